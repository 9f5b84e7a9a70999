"""LQR and LQG on the design model: integral action on the slider, weights on the tip.

The design model is the ZOH-discrete linear plant with few modes (``vf`` law, two-way coupling),
input ``supply_freq``. Its state is augmented with the integral of the slider's position error,
``z_{k+1} = z_k + dt (y_k - y_ref,k)``. The cost weights outputs, not raw states (MODEL_NOTES: a
tight slider weight pins the base and caps the arm's damping; Rayleigh-Ritz coordinates are coupled
through the tip mass, so modal weights are taken through the tip's deflection and rate)::

    J = sum (z_k^T W z_k + R u_k^2),   z = [slider error, tip deflection, tip rate, slider speed,
                                            position integral]

with Bryson's rule ``W = diag(1 / max^2)`` (:func:`bryson_weights`). A steady-state Kalman filter
(``control.dlqe``) estimates the state from the motor encoder and the root strain gauge; the
controller uses the filtered (current) estimate. The reference is the planned move run through the
design model, so in the nominal case the feedback only corrects what the model did not foresee;
the feedforward command is the planned move's (docs/notes, note 5).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import control as ct
import numpy as np
from numpy.typing import NDArray
from scipy import signal

from ..checks import check_array, check_integer, check_number
from ..errors import ParameterError
from ..model.closed_loop import Measurement, reachable_command
from ..model.parameters import Design
from ..model.plant import CoupledModel, build_model, linear_model, state_projection, zoh_states
from .moves import PlantResponse

__all__ = [
    "LQGController",
    "LQGDesign",
    "LQGWeights",
    "ModalProjector",
    "bryson_weights",
    "closed_loop_spectral_radius",
    "design_lqg",
    "run_reference",
]


@dataclass(frozen=True)
class LQGWeights:
    """Bryson's-rule maxima of the weighted signals, and the noise levels of the Kalman filter.

    Attributes
    ----------
    slider_error
        Acceptable slider position error, m.
    tip_deflection
        Acceptable tip deflection, m.
    tip_rate
        Acceptable tip deflection rate, m/s.
    slider_speed
        Acceptable slider speed error, m/s.
    position_integral
        Acceptable integral of the slider position error, m s.
    command
        Acceptable supply-frequency correction, Hz.
    input_noise
        Standard deviation of the process noise on the supply frequency, Hz (model error).
    modal_noise
        Standard deviation of the process noise on the modal accelerations (model error).
    position_noise
        Standard deviation of the slider position measurement, m.
    strain_noise
        Standard deviation of the root strain measurement (noise and unmodelled modes).
    """

    slider_error: float = 1e-3
    tip_deflection: float = 1e-3
    tip_rate: float = 1e-2
    slider_speed: float = 0.02
    position_integral: float = 1e-2
    command: float = 0.3
    input_noise: float = 0.5
    modal_noise: float = 0.5
    position_noise: float = 5e-6
    strain_noise: float = 5e-6

    def __post_init__(self) -> None:
        for name, value in self.__dict__.items():
            if not (value > 0 and math.isfinite(value)):
                raise ParameterError(f"LQG weight {name} = {value} must be finite and > 0")


def bryson_weights(maxima: NDArray[np.float64]) -> NDArray[np.float64]:
    """Bryson's rule: ``diag(1 / max_i^2)``."""
    maxima = np.asarray(maxima, dtype=float)
    if np.any(maxima <= 0) or not np.all(np.isfinite(maxima)):
        raise ParameterError("Bryson maxima must be finite and > 0")
    return np.diag(1.0 / maxima**2)


