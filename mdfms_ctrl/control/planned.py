"""The controllers built on minimum-time plans: ``mpc-plan``, ``robust-plan``, the MPC bank
(``mpc-bank``) and the re-planning MPC (``mpc-replan``), with the plans they track.

A plan is the planner's shortest vibration-free move on the design model (:func:`plan_for_move`),
its tip within :data:`PLAN_MARGIN` of the move's bound; an MPC tracks its plan on a filter and a
condensed QP (:func:`single_mpc`); the bank holds one per first-mode error of ``model_bank``
(:func:`mpc_bank`); the re-planner one MPC whose plan is made again during the move
(:func:`replanning_mpc`); the robust plan one open-loop plan for a band of arms (:func:`robust_plan`).
"""

from __future__ import annotations

import functools
import math
import threading
import warnings
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace
from typing import Any

import control as ct
import numpy as np
from numpy.typing import NDArray

from ..errors import FallbackWarning, SolverError
from ..model.closed_loop import (
    Controller,
)
from ..model.metrics import Tolerances
from ..model.parameters import Design
from ..model.plant import CoupledModel, build_model, linear_model, zoh_states
from ..model.simulate import load_compiled_loop
from .adaptive import AdaptiveMPC
from .limits import machine_limits
from .lqg import LQGDesign, LQGWeights, design_lqg
from .moves import (
    FeedforwardController,
    Move,
    simulated_response,
    simulated_strain,
    trapezoidal_move,
)
from .mpc import MPCController, MPCLimits, MPCReference, MPCSettings, build_reference
from .planner import (
    PLAN_TOLERANCE,
    MovePlan,
    drive_command,
    minimum_time_plan,
    residual_amplitude,
    rigid_minimum_time,
)
from .rebase import MoveBounds
from .replanning import (
    Arm,
    ReplanningMPC,
    ReplanSettings,
    first_prefix,
    replan_settings,
    tip_grace_samples,
)
from .spec import (
    ControllerSetup,
    MoveSpec,
    design_model,
    plain_vf_plant,
    plant_for,
    plant_law,
    scale_first_mode,
)
from .tuning import EI_SETTLING_SHARE

__all__ = [
    "PLAN_GUESS_PERIODS",
    "PLAN_MARGIN",
    "REPLAN_CURVE",
    "REPLAN_WEIGHTS",
    "ROBUST_EDGE",
    "ROBUST_MODES",
    "ROBUST_SLEW_SHARE",
    "ROBUST_SPACING",
    "ROBUST_TOLERANCE",
    "delayed_start",
    "deviation_design",
    "filter_design",
    "mpc_bank",
    "mpc_limits",
    "plan_floor",
    "plan_for_move",
    "plan_residual_on_plant",
    "planned_move",
    "replanning_mpc",
    "robust_plan",
    "single_mpc",
    "validated_design_modes",
]

ROBUST_MODES = 4
"""Modes of ``robust-plan``'s arm models: with 2 the plan left up to 0.06 mm more on the 6-mode
plant's stiff arms than it predicted (settling 2.18 s); with 3 the model's error took 0.015-0.02 mm
of the tolerance (the bound 0.08 mm: 2.065 s); with 4 the bound can be 0.093 mm (2.050 s), with 5
no better (2.048 s at 0.095 mm; docs/notes, note 11)."""

ROBUST_SPACING = 0.00625
"""First-mode error between ``robust-plan``'s sampled arms: at 2.5 % the residual between samples
of the soft arms reached 0.11 mm, at 1.25 % 0.104 mm (settling 2.19 s between samples); at
0.625 % every arm checked between samples settles by the plan's end (docs/notes, note 11)."""

ROBUST_EDGE = 0.01
"""``robust-plan`` samples arms this far (first-mode error) beyond its band on each side: sampled
only to the edge, the plan left the arm at the edge itself (-30 %) 0.1 mm on the plant (settling
2.173 s); with 0.01 every arm settles by the plan's end (2.07 s), with 0.02 too (2.105 s)."""

