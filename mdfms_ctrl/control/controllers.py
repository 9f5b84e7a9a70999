"""Named controllers on a design, the reference move, and robustness bands.

This is where a design, a move specification and a controller name become a runnable
:class:`~mdfms_ctrl.model.closed_loop.Controller`, and where a move is simulated on a (possibly
perturbed)
plant. The CLI's ``move`` command, the design scripts and the sweeps all go through here:

- :class:`MoveSpec` (distance, limits, profile, sample time, model sizes) and :func:`plan_move`;
- :func:`make_controller` for ``unshaped``, ``zv``, ``zvd``, ``zvdd``, ``ei``, ``ei2``, ``ei3``,
  ``lqr`` (full state), ``lqg``, ``mpc-bank`` (OSQP, tracking a minimum-time plan: the adaptive
  bank of :mod:`mdfms_ctrl.control.adaptive`, one model per entry of ``MoveSpec.model_bank``), ``mpc``
  (``mpc-replan`` on a design that states an uncertain arm, as the seed design does, else the
  bank), ``mpc-plan`` (the nominal minimum-time plan played open loop), ``robust-plan`` (one open-loop
  plan for a band of arms) and ``mpc-replan`` (one MPC that estimates the arm from the strain during
  the move and re-plans the rest: :mod:`mdfms_ctrl.control.replanning`);
- :func:`simulate_move` runs one on the nonlinear plant (Kloss law, two-way, ``plant_modes`` modes);
- :func:`settling_band` finds the band of first-mode frequency error over which it still settles.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, replace
from typing import Any

import control as ct
import numpy as np

from ..checks import check_integer, check_number
from ..errors import ParameterError, SolverError
from ..model.closed_loop import (
    ClosedLoopResult,
    Controller,
    Measurement,
    Sensors,
    check_load,
    run_closed_loop,
)
from ..model.parameters import Design
from ..model.plant import CoupledModel, build_model, coupled_modes, linear_model
from ..threads import single_threaded_blas
from .adaptive import AdaptiveMPC
from .latency import LATENCY_CLOCKS
from .lqg import LQGController, LQGDesign, LQGWeights, ModalProjector, design_lqg
from .moves import FeedforwardController, Move, frequency_command, s_curve_move, trapezoidal_move
from .mpc import MPCController, MPCLimits, MPCReference, MPCSettings, build_reference
from .planner import MovePlan, drive_command, minimum_time_plan, rigid_minimum_time
from .rebase import MoveBounds
from .replanning import Arm, ReplanningMPC, ReplanSettings, first_prefix, tip_grace_samples
from .shaping import SHAPER_KINDS, Shaper, design_shaper, shape_move, tolerance_for_settling

__all__ = [
    "CONTROLLERS",
    "ControllerSetup",
    "MoveSpec",
    "band_edge",
    "check_load_torque",
    "default_sample_time",
    "error_band",
    "make_controller",
    "move_band",
    "plan_move",
    "plant_for",
    "scale_first_mode",
    "settling_band",
    "simulate_move",
]

CONTROLLERS = ("unshaped", *SHAPER_KINDS, "lqr", "lqg", "mpc", "mpc-bank", "mpc-plan",
               "robust-plan", "mpc-replan")

ROBUST_MODES = 4
"""Modes of ``robust-plan``'s arm models: with 2 the plan left up to 0.06 mm more on the 6-mode
plant's stiff arms than it predicted (settling 2.18 s); with 3 the model's error took 0.015-0.02 mm
of the tolerance (the bound 0.08 mm: 2.065 s); with 4 the bound can be 0.093 mm (2.050 s), with 5
no better (2.048 s at 0.095 mm; docs/controllers.md, 11)."""
ROBUST_SPACING = 0.00625
"""First-mode error between ``robust-plan``'s sampled arms: at 2.5 % the residual between samples
of the soft arms reached 0.11 mm, at 1.25 % 0.104 mm (settling 2.19 s between samples); at
0.625 % every arm checked between samples settles by the plan's end (docs/controllers.md, 11)."""
ROBUST_EDGE = 0.01
"""``robust-plan`` samples arms this far (first-mode error) beyond its band on each side: sampled
only to the edge, the plan left the arm at the edge itself (-30 %) 0.1 mm on the plant (settling
2.173 s); with 0.01 every arm settles by the plan's end (2.07 s), with 0.02 too (2.105 s)."""
ROBUST_TOLERANCE = 0.93e-4
"""The residual ``robust-plan`` leaves on every sampled arm, m: 0.93 of the 0.1 mm settling
tolerance, the rest for what the plan's linear 4-mode V/f model leaves out (the Kloss drive, the
higher modes; the drive's slew the commands pre-compensate, planner.slew_compensated). Measured on
the 63 checks of docs/controllers.md, 11 (worst tip after the plan): 4 modes 0.09 mm 2.055 s (0.089
mm), 0.093 mm 2.050 s (0.0915 mm), 0.095 mm 2.050 or 2.045 s (with one BLAS thread or two: a
duration at the solver's edge), 0.1 mm 2.040 s (one arm 0.1001 mm); 3 modes 0.08 mm 2.065 s (0.088
mm), 0.085 mm 2.055 s (0.0996 mm)."""