@dataclass(frozen=True)
class LQGDesign:
    """A designed LQG: the discrete design model, gains, closed-loop poles and margins.

    Attributes
    ----------
    plant
        The ZOH-discrete design model (``control.StateSpace``, input ``supply_freq``).
    gain
        State-feedback gain ``K`` on ``[x, z]`` (``u = -K [x - x_ref, z]``).
    kalman_gain
        Filter gain ``M``: ``x_post = x_prior + M (y - C x_prior)``, outputs ``[slider_pos,
        root_strain]``.
    regulator_poles, estimator_poles
        Eigenvalues of ``A - B K`` (augmented) and of ``A - A M C`` (the prior's error dynamics).
    augmented_a, augmented_b
        The augmented model ``[x, z]`` the regulator was designed on.
    state_weight, input_weight, riccati
        ``Q``, ``R`` and the DARE solution ``S`` of the regulator on the augmented model (with
        zeros for the modes it does not regulate): an MPC's stage and terminal costs.
    controller
        The output-feedback controller as a ``control.StateSpace`` from ``[slider_pos,
        root_strain]`` to ``supply_freq`` (feedforward and reference left out).
    model
        The coupled design model the regulator and filter were designed on.
    measured_outputs
        The outputs of ``plant`` the filter compares with the sensors: ``slider_pos`` and
        ``root_strain``, or ``root_strain_filtered`` with a roll-off.
    strain_roll_off
        The strain roll-off filter's cutoff in Hz, or ``None``; with one, ``plant`` ends with the
        filter's states (its matrices: :attr:`roll_off`).
    delay
        The computation delay (samples) the controller predicts across.
    loop
        The loop broken at the plant input (``-controller * plant`` on the measured outputs, the
        delay included), or ``None``. Its stability margins, :attr:`gain_margin`,
        :attr:`phase_margin_deg` and :attr:`crossover_hz` (``inf`` where the loop never crosses
        the corresponding line, ``nan`` without the loop), are computed when first asked for: their
        frequency sweep was 0.1-0.5 s of an MPC's design, which no controller needs.
    """

    plant: ct.StateSpace
    gain: NDArray[np.float64]
    kalman_gain: NDArray[np.float64]
    regulator_poles: NDArray[np.complex128]
    estimator_poles: NDArray[np.complex128]
    controller: ct.StateSpace
    weights: LQGWeights = field(default_factory=LQGWeights)
    augmented_a: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 0)))
    augmented_b: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 1)))
    state_weight: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 0)))
    input_weight: float = 0.0
    riccati: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 0)))
    model: CoupledModel | None = None
    measured_outputs: tuple[str, str] = ("slider_pos", "root_strain")
    strain_roll_off: float | None = None
    delay: int = 0
    loop: ct.StateSpace | None = None

    @functools.cached_property
    def margins(self) -> tuple[float, float, float]:
        """``(gain margin, phase margin in degrees, crossover frequency in Hz)`` of :attr:`loop`,
        read on :data:`MARGIN_GRID` frequencies to the Nyquist frequency (python-control's own
        choice of grid converts the loop to a transfer function, badly conditioned for the larger
        loops); ``nan`` without the loop."""
        if self.loop is None:
            return math.nan, math.nan, math.nan
        omega = np.logspace(-2, math.log10(math.pi / self.dt), MARGIN_GRID)
        gm, pm, _, _, wgc, _ = ct.stability_margins(ct.frd(self.loop, omega), returnall=False)
        return float(gm), float(pm), float(wgc) / (2 * math.pi)

    @property
    def gain_margin(self) -> float:
        """The loop's gain margin (:attr:`margins`)."""
        return self.margins[0]

    @property
    def phase_margin_deg(self) -> float:
        """The loop's phase margin in degrees (:attr:`margins`)."""
        return self.margins[1]

    @property
    def crossover_hz(self) -> float:
        """The loop's gain-crossover frequency in Hz (:attr:`margins`)."""
        return self.margins[2]

    @functools.cached_property
    def roll_off(self) -> tuple[NDArray[np.float64], ...] | None:
        """The roll-off filter's matrices ``(a, b, c, d)`` (:func:`roll_off_filter`), or ``None``."""
        if self.strain_roll_off is None:
            return None
        return roll_off_filter(self.strain_roll_off, self.dt)

    @functools.cached_property
    def measurement_rows(self) -> NDArray[np.float64]:
        """The rows of ``plant``'s C the filter compares with the encoder and the gauge."""
        return _output_rows(self.plant, list(self.measured_outputs))

    @functools.cached_property
    def raw_strain_row(self) -> NDArray[np.float64]:
        """The row of ``plant``'s C of the unfiltered root strain."""
        return self.plant.C[self.plant.output_labels.index("root_strain")]

    def roll_off_filter(self) -> RollOff | None:
        """A fresh :class:`RollOff` for the measured strain (``None`` without a roll-off)."""
        return None if self.roll_off is None else RollOff(self.roll_off)

    @property
    def filter_matrices(self) -> FilterMatrices:
        """The Kalman filter's discrete matrices (what an export writes)."""
        return FilterMatrices(self.plant.A, self.plant.B[:, 0], self.measurement_rows,
                              self.kalman_gain)

    @property
    def regulator_gains(self) -> tuple[NDArray[np.float64], float]:
        """``(kx, kz)``: the regulator's gain on the deviation state and on the integral of the
        slider's deviation (``u = u_ff - kx x - kz z``)."""
        n = self.plant.nstates
        return self.gain[0, :n], float(self.gain[0, n])

    @property
    def dt(self) -> float:
        """Sample time, s."""
        return float(self.plant.dt)