ROBUST_SLEW_SHARE = 0.5
"""The share of the drive's slew in one sample (``max_frequency_rate dt``) a step of
``robust-plan``'s command may take. The plan is open loop and its residual over the band is
predicted on a zero-order hold; the drive ramps each step instead, and
:func:`~mdfms_ctrl.control.planner.drive_command` keeps each sample's frequency-time area but not
the ramp's timing, which shifts a step by up to half its ramp, more for larger steps. With the
whole slew allowed, the plans of the machines whose robust plan rides the rate limit (the 0.9 m
aluminium arm at 10 ms, the stiff 8 Hz arm at 5 ms) left 0.12 mm where 0.093 was predicted and
their band's soft edge settled 0.48-0.65 s after the plan (with a 40 times faster drive, 0.094 mm
and at the plan's end: the ramp it is); with half, every arm of their bands settles at the plan's
end, 3.22 and 1.25 s. The plans that do not ride the rate limit (the seed's) are unchanged."""

ROBUST_TOLERANCE = 0.93e-4
"""The residual ``robust-plan`` leaves on every sampled arm, m: 0.93 of the 0.1 mm settling
tolerance, the rest for what the plan's linear 4-mode V/f model leaves out (the Kloss drive, the
higher modes; the drive's slew the commands pre-compensate, planner.slew_compensated). Measured on
the 63 checks of docs/notes, note 11 (worst tip after the plan): 4 modes 0.09 mm 2.055 s (0.089
mm), 0.093 mm 2.050 s (0.0915 mm), 0.095 mm 2.050 or 2.045 s (with one BLAS thread or two: a
duration at the solver's edge), 0.1 mm 2.040 s (one arm 0.1001 mm); 3 modes 0.08 mm 2.065 s (0.088
mm), 0.085 mm 2.055 s (0.0996 mm)."""

def delayed_start(plan: MovePlan, samples: int) -> MovePlan:
    """``plan`` starting ``samples`` samples later (the drive at rest until then): the plan a
    controller with that computation delay tracks, whose first command reaches the drive then."""
    if not samples:
        return plan
    return replace(plan, command=np.concatenate([np.zeros(samples), plan.command]),
                   duration=plan.duration + samples * plan.dt)

def mpc_limits(design: Design, spec: MoveSpec, model: CoupledModel) -> MPCLimits:
    """The MPC's constraints: the drive's, the screw's stroke, the rated torque and a tip bound."""
    spec = spec.for_controller("mpc-bank", design)
    c = model.drive
    return MPCLimits(max_frequency=design.drive.max_frequency,
                     max_rate=design.drive.max_frequency_rate, stroke=design.screw.length,
                     tip_bound=spec.tip_bound, slip_limit=c.rated_slip_speed,
                     direction=1 if spec.distance > 0 else -1)

PLAN_MARGIN = 0.6
"""The planner keeps the tip within this fraction of the MPC's bound: room for the feedback."""

