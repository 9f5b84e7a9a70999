"""The coupled plant: motor, screw, slider and flexible arm as python-control systems.

Generalized coordinates are the motor angle ``phi`` and the arm's modal coordinates ``eta``
(the clamped arm's Rayleigh-Ritz eigenvectors, mass-normalised: ``q = Phi eta``), so the arm's
mass matrix is the identity and its stiffness ``diag(omega_i^2)`` even with the tip mass. The
slider is ``y = r phi``. Lagrange's equations of seed Eqs. 4-7 give (docs/model.md, section 4)::

    two-way:  [J_M      r g^T] [phi'']   [M_dc - M_fz - M_L          ]
              [r g      I    ] [eta''] = [-2 zeta Omega eta' - Omega^2 eta]

    one-way:  [J_M      0    ] [phi'']   (the seed's model: Eqs. 14 and 21; the arm rides on the
              [r g      I    ] [eta''] =  slider's motion and does not load the motor)

with ``g = Phi^T c`` the modal coupling (corrected Eq. 17) and ``J_M`` from
:func:`~mdfms_ctrl.model.drive.drive_constants` (two-way: slider, arm and end effector reflected).

The state is ``x = [slider_pos, motor_speed, eta_1..eta_n, eta_1'..eta_n']``. The only
nonlinearities are the torque law and the friction, both scalar torques at the shaft, so the
equations are ``x' = A_mech x + b_torque * (M_dc(f1, omega) - M_friction(v) - M_L)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import control as ct
import numpy as np
from numpy.typing import NDArray
from scipy import linalg

from ..checks import check_number
from ..errors import ParameterError
from .beam import ArmMatrices, rayleigh_ritz
from .drive import DriveConstants, drive_constants, electromagnetic_torque, torque_gradients
from .induction import InductionMachine, flux_linearisation
from .parameters import Design

__all__ = [
    "FRICTION_SMOOTHING_SPEED",
    "INPUTS",
    "LINEAR_OUTPUTS",
    "NONLINEAR_OUTPUTS",
    "CoupledModel",
    "OperatingPoint",
    "build_model",
    "coupled_modes",
    "impulse_response",
    "linear_model",
    "nonlinear_system",
    "operating_point",
    "state_projection",
    "zoh_states",
]

INPUTS = ("supply_freq", "load_torque")
LINEAR_OUTPUTS = (
    "slider_pos", "slider_vel", "motor_speed", "tip_deflection", "root_strain", "tip_accel",
)
NONLINEAR_OUTPUTS = (*LINEAR_OUTPUTS, "motor_torque", "slip_speed")

FRICTION_SMOOTHING_SPEED = 1e-4
"""Slider speed (m/s) over which the Coulomb friction's sign is smoothed by ``tanh(v / v_s)``."""