class FilterMatrices(NamedTuple):
    """A Kalman filter of the deviation from a plan: ``x+ = a x + b du``, the measured outputs
    ``c x`` (slider position, root strain), the measurement update ``x + m (y - c x)``."""

    a: NDArray[np.float64]
    b: NDArray[np.float64]
    c: NDArray[np.float64]
    m: NDArray[np.float64]


def _output_rows(sys: ct.StateSpace, names: list[str]) -> NDArray[np.float64]:
    return np.vstack([sys.C[sys.output_labels.index(n)] for n in names])


ROLL_OFF_ORDER = 4
"""Order of the strain gauge's roll-off filter (Butterworth, :func:`roll_off_filter`)."""


def roll_off_filter(cutoff: float, dt: float) -> tuple[NDArray[np.float64], ...]:
    """The discrete Butterworth low-pass of order :data:`ROLL_OFF_ORDER` at ``cutoff`` Hz for sample
    time ``dt``, as state-space matrices ``(a, b, c, d)`` (SciPy's design, bilinear with prewarping).
    """
    nyquist = 0.5 / dt
    cutoff = check_number("strain_roll_off", cutoff, "Hz", low=0, high=nyquist, low_open=True,
                          high_open=True)
    return _butterworth(cutoff, float(dt))


@functools.lru_cache(maxsize=16)
def _butterworth(cutoff: float, dt: float) -> tuple[NDArray[np.float64], ...]:
    """:func:`roll_off_filter`'s matrices, designed once per cutoff and sample time (read-only: the
    bank's 14 filters share one design, 3 ms of SciPy each, twice per filter)."""
    # a cascade of second-order sections, each well conditioned (one polynomial of order 4 with
    # its poles this close to 1 is not)
    a, b, c, d = np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), np.ones((1, 1))
    for section in signal.butter(ROLL_OFF_ORDER, cutoff, fs=1 / dt, output="sos"):
        a2, b2, c2, d2 = (np.atleast_2d(np.asarray(v, dtype=float))
                          for v in signal.tf2ss(section[:3], section[3:]))
        m = a.shape[0]
        a = np.block([[a, np.zeros((m, a2.shape[0]))], [b2 @ c, a2]])
        b, c, d = np.vstack([b, b2 @ d]), np.hstack([d2 @ c, c2]), d2 @ d
    for matrix in (a, b, c, d):
        matrix.flags.writeable = False
    return a, b, c, d


class RollOff:
    """The strain roll-off filter running on one signal, sample by sample (state kept).

    Parameters
    ----------
    matrices
        ``(a, b, c, d)`` from :func:`roll_off_filter`.
    """

    def __init__(self, matrices: tuple[NDArray[np.float64], ...]) -> None:
        self._a, b, c, d = matrices
        self._b, self._c, self._d = b[:, 0], c[0], float(d[0, 0])
        self.state = np.zeros(self._a.shape[0])

    def __call__(self, value: float) -> float:
        """The filtered value of this sample's input (the state then moves on)."""
        out = float(self._c @ self.state) + self._d * value
        self.state = self._a @ self.state + self._b * value
        return out


