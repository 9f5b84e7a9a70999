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
the feedforward command is the planned move's (docs/controllers.md, section 5).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import control as ct
import numpy as np
from numpy.typing import NDArray

from .checks import check_array, check_number
from .closed_loop import Measurement
from .errors import ParameterError
from .parameters import Design
from .plant import CoupledModel, build_model, linear_model, state_projection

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
    gain_margin, phase_margin_deg, crossover_hz
        Stability margins of the loop broken at the plant input (``inf`` where the loop never
        crosses the corresponding line).
    """

    plant: ct.StateSpace
    gain: NDArray[np.float64]
    kalman_gain: NDArray[np.float64]
    regulator_poles: NDArray[np.complex128]
    estimator_poles: NDArray[np.complex128]
    controller: ct.StateSpace
    gain_margin: float
    phase_margin_deg: float
    crossover_hz: float
    weights: LQGWeights = field(default_factory=LQGWeights)
    augmented_a: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 0)))
    augmented_b: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 1)))
    state_weight: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 0)))
    input_weight: float = 0.0
    riccati: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 0)))
    model: CoupledModel | None = None

    @property
    def dt(self) -> float:
        """Sample time, s."""
        return float(self.plant.dt)


def _output_rows(sys: ct.StateSpace, names: list[str]) -> NDArray[np.float64]:
    return np.vstack([sys.C[sys.output_labels.index(n)] for n in names])


def design_lqg(model: CoupledModel, dt: float, weights: LQGWeights | None = None, *,
               regulated_modes: int | None = None, margins: bool = True) -> LQGDesign:
    """Design the LQG for the design ``model`` (few modes, ``vf`` law) at sample time ``dt``.

    ``regulated_modes`` (default: all) limits the regulator to the lowest modes; the Kalman filter
    still estimates every mode of the design model, so the regulator is not misled by the others.

    Returns the gains, the poles of regulator and estimator, the controller as a StateSpace and the
    loop's stability margins at the plant input (``nan`` with ``margins=False``, which skips their
    frequency sweep: a tenth of a second).
    """
    weights = weights or LQGWeights()
    full = linear_model(model, supply_freq=0.0, dt=dt)
    plant = full[list(full.output_labels), "supply_freq"]
    a, b = plant.A, plant.B
    n = a.shape[0]
    n_modes = model.modes
    pos_row = _output_rows(plant, ["slider_pos"])
    tip_row = _output_rows(plant, ["tip_deflection"])
    tip_rate_row = np.zeros((1, n))
    tip_rate_row[0, 2 + n_modes:] = model.tip_gain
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
    # its gain padded with zeros for the others (which the filter still estimates)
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
    # Kalman filter on [slider_pos, root_strain]
    c_meas = _output_rows(plant, ["slider_pos", "root_strain"])
    g = np.hstack([b, np.zeros((n, n_modes))])
    g[2 + n_modes:, 1:] = np.eye(n_modes) * dt  # modal-acceleration noise enters the rates
    qn = np.diag([weights.input_noise**2, *([weights.modal_noise**2] * n_modes)])
    rn = np.diag([weights.position_noise**2, weights.strain_noise**2])
    _, p_prior, _ = ct.dlqe(a, g, c_meas, qn, rn)
    p_prior = np.asarray(p_prior)
    kalman = p_prior @ c_meas.T @ np.linalg.inv(c_meas @ p_prior @ c_meas.T + rn)
    estimator_poles = np.linalg.eigvals(a - a @ kalman @ c_meas)
    controller = _controller_system(a, b, c_meas, gain, kalman, dt, pos_row)
    loop = -(controller * plant[["slider_pos", "root_strain"], :])
    gm = pm = wgc = math.nan
    if margins:
        gm, pm, _, _, wgc, _ = ct.stability_margins(loop, returnall=False, method="frd")
    return LQGDesign(plant=plant, gain=gain, kalman_gain=kalman,
                     regulator_poles=np.asarray(regulator_poles),
                     estimator_poles=estimator_poles, controller=controller,
                     gain_margin=float(gm), phase_margin_deg=float(pm),
                     crossover_hz=float(wgc) / (2 * math.pi), weights=weights,
                     augmented_a=a_aug, augmented_b=b_aug, state_weight=q_kept,
                     input_weight=float(r[0, 0]), riccati=riccati, model=model)


def _controller_system(a, b, c, gain, kalman, dt, pos_row) -> ct.StateSpace:
    """The output-feedback law ``y -> u`` with state ``[x_prior, z]`` (reference set to zero)."""
    n = a.shape[0]
    kx, kz = gain[:, :n], gain[:, n:]
    eye = np.eye(n)
    # x_post = (I - M C) x_prior + M y ; u = -Kx x_post - Kz z
    # x_prior+ = A x_post + B u ; z+ = z + dt * pos_row x_post (the filtered position)
    post_x, post_y = eye - kalman @ c, kalman
    c_u = np.hstack([-kx @ post_x, -kz])
    d_u = -kx @ post_y
    a_x = a @ post_x + b @ c_u[:, :n]
    a_xz = b @ c_u[:, n:]
    a_z = dt * pos_row @ post_x
    a_c = np.block([[a_x, a_xz], [a_z, np.ones((1, 1))]])
    b_c = np.vstack([a @ post_y + b @ d_u, dt * pos_row @ post_y])
    return ct.ss(a_c, b_c, c_u, d_u, dt, inputs=["slider_pos", "root_strain"],
                 outputs=["supply_freq"], name="lqg_controller")


class ModalProjector:
    """Carries states of the design's models of any size onto one design model's coordinates.

    A state ``[y, w, eta_1..n, eta_1'..n']`` of the nominal design with ``n`` modes is projected
    with :func:`~mdfms_ctrl.plant.state_projection` (not cut by index); the matrices are built once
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
    a, b = reference_model.A, reference_model.B[:, 0]
    rows = [reference_model.output_labels.index(k) for k in ("slider_pos", "root_strain")]
    states = np.zeros((a.shape[0], len(feedforward) + 1))
    for k, u in enumerate(feedforward):
        states[:, k + 1] = a @ states[:, k] + b * u
    return states, reference_model.C[rows] @ states