MIN_SAMPLE_TIME = 5e-4
"""The shortest controller sample time, s: 0.5 ms (the MPC's 0.5 s horizon is then its largest,
1000 samples)."""

MODEL_BANK = (-0.3, -0.275, -0.25, -0.225, -0.2, -0.175, -0.15, -0.125, -0.1, -0.05, 0.0, 0.1, 0.2,
              0.3)
"""The adaptive MPC's first-mode frequency errors over the +/-30 % it is asked to cover: 2.5 %
apart where the arm is soft (a 2.5 % mismatch there costs about 0.5 s of settling), 10 % where it
is stiff (docs/controllers.md, section 8)."""


def default_sample_time(name: str) -> float:
    """The controller's default sample time: 10 ms for the open-loop commands, 5 ms for LQR/LQG.

    At 10 ms the arm's third and fourth modes alias onto the feedback's band on plants whose
    frequencies are 20 % off, and the LQG loses stability there; at 5 ms it stays stable over
    +/-36 % (tests/test_lqg.py; docs/controllers.md).
    """
    return 0.005 if name in ("lqr", "lqg", "mpc", "mpc-bank", "mpc-plan", "robust-plan",
                             "mpc-replan") else 0.01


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
        Controller sample time, s.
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
        First-mode frequency errors of the adaptive MPC's models (docs/controllers.md, section 8);
        it must hold 0 (the nominal model); ``(0.0,)`` is the single-model MPC.
    robust_band
        The first-mode frequency error (a fraction, 0.3 for +/-30 %) the move must cover:
        ``robust-plan``'s residual vibration stays within the tolerance over it
        (docs/controllers.md, section 11), and ``mpc-replan`` estimates the arm over
        :func:`~mdfms_ctrl.control.replanning.estimator_band` of it. ``None`` (the default): the
        design's ``model.first_mode_uncertainty``, else :data:`DEFAULT_BAND` (:func:`move_band`).
    mpc_horizon
        The MPC's prediction horizon, s (0.5 s by default; 0.15 s settles the measured moves the
        same and halves the step: docs/deploy.md).
    payload_bank
        End-effector masses (kg) the adaptive MPC adds models for, each with its own plan: the
        parts a pick-and-place cell may pick (the controller is not told which, or when;
        docs/controllers.md, section 12). Empty by default.
    compute_delay
        The loop's computation delay the LQR, LQG and MPCs are designed for, samples: each command
        reaches the drive this many samples after the measurement it answers, and the
        controller predicts across it (docs/controllers.md, section 14). It is the controller's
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
        back across the delay (docs/controllers.md, section 14).
    """

    distance: float = 0.2
    v_max: float = 0.15
    a_max: float = 2.0
    profile: str = "trapezoid"
    j_max: float = 40.0
    dt: float = 0.01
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
        number("dt", "s", low=MIN_SAMPLE_TIME, high=0.1)
        for name in ("design_modes", "plant_modes", "lqg_modes", "reference_modes"):
            object.__setattr__(self, name, check_integer(name, getattr(self, name), low=1,
                                                         high=30))
        number("tip_bound", "m", low=0, low_open=True)
        number("settle_time", "s", low=0, high=600)
        if self.robust_band is not None:
            number("robust_band", "(fraction)", low=0, high=0.6)
        number("mpc_horizon", "s", low=2 * self.dt, high=5.0)
        object.__setattr__(self, "compute_delay", check_integer(
            "compute_delay", self.compute_delay, low=0, high=100, unit="samples"))
        if self.strain_roll_off is not None:
            number("strain_roll_off", "Hz", low=0, high=0.5 / self.dt, high_open=True)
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
without; 6 Hz delays the first mode's estimate least (docs/controllers.md, section 14)."""

BANK_ROLL_OFF = 5.0
"""The strain roll-off's cutoff (Hz) of the MPC bank (``mpc-bank``), with a delay or without. Without
it the bank's members are linearly unstable on arms damped 0.5 % (spectral radius up to 1.0046,
the arm's higher modes fed back); at 6 Hz a member is unstable on arms 24 % softer than its own
(the -20 % member on a -44 % arm: 1.020); at 5 Hz every member is stable within 25 % of its own
arm at 0.5, 1 and 3 % damping (0.9995, the integrator), at 10 and 15 Hz not even near it
(docs/controllers.md, section 14). Not the LQG's: it slows the soft arms there."""


def delayed_start(plan: MovePlan, samples: int) -> MovePlan:
    """``plan`` starting ``samples`` samples later (the drive at rest until then): the plan a
    controller with that computation delay tracks, whose first command reaches the drive then."""
    if not samples:
        return plan
    return replace(plan, command=np.concatenate([np.zeros(samples), plan.command]),
                   duration=plan.duration + samples * plan.dt)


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
    """A controller ready to run, and what it was built from."""

    name: str
    controller: Controller
    move: Move
    shaper: Shaper | None = None
    lqg: LQGDesign | None = None
    ei_tolerance: float | None = None
    plan: MovePlan | None = None

    @property
    def planned_duration(self) -> float:
        """Duration of the planned (possibly shaped) move, s."""
        return self.move.duration


