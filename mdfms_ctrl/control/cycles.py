"""Pick-and-place cycles run segment by segment: moves between stops, a dwell at each stop, the
end effector's mass changing where a part is picked or placed.

A :class:`Cycle` is a list of slider positions (the first is where it starts), the payload the
end effector carries on each segment (the design's end effector plus the part), the dwell at each
stop (the gripper's time) and the window the end effector must be inside for the whole dwell.
:func:`run_cycle` runs it on the nonlinear plant with one controller per segment, each designed
for its segment's move and payload (the pick and the place are known), the plant carried from one
segment into the next (its state at the hand-over, projected onto the new payload's modes where
the mass changes: :func:`~mdfms_ctrl.model.plant.state_projection`; on the ``dq`` law the
machine's flux linkages with it). A segment's controller runs
until the end effector has been inside the window for the dwell (counted from the first sample
after the planned move from which the slider is within the window of its stop and the tip
deflection within it for the whole dwell); the next segment starts at the next sample.

Waypoints may be *passed* (``passing``): the slider need not stop there, and the arm need not
be still. A passed point between two positions on the same side of it lies on the move between
them: the segment is that one move, and the time the slider passes the point is reported. A point
where the slider turns back (a reversal) ends a move, and the next one starts at that move's
planned end, the arm still ringing (its state carried), with no dwell and no window there.

A part whose mass is known only as a range (``payloads`` entry ``(low, high)``) is told to the
segment's controller as the arm at the range's centre with the first-mode band widened to cover it
(:func:`payload_range_design`): the default ``mpc`` estimates the end effector from the strain
during the move and re-plans the rest of it, so a part heavier, lighter or dropped is found on the
move after the pick or the place.

This is the baseline the whole-cycle planner is measured against: the segments' moves are the
controllers' rest-to-rest moves, one after the other.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import brentq

from ..checks import check_integer, check_number
from ..errors import ParameterError
from ..model.beam import exact_frequencies_hz
from ..model.metrics import Tolerances
from ..model.parameters import Design
from ..model.plant import state_projection
from .controllers import make_controller, move_limits, simulate_move
from .planner import rigid_minimum_time
from .spec import MoveSpec, check_controller_name, plant_for

__all__ = ["Cycle", "CycleResult", "SegmentResult", "cycle_limit", "payload_range_design",
           "run_cycle"]


@dataclass(frozen=True)
class Cycle:
    """A pick-and-place cycle.

    Attributes
    ----------
    waypoints
        Slider positions, m, from the screw's start: where the cycle starts, then each stop (at
        least two; within ``[0, screw.length]``; two in a row must differ).
    dwell
        Seconds at each stop inside the window before the next move starts (the gripper's time):
        one for every stop, or one per stop.
    payloads
        The end effector's mass on each segment, kg (a pick adds the part at the stop before the
        segment, a place removes it); ``None``: the design's ``arm.tip_mass`` throughout. An
        entry may be a range ``(low, high)``: a part whose mass is known only to lie in it; the
        segment's controller is then given :func:`payload_range_design` (the estimating ``mpc``
        finds the mass during the move), and the plant carries the range's centre unless
        ``actual_payloads`` says otherwise.
    window
        The window the end effector must be in at a stop, m: the slider within it of the stop and
        the tip deflection within it (default: the settling tolerance, 0.1 mm).
    repeat
        How many times the cycle runs (the last stop is the next cycle's start, which must then
        be the first waypoint).
    actual_payloads
        The end effector's mass the plant has on each segment, kg, where it is not what the
        controller is told (``payloads``): a part heavier or lighter than expected, or dropped.
        ``None``: the told ones.
    passing
        Indices into ``waypoints`` (neither the first nor the last) of the points the slider
        passes without stopping (module docstring): no dwell, no window and no payload change
        there. ``dwell``, ``payloads`` and ``actual_payloads`` are then per stop: a segment runs
        from one stop to the next through the passed points between them.
    """

    waypoints: tuple[float, ...]
    dwell: float | tuple[float, ...] = 0.3
    payloads: tuple[float | tuple[float, float], ...] | None = None
    window: float = field(default_factory=lambda: Tolerances().tip)
    repeat: int = 1
    actual_payloads: tuple[float, ...] | None = None
    passing: tuple[int, ...] = ()

    def __post_init__(self) -> None:
        points = _numbers("waypoints", self.waypoints, "m", low=0.0)
        if len(points) < 2:
            raise ParameterError(f"waypoints = {list(points)} m: a cycle needs at least two "
                                 "positions (its start and a stop)")
        for k, (a, b) in enumerate(itertools.pairwise(points)):
            if a == b:
                raise ParameterError(f"waypoints {k} and {k + 1} are both {a:g} m: a segment "
                                     "must move (allowed: two in a row that differ)")
        object.__setattr__(self, "waypoints", points)
        if isinstance(self.passing, str) or not isinstance(self.passing, Sequence | np.ndarray):
            raise ParameterError(f"passing = {self.passing!r} is not a list of waypoint indices")
        if self.passing and len(points) < 3:
            raise ParameterError(f"passing = {list(self.passing)}: a cycle of {len(points)} "
                                 "waypoints has none between its start and its last stop")
        passing = tuple(check_integer(f"passing[{k}]", i, low=1, high=len(points) - 2)
                        for k, i in enumerate(self.passing))
        if len(set(passing)) != len(passing):
            raise ParameterError(f"passing = {list(passing)}: each waypoint index at most once")
        object.__setattr__(self, "passing", tuple(sorted(passing)))
        stops = len(points) - 1 - len(passing)
        dwell = (self.dwell,) * stops if isinstance(self.dwell, int | float) else self.dwell
        dwell = _numbers("dwell", dwell, "s", low=0.0)
        if len(dwell) != stops:
            raise ParameterError(f"dwell has {len(dwell)} values for {stops} stops: give one, "
                                 "or one per stop")
        object.__setattr__(self, "dwell", dwell)
        for name in ("payloads", "actual_payloads"):
            given = getattr(self, name)
            if given is not None:
                masses = (_payloads(given) if name == "payloads"
                          else _numbers(name, given, "kg", low=0.0, high=100.0))
                if len(masses) != stops:
                    raise ParameterError(f"{name} has {len(masses)} masses for {stops} "
                                         "segments: give one per segment")
                object.__setattr__(self, name, masses)
        check_number("window", self.window, "m", low=0, low_open=True, high=0.1)
        repeat = check_integer("repeat", self.repeat, low=1, high=100)
        if repeat > 1 and points[-1] != points[0]:
            raise ParameterError(f"repeat = {repeat} needs the cycle to end where it starts: "
                                 f"the last waypoint is {points[-1]:g} m, the first "
                                 f"{points[0]:g} m")

    @property
    def segments(self) -> int:
        """Segments in one cycle: from one stop to the next."""
        return len(self.waypoints) - 1 - len(self.passing)

    def moves(self) -> list[list[list[float]]]:
        """Each segment's moves, each as the positions it runs through, m: a segment from its
        stop (or the start) to the next stop, split where a passed point turns the slider back;
        a passed point the slider runs through stays inside its move (module docstring)."""
        out: list[list[list[float]]] = []
        legs: list[list[float]] = [[self.waypoints[0]]]
        for k, y in enumerate(self.waypoints[1:], start=1):
            legs[-1].append(y)
            if k not in self.passing:
                legs.append([y])
        for leg in legs[:-1]:
            moves = [[leg[0]]]
            for a, b, c in zip(leg, leg[1:], leg[2:], strict=False):
                moves[-1].append(b)
                if (b - a) * (c - b) < 0:  # the slider turns back at b
                    moves.append([b])
            moves[-1].append(leg[-1])
            out.append(moves)
        return out

    def told_design(self, design: Design, segment: int) -> Design:
        """The design segment ``segment``'s controller is made for: ``design`` with the told
        end effector, or :func:`payload_range_design` where the payload is a range."""
        payload = self.payload_range(segment)
        if payload is not None:
            return payload_range_design(design, *payload)
        told = self.payloads[segment] if self.payloads else design.arm.tip_mass
        return design.replace(**{"arm.tip_mass": told})

    def payload_range(self, segment: int) -> tuple[float, float] | None:
        """Segment ``segment``'s payload range, kg, if it is given as one, else None."""
        payload = self.payloads[segment] if self.payloads else None
        return payload if isinstance(payload, tuple) else None

    def masses_on(self, design: Design) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """Each segment's end-effector mass on ``design``, kg: the told one (``payloads``, else
        the design's ``arm.tip_mass``; a range's centre, :func:`payload_range_design`) and the
        plant's (``actual_payloads``, else the told)."""
        told = tuple(self.told_design(design, i).arm.tip_mass for i in range(self.segments))
        return told, self.actual_payloads or told


