"""The move a controller is made for, and the defaults every controller takes from the design.

:class:`MoveSpec` holds the move (distance, limits, profile) and how it is run (sample time, model
sizes, horizons, bands, delays); its fields left ``None`` are taken from the design and the
controller by :meth:`MoveSpec.for_controller` (the API and the command line take the same
defaults). :class:`ControllerSetup` is a controller ready to run with what it was built from; the
design model and the simulated plant of a spec are :func:`design_model` and :func:`plant_for`.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

from ..checks import check_integer, check_number
from ..errors import ParameterError
from ..model.closed_loop import (
    Controller,
)
from ..model.parameters import Design
from ..model.plant import CoupledModel, build_model
from .latency import LATENCY_CLOCKS
from .lqg import LQGDesign
from .moves import Move, s_curve_move, trapezoidal_move
from .planner import MovePlan
from .shaping import SHAPER_KINDS, Shaper

__all__ = [
    "BANK_ROLL_OFF",
    "CONTROLLERS",
    "DEFAULT_BAND",
    "DELAY_ROLL_OFF",
    "IGNORED_BY_MOVES",
    "MAX_HORIZON_SAMPLES",
    "MIN_SAMPLE_TIME",
    "MODEL_BANK",
    "MPC_STRIDE_SAMPLES",
    "ControllerSetup",
    "MoveSpec",
    "default_sample_time",
    "design_model",
    "move_band",
    "plan_move",
    "plant_for",
    "scale_first_mode",
]

CONTROLLERS = ("unshaped", *SHAPER_KINDS, "lqr", "lqg", "mpc", "mpc-bank", "mpc-plan",
               "robust-plan", "mpc-replan")

MIN_SAMPLE_TIME = 5e-4
"""The shortest controller sample time, s: 0.5 ms (the MPC's 0.5 s horizon is then its largest,
1000 samples)."""

MODEL_BANK = (-0.3, -0.275, -0.25, -0.225, -0.2, -0.175, -0.15, -0.125, -0.1, -0.05, 0.0, 0.1, 0.2,
              0.3)
"""The adaptive MPC's first-mode frequency errors over the +/-30 % it is asked to cover: 2.5 %
apart where the arm is soft (a 2.5 % mismatch there costs about 0.5 s of settling), 10 % where it
is stiff (docs/notes, note 8)."""

def default_sample_time(name: str) -> float:
    """The controller's default sample time: 10 ms for the open-loop commands, 5 ms for LQR/LQG.

    At 10 ms the arm's third and fourth modes alias onto the feedback's band on plants whose
    frequencies are 20 % off, and the LQG loses stability there; at 5 ms it stays stable over
    +/-36 % (tests/test_lqg.py; docs/controllers.md).
    """
    return 0.005 if name in ("lqr", "lqg", "mpc", "mpc-bank", "mpc-plan", "robust-plan",
                             "mpc-replan") else 0.01


IGNORED_BY_MOVES = {
    "model.modes": "the simulated plant has MoveSpec.plant_modes (6) modes and the controllers "
                   "their own model sizes",
    "model.coupling": "the simulated plant is always the two-way coupled one",
    "model.torque_law": "the simulated plant always runs on the Kloss law",
}
"""Design keys that change nothing a simulated move uses, and why (``move``, ``export`` and
``sweep`` refuse them)."""

MPC_STRIDE_SAMPLES = 5
"""The MPC's state constraints are imposed every this many samples (``MPCSettings.constraint_stride``):
its horizon must span at least one stride."""

MAX_HORIZON_SAMPLES = 400
"""The longest MPC horizon, samples: the condensed QP is dense in its ``N`` corrections (its set-up
grows as ``N^3``, each step as ``N^2``; the C export's generated solver with it), and 400 samples
are 2 s at 5 ms, longer than any move's settling needs to look ahead."""


@dataclass(frozen=True)
class MoveSpec:
    """A rest-to-rest move and how it is run.

    Attributes
    ----------
    distance, v_max, a_max
        Travel (m), speed limit (m/s), acceleration limit (m/s^2).
    profile
        ``"trapezoid"`` or ``"s-curve"`` (with ``j_max`` in m/s^3).
    dt
        Controller sample time, s; ``None`` (the default): the controller's own
        (:func:`default_sample_time`, :meth:`for_controller`), as the command line takes it.
    design_modes, plant_modes
        Modes of the controller's design model (shapers, reference) and of the simulated plant.
    lqg_modes
        Modes of the LQG's filter and regulator model (docs/controllers.md: one mode is what
        stays stable and settles over +/-30 % first-mode frequency error on the 6-mode plant).
    reference_modes
        Modes of the nominal model that predicts the planned move's sensor signals, from which the
        LQG's filter estimates the deviation.
    tip_tolerance
        If given (m), the EI family's tolerance V is chosen from it (docs/controllers.md).
    settle_time
        Seconds simulated after the planned move ends.
    tip_bound
        The MPC's and the planner's bound on the tip deflection, m.
    model_bank
        First-mode frequency errors of the adaptive MPC's models (docs/notes, note 8);
        it must hold 0 (the nominal model); ``(0.0,)`` is the single-model MPC.
    robust_band
        The first-mode frequency error (a fraction, 0.3 for +/-30 %) the move must cover:
        ``robust-plan``'s residual vibration stays within the tolerance over it
        (docs/notes, note 11), and ``mpc-replan`` estimates the arm over
        :func:`~mdfms_ctrl.control.replanning.estimator_band` of it. ``None`` (the default): the
        design's ``model.first_mode_uncertainty``, else :data:`DEFAULT_BAND` (:func:`move_band`).
    mpc_horizon
        The MPC's prediction horizon, s (0.5 s by default; 0.15 s settles the measured moves the
        same and halves the step: docs/deploy.md).
    payload_bank
        End-effector masses (kg) the adaptive MPC adds models for, each with its own plan: the
        parts a pick-and-place cell may pick (the controller is not told which, or when;
        docs/notes, note 12). Empty by default.
    compute_delay
        The loop's computation delay the LQR, LQG and MPCs are designed for, samples: each command
        reaches the drive this many samples after the measurement it answers, and the
        controller predicts across it (docs/notes, note 14). It is the controller's
        knowledge; the simulated loop's own delay is ``delay_samples`` of
        :func:`simulate_move`. 0 by default.
    latency
        What ``mpc-replan``'s (and ``mpc``'s) re-plans are timed by: ``"model"`` (the default:
        each is done within the latency it is given, so a move gives the same numbers on every
        machine, executor and load) or ``"wall"`` (measured on this computer: late ones are
        applied when ready; :mod:`~mdfms_ctrl.control.latency`).
    strain_roll_off
        Cutoff (Hz) of the low-pass the LQR, LQG and MPC filters see the root strain through
        (:func:`~mdfms_ctrl.control.lqg.roll_off_filter`, its states in the filter's model); 0 for none;
        ``None`` (the default): :data:`BANK_ROLL_OFF` for the MPC bank (``mpc-bank``),
        :data:`DELAY_ROLL_OFF` for the others with a computation delay, none without.
        It keeps the arm's higher modes, which the one-mode filter leaves out, from being fed
        back across the delay (docs/notes, note 14).
    """

    distance: float = 0.2
    v_max: float = 0.15
    a_max: float = 2.0
    profile: str = "trapezoid"
    j_max: float = 40.0
    dt: float | None = None
    design_modes: int = 2
    plant_modes: int = 6
    lqg_modes: int = 1
    reference_modes: int = 6
    tip_tolerance: float | None = None
    settle_time: float = 3.5
    tip_bound: float = 10e-3
    model_bank: tuple[float, ...] = MODEL_BANK
    robust_band: float | None = None
    payload_bank: tuple[float, ...] = ()
    mpc_horizon: float = 0.5
    compute_delay: int = 0
    strain_roll_off: float | None = None
    latency: str = "model"

    def __post_init__(self) -> None:
        def number(name: str, unit: str, **bounds: Any) -> None:
            object.__setattr__(self, name, check_number(name, getattr(self, name), unit, **bounds))

        if self.latency not in LATENCY_CLOCKS:
            raise ParameterError(f"latency = {self.latency!r} is not one of "
                                 + ", ".join(f'"{c}"' for c in LATENCY_CLOCKS))
        if self.profile not in ("trapezoid", "s-curve"):
            raise ParameterError(f'profile = {self.profile!r} is not one of "trapezoid", "s-curve"')
        number("distance", "m")
        if self.distance == 0:
            raise ParameterError("distance = 0 m: a move needs a non-zero distance")
        number("v_max", "m/s", low=0, low_open=True)
        number("a_max", "m/s^2", low=0, low_open=True)
        number("j_max", "m/s^3", low=0, low_open=True)
        if self.dt is not None:
            number("dt", "s", low=MIN_SAMPLE_TIME, high=0.1)
        for name in ("design_modes", "plant_modes", "lqg_modes", "reference_modes"):
            object.__setattr__(self, name, check_integer(name, getattr(self, name), low=1,
                                                         high=30))
        number("tip_bound", "m", low=0, low_open=True)
        number("settle_time", "s", low=0, high=600)
        if self.robust_band is not None:
            number("robust_band", "(fraction)", low=0, high=0.6)
        number("mpc_horizon", "s", low=0, low_open=True, high=5.0)
        object.__setattr__(self, "compute_delay", check_integer(
            "compute_delay", self.compute_delay, low=0, high=100, unit="samples"))
        if self.strain_roll_off is not None:
            number("strain_roll_off", "Hz", low=0)
        if self.dt is not None:
            self._check_sampled()
        try:
            masses = tuple(check_number("payload_bank entry", m, "kg", low=0, high=100)
                           for m in self.payload_bank)
        except TypeError:
            raise ParameterError(f"payload_bank = {self.payload_bank!r} is not a sequence of "
                                 "masses in kg") from None
        object.__setattr__(self, "payload_bank", masses)
        if self.tip_tolerance is not None:
            number("tip_tolerance", "m", low=0, low_open=True)
        try:
            bank = tuple(check_number("model_bank entry", e) for e in self.model_bank)
        except TypeError:
            raise ParameterError(f"model_bank = {self.model_bank!r} is not a sequence of "
                                 "first-mode frequency errors") from None
        object.__setattr__(self, "model_bank", bank)
        if 0.0 not in bank or len(set(bank)) != len(bank) or not all(-0.9 < e < 3 for e in bank):
            raise ParameterError(
                f"model_bank = {list(bank)} must hold 0 and distinct first-mode frequency errors "
                "in (-0.9, 3) (fractions: -0.3 is 30 % low)")

    def _check_sampled(self) -> None:
        """The checks that need the sample time: the MPC's horizon in samples, the roll-off below
        the Nyquist frequency."""
        assert self.dt is not None
        samples = round(self.mpc_horizon / self.dt)
        if not MPC_STRIDE_SAMPLES <= samples <= MAX_HORIZON_SAMPLES:
            raise ParameterError(
                f"mpc_horizon = {self.mpc_horizon:g} s is {samples} samples at dt = {self.dt:g} s: "
                f"allowed {MPC_STRIDE_SAMPLES} to {MAX_HORIZON_SAMPLES} samples "
                f"({MPC_STRIDE_SAMPLES * self.dt:g} to {MAX_HORIZON_SAMPLES * self.dt:g} s; "
                "--horizon)")
        if self.strain_roll_off is not None and self.strain_roll_off >= 0.5 / self.dt:
            raise ParameterError(
                f"strain_roll_off = {self.strain_roll_off:g} Hz is not below the Nyquist "
                f"frequency {0.5 / self.dt:g} Hz of dt = {self.dt:g} s: allowed 0 (none) to "
                f"{0.5 / self.dt:g} Hz (--roll-off)")

    def for_controller(self, name: str, design: Design) -> MoveSpec:
        """This spec with the fields left ``None`` taken from ``design`` and controller ``name``:
        the sample time (:func:`default_sample_time`) and the band (:func:`move_band`); every
        controller is designed from the spec this returns (:func:`~mdfms_ctrl.control.controllers
        .make_controller`), and its :class:`ControllerSetup` keeps it."""
        spec = self
        if spec.dt is None:
            spec = replace(spec, dt=default_sample_time(name))
        if spec.robust_band is None:
            spec = replace(spec, robust_band=move_band(design, spec))
        spec.check_stroke(design)
        return spec

    @property
    def sample_time(self) -> float:
        """``dt``, which a spec for a controller has (:meth:`for_controller`)."""
        if self.dt is None:
            raise ParameterError("the spec has no sample time yet: MoveSpec.for_controller(name, "
                                 "design) gives it the controller's own")
        return self.dt

    @property
    def roll_off(self) -> float | None:
        """The strain roll-off's cutoff the feedback designs use, Hz (``None``: none)."""
        if self.strain_roll_off is None:
            return DELAY_ROLL_OFF if self.compute_delay else None
        return self.strain_roll_off or None

    def check_stroke(self, design: Design) -> None:
        """Refuse a move longer than the screw's stroke (the slider starts at one end)."""
        stroke = design.screw.length
        if abs(self.distance) > stroke:
            raise ParameterError(
                f"distance = {self.distance:g} m is beyond the screw's stroke screw.length = "
                f"{stroke:g} m: allowed 0 < |distance| <= {stroke:g} m")

DEFAULT_BAND = 0.3
"""The first-mode error (fraction) a move covers when neither the spec nor the design states one."""

def move_band(design: Design, spec: MoveSpec) -> float:
    """The first-mode error (fraction, +/-) the move must cover: the spec's ``robust_band``, else
    the design's ``model.first_mode_uncertainty``, else :data:`DEFAULT_BAND`."""
    if spec.robust_band is not None:
        return spec.robust_band
    return design.model.first_mode_uncertainty or DEFAULT_BAND

DELAY_ROLL_OFF = 6.0
"""The strain roll-off's cutoff (Hz) with a computation delay: the one-sample-delayed loop of the
seed arm is linearly stable at 0.5 % damping over -30..+30 % with it (5 and 6 Hz), not at 8 Hz or
without; 6 Hz delays the first mode's estimate least (docs/notes, note 14)."""

BANK_ROLL_OFF = 5.0
"""The strain roll-off's cutoff (Hz) of the MPC bank (``mpc-bank``), with a delay or without. Without
it the bank's members are linearly unstable on arms damped 0.5 % (spectral radius up to 1.0046,
the arm's higher modes fed back); at 6 Hz a member is unstable on arms 24 % softer than its own
(the -20 % member on a -44 % arm: 1.020); at 5 Hz every member is stable within 25 % of its own
arm at 0.5, 1 and 3 % damping (0.9995, the integrator), at 10 and 15 Hz not even near it
(docs/notes, note 14). Not the LQG's: it slows the soft arms there."""

def plan_move(spec: MoveSpec) -> Move:
    """The unshaped reference move of a spec."""
    if spec.profile == "trapezoid":
        return trapezoidal_move(spec.distance, spec.v_max, spec.a_max)
    return s_curve_move(spec.distance, spec.v_max, spec.a_max, spec.j_max)

def design_model(design: Design, spec: MoveSpec) -> CoupledModel:
    """The controller's design model: ``design_modes`` modes, two-way coupling, ``vf`` law."""
    return build_model(design, modes=spec.design_modes, coupling="two-way", torque_law="vf")

def plant_for(design: Design, spec: MoveSpec) -> CoupledModel:
    """The simulated plant: ``plant_modes`` modes, two-way coupling, Kloss law."""
    return build_model(design, modes=spec.plant_modes, coupling="two-way", torque_law="kloss")

@dataclass
class ControllerSetup:
    """A controller ready to run, and what it was built from (``spec``: the move spec with every
    default taken, :meth:`MoveSpec.for_controller`)."""

    name: str
    controller: Controller
    move: Move
    spec: MoveSpec | None = None
    shaper: Shaper | None = None
    lqg: LQGDesign | None = None
    ei_tolerance: float | None = None
    plan: MovePlan | None = None

    @property
    def planned_duration(self) -> float:
        """Duration of the planned (possibly shaped) move, s."""
        return self.move.duration

def scale_first_mode(design: Design, error: float) -> Design:
    """The design with its arm's frequencies scaled by ``1 + error`` (Young's modulus by its square)."""
    error = check_number("frequency error", error, "(fraction)", low=-0.9, high=3, low_open=True,
                         high_open=True)
    return design.replace(**{"arm.youngs_modulus": design.arm.youngs_modulus * (1 + error) ** 2})

def with_spec(spec: MoveSpec, **changes: Any) -> MoveSpec:
    """A copy of a spec with changes (validated)."""
    return replace(spec, **changes)