def _unshaped_residual(plant: CoupledModel, spec: MoveSpec, move: Move) -> float:
    """Residual tip vibration of the unshaped move on the nominal design plant (for EI's V)."""
    command = frequency_command(plant, move, spec.dt, math.ceil(move.duration / spec.dt) + 1)
    result = run_closed_loop(plant, FeedforwardController(command, spec.dt), target=spec.distance,
                             duration=move.duration + 2.5)
    tip = result.series["tip_deflection"][result.series["t"] > move.duration]
    return float(np.max(np.abs(tip)))


def make_controller(name: str, design: Design, spec: MoveSpec, *,
                    lqg_weights: LQGWeights | None = None,
                    progress: Callable[[int, int], None] | None = None,
                    replan_settings: ReplanSettings | None = None) -> ControllerSetup:
    """Build the named controller from the nominal ``design`` (never from the simulated plant).

    ``progress(done, total)`` is called as the MPC's bank is built (one member at a time);
    ``replan_settings`` are ``mpc-replan``'s (:class:`~mdfms_ctrl.control.replanning.ReplanSettings`).
    ``mpc`` is ``mpc-replan`` when the design states an uncertain arm
    (``model.first_mode_uncertainty`` above 0, as the seed design does), else ``mpc-bank``, the
    adaptive bank."""
    if name not in CONTROLLERS:
        raise ParameterError(f"controller = {name!r} is not one of " + ", ".join(CONTROLLERS))
    if not isinstance(design, Design) or not isinstance(spec, MoveSpec):
        raise ParameterError("make_controller needs a Design (load_design) and a MoveSpec")
    spec.check_stroke(design)
    spec = replace(spec, robust_band=move_band(design, spec))
    # the designs' threads (the bank's chains, the re-planner's curve) share the cores: BLAS
    # threads of their own only contend (the bank from Python: 2.7 s with OpenBLAS's two, 1.8 s
    # with one; docs/controllers.md 17)
    with single_threaded_blas():
        return _design_controller(name, design, spec, lqg_weights=lqg_weights, progress=progress,
                                  replan_settings=replan_settings)


def _design_controller(name: str, design: Design, spec: MoveSpec, *,
                       lqg_weights: LQGWeights | None,
                       progress: Callable[[int, int], None] | None,
                       replan_settings: ReplanSettings | None) -> ControllerSetup:
    """:func:`make_controller` once its arguments are checked."""
    base = plan_move(spec)
    model = design_model(design, spec)
    modes = coupled_modes(model, 0.0)[: spec.design_modes]
    drive_model = build_model(design, modes=spec.design_modes, coupling="two-way",
                              torque_law="kloss")
    if name in ("unshaped", *SHAPER_KINDS):
        shaper = None
        move = base
        tolerance = None
        if name != "unshaped":
            tolerance = 0.05
            if name.startswith("ei") and spec.tip_tolerance is not None:
                tolerance = tolerance_for_settling(spec.tip_tolerance,
                                                   _unshaped_residual(drive_model, spec, base))
            shaper = design_shaper(name, modes, tolerance=tolerance, dt=spec.dt)
            move = shape_move(base, shaper)
        samples = math.ceil(move.duration / spec.dt) + 1
        command = frequency_command(drive_model, move, spec.dt, samples)
        return ControllerSetup(name=name, controller=FeedforwardController(command, spec.dt),
                               move=move, shaper=shaper,
                               ei_tolerance=tolerance if name.startswith("ei") else None)
    if name == "mpc" and design.model.first_mode_uncertainty:  # its arm is not known well
        return replace(_replanning_mpc(design, spec, lqg_weights, replan_settings), name="mpc")
    if name in ("mpc", "mpc-bank"):
        if spec.strain_roll_off is None:
            spec = replace(spec, strain_roll_off=BANK_ROLL_OFF)
        return replace(_make_mpc(design, spec, lqg_weights, progress), name=name)
    if name == "robust-plan":
        return _robust_plan(design, spec)
    if name == "mpc-replan":
        return _replanning_mpc(design, spec, lqg_weights, replan_settings)
    if name == "mpc-plan":
        planned = plan_for_move(model, spec)
        command = drive_command(planned, model)  # the plant's drive is on the Kloss curve
        return ControllerSetup(name=name, controller=FeedforwardController(command, spec.dt),
                               move=_planned_move(spec, planned.duration), plan=planned)
    lqg, reference = _deviation_design(design, spec, lqg_weights)
    shaper = design_shaper("zvd", modes, dt=spec.dt)
    move = shape_move(base, shaper)
    samples = math.ceil(move.duration / spec.dt) + 1
    feedforward = frequency_command(drive_model, move, spec.dt, samples)
    # the reference model (V/f, linear, no friction) is driven by the V/f command of the same
    # motion, as the MPC's is by its V/f plan: one consistent reference (docs/controllers.md, 5)
    model_command = frequency_command(model, move, spec.dt, samples, friction=False)
    rest = np.zeros(spec.compute_delay)  # the move starts when the first command arrives
    feedforward, model_command = (np.concatenate([rest, feedforward]),
                                  np.concatenate([rest, model_command]))
    controller: Controller = (FullStateLQR if name == "lqr" else LQGController)(
        lqg, feedforward, reference, model_command=model_command,
        max_frequency=design.drive.max_frequency, max_rate=design.drive.max_frequency_rate)
    return ControllerSetup(name=name, controller=controller, move=move, shaper=shaper, lqg=lqg)