@dataclass(frozen=True)
class SegmentResult:
    """One segment of a cycle run: times from the cycle run's start, s."""

    start: float
    stop: float
    distance: float
    payload: float
    """The end effector's mass the plant had, kg."""
    told_payload: float
    """The mass the segment's controller was designed for, kg."""
    planned_duration: float
    inside_window: float | None
    """When the end effector entered the window to stay there for the dwell; None: never."""
    handed_over: float
    """When the next segment started (or this run ended)."""
    controller_stats: dict[str, Any]
    stops: bool = True
    """Whether the move ends at a stop (False: at a passed point where the slider turns back,
    handed over at its planned end, with no window)."""
    passed: tuple[tuple[float, float | None], ...] = ()
    """The passed points the slider ran through on this move: (position m, time s it got there;
    None if it never did)."""
    payload_range: tuple[float, float] | None = None
    """The range the end effector's mass was told as, kg (None: a mass was told)."""

    @property
    def settling_time(self) -> float | None:
        """From the segment's start to the window, s."""
        return None if self.inside_window is None else self.inside_window - self.start

    @property
    def time_in_window(self) -> float:
        """Time inside the window before the next move started, s (0 if it never got there)."""
        return 0.0 if self.inside_window is None else self.handed_over - self.inside_window


@dataclass
class CycleResult:
    """A cycle run: its segments, its time, and the plant's signals over the whole of it."""

    controller: str
    cycle: Cycle
    segments: list[SegmentResult]
    series: dict[str, NDArray[np.float64]]

    @property
    def settled(self) -> bool:
        """Whether every stop was inside the window for its dwell."""
        return all(s.inside_window is not None for s in self.segments if s.stops)

    @property
    def cycle_time(self) -> float | None:
        """The time of one cycle, s: the whole run over the repeats (None: a stop never got
        inside the window)."""
        if not self.settled:
            return None
        return self.segments[-1].handed_over / self.cycle.repeat

    @property
    def cycles_per_minute(self) -> float | None:
        """60 over :attr:`cycle_time`."""
        return None if self.cycle_time is None else 60.0 / self.cycle_time

    def as_json(self) -> dict[str, Any]:
        """The run as JSON-ready numbers (no series)."""
        return {"controller": self.controller, "waypoints_m": list(self.cycle.waypoints),
                "dwell_s": list(self.cycle.dwell), "window_m": self.cycle.window,
                "repeat": self.cycle.repeat, "settled": self.settled,
                "cycle_time_s": self.cycle_time, "cycles_per_minute": self.cycles_per_minute,
                "segments": [{"start_s": s.start, "distance_m": s.distance, "payload_kg": s.payload,
                              "told_payload_kg": s.told_payload,
                              "planned_duration_s": s.planned_duration,
                              "settling_time_s": s.settling_time,
                              "time_in_window_s": s.time_in_window,
                              "handed_over_s": s.handed_over, "stops": s.stops,
                              "payload_range_kg": (None if s.payload_range is None
                                                   else list(s.payload_range)),
                              "passed": [{"position_m": y, "time_s": t} for y, t in s.passed]}
                             for s in self.segments], "passing": list(self.cycle.passing)}