def measurement_update(design: LQGDesign, x: NDArray[np.float64], deviation: NDArray[np.float64],
                       roll_off: RollOff | None) -> NDArray[np.float64]:
    """The Kalman filter's measurement update of the deviation estimate ``x`` with the sensors'
    ``deviation`` from the plan's prediction (encoder, strain), shared by the LQG and the MPC.

    ``roll_off`` (the design's, running) filters the strain's deviation first; through a sample
    that is not finite it is fed the estimate's own strain and ``x`` is returned unchanged (the
    filter predicts through it)."""
    ok = bool(np.all(np.isfinite(deviation)))
    if roll_off is not None:
        deviation = deviation.copy()
        deviation[1] = roll_off(float(deviation[1]) if ok else float(design.raw_strain_row @ x))
    if not ok:
        return x
    return x + design.kalman_gain @ (deviation - design.measurement_rows @ x)


def design_lqg(model: CoupledModel, dt: float, weights: LQGWeights | None = None, *,
               regulated_modes: int | None = None, margins: bool = True,
               strain_roll_off: float | None = None, delay: int = 0) -> LQGDesign:
    """Design the LQG for the design ``model`` (few modes, ``vf`` law) at sample time ``dt``.

    ``regulated_modes`` (default: all) limits the regulator to the lowest modes; the Kalman filter
    still estimates every mode of the design model, so the regulator is not misled by the others.

    ``strain_roll_off`` (Hz): the filter sees the root strain through a Butterworth low-pass
    (:func:`roll_off_filter`) whose states are part of its model, so the first mode's phase through
    it is known while the higher modes the model leaves out are not fed back (docs/notes, note 14).
    ``delay`` (samples): the loop's computation delay the controller predicts across.

    Returns the gains, the poles of regulator and estimator, the controller as a StateSpace and the
    loop broken at the plant input, whose stability margins are computed when first asked for
    (``margins=False`` keeps no loop: the margins are then ``nan``).
    """
    weights = weights or LQGWeights()
    delay = check_integer("delay", delay, low=0, high=100, unit="samples")
    full = linear_model(model, supply_freq=0.0, dt=dt)
    physical = full[list(full.output_labels), "supply_freq"]
    n_modes = model.modes
    roll_off = None if strain_roll_off is None else roll_off_filter(strain_roll_off, dt)
    plant = physical if roll_off is None else _with_roll_off(physical, roll_off)
    measured_outputs = ("slider_pos", "root_strain" if roll_off is None else "root_strain_filtered")
    a, b = plant.A, plant.B
    n = a.shape[0]
    pos_row = _output_rows(plant, ["slider_pos"])
    tip_row = _output_rows(plant, ["tip_deflection"])
    tip_rate_row = np.zeros((1, n))
    tip_rate_row[0, model.rates] = model.tip_gain  # (the dq model's fluxes come after them)
    speed_row = _output_rows(plant, ["slider_vel"])
    # augmented state [x, z], z integrates the position error
    a_aug = np.block([[a, np.zeros((n, 1))], [dt * pos_row, np.ones((1, 1))]])
    b_aug = np.vstack([b, np.zeros((1, 1))])
    rows = np.vstack([
        np.hstack([pos_row, [[0.0]]]), np.hstack([tip_row, [[0.0]]]),
        np.hstack([tip_rate_row, [[0.0]]]), np.hstack([speed_row, [[0.0]]]),
        np.hstack([np.zeros((1, n)), [[1.0]]]),
    ])
    w = bryson_weights(np.array([weights.slider_error, weights.tip_deflection, weights.tip_rate,
                                 weights.slider_speed, weights.position_integral]))
    q = rows.T @ w @ rows
    q = 0.5 * (q + q.T)
    r = bryson_weights(np.array([weights.command]))
    regulated = n_modes if regulated_modes is None else int(regulated_modes)
    if not 1 <= regulated <= n_modes:
        raise ParameterError(f"regulated_modes = {regulated} is outside [1, {n_modes}]")
    # the regulator acts on the first `regulated` modes: a modal truncation of the augmented model,
    # its gain padded with zeros for the others (which the filter still estimates) and for the
    # roll-off's states (which the command cannot move)
    keep = [0, 1, *range(2, 2 + regulated), *range(2 + n_modes, 2 + n_modes + regulated), n]
    gain_kept, riccati_kept, _ = ct.dlqr(a_aug[np.ix_(keep, keep)], b_aug[keep],
                                         q[np.ix_(keep, keep)], r)
    gain = np.zeros((1, n + 1))
    gain[0, keep] = np.asarray(gain_kept)[0]
    riccati = np.zeros((n + 1, n + 1))
    riccati[np.ix_(keep, keep)] = np.asarray(riccati_kept)
    q_kept = np.zeros_like(q)
    q_kept[np.ix_(keep, keep)] = q[np.ix_(keep, keep)]
    regulator_poles = np.linalg.eigvals(a_aug - b_aug @ gain)
    # Kalman filter on [slider_pos, root_strain (filtered with a roll-off)]
    c_meas = _output_rows(plant, list(measured_outputs))
    g = np.zeros((n, 1 + n_modes))
    g[:, :1] = b
    g[model.rates, 1:] = np.eye(n_modes) * dt  # modal-acceleration noise enters the rates
    qn = np.diag([weights.input_noise**2, *([weights.modal_noise**2] * n_modes)])
    rn = np.diag([weights.position_noise**2, weights.strain_noise**2])
    _, p_prior, _ = ct.dlqe(a, g, c_meas, qn, rn)
    p_prior = np.asarray(p_prior)
    kalman = p_prior @ c_meas.T @ np.linalg.inv(c_meas @ p_prior @ c_meas.T + rn)
    estimator_poles = np.linalg.eigvals(a - a @ kalman @ c_meas)
    controller = _controller_system(a, b, c_meas, gain, kalman, dt, pos_row, delay)
    if roll_off is not None:  # the controller's input is the raw strain
        raw = ct.ss([], [], [], [[1.0]], dt)
        filtered = ct.ss(*roll_off, dt)
        controller = ct.ss(controller * ct.append(raw, filtered), inputs=["slider_pos",
                           "root_strain"], outputs=["supply_freq"], name="lqg_controller")
    loop = None
    if margins:
        loop = -(controller * _delayed(physical[["slider_pos", "root_strain"], :], delay))
    return LQGDesign(plant=plant, gain=gain, kalman_gain=kalman,
                     regulator_poles=np.asarray(regulator_poles),
                     estimator_poles=estimator_poles, controller=controller, weights=weights,
                     augmented_a=a_aug, augmented_b=b_aug, state_weight=q_kept,
                     input_weight=float(r[0, 0]), riccati=riccati, model=model,
                     measured_outputs=measured_outputs, delay=delay,
                     strain_roll_off=strain_roll_off, loop=loop)