def mpc_limits(design: Design, spec: MoveSpec, model: CoupledModel) -> MPCLimits:
    """The MPC's constraints: the drive's, the screw's stroke, the rated torque and a tip bound."""
    c = model.drive
    return MPCLimits(max_frequency=design.drive.max_frequency,
                     max_rate=design.drive.max_frequency_rate, stroke=design.screw.length,
                     tip_bound=spec.tip_bound, slip_limit=c.rated_torque / c.vf_gradient,
                     direction=1 if spec.distance > 0 else -1)


PLAN_MARGIN = 0.6
"""The planner keeps the tip within this fraction of the MPC's bound: room for the feedback."""


def _planned_move(spec: MoveSpec, duration: float) -> Move:
    """A stand-in Move for a planned command: its duration and end point (for reports)."""
    base = trapezoidal_move(spec.distance, spec.v_max, spec.a_max)
    return Move(distance=spec.distance, duration=duration, position=base.position,
                velocity=base.velocity, acceleration=base.acceleration, name="planned")


PLAN_GUESS_PERIODS = 0.3
"""Without a guess, the minimum-time search starts this many first-mode periods over the rigid
minimum: short of where the seed's plans end (0.35 periods, 1.56 s), so that its first plans fail
and their residuals give the secant (4 solves; from the longest duration, 7)."""


def plan_for_move(model: CoupledModel, spec: MoveSpec, guess: float | None = None) -> MovePlan:
    """The minimum-time plan of a spec's move, its tip within ``PLAN_MARGIN`` of the bound, its
    jerk within ``j_max`` for an s-curve spec (``guess``: a duration to start the search from, s;
    by default :data:`PLAN_GUESS_PERIODS` first-mode periods over the rigid minimum)."""
    if guess is None:
        period = 2 * math.pi / float(model.arm_frequencies[0])
        guess = (rigid_minimum_time(spec.distance, spec.v_max, spec.a_max)
                 + PLAN_GUESS_PERIODS * period)
    return minimum_time_plan(model, distance=spec.distance, dt=spec.dt, v_max=spec.v_max,
                             a_max=spec.a_max, tip_bound=PLAN_MARGIN * spec.tip_bound,
                             guess=guess, j_max=spec.j_max if spec.profile == "s-curve" else None)


def _robust_plan(design: Design, spec: MoveSpec) -> ControllerSetup:
    """The robust open-loop plan: the shortest move whose predicted residual tip vibration stays
    within :data:`ROBUST_TOLERANCE` on every arm of first-mode error ``-robust_band ..
    +robust_band`` (sampled every :data:`ROBUST_SPACING`), played as a Kloss-compensated table."""
    model = build_model(design, modes=ROBUST_MODES, coupling="two-way", torque_law="vf")
    reach = spec.robust_band + ROBUST_EDGE
    count = max(3, round(2 * reach / ROBUST_SPACING) + 1)
    errors = np.linspace(-reach, reach, count)
    band = [build_model(scale_first_mode(design, float(e)), modes=ROBUST_MODES,
                        coupling="two-way", torque_law="vf") for e in errors]
    # the search starts short of where the seed design's robust plans end over the rigid minimum
    # (0.51, 0.93 and 1.48 first-mode periods for bands of +/-5, 15 and 30 %: about 0.33 + 3.85
    # band), so that its first plans fail and their worst residuals give the secant
    # (docs/controllers.md 19); from there the search widens, for any design
    period = 2 * math.pi / float(model.arm_frequencies[0])
    guess = (rigid_minimum_time(spec.distance, spec.v_max, spec.a_max)
             + (0.3 + 3.6 * spec.robust_band) * period)
    planned = minimum_time_plan(model, distance=spec.distance, dt=spec.dt, v_max=spec.v_max,
                                a_max=spec.a_max, tolerance=ROBUST_TOLERANCE,
                                tip_bound=spec.tip_bound, band=band, guess=guess,
                                j_max=spec.j_max if spec.profile == "s-curve" else None)
    command = drive_command(planned, model)
    return ControllerSetup(name="robust-plan", controller=FeedforwardController(command, spec.dt),
                           move=_planned_move(spec, planned.duration), plan=planned)


REPLAN_WEIGHTS = LQGWeights(strain_noise=1e-5, modal_noise=0.4)
"""``mpc-replan``'s filter trusts the strain gauge less than the other feedback designs do (strain
noise 1e-5 for 5e-6, modal noise 0.4 for 0.5): with the defaults the arm's third mode (34-42 Hz), in
the strain but not in the 1-mode filter, was fed back and went unstable on arms damped below 0.75 %
(spectral radius 1.0003-1.002 at 0.54 %), and kept a 34 Hz ripple of 1.5 mm/s in the slider of the
soft arms; with these the loop is stable at 0.5 % damping over -30..+30 % (largest radius 0.9998)
and most soft arms settle 0.1-0.3 s sooner (docs/controllers.md, 13). With a strain roll-off
(:attr:`MoveSpec.roll_off`) the shared weights are used instead."""