def run_cycle(cycle: Cycle, design: Design, controller: str, *,
              spec: MoveSpec | None = None) -> CycleResult:
    """Run ``cycle`` on ``design``'s nonlinear plant with ``controller`` on every segment (module
    docstring). ``spec``'s fields other than the distance (the segment's) are every segment's
    (default: the design's move, :meth:`~mdfms_ctrl.control.spec.MoveSpec.for_design`)."""
    check_controller_name(controller)
    if not isinstance(cycle, Cycle):
        raise ParameterError("run_cycle needs a Cycle")
    stroke = design.screw.length
    if max(cycle.waypoints) > stroke:
        raise ParameterError(f"waypoint {max(cycle.waypoints):g} m is beyond the screw's stroke "
                             f"screw.length = {stroke:g} m: allowed 0 to {stroke:g} m")
    base = spec or MoveSpec.for_design(design)
    payloads, actual = cycle.masses_on(design)
    segments: list[SegmentResult] = []
    pieces: dict[str, list[NDArray[np.float64]]] = {"t": [], "slider_pos": [],
                                                     "tip_deflection": [], "supply_freq": []}
    state: NDArray[np.float64] | None = None
    flux: NDArray[np.float64] | None = None  # the dq law's flux linkages, carried as the state
    supply, clock, previous_plant = 0.0, 0.0, None
    segment_moves = cycle.moves()
    for _ in range(cycle.repeat):
        for i, moves in enumerate(segment_moves):
            told = cycle.told_design(design, i)
            carried = design.replace(**{"arm.tip_mass": actual[i]})
            for j, through in enumerate(moves):
                start_at, stop_at = through[0], through[-1]
                stops = j == len(moves) - 1  # the last move of a segment ends at its stop
                dwell = cycle.dwell[i] if stops else 0.0
                seg_spec = _segment_spec(base, stop_at - start_at)
                setup = make_controller(controller, told, seg_spec)
                plant = plant_for(carried, setup.spec or seg_spec)
                if state is not None and previous_plant is not None:
                    state = state_projection(previous_plant, plant) @ state
                    state[0] -= start_at  # the segment's own frame: it starts at 0
                settle = ((setup.spec or seg_spec).settle_time or 0.0) if stops else 0.0
                result = simulate_move(setup, carried, seg_spec,
                                       duration=setup.planned_duration + settle + dwell,
                                       initial_state=state, initial_supply=supply,
                                       initial_flux=flux)
                sampled, dt = result.sampled, result.dt
                entered = None
                if stops:
                    entered = _inside_window(sampled, stop_at - start_at, cycle.window,
                                             after=setup.planned_duration,
                                             dwell_samples=math.ceil(dwell / dt - 1e-9))
                last = len(sampled["t"]) - 1
                if not stops:  # a reversal: the next move starts at this one's planned end
                    over = min(last, math.ceil(setup.planned_duration / dt - 1e-9))
                else:
                    over = last if entered is None else min(last, entered + math.ceil(
                        dwell / dt - 1e-9))
                reached = [(y, _passed_at(sampled, y - start_at, stop_at - start_at))
                           for y in through[1:-1]]
                passed = tuple((y, None if at is None else clock + at) for y, at in reached)
                segments.append(SegmentResult(
                    start=clock, stop=stop_at, distance=stop_at - start_at, payload=actual[i],
                    told_payload=payloads[i], planned_duration=setup.planned_duration,
                    inside_window=None if entered is None else clock + float(sampled["t"][entered]),
                    handed_over=clock + float(sampled["t"][over]),
                    controller_stats=result.controller_stats, stops=stops, passed=passed,
                    payload_range=cycle.payload_range(i)))
                assert result.sampled_states is not None  # run_closed_loop's
                state = result.sampled_states[:, over].copy()
                state[0] += start_at
                if result.sampled_fluxes is not None:  # the same machine: its fluxes carry over
                    flux = result.sampled_fluxes[:, over].copy()
                supply = float(sampled["supply_freq"][over])
                previous_plant = plant
                pieces["t"].append(clock + sampled["t"][:over])
                pieces["slider_pos"].append(start_at + sampled["slider_pos"][:over])
                pieces["tip_deflection"].append(sampled["tip_deflection"][:over])
                pieces["supply_freq"].append(sampled["supply_freq"][:over])
                clock += float(sampled["t"][over])
    series = {k: np.concatenate(v) for k, v in pieces.items()}
    return CycleResult(controller=controller, cycle=cycle, segments=segments, series=series)