MARGIN_GRID = 2000
"""Frequencies (log-spaced, 0.01 rad/s to Nyquist) the stability margins are read on."""


def _with_roll_off(plant: ct.StateSpace, roll_off: tuple[NDArray[np.float64], ...]
                   ) -> ct.StateSpace:
    """``plant`` with the roll-off filter on its root strain appended: states ``[x, f]``, the
    outputs padded, and the filtered strain as output ``root_strain_filtered``."""
    af, bf, cf, df = roll_off
    n, m = plant.nstates, af.shape[0]
    strain = plant.C[plant.output_labels.index("root_strain")][None, :]
    a = np.block([[plant.A, np.zeros((n, m))], [bf @ strain, af]])
    b = np.vstack([plant.B, np.zeros((m, plant.ninputs))])
    c = np.vstack([np.hstack([plant.C, np.zeros((plant.noutputs, m))]),
                   np.hstack([df @ strain, cf])])
    d = np.vstack([plant.D, np.zeros((1, plant.ninputs))])
    return ct.ss(a, b, c, d, plant.dt, inputs=list(plant.input_labels),
                 outputs=[*plant.output_labels, "root_strain_filtered"],
                 states=[*plant.state_labels, *(f"roll_off_{i}" for i in range(m))])


def _delayed(sys: ct.StateSpace, samples: int) -> ct.StateSpace:
    """``sys`` with its input ``samples`` samples late."""
    for _ in range(samples):
        sys = sys * ct.ss([[0.0]], [[1.0]], [[1.0]], [[0.0]], sys.dt)
    return sys