REPLAN_CURVE = (-1.0, -5 / 6, -2 / 3, -1 / 2, -1 / 3, -1 / 6, 1 / 6, 1 / 3, 2 / 3, 1.0)
"""The arms of ``mpc-replan``'s curve of first re-plans, as fractions of ``robust_band`` (the
default: -30, -25, ..., -5, +5, +10, +20, +30 %). With -15 and -30 % alone the interpolated
duration was 5-30 ms over the arm's shortest on the soft side, and on the stiff side the nominal
length 5-40 ms over it, or short of it by a sample, so that the re-plan took a second solve at
40 ms more (docs/controllers.md, section 13)."""


def _extrapolated_duration(done: Sequence[tuple[float, float]], error: float,
                           rigid: float) -> float:
    """The minimum-time duration (s) of the arm ``error`` off, extrapolated linearly from the
    last two ``(error, duration)`` of a chain of arms planned in order: the durations change
    smoothly with the first-mode error, so a search started there takes few solves (the bank's
    members and the first re-plans' curve). From one arm alone, its time over the ``rigid``
    minimum scaled by the ratio of the first-mode periods (the -30 % member from the nominal:
    5 solves, 8 from the nominal's duration itself)."""
    if len(done) < 2:
        e0, d0 = done[-1]
        return rigid + (d0 - rigid) * (1 + e0) / (1 + error)
    (e0, d0), (e1, d1) = done[-2:]
    return d1 + (d1 - d0) * (error - e1) / (e1 - e0)


def _replanning_mpc(design: Design, spec: MoveSpec, weights: LQGWeights | None,
                    settings: ReplanSettings | None = None) -> ControllerSetup:
    """The MPC on the nominal arm that estimates the arm and re-plans the rest of the move
    (:mod:`mdfms_ctrl.control.replanning`), on :data:`REPLAN_WEIGHTS` (the shared ones with a strain
    roll-off) unless ``weights`` are given. Its design also plans the shortest first re-plan of
    the arms at :data:`REPLAN_CURVE` (times ``robust_band``; the nominal plan's first samples kept,
    the planner's bound on the tip), whose durations the first re-plan interpolates between."""
    settings = settings or ReplanSettings()
    # with the roll-off the higher modes are out of the loop already: the shared weights then
    # settle the soft arms sooner (docs/controllers.md, section 14)
    weights = weights or (LQGWeights() if spec.roll_off else REPLAN_WEIGHTS)
    nominal = design_model(design, spec)
    planned = delayed_start(plan_for_move(nominal, spec), spec.compute_delay)
    move = MoveBounds(distance=spec.distance, v_max=spec.v_max, a_max=spec.a_max,
                      tip_bound=PLAN_MARGIN * spec.tip_bound, relaxed_tip_bound=spec.tip_bound,
                      j_max=spec.j_max if spec.profile == "s-curve" else None)
    prefix = planned.command[:first_prefix(settings, spec.dt, spec.compute_delay)]
    rigid = rigid_minimum_time(spec.distance, spec.v_max, spec.a_max)

    def first_replans(errors: list[float]) -> list[tuple[float, float]]:
        """``(error, duration in s)`` of the shortest first re-plans of the arms ``errors`` off,
        in order, each search starting from the duration extrapolated from the two before it
        (the nominal plan's first): the curve's durations change smoothly. The chain ends at an
        arm with no re-plan."""
        done = [(0.0, planned.duration)]
        for error in errors:
            guess = _extrapolated_duration(done, error, rigid)
            arm = scale_first_mode(design, error)
            try:
                done.append((error, minimum_time_plan(
                    design_model(arm, spec), distance=spec.distance,
                    dt=spec.dt, v_max=spec.v_max, a_max=spec.a_max, tip_bound=move.tip_bound,
                    j_max=move.j_max, guess=guess, prefix=prefix,
                    tip_grace=tip_grace_samples(settings, spec.dt),
                    end_model=build_model(arm, modes=spec.reference_modes, coupling="two-way",
                                          torque_law="vf")).duration))
            except SolverError:  # no re-plan for that arm: the curve ends at the last one
                break
        return done[1:]

    # the curve is planned in two chains on threads, the soft side and the stiff side (the
    # interior-point solves release the GIL), while this thread designs the filter, the QP and
    # the estimator (docs/controllers.md, section 13)
    errors = sorted({float(spec.robust_band * f) for f in REPLAN_CURVE} - {0.0})
    if len(prefix) >= len(planned.command) - 1:  # the first re-plan comes after the plan's end
        errors = []
    with ThreadPoolExecutor(max_workers=2) as pool:
        chains = [pool.submit(first_replans, side) for side in
                  ([e for e in errors if e < 0][::-1], [e for e in errors if e > 0]) if side]
        mpc, lqg, planned, _ = _single_mpc(design, spec, weights, planned=planned)
        padding = round((spec.settle_time + 1.0) / spec.dt) + round(spec.mpc_horizon / spec.dt)
        limits = mpc_limits(design, spec, nominal)

        def arm_at(arm: Arm) -> Design:
            design_of = scale_first_mode(design, arm.error)
            changes: dict[str, Any] = {}
            if math.isfinite(arm.zeta):  # every mode gets the estimated damping
                changes["model.damping_ratio"] = arm.zeta
                listed = len(design_of.model.mode_damping or ())
                if listed:
                    changes["model.mode_damping"] = [arm.zeta] * listed
            if math.isfinite(arm.mass):
                changes["arm.tip_mass"] = arm.mass
            return design_of.replace(**changes) if changes else design_of

        def mpc_for(arm: Arm, reference: MPCReference) -> MPCController:
            filter_design = _filter_design(arm_at(arm), spec, weights, margins=False)
            return MPCController(filter_design, reference, limits, mpc.qp.settings,
                                 pole_pairs=nominal.drive.pole_pairs, ratio=nominal.ratio,
                                 prime=False)

        controller = ReplanningMPC(mpc, planned, arm_at, move=move,
                                   design_modes=spec.design_modes,
                                   reference_modes=spec.reference_modes, padding=padding,
                                   band=spec.robust_band,
                                   mpc_for=mpc_for if settings.retune != math.inf else None,
                                   settings=settings, clock=spec.latency)
        durations = [(0.0, planned.duration)] + [p for chain in chains for p in chain.result()]
    controller.set_durations(durations)
    return ControllerSetup(name="mpc-replan", controller=controller,
                           move=_planned_move(spec, planned.duration), lqg=lqg, plan=planned)


