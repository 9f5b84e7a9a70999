"""On-line identification and re-planning: the MPC that finds the arm during the move.

A plan made for the wrong arm leaves it ringing, and the MPC's feedback then spends half a second
damping what the plan excited (docs/notes, notes 8 and 13). :class:`ReplanningMPC`
keeps one MPC (:class:`~mdfms_ctrl.control.mpc.MPCController`, designed on the nominal arm) and
changes what it tracks, from four parts that each stand alone:

1. **Estimate** (:class:`~mdfms_ctrl.control.estimation.ArmEstimator`). Every ``every`` seconds
   from ``first`` on, the arm -- its stiffness as a first-mode frequency error ``e``, the damping
   ratio ``zeta`` of its modes and the end-effector mass ``m`` -- is fitted to the strain gauge's
   record so far (an output-error fit over the growing window) under the commands the loop
   actually sent, in the reference model's terms (``v_j = plan model command + (u_j - u_ff,j)``).
2. **Re-plan** (:func:`~mdfms_ctrl.control.rebase.replan_rest`). When the estimate has moved from
   the arm the current plan was made for (by more than ``change``, ``refine`` once re-planned, and
   ``confidence`` standard deviations) and the move would leave more than ``worth`` on it -- or,
   once re-planned, when the commands sent would leave the slider more than ``offset`` off the
   target or the arm more than ``worth`` ringing -- the rest of the move is planned again on the
   estimated arm, with the commands already committed as a prefix
   (:func:`~mdfms_ctrl.control.rebase.committed_commands`: those the drive applied so far, the
   feedback's corrections in them, then the current plan's), the first time at the duration
   interpolated from the design's curve of first re-plans, later at the current plan's length,
   longer by ``stretch`` if that leaves more than the tolerance.
3. **Latency** (:class:`~mdfms_ctrl.control.latency.ReplanLatency`). A re-plan started at sample
   ``k`` is given ``latency`` seconds: its prefix holds the current plan up to sample ``k + L``,
   and it takes effect there. On the ``model`` clock (the default) the computer meets that
   deadline, so the numbers are the same on every machine; on the ``wall`` clock the time is
   measured and a late re-plan is applied when ready, dropped, or applied on time (``late``).
4. **Rebase** (:func:`~mdfms_ctrl.control.rebase.rebased_commands`). ``rebase`` seconds before a
   re-plan takes effect, its commands up to there are replaced by those committed by then, and its
   later commands get the smallest change to their steps that leaves the estimated arm's
   reference model where the plan leaves it. A rebase that would take the planning model past the
   move's limits (:func:`~mdfms_ctrl.control.rebase.within_move_limits`) solves the plan again from
   the commands committed ``resolve`` ahead, then rebases that. Without it the commands sent
   meanwhile were a deviation the MPC corrected without regard to the move's end (a soft arm whose
   first re-plan came 35 ms late settled 0.7 s later; docs/notes, notes 15 and 16).

The MPC then tracks the new plan (with ``retune``, on a filter and QP designed on the estimated
arm, ``mpc_for``): its Kalman filter is run again from the start against the new reference, its
integral starts again from 0, and its QP from a solution primed for that sample
(:meth:`~mdfms_ctrl.control.mpc.MPCController.take_over`,
:meth:`~mdfms_ctrl.control.mpc.MPCController.retarget`,
:meth:`~mdfms_ctrl.control.mpc.MPCController.restart_integral`). After ``last`` seconds no new
re-plan starts (the move's end is then too close for a plan to change much).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from ..checks import check_integer, check_number
from ..errors import ParameterError
from ..model.closed_loop import Measurement
from ..model.parameters import Design
from ..model.plant import CoupledModel, build_model, linear_model
from ..model.simulate import slewed_step
from .estimation import Arm, ArmEstimator
from .latency import LATE_CHOICES, ReplanLatency
from .moves import simulated_strain
from .mpc import MPCController, MPCReference, build_reference
from .planner import MovePlan, drive_command, slewed_drive
from .rebase import (
    ArmModels,
    MoveBounds,
    committed_commands,
    plan_end,
    rebased_commands,
    replan_rest,
    within_move_limits,
)
from .tuning import replan_times

__all__ = ["Arm", "ReplanSettings", "ReplanningMPC", "estimator_band", "replan_settings"]

ESTIMATOR_REACH = 4 / 3
"""The estimator searches this multiple of the move's stated band of first-mode error (+/-40 %
for the seed's +/-30 %): room to find an arm at the band's edge with the fit's start beyond it."""