def planned_move(spec: MoveSpec, duration: float) -> Move:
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
    by default :data:`PLAN_GUESS_PERIODS` first-mode periods over the rigid minimum).

    Without a ``guess``, where the first plan (the rule's) passes, the search goes next to the
    vibration-free limit of the plan's own model (:func:`plan_floor`) instead of widening down
    from it one sample, two, four... at a time: on the stiff, fast arm of ``designs/machines``
    (8.2 Hz, 1 ms samples) the rule's guess is 31 samples over the answer, 10 plans from it, 5
    by the limit. A caller's guess (the bank's, from the members planned before) is close
    enough that the limit's program costs more than the plans it saves (the seed's bank took
    8.8-9.8 s with it for every member whose first plan passed, 6.0 s without)."""
    spec = spec.for_controller("mpc-plan", model.design)
    tip_bound = PLAN_MARGIN * spec.tip_bound
    floor: Callable[[], float | None] | None = None
    if guess is None:
        period = 2 * math.pi / float(model.arm_frequencies[0])
        guess = (rigid_minimum_time(spec.distance, spec.v_max, spec.a_max)
                 + PLAN_GUESS_PERIODS * period)
        floor = functools.partial(plan_floor, model, spec, tip_bound)
    return minimum_time_plan(model, distance=spec.distance, dt=spec.dt, v_max=spec.v_max,
                             a_max=spec.a_max, tip_bound=tip_bound, guess=guess,
                             j_max=spec.j_max if spec.profile == "s-curve" else None,
                             floor=floor)


def plan_floor(model: CoupledModel, spec: MoveSpec, tip_bound: float) -> float | None:
    """The vibration-free limit of the spec's move on ``model``'s own arm (its modes, the spec's
    speed and acceleration limits, ``tip_bound`` and the screw's stroke; the modes held at rest
    those the plan's residual tolerance asks), s, or None where it has none
    (:func:`~mdfms_ctrl.control.limits.machine_limits`, kept on disk as the plans are). The
    limit leaves out the drive and holds the modes exactly at rest where the plan leaves a
    residual, so that a plan lies within a few samples of it either way (the stiff arm's 1.156 s
    plan, its limit 1.157 s): where to look next, not a bound."""
    return machine_limits(model, distance=spec.distance, v_max=spec.v_max, a_max=spec.a_max,
                          tip_bound=tip_bound, stroke=model.design.screw.length,
                          tolerance=PLAN_TOLERANCE).vibration_free_s

def plan_residual_on_plant(plan: MovePlan, design: Design, modes: int, law: str = "vf") -> float:
    """The residual tip vibration a plan leaves on the design's ``modes``-mode linear plant (the
    ``law`` the plan was made on, two-way; the drive let settle for 20 time constants after the
    last command), m: what the modes and the truncation the design model leaves out make of it
    (:func:`~mdfms_ctrl.control.planner.residual_amplitude`)."""
    plant = build_model(design, modes=modes, coupling="two-way", torque_law=law)
    system = linear_model(plant, supply_freq=0.0, dt=plan.dt)[:, "supply_freq"]
    tail = math.ceil(20 * plant.drive.drive_time_constant / plan.dt)
    states = zoh_states(np.asarray(system.A), np.asarray(system.B)[:, 0],
                        np.concatenate([plan.command, np.zeros(tail)]))
    return residual_amplitude(plant, states[-1])

def played_command(plan: MovePlan, model: CoupledModel, design: Design, spec: MoveSpec, *,
                   band: Sequence[float] = ()) -> NDArray[np.float64]:
    """An open-loop plan's command for the plant's drive
    (:func:`~mdfms_ctrl.control.planner.drive_command`): under the plain V/f inverter of the
    ``dq`` plant, corrected on the design's machine (:func:`machine_command`) with its
    ``plant_modes``-mode arm within the spec's speed, acceleration and tip bound, and on a robust
    plan's arms of first-mode error ``band`` (``model``'s modes)."""
    if plain_vf_plant(design):
        return machine_command(drive_command(plan, model), model, design, spec, band=band)
    return drive_command(plan, model, machine=plant_law(design))


def machine_command(command: NDArray, model: CoupledModel, design: Design, spec: MoveSpec, *,
                    band: Sequence[float] = (), track: bool = False) -> NDArray[np.float64]:
    """A move's Kloss command (Hz per sample of ``spec.dt``) corrected on the design's machine
    under the plain V/f inverter (:func:`~mdfms_ctrl.control.vf_inversion.vf_command`), with its
    ``plant_modes``-mode arm, within the spec's speed, acceleration and tip bound, and on the
    arms of first-mode error ``band`` (``model``'s modes); ``track``: the arm kept near its motion
    on the Kloss plant through the move (a shaped move's robustness); the command itself where
    that does not converge (with a :class:`~mdfms_ctrl.errors.FallbackWarning`)."""
    from .vf_inversion import MoveLimits, vf_command

    assert spec.tip_bound is not None  # for_controller's
    limits = MoveLimits(spec.distance, spec.v_max, spec.a_max, spec.tip_bound)
    arms = [build_model(scale_first_mode(design, e), modes=model.modes, coupling="two-way",
                        torque_law=model.torque_law) for e in band]
    if track:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", FallbackWarning)
            corrected = vf_command(model, command, spec.dt, limits, modes=spec.plant_modes,
                                   band=arms, track=True)
        if corrected is not None:
            return corrected.command
        warnings.warn("the shaped move's command on the plain V/f inverter converged only with "
                      "the arm's motion through the move left free: off the nominal arm it rings "
                      "more than on the Kloss plant", FallbackWarning, stacklevel=2)
    corrected = vf_command(model, command, spec.dt, limits, modes=spec.plant_modes, band=arms)
    return np.asarray(command, dtype=float) if corrected is None else corrected.command


def padded(command: NDArray, samples: int) -> NDArray[np.float64]:
    """``command`` with 0 Hz after its end up to ``samples`` samples (itself where it has them)."""
    command = np.asarray(command, dtype=float)
    return np.concatenate([command, np.zeros(max(0, samples - len(command)))])


def validated_design_modes(design: Design, spec: MoveSpec) -> int:
    """The design model's modes for the planned controllers: from the spec's rule
    (:func:`~mdfms_ctrl.control.tuning.design_modes`) up, one at a time, while the model's
    minimum-time plan leaves more than :data:`~mdfms_ctrl.control.tuning.EI_SETTLING_SHARE` of
    the settling tolerance on the ``plant_modes``-mode plant (:func:`plan_residual_on_plant`).

    A truncated model's first mode is a little stiff: over a long, strongly excited move its phase
    drifts (the 0.9 m aluminium arm of ``designs/machines``: 0.13 % high on two modes, a 2.7 s
    plan left 0.12 mm; with three, 24 um). Each plan tried is the one the controller then uses
    (the plan cache holds it)."""
    spec = spec.for_controller("mpc-plan", design)
    assert spec.design_modes is not None  # for_controller's
    allowed = EI_SETTLING_SHARE * Tolerances().tip
    modes = spec.design_modes
    while modes < spec.plant_modes:
        trial = replace(spec, design_modes=modes)
        plan = plan_for_move(design_model(design, trial), trial)
        if plan_residual_on_plant(plan, design, spec.plant_modes,
                                  spec.linear_law) <= allowed:
            break
        modes += 1
    return modes

def robust_plan(design: Design, spec: MoveSpec) -> ControllerSetup:
    """The robust open-loop plan: the shortest move whose predicted residual tip vibration stays
    within :data:`ROBUST_TOLERANCE` on every arm of first-mode error ``-robust_band ..
    +robust_band`` (sampled every :data:`ROBUST_SPACING`), its steps within
    :data:`ROBUST_SLEW_SHARE` of the drive's slew, played as a Kloss-compensated table. Where the
    plant is the dq machine under the flux inverter the arms are its flux dynamics
    (``spec.model_law``) and the table is only slew-compensated."""
    spec = spec.for_controller("robust-plan", design)
    law = spec.linear_law  # the machine's flux dynamics where the plant has them
    model = build_model(design, modes=ROBUST_MODES, coupling="two-way", torque_law=law)
    reach = spec.robust_band + ROBUST_EDGE
    count = max(3, round(2 * reach / ROBUST_SPACING) + 1)
    errors = np.linspace(-reach, reach, count)
    band = [build_model(scale_first_mode(design, float(e)), modes=ROBUST_MODES,
                        coupling="two-way", torque_law=law) for e in errors]
    # the search starts short of where the seed design's robust plans end over the rigid minimum
    # (0.51, 0.93 and 1.48 first-mode periods for bands of +/-5, 15 and 30 %: about 0.33 + 3.85
    # band), so that its first plans fail and their worst residuals give the secant
    # (docs/notes, note 19); from there the search widens, for any design
    period = 2 * math.pi / float(model.arm_frequencies[0])
    guess = (rigid_minimum_time(spec.distance, spec.v_max, spec.a_max)
             + (0.3 + 3.6 * spec.robust_band) * period)
    planned = minimum_time_plan(model, distance=spec.distance, dt=spec.dt, v_max=spec.v_max,
                                a_max=spec.a_max, tolerance=ROBUST_TOLERANCE,
                                tip_bound=spec.tip_bound, band=band, guess=guess,
                                j_max=spec.j_max if spec.profile == "s-curve" else None,
                                slew_share=ROBUST_SLEW_SHARE)
    # under the plain V/f inverter the correction holds the band's edges and its middles too
    command = played_command(planned, model, design, spec,
                             band=(-reach, -reach / 2, reach / 2, reach))
    return ControllerSetup(name="robust-plan", controller=FeedforwardController(command, spec.dt),
                           move=planned_move(spec, planned.duration), plan=planned)

REPLAN_WEIGHTS = LQGWeights(strain_noise=1e-5, modal_noise=0.4)
"""``mpc-replan``'s filter trusts the strain gauge less than the other feedback designs do (strain
noise 1e-5 for 5e-6, modal noise 0.4 for 0.5): with the defaults the arm's third mode (34-42 Hz), in
the strain but not in the 1-mode filter, was fed back and went unstable on arms damped below 0.75 %
(spectral radius 1.0003-1.002 at 0.54 %), and kept a 34 Hz ripple of 1.5 mm/s in the slider of the
soft arms; with these the loop is stable at 0.5 % damping over -30..+30 % (largest radius 0.9998)
and most soft arms settle 0.1-0.3 s sooner (docs/notes, note 13). With a strain roll-off
(:attr:`MoveSpec.roll_off`) the shared weights are used instead."""

REPLAN_CURVE = (-1.0, -5 / 6, -2 / 3, -1 / 2, -1 / 3, -1 / 6, 1 / 6, 1 / 3, 2 / 3, 1.0)
"""The arms of ``mpc-replan``'s curve of first re-plans, as fractions of ``robust_band`` (the
default: -30, -25, ..., -5, +5, +10, +20, +30 %). With -15 and -30 % alone the interpolated
duration was 5-30 ms over the arm's shortest on the soft side, and on the stiff side the nominal
length 5-40 ms over it, or short of it by a sample, so that the re-plan took a second solve at
40 ms more (docs/notes, note 13)."""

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

def replanning_mpc(design: Design, spec: MoveSpec, weights: LQGWeights | None,
                    settings: ReplanSettings | None = None) -> ControllerSetup:
    """The MPC on the nominal arm that estimates the arm and re-plans the rest of the move
    (:mod:`mdfms_ctrl.control.replanning`), on :data:`REPLAN_WEIGHTS` (the shared ones with a strain
    roll-off) unless ``weights`` are given. Its design also plans the shortest first re-plan of
    the arms at :data:`REPLAN_CURVE` (times ``robust_band``; the nominal plan's first samples kept,
    the planner's bound on the tip), whose durations the first re-plan interpolates between."""
    spec = spec.for_controller("mpc-replan", design)
    # every re-plan runs the estimated arm's plant under its commands (its reference strain), in
    # the re-plan's own time: 1-2 ms in the compiled loop against 60 ms in Python
    load_compiled_loop()
    settings = settings or replan_settings(design)
    # with the roll-off the higher modes are out of the loop already: the shared weights then
    # settle the soft arms sooner (docs/notes, note 14)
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
                                          torque_law=spec.linear_law)).duration))
            except SolverError:  # no re-plan for that arm: the curve ends at the last one
                break
        return done[1:]

    # the curve is planned in two chains on threads, the soft side and the stiff side (the
    # interior-point solves release the GIL), while this thread designs the filter, the QP and
    # the estimator (docs/notes, note 13)
    errors = sorted({float(spec.robust_band * f) for f in REPLAN_CURVE} - {0.0})
    if len(prefix) >= len(planned.command) - 1:  # the first re-plan comes after the plan's end
        errors = []
    with ThreadPoolExecutor(max_workers=2) as pool:
        chains = [pool.submit(first_replans, side) for side in
                  ([e for e in errors if e < 0][::-1], [e for e in errors if e > 0]) if side]
        mpc, lqg, planned, _ = single_mpc(design, spec, weights, planned=planned)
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
            estimated = filter_design(arm_at(arm), spec, weights, margins=False)
            return MPCController(estimated, reference, limits, mpc.qp.settings,
                                 pole_pairs=nominal.drive.pole_pairs, ratio=nominal.ratio,
                                 prime=False)

        controller = ReplanningMPC(mpc, planned, arm_at, move=move,
                                   design_modes=spec.design_modes,
                                   reference_modes=spec.reference_modes, padding=padding,
                                   band=spec.robust_band,
                                   mpc_for=mpc_for if settings.retune != math.inf else None,
                                   settings=settings, clock=spec.latency,
                                   law=spec.linear_law,
                                   strain_plant=lambda arm: plant_for(arm_at(arm), spec))
        durations = [(0.0, planned.duration)] + [p for chain in chains for p in chain.result()]
    controller.set_durations(durations)
    return ControllerSetup(name="mpc-replan", controller=controller,
                           move=planned_move(spec, planned.duration), lqg=lqg, plan=planned)