def _deviation_design(design: Design, spec: MoveSpec, weights: LQGWeights | None, *,
                      margins: bool = True) -> tuple[LQGDesign, ct.StateSpace]:
    """The LQG of the deviation from a plan (``lqg_modes`` modes) and the nominal reference model
    (``reference_modes`` modes) that predicts the plan: shared by the LQR, LQG and MPC."""
    reference_model = build_model(design, modes=spec.reference_modes, coupling="two-way",
                                  torque_law="vf")
    return (_filter_design(design, spec, weights, margins=margins),
            linear_model(reference_model, supply_freq=0.0, dt=spec.dt)[:, "supply_freq"])


def _filter_design(design: Design, spec: MoveSpec, weights: LQGWeights | None, *,
                   margins: bool = True) -> LQGDesign:
    """The LQG of the deviation from a plan on ``design``'s arm (``lqg_modes`` modes, the spec's
    roll-off and delay)."""
    filter_model = build_model(design, modes=spec.lqg_modes, coupling="two-way", torque_law="vf")
    return design_lqg(filter_model, spec.dt, weights or LQGWeights(), margins=margins,
                      strain_roll_off=spec.roll_off, delay=spec.compute_delay)


def _make_mpc(design: Design, spec: MoveSpec, weights: LQGWeights | None,
              progress: Callable[[int, int], None] | None = None) -> ControllerSetup:
    """The MPC: one per model of the spec's bank, each tracking its own Kloss-compensated
    minimum-time plan; with more than one, the adaptive MPC's supervisor picks among them.

    The members are built outward from the nominal one, each plan's search starting from the
    duration extrapolated linearly from its two inner neighbours (from the nominal one's for the
    first on each side): the same plans in fewer planning solves (53 for the default bank, 107
    from no guess). Three chains are built on threads, from the nominal plan: the soft side's
    inner half outward, its outer half inward from its end, and the stiff side; the nominal
    member's filter, reference and QP are built meanwhile."""
    planned = delayed_start(plan_for_move(design_model(design, spec), spec), spec.compute_delay)
    durations = {0.0: planned.duration}  # each member's plan's, for the next one's guess
    members: dict[float, tuple[MPCController, LQGDesign, MovePlan, ct.StateSpace]] = {}
    rigid = rigid_minimum_time(spec.distance, spec.v_max, spec.a_max)
    lock = threading.Lock()

    def build_side(side: list[float]) -> None:
        """One chain of the bank's members, in order, each search starting from the durations
        of the chain's members before it (the nominal one first)."""
        inner = [0.0]
        for error in side:
            guess = _extrapolated_duration([(e, durations[e]) for e in inner[-2:]], error,
                                           rigid)
            try:
                member = _single_mpc(scale_first_mode(design, error), spec, weights,
                                     guess=guess, margins=False)
            except SolverError as exc:
                raise SolverError(f"the MPC bank's model {100 * error:+.1f} % (first-mode "
                                  f"frequency): {exc}; choose the bank with model_bank "
                                  "(--model-bank)") from None
            with lock:
                members[error], durations[error] = member, member[2].duration
                if progress:
                    progress(len(members), len(spec.model_bank))
            inner.append(error)

    # three chains on threads: the planner's interior-point solves release the GIL, so on two
    # cores the chains overlap; the soft side is split, its far half built inward from its end
    # (from the nominal duration, then interpolated) (docs/controllers.md, section 8)
    soft = sorted((e for e in spec.model_bank if e < 0), reverse=True)
    half = (len(soft) + 1) // 2
    chains = (soft[:half], soft[half:][::-1], sorted(e for e in spec.model_bank if e > 0))
    with ThreadPoolExecutor(max_workers=3) as pool:
        sides = [pool.submit(build_side, chain) for chain in chains if chain]
        # the nominal member's filter, reference and QP while the chains plan
        nominal_member = _single_mpc(design, spec, weights, planned=planned)
        with lock:
            members[0.0] = nominal_member
            if progress:
                progress(len(members), len(spec.model_bank))
        for done in sides:
            done.result()
    order = list(spec.model_bank)
    nominal_frequency = float(design_model(design, spec).arm_frequencies[0])
    for mass in spec.payload_bank:  # end effectors of other masses (a part picked or dropped)
        variant = design.replace(**{"arm.tip_mass": mass})
        error = float(design_model(variant, spec).arm_frequencies[0]) / nominal_frequency - 1
        while error in members:  # a label per member: the first-mode error, made unique
            error += 1e-9
        members[error] = _single_mpc(variant, spec, weights, guess=members[0.0][2].duration,
                                     margins=False)
        order.append(error)
        if progress:
            progress(len(members), len(spec.model_bank) + len(spec.payload_bank))
    nominal, lqg, planned, _ = members[0.0]
    controller: Controller = nominal
    if len(members) > 1:
        controller = AdaptiveMPC([members[e][0] for e in order], order,
                                 [members[e][3] for e in order])
    return ControllerSetup(name="mpc", controller=controller,
                           move=_planned_move(spec, planned.duration), lqg=lqg, plan=planned)