def cycle_limit(cycle: Cycle, design: Design, *, spec: MoveSpec | None = None) -> float:
    """The shortest time one cycle can take, s: each move's vibration-free minimum
    (:func:`~mdfms_ctrl.control.controllers.move_limits`: an ideal slider, the lowest modes at
    rest at the stop, the arm carrying the segment's actual payload, the same speed, acceleration
    and tip bound) plus the dwell at its stop. A stop must be inside the window for its dwell, so
    no cycle of these stops, planned move by move or as a whole, is shorter, to within each
    move's limit grid (:attr:`~mdfms_ctrl.control.limits.MachineLimits.grid_s`: each limit is
    the shortest move on its grid, which a move between its nodes may undercut by up to a
    step). Where the slider turns back at a passed point, the arm need not be at rest there: the
    moves into and out of it count their rigid-body minimum (the slider must still stop to
    turn), a lower bound too."""
    base = spec or MoveSpec.for_design(design)
    _, actual = cycle.masses_on(design)
    total = 0.0
    for i, moves in enumerate(cycle.moves()):
        carried = design.replace(**{"arm.tip_mass": actual[i]})
        for j, through in enumerate(moves):
            move_spec = _segment_spec(base, abs(through[-1] - through[0]))
            if len(moves) == 1:  # from rest to rest (a stop, or the start, at both ends)
                total += move_limits(carried, move_spec, robust=False).vibration_free_s
            else:
                total += rigid_minimum_time(move_spec.distance, move_spec.v_max,
                                            move_spec.a_max)
            if j == len(moves) - 1:
                total += cycle.dwell[i]
    return total