def deviation_design(design: Design, spec: MoveSpec, weights: LQGWeights | None, *,
                      margins: bool = True) -> tuple[LQGDesign, ct.StateSpace]:
    """The LQG of the deviation from a plan (``lqg_modes`` modes) and the nominal reference model
    (``reference_modes`` modes) that predicts the plan: shared by the LQR, LQG and MPC."""
    spec = spec.for_controller("lqg", design)
    reference_model = build_model(design, modes=spec.reference_modes, coupling="two-way",
                                  torque_law=spec.linear_law)
    return (filter_design(design, spec, weights, margins=margins),
            linear_model(reference_model, supply_freq=0.0, dt=spec.dt)[:, "supply_freq"])

def filter_design(design: Design, spec: MoveSpec, weights: LQGWeights | None, *,
                   margins: bool = True) -> LQGDesign:
    """The LQG of the deviation from a plan on ``design``'s arm (``lqg_modes`` modes, the spec's
    roll-off and delay)."""
    spec = spec.for_controller("lqg", design)
    filter_model = build_model(design, modes=spec.lqg_modes, coupling="two-way",
                               torque_law=spec.linear_law)
    return design_lqg(filter_model, spec.dt, weights or LQGWeights(), margins=margins,
                      strain_roll_off=spec.roll_off, delay=spec.compute_delay)