ESTIMATOR_GRID_POINTS = 16
"""The estimator's first search has this many grid steps on each side (2.5 % apart for +/-40 %)."""


def estimator_band(band: float) -> float:
    """The estimator's search range (fraction) for a move that must cover ``+/- band``:
    :data:`ESTIMATOR_REACH` times it, within (0, 0.9)."""
    return min(0.89, ESTIMATOR_REACH * band)


@dataclass(frozen=True)
class ReplanSettings:
    """When the arm is estimated and the move re-planned (module docstring).

    Attributes
    ----------
    first, every, last
        The first estimate, the time between estimates and the last time a re-plan may start, s.
    latency, max_latency
        Time a re-plan may take, s: it takes effect this long after the data it was made from
        (its prefix holds the current plan to there); after one that took longer, the next is
        given the time the last one took, with a quarter to spare (twice the time with
        ``late="drop"``), up to ``max_latency``. The first re-plan takes effect at ``first +
        latency`` (0.2 s): later leaves the soft arms too little of the move (0.25 s: the
        Monte Carlo study's first-mode p95 3.24 s for 1.72 s; with 0.2 s, 2.14 s today); an
        earlier estimate (0.03 s, 0.17 s for the re-plan) misjudges a heavy end effector (0.052
        kg for 0.137 kg) but, the re-plans starting from the applied commands, settles the study
        within 0.01 s of this on time; with the wall clock the comparison was not conclusive
        (docs/notes, notes 13 and 15).
    change, refine, confidence, worth
        Leave the nominal plan when the estimated first-mode error is more than ``change``
        (fraction; the estimator's bias on the nominal arm at 0.1 s is 0.3 %) and ``confidence``
        standard deviations from 0, and the plan would leave more than ``worth`` (m) on the
        estimated arm; re-plan again when the estimate moved by more than ``refine`` and as many
        standard deviations, and the same holds.
    offset
        Once re-planned, re-plan again, whatever the estimate, when the commands applied so far
        and the plan's after them would leave the slider more than this from the target (m), or
        the estimated arm with more than ``worth`` on it: the feedback's corrections while the
        last re-plan was computed, which it did not know of. (Without the second condition a
        first estimate biased a few per cent, re-planned and then corrected, left the corrected
        plan's residual to the feedback: a random machine of the family's ranges with a 0.94 kg
        end effector on a 1.2 m steel arm settled 1.24 s late, 0.38-0.46 mm ringing, on arms 2-5 %
        off its model; with it, within 0.06 s of its plan: docs/notes, note 22.)
    tolerance
        Predicted residual a re-plan must leave on its model, m.
    tip_grace
        After the prefix the re-plan's tip bound holds only from this much later, s.
    late
        On the wall clock, what happens to a re-plan that took longer than its time:
        ``"when-ready"`` (the default) applies it at the first sample after it was done, rebased
        on the commands the old plan sent meanwhile (``rebase``; without, they are a deviation the
        MPC's filter sees and its QP corrects); ``"drop"`` drops it (the samples it was to replace
        are gone); ``"on-time"`` applies it where it was planned to take effect all the same. The
        late ones are counted (``late_replans``), but for ``"on-time"``.
    rebase
        This long (s) before a re-plan takes effect, its commands up to there are replaced by
        those committed by then (the feedback's corrections while it was computed, and, for a
        late one, the old plan's commands it was too late for), and its later commands are
        corrected by the smallest change to their steps that keeps its end state on the
        estimated arm's reference model (:meth:`ReplanningMPC._rebase_pending`); ``inf``: never
        (the MPC then corrects those differences as deviations).
    resolve
        Time (s) given to solving a re-plan again when its rebase breaks the move's limits (a
        late re-plan, the old plan's commands far from its own): the planning QP from the
        commands committed this long ahead, on the same arm and length, then rebased in turn.
    retune
        A re-plan for an arm whose first-mode frequency is more than this fraction from the
        nominal one also puts the MPC's filter and QP on the estimated arm (the controller then
        needs ``mpc_for``); 0: every re-plan, ``inf``: none. It adds about 40 ms to a re-plan and
        did not settle the arms within 30 % sooner (-29 %: 1.94 s for 1.85 s), but beyond, the
        nominal filter and QP are what holds the move up: on the 20 slowest points of the Monte
        Carlo study (soft arms with heavy end effectors, first mode 18-38 % low) the worst went
        from 4.96 s to 2.43 s (docs/notes, note 13).
    max_solves, stretch
        Planning solves per re-plan (each about 0.1 s on this machine's core), and how much
        longer each one is than the last, s.
    pad
        Added to the first re-plan's duration interpolated from the design's curve
        (:data:`~mdfms_ctrl.control.planned.REPLAN_CURVE`), s: room for the estimate's error, the
        model's and a late re-plan. 5 ms settled the Monte Carlo study's first-mode points a
        little sooner with the re-plans on time (p95 1.710 s for 1.720 s) but an arm whose
        re-plans all come 80 ms late in 2.04 s for 1.71 s (tests/test_replanning.py), and a soft
        arm's feedback fell back more often. The pad is in proportion to the estimated
        first-mode error up to the curve's arm nearest the nominal one, whole from there on: a
        first estimate biased a little off the nominal arm re-plans at the nominal length (the
        seed's pick-and-place cycle 6.870 -> 6.855 s; its arms +/-2 % 1.584 -> 1.574 s; its
        reverse move 1.579 -> 1.564 s). It waited until tracking the nominal plan held on
        random machine 1 of the family's seeded draws (18 % over there before the references
        expected the plant's own strain; docs/notes, note 22).
    """

    first: float = 0.05
    every: float = 0.05
    last: float = 0.8
    latency: float = 0.15
    max_latency: float = 0.6
    change: float = 0.004
    refine: float = 0.001
    confidence: float = 4.0
    worth: float = 4e-5
    tolerance: float = 2e-5
    max_solves: int = 4
    stretch: float = 0.04
    pad: float = 0.015
    offset: float = 2e-5
    tip_grace: float = 0.1
    late: str = "when-ready"
    retune: float = 0.3
    rebase: float = 0.025
    resolve: float = 0.08

    def __post_init__(self) -> None:
        for name in ("first", "every", "last", "latency", "max_latency", "stretch", "pad",
                     "tip_grace", "resolve") + (("rebase",) if self.rebase != math.inf else ()):
            check_number(f"re-plan setting {name}", getattr(self, name), "s", low=0,
                         low_open=name not in ("pad", "tip_grace"))
        for name in ("change", "refine"):
            check_number(f"re-plan setting {name}", getattr(self, name), "(fraction)", low=0,
                         high=0.9, low_open=True, high_open=True)
        check_number("re-plan setting confidence", self.confidence, "(standard deviations)",
                     low=0, low_open=True)
        for name in ("worth", "tolerance", "offset"):
            check_number(f"re-plan setting {name}", getattr(self, name), "m", low=0,
                         low_open=True)
        check_integer("re-plan setting max_solves", self.max_solves, low=1, high=100)
        if self.retune != math.inf:  # inf: never
            check_number("re-plan setting retune", self.retune, "(fraction)", low=0)
        if self.late not in LATE_CHOICES:
            raise ParameterError(f"re-plan setting late = {self.late!r} is not one of "
                                 + ", ".join(f'"{c}"' for c in LATE_CHOICES))