def _single_mpc(design: Design, spec: MoveSpec, weights: LQGWeights | None, *,
                guess: float | None = None, margins: bool = True,
                planned: MovePlan | None = None
                ) -> tuple[MPCController, LQGDesign, MovePlan, ct.StateSpace]:
    """The MPC of one model: its minimum-time plan (or ``planned``, that plan already made, its
    start delayed), its filter, its QP and its reference model."""
    model = design_model(design, spec)
    lqg, reference_model = _deviation_design(design, spec, weights, margins=margins)
    if planned is None:
        planned = delayed_start(plan_for_move(model, spec, guess), spec.compute_delay)
    settings = MPCSettings(horizon_samples=round(spec.mpc_horizon / spec.dt))
    padding = round((spec.settle_time + 1.0) / spec.dt) + settings.horizon_samples
    reference = build_reference(lqg, reference_model, drive_command(planned, model),
                                ratio=model.ratio, pole_pairs=model.drive.pole_pairs, dt=spec.dt,
                                padding=padding, model_command=planned.command)
    controller = MPCController(lqg, reference, mpc_limits(design, spec, model), settings,
                               pole_pairs=model.drive.pole_pairs, ratio=model.ratio)
    return controller, lqg, planned, reference_model


class FullStateLQR(LQGController):
    """The LQR with the true deviation state in place of the Kalman estimate (no estimator).

    The deviation is the simulated plant's state less the reference model's, both projected onto
    the design model's coordinates (:class:`~mdfms_ctrl.control.lqg.ModalProjector`). It separates what
    the
    estimator costs from what the regulator can do.
    """

    _projector: ModalProjector | None = None

    def step(self, t: float, measurement: Measurement) -> float:
        """One sample with the plant's deviation state in place of the estimate."""
        state = measurement.plant_state
        if state is None:
            raise ParameterError("the full-state LQR needs Measurement.plant_state")
        k = min(self._k, self.reference_states.shape[1] - 1)
        if self._projector is None:
            if self.design.model is None:
                raise ParameterError("the full-state LQR needs an LQG design with its model")
            self._projector = ModalProjector(self.design.model)
        x_dev = self._projector(state) - self._projector(self.reference_states[:, k])
        x_dev = np.concatenate([x_dev, np.zeros(len(self._x) - len(x_dev))])  # roll-off states
        return self._finish(x_dev, float(self._pos @ x_dev))


def scale_first_mode(design: Design, error: float) -> Design:
    """The design with its arm's frequencies scaled by ``1 + error`` (Young's modulus by its square)."""
    error = check_number("frequency error", error, "(fraction)", low=-0.9, high=3, low_open=True,
                         high_open=True)
    return design.replace(**{"arm.youngs_modulus": design.arm.youngs_modulus * (1 + error) ** 2})


def check_load_torque(plant_design: Design, spec: MoveSpec, load_torque: float) -> float:
    """``load_torque`` (N m) if the motor of the simulated plant can still turn against it and the
    friction, or an error (:func:`~mdfms_ctrl.model.closed_loop.check_load`): for a check before any
    controller is designed."""
    return check_load(plant_for(plant_design, spec),
                      check_number("load_torque", load_torque, "N m"))