def payload_range_design(design: Design, low: float, high: float) -> Design:
    """The design a controller is given for an end effector whose mass is only known to lie in
    ``[low, high]`` kg.

    The arm carries the mass whose first mode is the geometric mean ``f_c`` of the first modes
    of the range's ends (exact modes, :func:`~mdfms_ctrl.model.beam.exact_frequencies_hz`;
    ``f_light`` with ``low``, ``f_heavy`` with ``high``), and ``model.first_mode_uncertainty``
    is widened so that its band covers both ends, each with the design's own uncertainty ``u_d``
    around it::

        u = max(f_light (1 + u_d) / f_c - 1,  1 - f_heavy (1 - u_d) / f_c)

    The estimating ``mpc`` then searches that band (its end-effector prior scales with it,
    :func:`~mdfms_ctrl.control.tuning.estimator_priors`); a shaper or a plan is made for the
    centre, and a robust plan for the band. A range whose band would pass the key's 0.6 is
    refused."""
    low = check_number("payload range low", low, "kg", low=0.0, high=100.0)
    high = check_number("payload range high", high, "kg", low=0.0, high=100.0)
    if not low < high:
        raise ParameterError(f"payload range {low:g}-{high:g} kg: its low mass must be below its "
                             "high one (allowed 0 <= low < high <= 100 kg)")

    def first_mode(mass: float) -> float:
        return float(exact_frequencies_hz(design.replace(**{"arm.tip_mass": mass}).arm, 1)[0])

    light, heavy = first_mode(low), first_mode(high)
    centre = math.sqrt(light * heavy)
    mass = brentq(lambda m: first_mode(m) - centre, low, high, xtol=1e-12)
    stated = design.model.first_mode_uncertainty or 0.0
    band = max(light * (1 + stated) / centre - 1, 1 - heavy * (1 - stated) / centre)
    if band > 0.6:
        raise ParameterError(f"payload range {low:g}-{high:g} kg: its first modes {heavy:.3g}-"
                             f"{light:.3g} Hz with the design's +/-{100 * stated:g} % need a band "
                             f"of +/-{100 * band:.0f} %: allowed up to model.first_mode_uncertainty"
                             " = 0.6 (narrow the range)")
    return design.replace(**{"arm.tip_mass": mass, "model.first_mode_uncertainty": band})