def replan_settings(design: Design, **changes: Any) -> ReplanSettings:
    """The re-planner's settings on ``design``: its times in first-mode periods
    (:func:`~mdfms_ctrl.control.tuning.replan_times`; the seed's are the class's defaults),
    ``changes`` over them."""
    return ReplanSettings(**{**replan_times(design), **changes})


def first_prefix(settings: ReplanSettings, dt: float, delay: int) -> int:
    """Samples of the nominal plan the first re-plan keeps: its estimate's time, the latency
    and the MPC's computation delay of ``delay`` samples (for a design that plans the first
    re-plans before the controller exists)."""
    return round(settings.first / dt) + max(1, round(settings.latency / dt)) + delay


def tip_grace_samples(settings: ReplanSettings, dt: float) -> int:
    """Samples after a re-plan's prefix before its tip bound holds (``settings.tip_grace``)."""
    return round(settings.tip_grace / dt)


@dataclass(frozen=True)
class _Pending:
    at: int
    plan: MovePlan
    arm: Arm
    reference: MPCReference
    mpc: MPCController | None
    rebased: bool = False
    resolved: bool = False  # solved again once already (its rebase broke a limit)


class ReplanningMPC:
    """One MPC whose plan is made again, during the move, for the arm the strain says it is.

    Parameters
    ----------
    mpc
        The MPC, with its nominal plan (its reference) and filter.
    plan
        The plan it tracks (model commands on the design model).
    arm_at
        The design of an :class:`Arm` (the nominal design with its stiffness, damping and
        end-effector mass changed; a NaN field keeps the design's).
    move
        The move's limits and tip bounds (:class:`~mdfms_ctrl.control.rebase.MoveBounds`).
    design_modes, reference_modes
        Modes of the planning model and of the reference model (the MPC's prediction).
    padding
        Samples of rest appended to every reference (as the MPC's own).
    band
        The first-mode error (fraction, +/-) the move must cover: the estimator searches
        :func:`estimator_band` of it.
    mpc_for
        Builds the MPC (filter and QP) of an :class:`Arm` for a reference: with it, each re-plan
        also puts the filter and the QP on the estimated arm (:meth:`MPCController.take_over`);
        without it the nominal MPC tracks every plan.
    settings
        When to estimate and re-plan.
    clock
        What the re-plans' and rebases' time is read from
        (:data:`~mdfms_ctrl.control.latency.LATENCY_CLOCKS`): ``"model"`` (the default: each is
        done within the time it is given, so the numbers do not depend on the computer or its
        load) or ``"wall"`` (measured on this computer).
    law
        The torque law of the arms' models, the estimator's and the re-plans'
        (:attr:`~mdfms_ctrl.control.spec.MoveSpec.model_law`).
    strain_plant
        The nonlinear model of an arm (the simulated plant's modes and torque law) whose root
        strain under a re-plan's commands the re-plan's reference expects
        (:func:`~mdfms_ctrl.control.moves.simulated_strain`, as the first plan's does); without
        it, the reference model's.

    Attributes
    ----------
    estimator
        The record of the move and the arm that fits it.
    latency
        The clock, budget and late policy of the re-plans and rebases (its ``clock`` and
        ``rebase_clock`` may be replaced by a test's).
    """

    def __init__(self, mpc: MPCController, plan: MovePlan,
                 arm_at: Callable[[Arm], Design], *, move: MoveBounds, design_modes: int,
                 reference_modes: int, padding: int, band: float,
                 mpc_for: Callable[[Arm, MPCReference], MPCController] | None = None,
                 settings: ReplanSettings | None = None, clock: str = "model",
                 law: str = "vf",
                 strain_plant: Callable[[Arm], CoupledModel] | None = None) -> None:
        self.mpc = self._nominal_mpc = mpc
        self._strain_plant = strain_plant
        self._mpc_for = mpc_for
        self.dt = mpc.dt
        if abs(plan.dt - self.dt) > 1e-12:
            raise ParameterError(f"the plan's sample time {plan.dt} s is not the MPC's {self.dt} s")
        # without settings, the nominal arm's (its design is the one the arm is estimated from)
        self.settings = s = settings or replan_settings(arm_at(Arm(0.0, math.nan, math.nan)))
        self._nominal_plan = plan
        self._nominal_reference = mpc.reference
        self._move = move
        self._design_modes, self._reference_modes = design_modes, reference_modes
        self._padding = padding
        self._models = ArmModels(arm_at, self.dt, law)
        self._first = round(s.first / self.dt)
        self._every = max(1, round(s.every / self.dt))
        self._last = round(s.last / self.dt)
        self._stretch = max(1, round(s.stretch / self.dt))
        self._rebase = None if s.rebase == math.inf else max(1, round(s.rebase / self.dt))
        self._resolve = max(1, round(s.resolve / self.dt))
        self.grace = tip_grace_samples(s, self.dt)
        searched = estimator_band(band)
        self.estimator = ArmEstimator(arm_at, dt=self.dt, modes=reference_modes, band=searched,
                                      grid=searched / ESTIMATOR_GRID_POINTS,
                                      samples=self._last + 1, law=law)
        self._clock = clock
        self.latency = ReplanLatency(self.dt, latency=s.latency, max_latency=s.max_latency,
                                     late=s.late, clock=clock)
        nominal = arm_at(Arm(0.0, math.nan, math.nan))
        self._drive = slewed_drive(build_model(nominal, modes=design_modes, coupling="two-way",
                                               torque_law="vf"), self.dt)._replace(pole=0.0)
        self._durations: list[tuple[float, float]] = []  # set_durations
        self.reset()

    def set_durations(self, durations: Sequence[tuple[float, float]]) -> None:
        """``(first-mode error, duration in s)`` of the shortest first re-plans of a few arms (made
        at design time from :meth:`first_prefix` and :attr:`grace`): the first re-plan's duration
        is interpolated from them, so it takes one solve instead of a search. Without them it
        starts from the current plan's length."""
        self._durations = sorted((float(e), float(d)) for e, d in durations)

    @property
    def first_prefix(self) -> int:
        """Samples of the nominal plan the first re-plan keeps (its estimate's time, the
        latency and the MPC's computation delay): :func:`first_prefix`."""
        return first_prefix(self.settings, self.dt, self.mpc.delay)

    def reset(self) -> None:
        """The nominal plan back, the record emptied, the statistics at zero."""
        self.mpc = self._nominal_mpc
        self.mpc.reference = self._nominal_reference
        self.mpc.reset()
        self.plan = self._nominal_plan
        self.planned = self.estimator.nominal
        self.estimator.reset()
        self.latency.reset()
        self.estimates: list[tuple[float, Arm, Arm]] = []
        self._samples: int | None = None  # the last re-plan's length that met the tolerance
        self._bound: float | None = None  # the tip bound of the last re-plan
        self.replans: list[dict[str, float]] = []
        self.replans_applied = 0
        self.failed_replans = 0
        self.estimates_at_edge = 0
        self.solve_times: list[float] = []
        self._pending: _Pending | None = None
        self._k = 0
        self._reached = 0.0  # the drive's frequency at the sample's start (Hz)
        self._applied_levels: list[float] = []  # each sample's level of equal area, model terms

    def step(self, t: float, measurement: Measurement) -> float:
        """One sample: a re-plan that is due takes effect, the MPC's step, then maybe a pending
        re-plan's rebase or a new estimate and re-plan (whose times count against their lead and
        latency, not this step: work a real controller does beside the loop)."""
        started = time.perf_counter()
        k = self._k
        # a re-plan for sample `at` is tracked from the sample whose command reaches the drive
        # there (`at` itself without a computation delay)
        if self._pending is not None and self._pending.at == k + self.mpc.delay:
            self._apply(self._pending)
            self._pending = None
        u = self.mpc.step(t, measurement)
        self.estimator.record(*self._model_input(k), measurement.root_strain)
        self._k += 1
        self.solve_times.append(time.perf_counter() - started)
        pending = self._pending
        if (pending is not None and not pending.rebased and self._rebase is not None
                and self._k >= pending.at - self.mpc.delay - self._rebase):
            self._pending = self._rebase_pending(pending)
        if (self._pending is None and k + 1 >= self._first and k + 1 <= self._last
                and (k + 1 - self._first) % self._every == 0):
            self._estimate_and_replan(k + 1)
        return u

    def _model_input(self, k: int) -> tuple[float, float, float]:
        """Sample ``k``'s input to the reference model: the held command ``v_k`` in the model's
        terms, and the step ``d`` (Hz) the drive slews through at its start and the time ``tau``
        (s) it takes; also keeps the level of equal frequency-time area (:meth:`_committed`).

        The drive slews from the frequency it reached, ``f``, to the applied command ``u`` at
        ``rate`` and holds it (:func:`~mdfms_ctrl.model.simulate.slewed_step`): against ``u``
        held, the sample loses the ramp ``d (1 - t / tau)`` for ``t < tau``, ``d = u - f``,
        ``tau = |d| / rate`` (the estimator's strain prediction). The plan's feedforward ``u_ff``
        slews too; the level whose hold gives its area over the sample
        (:meth:`~mdfms_ctrl.control.planner.SlewedDrive.held_level` with the pole at 0,
        ``planner.slew_compensated``'s target) is what stands for the plan's model command:
        ``v_k = model command + u - held level of u_ff``."""
        full = self._drive.full
        ff = self.mpc.reference.feedforward
        feedforward = float(ff[min(k, len(ff) - 1)])
        ff_before = float(ff[min(k - 1, len(ff) - 1)]) if k > 0 else 0.0
        before = self._reached
        self._reached, mean = slewed_step(before, self.mpc.applied, full)
        step = self._reached - before
        command = self.plan.command
        model_command = float(command[k]) if k < len(command) else 0.0
        level = self._drive.held_level(feedforward, ff_before)
        self._applied_levels.append(model_command + mean - level)
        held = model_command + self._reached - level
        return held, step, abs(step) / full * self.dt

    # -- the parts' inputs ----------------------------------------------------------------------

    def _committed(self, at: int) -> np.ndarray:
        """The first ``at`` commands of the move in the model's terms (applied, then planned)."""
        return committed_commands(self._applied_levels, self.plan.command, at)

    def _reference(self, arm: Arm, plan: MovePlan, at: int) -> MPCReference | None:
        """The MPC's reference for ``plan`` taking over at ``at``, or None when its commands would
        ask the drive for more than its breakdown torque on the Kloss curve somewhere
        (:func:`~mdfms_ctrl.control.planner.drive_command` refuses them): the plan is then not
        taken (a failed re-plan, or a rebase not made), and the move goes on on the plan it has."""
        model = self._models(arm, self._reference_modes).model
        reference_model = linear_model(model, supply_freq=0.0, dt=self.dt)[:, "supply_freq"]
        try:
            feedforward = drive_command(plan, self._models(arm, self._design_modes).model)
        except ParameterError:
            return None
        # the samples already committed are sent as they were: those applied so far as the
        # drive applied them (the plan's model commands hold the feedback's corrections there,
        # so the filter run again over the record sees no deviation of the commands), the rest
        # of the prefix as the current plan sends them
        old = self.mpc.reference.feedforward
        feedforward[:at] = old[:at]
        sent = self.mpc.sent[:at]
        feedforward[:len(sent)] = sent
        strain = None
        if self._strain_plant is not None:
            strain = simulated_strain(self._strain_plant(arm), feedforward, self.dt)
        return build_reference(self.mpc.design, reference_model, feedforward, ratio=model.ratio,
                               pole_pairs=model.drive.pole_pairs, dt=self.dt,
                               padding=self._padding, model_command=plan.command, strain=strain)

    def _replan(self, arm: Arm, at: int) -> MovePlan | None:
        """The plan on ``arm`` whose first ``at`` commands are those committed.

        The first re-plan starts from the duration the design's curve gives for the arm's
        first-mode frequency error and the ``pad`` (settings; a share of it below the curve's
        arm nearest the nominal one, in proportion to the error), never shorter than the current
        plan (a stiffer arm keeps the nominal length, within 2 % of its limit already); later
        ones from the current plan's length (:func:`~mdfms_ctrl.control.rebase.replan_rest`)."""
        planning = self._models(arm, self._design_modes).model
        samples = len(self.plan.command)
        if self._samples is not None:
            samples = max(samples, self._samples)
        elif self._durations:
            errors, durations = zip(*self._durations, strict=True)
            error = self.estimator.frequency_error(arm)
            nearest = min((abs(e) for e in errors if e != 0.0), default=0.0)
            share = 1.0 if nearest == 0.0 else min(1.0, abs(error) / nearest)
            guess = float(np.interp(error, errors, durations)) + share * self.settings.pad
            samples = max(samples, math.ceil(guess / self.dt - 1e-9))
        s = self.settings
        found = replan_rest(planning, self._models(arm, self._reference_modes).model,
                            self._committed(at), move=self._move, samples=samples, dt=self.dt,
                            grace=self.grace, tolerance=s.tolerance, max_solves=s.max_solves,
                            stretch=self._stretch)
        if found is None:
            return None
        self._samples, self._bound = found.samples, found.tip_bound
        return found.plan

    # -- estimate and re-plan -------------------------------------------------------------------

    def _estimate_and_replan(self, now: int) -> None:
        started = self.latency.clock()
        arm, sigma = self.estimator.estimate(self.estimates[-1][1] if self.estimates else None)
        self.estimates.append((now * self.dt, arm, sigma))
        if self.estimator.at_range_edge(arm):
            self.estimates_at_edge += 1
        s = self.settings
        floor = s.refine if self.replans_applied else s.change
        mass = self.estimator.mass
        moved = (abs(arm.error - self.planned.error) > max(floor, s.confidence * sigma.error)
                 or abs(arm.mass - self.planned.mass) > max(floor * max(mass, 0.01),
                                                            s.confidence * sigma.mass))
        if not (moved or self.replans_applied):
            return  # on the nominal plan only a new estimate re-plans
        commands = self._committed(len(self.plan.command))
        residual, offset = plan_end(self._models(arm, self._reference_modes),
                                    self._models(arm, self._design_modes), commands,
                                    self._move.distance)
        # a new estimate whose arm the plan does not suit; or, once the move is on a plan made
        # for the estimated arm, the commands sent so far (the feedback's corrections while the
        # last re-plan was computed) leaving the slider off the target or the arm ringing at the
        # plan's end (on the nominal plan the corrections are mostly the plant's difference from
        # the model, and what they predict on the model is not the plant's)
        drift = self.replans_applied > 0 and (abs(offset) > s.offset or residual > s.worth)
        if not ((moved and residual > s.worth) or drift):
            return
        at = now + self.latency.budget + self.mpc.delay  # the commands up to `at` are sent by then
        if at >= len(self.plan.command) - 1:
            return
        plan = self._replan(arm, at)
        reference = None if plan is None else self._reference(arm, plan, at)
        if plan is None or reference is None:
            self.failed_replans += 1
            return
        successor = None
        frequency_error = self.estimator.frequency_error(arm)
        if self._mpc_for is not None and abs(frequency_error) > s.retune:
            successor = self._mpc_for(arm, reference)
            successor.prime_at(at - self.mpc.delay, self.mpc.last_solution)
        wall = self.latency.clock() - started
        record = {"t_s": now * self.dt, "frequency_error": frequency_error,
                  "youngs_modulus_ratio": (1 + arm.error) ** 2, "damping_ratio": arm.zeta,
                  "tip_mass_kg": arm.mass, "duration_s": plan.duration, "wall_time_s": wall,
                  "applied_at_s": at * self.dt, "tip_bound_m": self._bound,
                  "retuned": float(successor is not None)}
        self.replans.append(record)
        scheduled = self.latency.replan_done(now, wall, delay=self.mpc.delay,
                                             end=len(plan.command) - 1)
        if scheduled.late:
            record["late"] = 1.0
        if scheduled.at is None:
            record["dropped"] = 1.0
            return
        if scheduled.at != at:
            at = scheduled.at
            record["applied_at_s"] = at * self.dt
            if successor is not None:  # primed for the sample it now takes over
                successor.prime_at(at - self.mpc.delay, self.mpc.last_solution)
        self._pending = _Pending(at=at, plan=plan, arm=arm, reference=reference, mpc=successor)

    # -- rebase ---------------------------------------------------------------------------------

    def _rebase_pending(self, pending: _Pending) -> _Pending | None:
        """``pending`` with its plan's commands before its take-over ``at`` replaced by those
        committed now, and its commands from ``at`` on corrected by the smallest change to their
        steps (:func:`~mdfms_ctrl.control.rebase.rebased_commands`), with its reference built
        again (settings ``rebase``). If that breaks the move's limits
        (:func:`~mdfms_ctrl.control.rebase.within_move_limits`: a late re-plan whose own commands
        were far from the old plan's), the plan is solved again from the commands committed
        ``resolve`` ahead (:meth:`_resolve_pending`), once; a re-solved plan whose rebase breaks
        them is kept as it is. The times are recorded with the re-plan's
        (``rebase_wall_time_s``, ``resolve_wall_time_s``); None if, slower than its lead, it would
        take over after the plan's end."""
        started = self.latency.rebase_clock()
        plan, at = pending.plan, pending.at
        committed = self._committed(at)
        if np.array_equal(committed, plan.command[:at]):
            return replace(pending, rebased=True)
        rebased = replace(plan, command=rebased_commands(
            self._models(pending.arm, self._reference_modes), plan.command, committed))
        record = self.replans[-1]  # the pending re-plan's (made with it)
        if not within_move_limits(self._models(pending.arm, self._design_modes), rebased.command,
                                  at, move=self._move, grace=self.grace, dt=self.dt):
            record["rebase_broke_limits"] = 1.0
            if pending.resolved:
                return replace(pending, rebased=True)
            return self._resolve_pending(pending, started)
        reference = self._reference(pending.arm, rebased, at)
        if reference is None:
            return replace(pending, rebased=True)
        if pending.mpc is not None:
            pending.mpc.reference = reference
        wall = self.latency.rebase_clock() - started
        record["rebase_wall_time_s"] = wall
        return self._when_ready(replace(pending, plan=rebased, reference=reference, rebased=True),
                                wall, self._rebase)

    def _when_ready(self, pending: _Pending, wall: float, lead: int | None) -> _Pending | None:
        """``pending`` (rebased or solved again within ``wall`` s, ``lead`` samples before it
        takes over), its take-over moved to the first sample after it was done if it was slower;
        None past the plan's end."""
        scheduled = self.latency.rebase_done(pending.at, self._k, wall, lead or 0,
                                             delay=self.mpc.delay,
                                             end=len(pending.plan.command) - 1)
        if not scheduled.late:
            return pending
        record = self.replans[-1]
        if scheduled.at is None:
            record["dropped"] = 1.0
            return None
        record["applied_at_s"] = scheduled.at * self.dt
        if pending.mpc is not None:
            pending.mpc.prime_at(scheduled.at - self.mpc.delay, self.mpc.last_solution)
        return replace(pending, at=scheduled.at)

    def _resolve_pending(self, pending: _Pending, started: float) -> _Pending | None:
        """``pending`` solved again (the same arm, from its length) from the commands committed
        ``resolve`` ahead, to be rebased in turn; ``pending`` unrebased if there is no such plan
        (or no room for it before the plan's end)."""
        at = self._k + self._resolve + self.mpc.delay
        if at >= len(self.plan.command) - 1:
            return replace(pending, rebased=True)
        plan = self._replan(pending.arm, at)
        reference = None if plan is None else self._reference(pending.arm, plan, at)
        if plan is None or reference is None:
            return replace(pending, rebased=True)
        if pending.mpc is not None:
            pending.mpc.reference = reference
            pending.mpc.prime_at(at - self.mpc.delay, self.mpc.last_solution)
        wall = self.latency.rebase_clock() - started
        self.replans[-1].update(resolve_wall_time_s=wall, applied_at_s=at * self.dt,
                                duration_s=plan.duration)
        return self._when_ready(replace(pending, at=at, plan=plan, reference=reference,
                                        resolved=True), wall, self._resolve)

    def _apply(self, pending: _Pending) -> None:
        self.replans_applied += 1
        if pending.mpc is None:
            self.mpc.retarget(pending.reference)
        else:
            pending.mpc.take_over(self.mpc)
            self.mpc = pending.mpc
        # the integral restarts with the plan: the deviation it wound up tracking a plan made for
        # another arm (a soft, heavy arm lagging the first plans by 1.8 mm for 0.7 s) would hold
        # the slider 0.1 mm past the target at the end (docs/notes, note 13)
        self.mpc.restart_integral()
        self.plan = pending.plan
        self.planned = pending.arm

    def stats(self) -> dict[str, Any]:
        """The MPC's statistics, the estimates, the re-plans (with their times)."""
        out = self.mpc.stats()
        times = np.array(self.solve_times) if self.solve_times else np.zeros(1)
        out["step_time_median_s"] = float(np.median(times))
        out["step_time_p99_s"] = float(np.percentile(times, 99))
        out["estimates"] = [{"t_s": t, "youngs_modulus_ratio": (1 + arm.error) ** 2,
                             "damping_ratio": arm.zeta, "tip_mass_kg": arm.mass,
                             "sigma": sd.error, "sigma_tip_mass_kg": sd.mass}
                            for t, arm, sd in self.estimates]
        out["estimates_at_range_edge"] = self.estimates_at_edge
        out["estimator_band"] = self.estimator.band
        out["replans"] = self.replans
        out["late_replans"] = self.latency.late_replans
        out["late_rebases"] = self.latency.late_rebases
        out["latency_clock"] = self._clock
        out["failed_replans"] = self.failed_replans
        out["identified_frequency_error"] = self.estimator.frequency_error(self.planned)
        out["identified_arm"] = self.planned._asdict()
        out["planned_duration_s"] = self.plan.duration
        return out