class LQGController:
    """The LQG on deviations from the planned move: ``u = u_ff - K [x_dev, z]``.

    The planned move's feedforward ``u_ff`` (what is sent to the drive, Kloss-compensated) and its
    model command (the V/f command that makes the same motion on the linear reference model, the
    nominal plant with possibly more modes than the filter's design model) are known in advance;
    the model command run through the reference model predicts the encoder and strain signals, the
    Kalman filter estimates the *deviation* of the plant from that prediction, and the regulator
    drives it to zero. The MPC uses the same reference (docs/controllers.md, section 5). On the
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
        :func:`~mdfms_ctrl.moves.frequency_command`; 0 Hz after its end.
    reference_model
        ZOH-discrete model at the same sample time with input ``supply_freq`` and outputs
        including ``slider_pos`` and ``root_strain``; default: the design's own model.
    model_command
        The command that makes the planned motion on ``reference_model`` (default: the
        feedforward itself, when the drive and the reference model share one torque law).
    max_frequency, max_rate
        The drive's limits, Hz and Hz/s (default: none).
    """

    def __init__(self, design: LQGDesign, feedforward: NDArray[np.float64],
                 reference_model: ct.StateSpace | None = None, *,
                 model_command: NDArray[np.float64] | None = None,
                 max_frequency: float = math.inf, max_rate: float = math.inf) -> None:
        self.design = design
        self.dt = design.dt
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
        n = design.plant.nstates
        self._a, self._b = design.plant.A, design.plant.B[:, 0]
        self._c = np.vstack([design.plant.C[design.plant.output_labels.index(k)]
                             for k in ("slider_pos", "root_strain")])
        self._pos = self._c[0]
        self._kx, self._kz = design.gain[0, :n], float(design.gain[0, n])
        self._m = design.kalman_gain
        self.reset()

    def reset(self) -> None:
        """Deviation estimate and integral at zero, the drive at rest, the counters at zero."""
        self._x = np.zeros(self._a.shape[0])
        self._z = 0.0
        self._k = 0
        self._u_prev = 0.0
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
            return self._x
        return self._x + self._m @ (measured - y_ref - self._c @ self._x)

    def _applied(self, u: float) -> float:
        """``u`` clipped as the drive will apply it (range, then rate from the last command)."""
        step = self.max_rate * self.dt
        return min(max(u, self._u_prev - step, -self.max_frequency),
                   self._u_prev + step, self.max_frequency)

    def _finish(self, x_post: NDArray[np.float64], u_ff: float, correction: float,
                position_error: float) -> float:
        """Apply the limits, hold the integral while clipped, predict with the applied command."""
        requested = u_ff + correction
        u = self._applied(requested)
        if u != requested:
            self.clipped_commands += 1
        else:
            self._z += self.dt * position_error
        self._x = self._a @ x_post + self._b * (u - u_ff)
        self._u_prev = u
        self._k += 1
        self._max_correction = max(self._max_correction, abs(correction))
        return u

    def step(self, t: float, measurement: Measurement) -> float:
        """One sample: filter the deviation, feed it back, predict with the applied command."""
        y_ref, u_ff = self._ref(self._k)
        x_post = self._filtered(measurement, y_ref)
        correction = -float(self._kx @ x_post) - self._kz * self._z
        return self._finish(x_post, u_ff, correction, float(self._pos @ x_post))

    def stats(self) -> dict[str, Any]:
        """Largest feedback correction (Hz), rejected sensor samples and clipped commands."""
        return {"max_correction_hz": self._max_correction,
                "rejected_samples": self.rejected_samples,
                "clipped_commands": self.clipped_commands}


def closed_loop_spectral_radius(design: LQGDesign, plant: Design, *, modes: int = 6,
                                delay_samples: int = 0) -> float:
    """The largest pole magnitude of the LQG's linear closed loop with ``plant`` (its linear model,
    ``modes`` modes, two-way, ``vf``, ZOH at the LQG's sample time), the command reaching the drive
    ``delay_samples`` late: below 1 is stable.

    Without active constraints the MPC's law is the LQR's (tests/test_mpc.py), so this is also the
    linear stability check of an MPC member with this LQG's filter and gain.
    """
    model = build_model(plant, modes=modes, coupling="two-way", torque_law="vf")
    sys = linear_model(model, supply_freq=0.0, dt=design.dt)[["slider_pos", "root_strain"],
                                                            "supply_freq"]
    for _ in range(delay_samples):
        sys = sys * ct.ss([[0.0]], [[1.0]], [[1.0]], [[0.0]], design.dt)
    return float(np.max(np.abs(ct.feedback(sys, design.controller, sign=+1).poles())))