def _passed_at(sampled: dict[str, NDArray[np.float64]], point: float, target: float
               ) -> float | None:
    """When the slider first reached ``point`` on its way to ``target`` (the move's own frame,
    from 0), s: the first controller sample at or past it; None if it never did."""
    ahead = np.sign(target) * (sampled["slider_pos"] - point) >= 0
    return float(sampled["t"][int(np.argmax(ahead))]) if ahead.any() else None


def _segment_spec(base: MoveSpec, distance: float) -> MoveSpec:
    """``base`` with the segment's distance (its other fields every segment's)."""
    return replace(base, distance=distance)


def _inside_window(sampled: dict[str, NDArray[np.float64]], target: float, window: float, *,
                   after: float, dwell_samples: int) -> int | None:
    """The first controller sample at or after ``after`` s from which the slider is within
    ``window`` of ``target`` and the tip deflection within ``window`` for ``dwell_samples``
    samples more; None if there is none in the run."""
    t = sampled["t"]
    inside = ((np.abs(sampled["slider_pos"] - target) <= window)
              & (np.abs(sampled["tip_deflection"]) <= window))
    # the samples from which the next dwell_samples + 1 are all inside
    run = np.zeros(len(inside) + 1, dtype=int)
    for k in range(len(inside) - 1, -1, -1):
        run[k] = run[k + 1] + 1 if inside[k] else 0
    candidates = np.flatnonzero((t >= after - 1e-9) & (run[:-1] >= dwell_samples + 1))
    return int(candidates[0]) if len(candidates) else None


def _payloads(values: Any) -> tuple[float | tuple[float, float], ...]:
    """``payloads`` checked: each entry a mass, or a range ``(low, high)`` of masses, kg."""
    if isinstance(values, str) or not isinstance(values, Sequence | np.ndarray):
        raise ParameterError(f"payloads = {values!r} is not a list of masses (kg)")
    out: list[float | tuple[float, float]] = []
    for k, value in enumerate(values):
        if isinstance(value, Sequence | np.ndarray) and not isinstance(value, str):
            if len(value) != 2:
                raise ParameterError(f"payloads[{k}] = {list(value)} kg: a range is two masses "
                                     "(low, high)")
            low, high = (check_number(f"payloads[{k}]", v, "kg", low=0.0, high=100.0)
                         for v in value)
            if not low < high:
                raise ParameterError(f"payloads[{k}] = {low:g}-{high:g} kg: a range's low mass "
                                     "must be below its high one (allowed 0 <= low < high <= "
                                     "100 kg)")
            out.append((low, high))
        else:
            out.append(check_number(f"payloads[{k}]", value, "kg", low=0.0, high=100.0))
    return tuple(out)


def _numbers(name: str, values: Any, unit: str, *, low: float, high: float | None = None
             ) -> tuple[float, ...]:
    """``values`` as a tuple of checked numbers (one line naming the entry on bad input)."""
    if isinstance(values, str) or not isinstance(values, Sequence | np.ndarray):
        raise ParameterError(f"{name} = {values!r} is not a list of numbers ({unit})")
    return tuple(check_number(f"{name}[{k}]", v, unit, low=low, high=high)
                 for k, v in enumerate(values))