@dataclass(frozen=True)
class CoupledModel:
    """The coupled plant's matrices, built once from a design by :func:`build_model`.

    Attributes
    ----------
    design
        The design it was built from.
    modes, coupling, torque_law
        The model settings in force (from ``design.model`` unless overridden).
    arm
        Rayleigh-Ritz matrices in the seed's assumed modes.
    drive
        Derived drive-train constants for this coupling.
    arm_frequencies
        Natural frequencies of the clamped arm, ``omega_i`` in rad/s (Rayleigh-Ritz).
    arm_modes
        ``Phi``, mass-normalised eigenvectors: ``q = Phi eta``, ``Phi^T M Phi = I``.
    modal_coupling
        ``g = Phi^T c`` in kg^(1/2).
    tip_gain
        Tip deflection per modal coordinate, ``W(L)^T Phi``.
    strain_gain
        Root surface strain per modal coordinate, ``(h/2) W''(0)^T Phi``.
    mass_matrix
        The generalized mass matrix of ``(phi, eta)`` (symmetric for two-way coupling).
    a_mech
        ``A`` of the mechanical system without the motor's torque law.
    b_torque
        The state derivative per unit net shaft torque.
    """

    design: Design
    modes: int
    coupling: str
    torque_law: str
    arm: ArmMatrices
    drive: DriveConstants
    arm_frequencies: NDArray[np.float64]
    arm_modes: NDArray[np.float64]
    modal_coupling: NDArray[np.float64]
    tip_gain: NDArray[np.float64]
    strain_gain: NDArray[np.float64]
    mass_matrix: NDArray[np.float64]
    a_mech: NDArray[np.float64]
    b_torque: NDArray[np.float64]
    state_names: tuple[str, ...] = field(default=())

    @property
    def n_states(self) -> int:
        """Number of states, ``2 + 2 * modes``."""
        return 2 + 2 * self.modes

    @property
    def coordinates(self) -> slice:
        """Where the modal coordinates ``eta_i`` are in the state (after the slider and the
        shaft; the linear model's drive states, the dq model's fluxes, come after the rates)."""
        return slice(2, 2 + self.modes)

    @property
    def rates(self) -> slice:
        """Where the modal rates ``eta_i'`` are in the state (after the coordinates)."""
        return slice(2 + self.modes, 2 + 2 * self.modes)

    @property
    def ratio(self) -> float:
        """Transmission ratio r = dy/dphi in m/rad."""
        return self.drive.transmission_ratio

    def friction_torque(self, slider_vel: NDArray[np.float64] | float) -> Any:
        """Friction load at the shaft (N m), opposing motion (seed Eq. 38, sign smoothed)."""
        return self.drive.load_torque * np.tanh(np.asarray(slider_vel) / FRICTION_SMOOTHING_SPEED)

    def output_matrices(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``C_mech`` and ``d_torque``: outputs ``y = C_mech x + d_torque * net_torque``.

        Only ``tip_accel`` (the absolute acceleration of the end effector, ``y'' + w''(L)``)
        depends on the net torque.
        """
        n = self.modes
        c = np.zeros((len(LINEAR_OUTPUTS), self.n_states))
        c[0, 0] = 1.0
        c[1, 1] = self.ratio
        c[2, 1] = 1.0
        c[3, 2:2 + n] = self.tip_gain
        c[4, 2:2 + n] = self.strain_gain
        accel_row = np.zeros(self.n_states)
        accel_row[1] = self.ratio
        accel_row[2 + n:] = self.tip_gain
        c[5] = accel_row @ self.a_mech
        d = np.zeros(len(LINEAR_OUTPUTS))
        d[5] = accel_row @ self.b_torque
        return c, d


def build_model(
    design: Design,
    *,
    modes: int | None = None,
    coupling: str | None = None,
    torque_law: str | None = None,
) -> CoupledModel:
    """Build the coupled plant's matrices from a design (docs/model.md, section 4).

    Parameters
    ----------
    design
        Validated design (:func:`~mdfms_ctrl.model.parameters.load_design`).
    modes, coupling, torque_law
        Override ``design.model``; validated as the design keys are.
    """
    if not isinstance(design, Design):
        raise ParameterError(f"design = {design!r:.80} is not a Design (load one with load_design)")
    changes = {k: v for k, v in
               {"model.modes": modes, "model.coupling": coupling, "model.torque_law": torque_law}
               .items() if v is not None}
    if changes:
        design = design.replace(**changes)
    settings = design.model
    n = settings.modes
    arm = rayleigh_ritz(design.arm, n)
    drive = drive_constants(design, settings.coupling)
    eigenvalues, shapes = linalg.eigh(arm.stiffness, arm.mass)
    # LAPACK returns each eigenvector with whatever sign: fix it (every mode's tip gain positive),
    # so that mode i means the same coordinate in models of any size (docs/model.md, section 4)
    shapes = shapes * np.where(arm.tip_shape @ shapes < 0, -1.0, 1.0)
    omega = np.sqrt(eigenvalues)
    g = shapes.T @ arm.coupling
    r = drive.transmission_ratio
    mass = np.eye(n + 1)
    mass[0, 0] = drive.shaft_inertia
    mass[1:, 0] = r * g
    if settings.coupling == "two-way":
        mass[0, 1:] = r * g
    inverse = linalg.inv(mass)
    zeta = np.array(settings.damping(n))
    a = np.zeros((2 + 2 * n, 2 + 2 * n))
    a[0, 1] = r
    a[2:2 + n, 2 + n:] = np.eye(n)
    dyn_rows = [1, *range(2 + n, 2 + 2 * n)]  # omega', eta''
    a[np.ix_(dyn_rows, range(2, 2 + n))] = inverse[:, 1:] @ -np.diag(omega**2)
    a[np.ix_(dyn_rows, range(2 + n, 2 + 2 * n))] = inverse[:, 1:] @ -np.diag(2 * zeta * omega)
    b = np.zeros(2 + 2 * n)
    b[dyn_rows] = inverse[:, 0]
    names = ("slider_pos", "motor_speed", *(f"mode{i + 1}" for i in range(n)),
             *(f"mode{i + 1}_rate" for i in range(n)))
    half_thickness = design.arm.thickness / 2
    return CoupledModel(
        design=design, modes=n, coupling=settings.coupling, torque_law=settings.torque_law,
        arm=arm, drive=drive, arm_frequencies=omega, arm_modes=shapes, modal_coupling=g,
        tip_gain=arm.tip_shape @ shapes, strain_gain=half_thickness * arm.root_curvature @ shapes,
        mass_matrix=mass, a_mech=a, b_torque=b, state_names=names,
    )


def state_projection(source: CoupledModel, target: CoupledModel) -> NDArray[np.float64]:
    """The matrix that maps a state of ``source`` onto the coordinates of ``target``.

    The slider position and motor speed carry over; the arm's deflection ``w = W^T Phi_s eta_s``
    (and its rate) is projected onto the target's modes in the target's mass inner product,
    ``eta_t = Phi_t^T M_ts Phi_s eta_s`` with ``M_ts`` the target arm's mass matrix between its
    ``m`` and the source's ``n`` assumed modes (the assumed modes are nested, so ``M_ts`` is the
    leading ``m x n`` block of the larger model's). For equal models it is the identity; cutting a
    state by index instead would mix modes whenever the bases differ (docs/model.md, section 4).
    """
    m, n = target.modes, source.modes
    arm = rayleigh_ritz(target.design.arm, max(m, n))
    cross = arm.mass[:m, :n]
    modal = target.arm_modes.T @ cross @ source.arm_modes
    projection = np.zeros((target.n_states, source.n_states))
    projection[0, 0] = projection[1, 1] = 1.0
    projection[2:2 + m, 2:2 + n] = modal
    projection[2 + m:, 2 + n:] = modal
    return projection


@dataclass(frozen=True)
class OperatingPoint:
    """Steady motion at a constant supply frequency, about which the plant is linearised.

    Attributes
    ----------
    supply_freq
        f1 in Hz.
    motor_speed
        Steady shaft speed omega_0 in rad/s, where the torque law balances the friction.
    slider_vel
        ``r omega_0`` in m/s.
    motor_torque
        Electromagnetic torque at the operating point (the friction load), N m.
    slip
        Slip ``1 - p omega_0 / (2 pi f1)`` (seed Eq. 40; Eq. 48 for the seed law), or 0 at f1 = 0.
    """

    supply_freq: float
    motor_speed: float
    slider_vel: float
    motor_torque: float
    slip: float


def operating_point(model: CoupledModel, supply_freq: float | None = None) -> OperatingPoint:
    """The steady motion of the plant at a constant supply frequency (default: rated frequency).

    The friction opposes the motion, which has the supply frequency's sign; at 0 Hz the plant
    rests and the friction holds it (zero torque).
    """
    f = (model.design.motor.rated_frequency if supply_freq is None
         else check_number("operating supply_freq", supply_freq, "Hz"))
    c = model.drive
    p = c.pole_pairs
    load = math.copysign(c.load_torque, f) if f != 0 else 0.0
    sync = 2 * math.pi * f / p
    law = model.torque_law
    if law == "seed":
        if f <= 0:
            raise ParameterError(
                f"operating supply_freq = {f:g} Hz: the seed torque law needs > 0 Hz"
            )
        slip = load * c.critical_slip / (2 * c.breakdown_torque)  # Eq. 48
        speed = sync * (1 - slip)
    elif law == "vf":
        speed = sync - load / c.vf_gradient
    else:
        tau = load / (2 * c.breakdown_torque)
        if abs(tau) >= 0.5:
            raise ParameterError(
                f"the friction load {c.load_torque:g} N m exceeds the breakdown torque "
                f"{c.breakdown_torque:g} N m: the motor cannot move the slider"
            )
        x = 2 * tau / (1 + math.sqrt(1 - 4 * tau * tau))  # small root of x/(1+x^2) = tau
        speed = sync - x * c.critical_slip_speed
    slip = 1 - speed / sync if f != 0 else 0.0
    return OperatingPoint(supply_freq=f, motor_speed=speed, slider_vel=model.ratio * speed,
                          motor_torque=load, slip=slip)


def linear_model(
    model: CoupledModel,
    *,
    supply_freq: float | None = None,
    dt: float | None = None,
    name: str = "mdfms_plant",
) -> ct.StateSpace:
    """The plant linearised about steady motion at ``supply_freq``, as a named StateSpace.

    Parameters
    ----------
    model
        From :func:`build_model`.
    supply_freq
        Operating supply frequency in Hz (default: the motor's rated frequency). For the ``vf``
        law the matrices do not depend on it.
    dt
        Sample time in s for a ZOH-discrete model; ``None`` for continuous time.
    name
        The system's name.

    Returns
    -------
    control.StateSpace
        Inputs ``supply_freq`` (Hz), ``load_torque`` (N m, an extra load at the shaft); outputs
        ``slider_pos`` (m), ``slider_vel`` (m/s), ``motor_speed`` (rad/s), ``tip_deflection``
        (m, relative to the slider), ``root_strain`` (-), ``tip_accel`` (m/s^2, absolute);
        states ``slider_pos``, ``motor_speed``, ``mode<i>``, ``mode<i>_rate`` (the ``dq`` law:
        and the machine's fluxes, :func:`_linear_dq_model`). All signals are deviations from the
        operating point (:func:`operating_point`).
    """
    if not isinstance(model, CoupledModel):
        raise ParameterError(f"model = {model!r:.80} is not a CoupledModel (build one with "
                             "build_model)")
    op = operating_point(model, supply_freq)
    if model.torque_law == "dq":
        return _linear_dq_model(model, op, dt=dt, name=name)
    d_freq, d_speed = torque_gradients(model.torque_law, model.drive, op.supply_freq,
                                       op.motor_speed)
    a = model.a_mech.copy()
    a[:, 1] += model.b_torque * d_speed
    b = np.column_stack([model.b_torque * d_freq, -model.b_torque])
    c_mech, d_torque = model.output_matrices()
    c = c_mech.copy()
    c[:, 1] += d_torque * d_speed
    d = np.column_stack([d_torque * d_freq, -d_torque])
    sys = ct.ss(a, b, c, d, inputs=list(INPUTS), outputs=list(LINEAR_OUTPUTS),
                states=list(model.state_names), name=name)
    if dt is None:
        return sys
    dt = check_number("dt", dt, "s", low=0, low_open=True)
    return sys.sample(dt, method="zoh", name=name)


def _linear_dq_model(model: CoupledModel, op: OperatingPoint, *, dt: float | None,
                     name: str) -> ct.StateSpace:
    """The ``dq`` plant linearised about ``op``: the mechanics and the arm driven by the
    machine's torque, a function of its fluxes, whose rates take the shaft's speed and the supply
    frequency (:func:`~mdfms_ctrl.model.induction.flux_linearisation`; the friction left out, as
    for the other laws). States: the mechanical ones, then the fluxes."""
    flux = flux_linearisation(InductionMachine.of(model.design, model.drive), op.supply_freq,
                              op.motor_speed)
    n, nf = model.n_states, len(flux.names)
    a = np.zeros((n + nf, n + nf))
    a[:n, :n] = model.a_mech
    a[:n, n:] = np.outer(model.b_torque, flux.torque_row)
    a[n:, n:] = flux.a
    a[n:, 1] = flux.speed_column
    b = np.zeros((n + nf, 2))
    b[n:, 0] = flux.frequency_column
    b[:n, 1] = -model.b_torque
    c_mech, d_torque = model.output_matrices()
    c = np.hstack([c_mech, np.outer(d_torque, flux.torque_row)])
    d = np.column_stack([np.zeros(len(d_torque)), -d_torque])
    sys = ct.ss(a, b, c, d, inputs=list(INPUTS), outputs=list(LINEAR_OUTPUTS),
                states=[*model.state_names, *flux.names], name=name)
    if dt is None:
        return sys
    return sys.sample(check_number("dt", dt, "s", low=0, low_open=True), method="zoh", name=name)


def coupled_modes(
    model: CoupledModel, supply_freq: float | None = None
) -> list[tuple[float, float]]:
    """Natural frequencies (Hz) and damping ratios of the linear plant's oscillatory poles.

    Sorted by frequency; real poles (the slider's integrator, the motor's electromechanical pole)
    are left out.
    """
    poles = np.linalg.eigvals(linear_model(model, supply_freq=supply_freq).A)
    oscillatory = poles[poles.imag > 1e-9 * np.abs(poles).max()]
    wn = np.abs(oscillatory)
    order = np.argsort(wn)
    return [(float(wn[i] / (2 * math.pi)), float(-oscillatory[i].real / wn[i])) for i in order]


def _net_torque(model: CoupledModel, x: NDArray[np.float64], u: NDArray[np.float64]) -> float:
    torque = float(electromagnetic_torque(model.torque_law, model.drive, u[0], x[1]))
    return torque - float(model.friction_torque(model.ratio * x[1])) - u[1]


def nonlinear_system(model: CoupledModel, *, name: str = "mdfms_nonlinear") -> ct.NonlinearIOSystem:
    """The nonlinear plant (torque law, Coulomb friction, the model's coupling) as an I/O system.

    Same states and inputs as :func:`linear_model` but in absolute values; outputs those of the
    linear model plus ``motor_torque`` (N m, electromagnetic) and ``slip_speed``
    (``2 pi f1 / p - omega`` in rad/s). For long runs use :mod:`mdfms_ctrl.model.simulate`, which
    integrates the same equations at a fixed step, much faster than
    ``control.input_output_response``.
    """
    c_mech, d_torque = model.output_matrices()
    p = model.drive.pole_pairs

    def update(t: float, x: NDArray[np.float64], u: NDArray[np.float64], params: dict) -> Any:
        return model.a_mech @ x + model.b_torque * _net_torque(model, x, u)

    def output(t: float, x: NDArray[np.float64], u: NDArray[np.float64], params: dict) -> Any:
        torque = float(electromagnetic_torque(model.torque_law, model.drive, u[0], x[1]))
        net = torque - float(model.friction_torque(model.ratio * x[1])) - u[1]
        y = c_mech @ x + d_torque * net
        return np.concatenate([y, [torque, 2 * math.pi * u[0] / p - x[1]]])

    return ct.nlsys(
        update, output, inputs=list(INPUTS), outputs=list(NONLINEAR_OUTPUTS),
        states=list(model.state_names), name=name,
    )


def impulse_response(a: NDArray, b: NDArray, n: int) -> NDArray[np.float64]:
    """``a^k b`` for ``k = 0..n-1``: shape ``(n, len(b))``, or ``(batch, n, len(b))`` for a batch
    of systems (``a`` (batch, nx, nx), ``b`` (batch, nx))."""
    x = np.array(b, dtype=float)
    out = np.empty((*x.shape[:-1], n, x.shape[-1]))
    for k in range(n):
        out[..., k, :] = x
        x = np.einsum("...ij,...j->...i", a, x)
    return out


ZOH_BLOCK = 32
"""Samples :func:`zoh_states` advances with one product (its lifted recursion)."""


def zoh_states(a: NDArray, b: NDArray, commands: NDArray) -> NDArray[np.float64]:
    """The states ``x_0 = 0, x_{j+1} = a x_j + b u_j`` under ``commands``, one row per sample:
    shape ``(len(commands) + 1, len(b))`` (the plan's and a re-plan's motion on a ZOH model).

    The recursion is lifted to blocks of :data:`ZOH_BLOCK` samples, ``x_{i+1+j} = a^(j+1) x_i +
    sum_(l <= j) a^(j-l) b u_(i+l)``, two products a block (a Python step per sample took 4-7 ms
    for an MPC's 1,350-sample reference); the same states to rounding."""
    commands = np.asarray(commands, dtype=float)
    n, nx = len(commands), len(b)
    states = np.zeros((n + 1, nx))
    block = min(ZOH_BLOCK, n)
    if block == 0:
        return states
    pulses = impulse_response(a, b, block)  # a^j b
    powers = np.empty((block, nx, nx))  # a^(j+1)
    powers[0] = a
    for j in range(1, block):
        powers[j] = a @ powers[j - 1]
    lower = np.zeros((block, nx, block))  # lower[j, :, l] = a^(j-l) b for l <= j
    for j in range(block):
        lower[j, :, :j + 1] = pulses[j::-1].T
    for first in range(0, n, block):
        u = commands[first:first + block]
        m = len(u)
        states[first + 1:first + 1 + m] = powers[:m] @ states[first] + lower[:m, :, :m] @ u
    return states