def _controller_system(a, b, c, gain, kalman, dt, pos_row, delay: int = 0) -> ct.StateSpace:
    """The output-feedback law ``y -> u`` with state ``[x_prior, z, u_1 .. u_delay]`` (reference
    set to zero; ``u_i`` the commands in flight, oldest first).

    Each quantity is a linear map of the state ``s`` and the input ``y``, built step by step::

        x_post = (I - M C) x_prior + M y
        x_0, z_0 = x_post, z;  x_i = A x_(i-1) + B u_i,  z_i = z_(i-1) + dt pos x_(i-1)
        u = -Kx x_delay - Kz z_delay
        x_prior+ = A x_post + B u_1 (u itself without a delay),  z+ = z + dt pos x_post
    """
    n = a.shape[0]
    kx, kz = gain[:, :n], gain[:, n:]
    # each quantity as a pair (matrix on the state s, matrix on the input y)
    select = np.eye(n + 1 + delay)
    no_y = np.zeros((1, 2))
    x_prior, z = (select[:n], np.zeros((n, 2))), (select[n:n + 1], no_y)
    flight = [(select[n + 1 + i:n + 2 + i], no_y) for i in range(delay)]
    post = ((np.eye(n) - kalman @ c) @ x_prior[0], kalman)
    x_i, z_i = post, z
    for u_i in flight:
        z_i = tuple(zi + dt * pos_row @ xi for zi, xi in zip(z_i, x_i, strict=True))
        x_i = tuple(a @ xi + b @ ui for xi, ui in zip(x_i, u_i, strict=True))
    u = tuple(-kx @ xi - kz @ zi for xi, zi in zip(x_i, z_i, strict=True))
    applied = flight[0] if delay else u
    following = [
        tuple(a @ p + b @ q for p, q in zip(post, applied, strict=True)),  # x_prior+
        tuple(zz + dt * pos_row @ p for zz, p in zip(z, post, strict=True)),  # z+
        *flight[1:], *([u] if delay else []),  # the commands in flight move up by one
    ]
    return ct.ss(np.vstack([f[0] for f in following]), np.vstack([f[1] for f in following]),
                 u[0], u[1], dt, inputs=["slider_pos", "root_strain"], outputs=["supply_freq"],
                 name="lqg_controller")


class ModalProjector:
    """Carries states of the design's models of any size onto one design model's coordinates.

    A state ``[y, w, eta_1..n, eta_1'..n']`` of the nominal design with ``n`` modes is projected
    with :func:`~mdfms_ctrl.model.plant.state_projection` (not cut by index); the matrices are built once
    per size. A simulated plant's state is read in the nominal model's modal basis (exact where the
    plant differs from it only in Young's modulus, which scales the stiffness alone).
    """

    def __init__(self, target: CoupledModel) -> None:
        self.target = target
        self._matrices: dict[int, NDArray[np.float64]] = {}

    def __call__(self, state: NDArray[np.float64]) -> NDArray[np.float64]:
        """The state in the target's coordinates."""
        size = len(state)
        if size < 4 or size % 2:
            raise ParameterError(f"a plant state has 2 + 2 n entries (n >= 1 modes), not {size}")
        matrix = self._matrices.get(size)
        if matrix is None:
            t = self.target
            source = build_model(t.design, modes=(size - 2) // 2, coupling=t.coupling,
                                 torque_law=t.torque_law)
            matrix = self._matrices[size] = state_projection(source, t)
        return matrix @ state