def simulate_move(setup: ControllerSetup, plant_design: Design, spec: MoveSpec, *,
                  sensors: Sensors | None = None, duration: float | None = None,
                  load_torque: float | Callable[[float], float] = 0.0, delay_samples: int = 0,
                  payload_change: tuple[float, float] | None = None) -> ClosedLoopResult:
    """Run a controller setup on the nonlinear plant built from ``plant_design``.

    ``load_torque`` (N m at the shaft, on top of the friction; a number or a function of time in
    s) must leave the motor able to turn: with the friction it stays below the breakdown torque.
    ``delay_samples`` and ``payload_change`` are those of
    :func:`~mdfms_ctrl.model.closed_loop.run_closed_loop` (a computation delay; a part picked or dropped
    at a given time, unknown to the controller).
    """
    sensors = sensors or Sensors()
    spec.check_stroke(plant_design)
    plant = plant_for(plant_design, spec)
    run_for = setup.planned_duration + spec.settle_time if duration is None else duration
    return run_closed_loop(plant, setup.controller, target=spec.distance, duration=run_for,
                           sensors=sensors, load_torque=load_torque, name=setup.name,
                           delay_samples=delay_samples, payload_change=payload_change)


def error_band(setup: ControllerSetup, design: Design, spec: MoveSpec,
               accept: Callable[[ClosedLoopResult], bool], *, limit: float = 0.5,
               resolution: float = 0.005, step: float = 0.05,
               progress: Callable[[int, int], None] | None = None
               ) -> tuple[float, float] | None:
    """The band of first-mode frequency error around 0 over which ``accept(result)`` holds.

    On each side of 0 the plants ``step, 2 step, ...`` (to ``limit``) are tried until one is
    rejected; the edge is then found by bisection between the last accepted plant and that one, to
    ``resolution``. So every plant of the ``step`` grid inside the band is accepted, and a band at
    ``+/-limit`` is at least that wide; an accepted set with holes between grid points can still
    hide them. ``None`` if the nominal plant is not accepted.
    """
    limit, resolution, step = _band_search_steps(limit, resolution, step)
    total = 1 + 2 * (math.ceil(limit / step) + math.ceil(math.log2(step / resolution)) + 1)
    runs = [0]

    def ok(error: float) -> bool:
        runs[0] += 1
        if progress:
            progress(min(runs[0], total - 1), total)
        return accept(simulate_move(setup, scale_first_mode(design, error), spec))

    if not ok(0.0):
        return None
    edges = [_search_edge(ok, direction, limit, resolution, step) for direction in (-1.0, 1.0)]
    if progress:
        progress(total, total)
    return edges[0], edges[1]


def band_edge(setup: ControllerSetup, design: Design, spec: MoveSpec,
              accept: Callable[[ClosedLoopResult], bool], direction: float, *,
              limit: float = 0.5, resolution: float = 0.005, step: float = 0.05) -> float:
    """One edge of :func:`error_band` (``direction`` -1: the low one, +1: the high one), the
    nominal plant taken as accepted: the two sides of a band can be searched in parallel."""
    limit, resolution, step = _band_search_steps(limit, resolution, step)
    if direction not in (-1.0, 1.0):
        raise ParameterError(f"direction = {direction!r} must be -1 or +1")

    def ok(error: float) -> bool:
        return accept(simulate_move(setup, scale_first_mode(design, error), spec))

    return _search_edge(ok, float(direction), limit, resolution, step)


def _band_search_steps(limit: float, resolution: float, step: float
                       ) -> tuple[float, float, float]:
    limit = check_number("limit", limit, "(fraction)", low=0, high=0.9, low_open=True)
    resolution = check_number("resolution", resolution, "(fraction)", low=1e-4, high=limit)
    step = check_number("step", step, "(fraction)", low=resolution, high=limit)
    return limit, resolution, step


def _search_edge(ok: Callable[[float], bool], direction: float, limit: float, resolution: float,
                 step: float) -> float:
    """The last accepted error on one side of 0 (:func:`error_band`'s search)."""
    good, bad = 0.0, None
    while bad is None and abs(good) < limit:
        trial = direction * min(abs(good) + step, limit)
        if ok(trial):
            good = trial
        else:
            bad = trial
    while bad is not None and abs(bad - good) > resolution:
        mid = 0.5 * (good + bad)
        if ok(mid):
            good = mid
        else:
            bad = mid
    return good


def settling_band(setup: ControllerSetup, design: Design, spec: MoveSpec, *,
                  limit: float = 0.5, resolution: float = 0.005,
                  progress: Callable[[int, int], None] | None = None
                  ) -> tuple[float, float] | None:
    """The band ``(low, high)`` of first-mode frequency error over which the move settles to 0.1 mm.

    Found by bisection on each side of 0 (the connected band around the nominal plant), to
    ``resolution``; ``None`` if the nominal plant itself does not settle. The run lasts the planned
    move plus ``spec.settle_time``.
    """
    return error_band(setup, design, spec, lambda r: r.metrics.settling_time is not None,
                      limit=limit, resolution=resolution, progress=progress)


def with_spec(spec: MoveSpec, **changes: Any) -> MoveSpec:
    """A copy of a spec with changes (validated)."""
    return replace(spec, **changes)
