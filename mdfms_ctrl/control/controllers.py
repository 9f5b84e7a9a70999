"""Named controllers on a design, and a move simulated under one.

This is where a design, a move specification and a controller name become a runnable
:class:`~mdfms_ctrl.model.closed_loop.Controller` (:func:`make_controller`), and where a move is
simulated on a (possibly perturbed) plant (:func:`simulate_move`). The CLI's ``move`` command, the
design scripts and the sweeps all go through here: ``unshaped``, ``zv``, ``zvd``, ``zvdd``, ``ei``,
``ei2``, ``ei3``, ``lqr`` (full state), ``lqg``, and the planned controllers of
:mod:`~mdfms_ctrl.control.planned`: ``mpc-bank`` (the adaptive bank of
:mod:`~mdfms_ctrl.control.adaptive`), ``mpc`` (``mpc-replan`` on a design that states an uncertain
arm, as the seed design does, else the bank), ``mpc-plan`` (the nominal minimum-time plan played
open loop), ``robust-plan`` (one open-loop plan for a band of arms) and ``mpc-replan`` (one MPC that
estimates the arm from the strain during the move and re-plans the rest:
:mod:`~mdfms_ctrl.control.replanning`).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import replace
from typing import Any

import numpy as np

from ..checks import check_number
from ..errors import ParameterError
from ..model.closed_loop import (
    ClosedLoopResult,
    Controller,
    Measurement,
    Sensors,
    check_load,
    run_closed_loop,
)
from ..model.metrics import Tolerances
from ..model.parameters import Design
from ..model.plant import CoupledModel, build_model, coupled_modes
from ..threads import single_threaded_blas
from .limits import MachineLimits, machine_limits
from .lqg import LQGController, LQGWeights, ModalProjector, closed_loop_spectral_radius
from .moves import (
    FeedforwardController,
    Move,
    frequency_command,
    simulated_response,
    simulated_strain,
)
from .planned import (
    deviation_design,
    machine_command,
    mpc_bank,
    padded,
    plan_for_move,
    planned_move,
    played_command,
    replanning_mpc,
    robust_plan,
    validated_design_modes,
)
from .planner import drive_command, rigid_minimum_time, slew_compensated, slewed_drive
from .replanning import ReplanSettings
from .shaping import SHAPER_KINDS, Shaper, design_shaper, shape_move
from .spec import (
    ControllerSetup,
    MoveSpec,
    check_controller_name,
    design_model,
    plain_vf_plant,
    plan_move,
    plant_for,
    plant_law,
)
from .tuning import EI_STANDARD_TOLERANCE, ei_tolerance, lqg_reference

__all__ = [
    "FullStateLQR",
    "broken_limits",
    "check_load_torque",
    "controller_for",
    "controller_spec",
    "limits_of_run",
    "make_controller",
    "move_limits",
    "simulate_move",
]

PLANNED_CONTROLLERS = ("mpc", "mpc-bank", "mpc-plan", "mpc-replan")
"""The controllers that follow a minimum-time plan on the design model: their design model has as
many modes as the plan needs (:func:`~mdfms_ctrl.control.planned.validated_design_modes`) unless
the spec states ``design_modes``."""

def _ei_tolerance(spec: MoveSpec, unshaped_residual: float) -> float:
    """The EI family's ``V`` for the spec's settling tolerance (``tip_tolerance``, else the settling
    metric's): :func:`~mdfms_ctrl.control.tuning.ei_tolerance`."""
    tolerance = spec.tip_tolerance if spec.tip_tolerance is not None else Tolerances().tip
    return ei_tolerance(tolerance, unshaped_residual)

def open_loop_command(drive_model: CoupledModel, model: CoupledModel, move: Move,
                      dt: float) -> np.ndarray:
    """The supply-frequency table of an open-loop move (``unshaped`` and the shapers): each
    sample's mean of the move's motion on the drive's torque law
    (:func:`~mdfms_ctrl.control.moves.frequency_command` on ``drive_model``), stepped so that the
    drive, slewing at ``max_frequency_rate`` to each command, gives every sample that area
    (:func:`~mdfms_ctrl.control.planner.slew_compensated`, the motor's lag from ``model``, as the
    planners' commands are). Without it a shaped move whose steps take much of the drive's slew
    rings on: ZVD on a 1.8 Hz arm 200 tolerances excited left 0.11 mm (0.005 mm with it; the
    seed's 0.015 mm, 0.005 with it)."""
    samples = math.ceil(move.duration / dt) + 1
    return slew_compensated(frequency_command(drive_model, move, dt, samples),
                            slewed_drive(model, dt))

def _unshaped_residual(drive_model: CoupledModel, model: CoupledModel, spec: MoveSpec,
                       move: Move) -> float:
    """Residual tip vibration of the unshaped move on the nominal design plant (for EI's V)."""
    assert spec.dt is not None  # a spec for the controller
    command = open_loop_command(drive_model, model, move, spec.dt)
    result = run_closed_loop(drive_model, FeedforwardController(command, spec.dt),
                             target=spec.distance, duration=move.duration + 2.5)
    tip = result.series["tip_deflection"][result.series["t"] > move.duration]
    return float(np.max(np.abs(tip)))

def shaper_modes(design: Design, spec: MoveSpec) -> list[tuple[float, float]]:
    """The modes (Hz, damping ratio) the open-loop shapers are designed on: the lowest
    ``design_modes`` of the arm with the simulated plant's ``plant_modes`` assumed modes (two-way
    coupling, ``vf`` law, at rest). A truncated model's first mode is a little
    stiff: 0.2 % on two modes of a short arm under a heavy end effector, enough for ZV, which has
    no robustness to it, to leave 0.11 mm on an arm its move excites 200 tolerances (0.017 mm on
    six); the seed's two-mode first mode is 0.006 % off."""
    assert spec.design_modes is not None  # a spec for the controller
    converged = build_model(design, modes=spec.plant_modes, coupling="two-way", torque_law="vf")
    return coupled_modes(converged, 0.0)[: spec.design_modes]

def controller_for(name: str, design: Design) -> str:
    """The controller ``name`` is on ``design``: ``mpc`` is the re-planning MPC
    (``mpc-replan``) where the design states a first-mode uncertainty
    (``model.first_mode_uncertainty`` above 0: an arm not known well), else the adaptive bank
    (``mpc-bank``); every other name is itself. :func:`make_controller` builds ``mpc`` as this
    controller (the same spec, the same commands, named ``mpc``)."""
    check_controller_name(name)
    if name != "mpc":
        return name
    return "mpc-replan" if design.model.first_mode_uncertainty else "mpc-bank"

def controller_spec(name: str, design: Design, spec: MoveSpec) -> MoveSpec:
    """The spec controller ``name`` is designed from on ``design``: the spec's fields left
    ``None`` by their rules (:meth:`~mdfms_ctrl.control.spec.MoveSpec.for_controller`), and for
    the planned controllers (:data:`PLANNED_CONTROLLERS`) the design modes their plan needs
    (:func:`~mdfms_ctrl.control.planned.validated_design_modes`) unless the spec states them.
    A caller that fills a spec before :func:`make_controller` (the command line, a sweep) fills it
    here: ``for_controller`` alone gives the plan the rule's modes, not the validated ones."""
    chosen_modes = spec.design_modes
    spec = spec.for_controller(name, design)
    if name in ("lqr", "lqg") and spec.lqg_reference is None:
        zvd_end = plan_move(spec).duration + zvd_reference(design, spec).duration
        # the limit is never below the rigid minimum: within the budget of that, ZVD fits
        # without the limit's linear programs
        rigid = rigid_minimum_time(spec.distance, spec.v_max, spec.a_max)
        reference = lqg_reference(zvd_end, rigid)
        if reference != "zvd":
            reference = lqg_reference(zvd_end, _vibration_free_limit(design, spec))
        spec = replace(spec, lqg_reference=reference)
    planned = name in PLANNED_CONTROLLERS or (name in ("lqr", "lqg")
                                              and spec.lqg_reference == "plan")
    if chosen_modes is None and planned:  # a plan the plant bears out
        spec = replace(spec, design_modes=validated_design_modes(design, spec))
    return spec

def zvd_reference(design: Design, spec: MoveSpec) -> Shaper:
    """The shaper of the LQR's and LQG's ZVD-shaped reference: ZVD on the design model's modes
    (the feedback takes what that leaves)."""
    modes = coupled_modes(design_model(design, spec), 0.0)[: spec.design_modes]
    return design_shaper("zvd", modes, dt=spec.dt)

def make_controller(name: str, design: Design, spec: MoveSpec, *,
                    lqg_weights: LQGWeights | None = None,
                    progress: Callable[[int, int], None] | None = None,
                    replan_settings: ReplanSettings | None = None) -> ControllerSetup:
    """Build the named controller from the nominal ``design`` (never from the simulated plant).

    ``progress(done, total)`` is called as the MPC's bank is built (one member at a time);
    ``replan_settings`` are ``mpc-replan``'s (:class:`~mdfms_ctrl.control.replanning.ReplanSettings`).
    ``mpc`` is ``mpc-replan`` when the design states an uncertain arm
    (``model.first_mode_uncertainty`` above 0, as the seed design does), else ``mpc-bank``, the
    adaptive bank (:func:`controller_for`). The spec's fields left ``None`` are the design's and
    the controller's (:func:`controller_spec`); the setup keeps the spec it was made from
    (``setup.spec``)."""
    check_controller_name(name)
    if not isinstance(design, Design) or not isinstance(spec, MoveSpec):
        raise ParameterError("make_controller needs a Design (load_design) and a MoveSpec")
    # the designs' threads (the bank's chains, the re-planner's curve) share the cores: BLAS
    # threads of their own only contend (the bank from Python: 2.7 s with OpenBLAS's two, 1.8 s
    # with one; docs/notes, note 17). The spec's rules too: the plans its design modes are
    # validated by are the ones the controller then takes from the cache, whose key holds the
    # BLAS threads (under the default threads each was planned twice)
    with single_threaded_blas():
        spec = controller_spec(name, design, spec)
        setup = _design_controller(name, design, spec, lqg_weights=lqg_weights,
                                   progress=progress, replan_settings=replan_settings)
    return replace(setup, spec=spec)


def _design_controller(name: str, design: Design, spec: MoveSpec, *,
                       lqg_weights: LQGWeights | None,
                       progress: Callable[[int, int], None] | None,
                       replan_settings: ReplanSettings | None) -> ControllerSetup:
    """:func:`make_controller` once its arguments are checked."""
    base = plan_move(spec)
    model = design_model(design, spec)
    modes = shaper_modes(design, spec)
    drive_model = build_model(design, modes=spec.design_modes, coupling="two-way",
                              torque_law="kloss")
    if name in ("unshaped", *SHAPER_KINDS):
        shaper = None
        move = base
        tolerance = None
        if name != "unshaped":
            tolerance = EI_STANDARD_TOLERANCE
            if name.startswith("ei"):
                tolerance = _ei_tolerance(spec, _unshaped_residual(drive_model, model, spec, base))
            shaper = design_shaper(name, modes, tolerance=tolerance, dt=spec.dt)
            move = shape_move(base, shaper)
        command = open_loop_command(drive_model, model, move, spec.dt)
        if shaper is not None and plain_vf_plant(design):  # on the machine, the arm's motion
            command = machine_command(command, model, design, spec, track=True)  # kept
        return ControllerSetup(name=name, controller=FeedforwardController(command, spec.dt),
                               move=move, shaper=shaper,
                               ei_tolerance=tolerance if name.startswith("ei") else None)
    if name == "mpc":
        return replace(_design_controller(controller_for(name, design), design, spec,
                                          lqg_weights=lqg_weights, progress=progress,
                                          replan_settings=replan_settings), name="mpc")
    if name == "mpc-bank":
        return replace(mpc_bank(design, spec, lqg_weights, progress), name=name)
    if name == "robust-plan":
        return robust_plan(design, spec)
    if name == "mpc-replan":
        return replanning_mpc(design, spec, lqg_weights, replan_settings)
    if name == "mpc-plan":
        planned = plan_for_move(model, spec)
        command = played_command(planned, model, design, spec)
        return ControllerSetup(name=name, controller=FeedforwardController(command, spec.dt),
                               move=planned_move(spec, planned.duration), plan=planned)
    lqg, reference = deviation_design(design, spec, lqg_weights)
    if spec.lqg_reference == "zvd":
        shaper = zvd_reference(design, spec)
        move = shape_move(base, shaper)
        samples = math.ceil(move.duration / spec.dt) + 1
        feedforward = move_command = frequency_command(drive_model, move, spec.dt, samples)
        # the reference model (V/f, linear, no friction) is driven by the V/f command of the same
        # motion, as the MPC's is by its V/f plan: one consistent reference (docs/notes, note 5)
        model_command = frequency_command(model, move, spec.dt, samples, friction=False)
    else:  # the minimum-time plan the MPC tracks, held at rest while the plant settles
        shaper = None
        planned = plan_for_move(model, spec)
        move = planned_move(spec, planned.duration)
        rest_after = np.zeros(round(spec.settle_time / spec.dt))
        move_command = drive_command(planned, model, machine=plant_law(design))
        feedforward = np.concatenate([move_command, rest_after])
        model_command = np.concatenate([planned.command, rest_after])
    plant = plant_for(design, spec)
    on_machine = plain_vf_plant(design)
    if on_machine:  # corrected on the machine, whose path the filter expects
        rest_after_move = len(feedforward) - len(move_command)
        move_command = machine_command(move_command, model, design, spec)
        feedforward = padded(move_command, len(move_command) + rest_after_move)
        model_command = padded(model_command, len(feedforward))
    rest = np.zeros(spec.compute_delay)  # the move starts when the first command arrives
    moving = len(rest) + len(move_command)  # the move's samples, before the rest after it
    feedforward, model_command = (np.concatenate([rest, feedforward]),
                                  np.concatenate([rest, model_command]))
    response = simulated_response(plant, feedforward, spec.dt) if on_machine else None
    strain = None if on_machine else simulated_strain(plant, feedforward[:moving], spec.dt)
    controller: Controller = (FullStateLQR if name == "lqr" else LQGController)(
        lqg, feedforward, reference, model_command=model_command,
        max_frequency=design.drive.max_frequency, max_rate=design.drive.max_frequency_rate,
        strain=strain, response=response)
    return ControllerSetup(name=name, controller=controller, move=move, shaper=shaper, lqg=lqg)

class FullStateLQR(LQGController):
    """The LQR with the true deviation state in place of the Kalman estimate (no estimator).

    The deviation is the simulated plant's state less the reference model's (where the
    feedforward was corrected on the machine, the machine's own along it: ``machine_states``),
    both projected onto the design model's coordinates
    (:class:`~mdfms_ctrl.control.lqg.ModalProjector`). It separates what the estimator costs from
    what the regulator can do.
    """

    _projector: ModalProjector | None = None

    def step(self, t: float, measurement: Measurement) -> float:
        """One sample with the plant's deviation state in place of the estimate."""
        state = measurement.plant_state
        if state is None:
            raise ParameterError("the full-state LQR needs Measurement.plant_state")
        reference = (self.reference_states if self.machine_states is None
                     else self.machine_states)
        k = min(self._k, reference.shape[1] - 1)
        if self._projector is None:
            if self.design.model is None:
                raise ParameterError("the full-state LQR needs an LQG design with its model")
            self._projector = ModalProjector(self.design.model)
        x_dev = self._projector(state) - self._projector(reference[:, k])
        x_dev = np.concatenate([x_dev, np.zeros(len(self._x) - len(x_dev))])  # roll-off states
        return self._finish(x_dev, float(self._pos @ x_dev))

def check_load_torque(plant_design: Design, spec: MoveSpec, load_torque: float) -> float:
    """``load_torque`` (N m) if the motor of the simulated plant can still turn against it and the
    friction, or an error (:func:`~mdfms_ctrl.model.closed_loop.check_load`): for a check before any
    controller is designed."""
    return check_load(plant_for(plant_design, spec),
                      check_number("load_torque", load_torque, "N m"))

def simulate_move(setup: ControllerSetup, plant_design: Design, spec: MoveSpec, *,
                  sensors: Sensors | None = None, duration: float | None = None,
                  load_torque: float | Callable[[float], float] = 0.0, delay_samples: int = 0,
                  payload_change: tuple[float, float] | None = None,
                  initial_state: np.ndarray | None = None,
                  initial_supply: float = 0.0,
                  initial_flux: np.ndarray | None = None) -> ClosedLoopResult:
    """Run a controller setup on the nonlinear plant built from ``plant_design``.

    ``load_torque`` (N m at the shaft, on top of the friction; a number or a function of time in
    s) must leave the motor able to turn: with the friction it stays below the breakdown torque.
    ``delay_samples`` and ``payload_change`` are those of
    :func:`~mdfms_ctrl.model.closed_loop.run_closed_loop` (a computation delay; a part picked or dropped
    at a given time, unknown to the controller), as are ``initial_state``, ``initial_supply``
    and, on the ``dq`` law, ``initial_flux`` (a run that continues another: a cycle's segments,
    :mod:`~mdfms_ctrl.control.cycles`).
    """
    sensors = sensors or Sensors()
    spec.check_stroke(plant_design)
    plant = plant_for(plant_design, spec)
    settle = (setup.spec or spec.for_controller(setup.name, plant_design)).settle_time
    assert settle is not None  # a spec for a controller has it
    run_for = setup.planned_duration + settle if duration is None else duration
    result = run_closed_loop(plant, setup.controller, target=spec.distance, duration=run_for,
                             sensors=sensors, load_torque=load_torque, name=setup.name,
                             delay_samples=delay_samples, payload_change=payload_change,
                             initial_state=initial_state, initial_supply=initial_supply,
                             initial_flux=initial_flux)
    if setup.lqg is not None and plant_design.model.torque_law == "dq":
        # the feedback's linear loop on the machine with its flux dynamics and every mode: the
        # margin its design cannot see (docs/controllers.md, "On the dq plant")
        result.controller_stats["dq_loop_spectral_radius"] = closed_loop_spectral_radius(
            setup.lqg, plant_design, modes=spec.plant_modes,
            delay_samples=delay_samples or None)
        result.controller_stats["dq_loop_design_law"] = (
            setup.spec.linear_law if setup.spec is not None else "vf")
    return result

def move_limits(design: Design, spec: MoveSpec, *, robust: bool = True) -> MachineLimits:
    """The machine's own limits of the spec's move (:mod:`~mdfms_ctrl.control.limits`): on the
    design's ``plant_modes``-mode arm, under the spec's speed and acceleration limits, its tip
    bound and band (the design's when the spec states none:
    :meth:`~mdfms_ctrl.control.spec.MoveSpec.for_controller`) and the screw's stroke; the robust
    limit only with ``robust``."""
    spec = spec.for_controller("mpc-plan", design)
    assert spec.tip_bound is not None and spec.robust_band is not None  # for_controller's
    model = build_model(design, modes=spec.plant_modes, coupling="two-way", torque_law="vf")
    return machine_limits(model, distance=spec.distance, v_max=spec.v_max, a_max=spec.a_max,
                          tip_bound=spec.tip_bound, stroke=design.screw.length,
                          band=spec.robust_band if robust else 0.0)

def _vibration_free_limit(design: Design, spec: MoveSpec) -> float:
    """The machine's vibration-free limit of the spec's move, s (:func:`move_limits`), cached on
    what it depends on: the move, the tip bound and the plant's modes, not the controller's sample
    time, delay or roll-off."""
    return _cached_limit(design, MoveSpec(distance=spec.distance, v_max=spec.v_max,
                                          a_max=spec.a_max, tip_bound=spec.tip_bound,
                                          plant_modes=spec.plant_modes))


@functools.lru_cache(maxsize=32)
def _cached_limit(design: Design, move: MoveSpec) -> float:
    """:func:`_vibration_free_limit`'s cache (designs and specs are frozen: a cached limit is the
    one they give)."""
    return move_limits(design, move, robust=False).vibration_free_s

LIMIT_GRACE = 0.01
"""A run breaks a limit it was given when it passes it by more than this share (a feedback's
correction may graze a bound the plan keeps)."""

def limits_of_run(limits: MachineLimits, result: ClosedLoopResult, spec: MoveSpec
                  ) -> dict[str, Any]:
    """How far a run settles from the machine's limits (``distance_pct``: per cent over each
    limit; ``None`` where it does not settle or there is no limit) and the limits it broke (one
    line each: the tip bound and the speed limit, past :data:`LIMIT_GRACE`)."""
    settling = result.metrics.settling_time
    distance = {f"{key}_pct": (None if settling is None or limit is None
                               else 100.0 * (settling / limit - 1.0))
                for key, limit in (("rigid", limits.rigid_s),
                                   ("vibration_free", limits.vibration_free_s),
                                   ("robust", limits.robust_s))}
    return {"limits": limits.as_json(), "distance_to_limits": distance,
            "broken_limits": broken_limits(result, spec, tip_bound=limits.tip_bound_m)}

def broken_limits(result: ClosedLoopResult, spec: MoveSpec, *, tip_bound: float) -> list[str]:
    """The limits a run broke, one line each: the tip bound and the speed limit, passed by more
    than :data:`LIMIT_GRACE`."""
    broken = []
    peak_tip = result.metrics.peak_tip_deflection
    if peak_tip > (1 + LIMIT_GRACE) * tip_bound:
        broken.append(f"tip: the arm bends {1e3 * peak_tip:.3g} mm, past the tip bound "
                      f"{1e3 * tip_bound:.3g} mm the limits hold")
    speed = float(np.max(np.abs(result.series["slider_vel"])))
    if speed > (1 + LIMIT_GRACE) * spec.v_max:
        broken.append(f"speed: the slider reaches {speed:.3g} m/s, past v_max = "
                      f"{spec.v_max:g} m/s")
    return broken