def mpc_bank(design: Design, spec: MoveSpec, weights: LQGWeights | None,
              progress: Callable[[int, int], None] | None = None) -> ControllerSetup:
    """The MPC: one per model of the spec's bank, each tracking its own Kloss-compensated
    minimum-time plan; with more than one, the adaptive MPC's supervisor picks among them.

    The members are built outward from the nominal one, each plan's search starting from the
    duration extrapolated linearly from its two inner neighbours (from the nominal one's for the
    first on each side): the same plans in fewer planning solves (53 for the default bank, 107
    from no guess). Three chains are built on threads, from the nominal plan: the soft side's
    inner half outward, its outer half inward from its end, and the stiff side; the nominal
    member's filter, reference and QP are built meanwhile."""
    spec = spec.for_controller("mpc-bank", design)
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
                member = single_mpc(scale_first_mode(design, error), spec, weights,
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
    # (from the nominal duration, then interpolated) (docs/notes, note 8)
    soft = sorted((e for e in spec.model_bank if e < 0), reverse=True)
    half = (len(soft) + 1) // 2
    chains = (soft[:half], soft[half:][::-1], sorted(e for e in spec.model_bank if e > 0))
    with ThreadPoolExecutor(max_workers=3) as pool:
        sides = [pool.submit(build_side, chain) for chain in chains if chain]
        # the nominal member's filter, reference and QP while the chains plan
        nominal_member = single_mpc(design, spec, weights, planned=planned)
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
        members[error] = single_mpc(variant, spec, weights, guess=members[0.0][2].duration,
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
                           move=planned_move(spec, planned.duration), lqg=lqg, plan=planned)

def single_mpc(design: Design, spec: MoveSpec, weights: LQGWeights | None, *,
                guess: float | None = None, margins: bool = True,
                planned: MovePlan | None = None
                ) -> tuple[MPCController, LQGDesign, MovePlan, ct.StateSpace]:
    """The MPC of one model: its minimum-time plan (or ``planned``, that plan already made, its
    start delayed), its filter, its QP and its reference model."""
    spec = spec.for_controller("mpc-bank", design)
    model = design_model(design, spec)
    lqg, reference_model = deviation_design(design, spec, weights, margins=margins)
    if planned is None:
        planned = delayed_start(plan_for_move(model, spec, guess), spec.compute_delay)
    settings = MPCSettings(horizon_samples=round(spec.mpc_horizon / spec.dt),
                           solver=spec.mpc_solver)
    padding = round((spec.settle_time + 1.0) / spec.dt) + settings.horizon_samples
    plant = plant_for(design, spec)
    model_command, strain, response = planned.command, None, None
    if plain_vf_plant(design):  # corrected on the machine, whose path the filter expects
        feedforward = played_command(planned, model, design, spec)
        model_command = padded(planned.command, len(feedforward))
        response = simulated_response(plant, padded(feedforward, len(feedforward) + padding),
                                      spec.dt)
    else:
        feedforward = drive_command(planned, model)
        strain = simulated_strain(plant, feedforward, spec.dt)
    reference = build_reference(lqg, reference_model, feedforward,
                                ratio=model.ratio, pole_pairs=model.drive.pole_pairs, dt=spec.dt,
                                padding=padding, model_command=model_command, strain=strain,
                                response=response)
    controller = MPCController(lqg, reference, mpc_limits(design, spec, model), settings,
                               pole_pairs=model.drive.pole_pairs, ratio=model.ratio)
    return controller, lqg, planned, reference_model