def run_reference(reference_model: ct.StateSpace, feedforward: NDArray[np.float64]
                  ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """States and measured signals ``[slider_pos, root_strain]`` of the reference model under the
    feedforward command, one column per sample (before that sample's input takes effect)."""
    rows = [reference_model.output_labels.index(k) for k in ("slider_pos", "root_strain")]
    states = zoh_states(reference_model.A, reference_model.B[:, 0], feedforward).T
    return states, reference_model.C[rows] @ states


class LQGController:
    """The LQG on deviations from the planned move: ``u = u_ff - K [x_dev, z]``.

    The planned move's feedforward ``u_ff`` (what is sent to the drive, Kloss-compensated) and its
    model command (the V/f command that makes the same motion on the linear reference model, the
    nominal plant with possibly more modes than the filter's design model) are known in advance;
    the model command run through the reference model predicts the encoder and strain signals, the
    Kalman filter estimates the *deviation* of the plant from that prediction, and the regulator
    drives it to zero. The MPC uses the same reference (docs/notes, note 5). On the
    nominal plant the deviation stays near zero and the move is the planned one; off nominal, the
    filter sees the difference and the feedback damps it.

    Every command is what the drive will apply: clipped to ``max_frequency`` and to
    ``max_rate * dt`` from the previous one, and the filter advances with that applied command, not
    the one the regulator asked for. While the command is clipped, the integral of the slider error
    is held (clamping anti-windup). A sample with a non-finite encoder or strain reading is not
    used: the filter predicts through it, and the sample is counted (``rejected_samples``).

    Parameters
    ----------
    design
        From :func:`design_lqg`.
    feedforward
        The planned move's supply-frequency samples (Hz) sent to the drive, from
        :func:`~mdfms_ctrl.control.moves.frequency_command`; 0 Hz after its end.
    reference_model
        ZOH-discrete model at the same sample time with input ``supply_freq`` and outputs
        including ``slider_pos`` and ``root_strain``; default: the design's own model.
    model_command
        The command that makes the planned motion on ``reference_model`` (default: the
        feedforward itself, when the drive and the reference model share one torque law).
    max_frequency, max_rate
        The drive's limits, Hz and Hz/s (default: none).
    strain
        The root strain the filter is to expect over the first samples, in place of the
        reference model's prediction (:func:`~mdfms_ctrl.control.moves.simulated_strain`: the
        nonlinear model's under the feedforward); default: the reference model's throughout.
    response
        The slider position and the root strain the filter is to expect over its samples, in
        place of the reference model's and of ``strain``: the nonlinear plant's response to the
        feedforward (:func:`~mdfms_ctrl.control.moves.simulated_response`), for a feedforward
        corrected on the plant itself, whose path is the plant's
        (:func:`~mdfms_ctrl.control.mpc.build_reference`); its states are what a full-state
        regulator deviates from (``machine_states``).

    The design's computation delay ``d`` (``design.delay``: the command computed from sample
    ``k``'s measurement reaches the drive at ``k + d``) is predicted across: the regulator acts on
    the estimate carried through the commands in flight, with the feedforward of the sample its
    command reaches. With a strain roll-off the strain's deviation from the reference passes the
    roll-off filter before the filter sees it (docs/notes, note 14).
    """

    def __init__(self, design: LQGDesign, feedforward: NDArray[np.float64],
                 reference_model: ct.StateSpace | None = None, *,
                 model_command: NDArray[np.float64] | None = None,
                 max_frequency: float = math.inf, max_rate: float = math.inf,
                 strain: NDArray[np.float64] | None = None,
                 response: PlantResponse | None = None) -> None:
        self.design = design
        self.dt = design.dt
        self.delay = design.delay
        self.feedforward = check_array("feedforward", feedforward, "Hz")
        driven = self.feedforward if model_command is None else check_array(
            "model_command", model_command, "Hz")
        if len(driven) != len(self.feedforward):
            raise ParameterError(f"model_command has {len(driven)} samples, the feedforward "
                                 f"{len(self.feedforward)}")
        self.max_frequency = check_number("max_frequency", max_frequency, "Hz", low=0,
                                          low_open=True) if math.isfinite(max_frequency) \
            else math.inf
        self.max_rate = check_number("max_rate", max_rate, "Hz/s", low=0, low_open=True) \
            if math.isfinite(max_rate) else math.inf
        reference = design.plant if reference_model is None else reference_model
        if not math.isclose(float(reference.dt), self.dt):
            raise ParameterError(
                f"reference model sample time {reference.dt} s differs from the design's {self.dt} s"
            )
        self.reference_states, self.reference = run_reference(reference, driven)
        if strain is not None:
            self.reference[1, :len(strain)] = check_array("strain", strain, "-")[
                :self.reference.shape[1]]
        self.machine_states = None if response is None else response.states
        if response is not None:
            known = min(len(response.slider_pos), self.reference.shape[1])
            self.reference[0, :known] = response.slider_pos[:known]
            self.reference[1, :known] = response.strain[:known]
        self._a, self._b, self._c, self._m = design.filter_matrices
        self._pos = self._c[0]
        self._kx, self._kz = design.regulator_gains
        self.reset()

    def reset(self) -> None:
        """Deviation estimate and integral at zero, the drive at rest, the counters at zero."""
        self._x = np.zeros(self._a.shape[0])
        self._z = 0.0
        self._k = 0
        self._u_prev = 0.0  # the last command computed (the drive's, without a delay)
        self._in_flight = [0.0] * self.delay  # computed, not yet at the drive
        self._roll_off = self.design.roll_off_filter()
        self._max_correction = 0.0
        self.rejected_samples = 0
        self.clipped_commands = 0

    def _ref(self, k: int) -> tuple[NDArray[np.float64], float]:
        last = self.reference.shape[1] - 1
        u_ff = self.feedforward[k] if k < len(self.feedforward) else 0.0
        return self.reference[:, min(k, last)], float(u_ff)

    def _filtered(self, measurement: Measurement, y_ref: NDArray[np.float64]
                  ) -> NDArray[np.float64]:
        """The deviation estimate after this sample (the prediction alone if it is not finite)."""
        measured = np.array([measurement.slider_pos, measurement.root_strain], dtype=float)
        if not np.all(np.isfinite(measured)):
            self.rejected_samples += 1
        return measurement_update(self.design, self._x, measured - y_ref, self._roll_off)

    def _finish(self, x_post: NDArray[np.float64], position_error: float) -> float:
        """Feed back the deviation ``x_post`` (predicted across the delay), apply the limits, hold
        the integral while clipped, predict with the command the drive applies now."""
        x, z, k = self._ahead(x_post)
        correction = -float(self._kx @ x) - self._kz * z
        requested = self._ref(k)[1] + correction
        u = reachable_command(requested, self._u_prev, self.max_frequency,
                              self.max_rate * self.dt)
        if u != requested:
            self.clipped_commands += 1
        else:
            self._z += self.dt * position_error
        self._u_prev = u
        if self.delay:
            self._in_flight.append(u)
            u_now = self._in_flight.pop(0)
        else:
            u_now = u
        self._x = self._a @ x_post + self._b * (u_now - self._ref(self._k)[1])
        self._k += 1
        self._max_correction = max(self._max_correction, abs(correction))
        return u

    def step(self, t: float, measurement: Measurement) -> float:
        """One sample: filter the deviation, feed it back, predict with the applied command."""
        y_ref, _ = self._ref(self._k)
        x_post = self._filtered(measurement, y_ref)
        return self._finish(x_post, float(self._pos @ x_post))

    def _ahead(self, x: NDArray[np.float64]) -> tuple[NDArray[np.float64], float, int]:
        """The deviation ``x`` and the integral predicted across the commands in flight, and the
        sample the next command reaches."""
        z, k = self._z, self._k
        for u in self._in_flight:
            z += self.dt * float(self._pos @ x)
            x = self._a @ x + self._b * (u - self._ref(k)[1])
            k += 1
        return x, z, k

    def stats(self) -> dict[str, Any]:
        """Largest feedback correction (Hz), rejected sensor samples and clipped commands."""
        return {"max_correction_hz": self._max_correction,
                "rejected_samples": self.rejected_samples,
                "clipped_commands": self.clipped_commands}


def closed_loop_spectral_radius(design: LQGDesign, plant: Design, *, modes: int = 6,
                                delay_samples: int | None = None) -> float:
    """The largest pole magnitude of the LQG's linear closed loop with ``plant`` (its linear model,
    ``modes`` modes, two-way, ``vf``, ZOH at the LQG's sample time; a plant whose design says
    ``dq``: the machine's fluxes as states, linearised at standstill), the command reaching the
    drive ``delay_samples`` late (default: the delay the design predicts across): below 1 is
    stable.

    Without active constraints the MPC's law is the LQR's (tests/test_mpc.py), so this is also the
    linear stability check of an MPC member with this LQG's filter and gain.
    """
    law = "dq" if plant.model.torque_law == "dq" else "vf"
    model = build_model(plant, modes=modes, coupling="two-way", torque_law=law)
    sys = linear_model(model, supply_freq=0.0, dt=design.dt)[["slider_pos", "root_strain"],
                                                            "supply_freq"]
    delay = design.delay if delay_samples is None else delay_samples
    return float(np.max(np.abs(ct.feedback(_delayed(sys, delay), design.controller,
                                           sign=+1).poles())))
