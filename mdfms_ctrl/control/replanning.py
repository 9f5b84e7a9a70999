"""On-line identification and re-planning: the MPC that finds the arm during the move.

A plan made for the wrong arm leaves it ringing, and the MPC's feedback then spends half a second
damping what the plan excited (docs/controllers.md, sections 8 and 13). :class:`ReplanningMPC`
keeps one MPC (:class:`~mdfms_ctrl.control.mpc.MPCController`, designed on the nominal arm) and changes
what it tracks:

1. **Estimate.** Every ``every`` seconds from ``first`` on, the arm -- its stiffness as a
   first-mode frequency error ``e`` (Young's modulus scaled by ``(1 + e)^2``), the damping ratio
   ``zeta`` of its modes and the end-effector mass ``m`` (an :class:`Arm`) -- is fitted to the
   strain gauge's record so far (an output-error fit over the growing window, the identification
   module's criterion; docs/controllers.md, section 13)::

       arm_hat = argmin sum_j (strain_j - strain_j(arm))^2 + priors on zeta and m

   where ``strain_j(arm)`` is the root strain of the linear reference model of that arm
   (``reference_modes`` modes, V/f law, two-way) under the commands the loop actually sent, in
   the model's terms (``v_j = plan model command + (u_j - u_ff,j)``): the convolution of ``v``
   with the model's impulse response. A grid over ``e`` (``grid`` apart within ``+/- band``)
   starts a bounded Gauss-Newton fit (SciPy ``least_squares``) of all three.
2. **Re-plan.** When the estimate has moved from the arm the current plan was made for (by more
   than ``change``, ``refine`` once re-planned, and ``confidence`` standard deviations) and the
   move would leave more than ``worth`` on it -- or, once re-planned, when the commands sent
   would leave the slider more than ``offset`` off the target -- the rest of the move is planned
   again on the estimated arm (:func:`~mdfms_ctrl.control.planner.plan_fixed_duration` with the commands
   already committed as a ``prefix``: those the drive applied so far, the feedback's corrections
   in them, then the current plan's), the first time at the duration interpolated from the design's
   curve of first re-plans, later at the current plan's length; longer by ``stretch`` if that
   leaves more than the planner's tolerance (and with the MPC's own tip bound if the planner's
   cannot be kept: an arm far from the plan's may have swung past it already).
3. **Latency.** A re-plan started at sample ``k`` may take ``latency`` seconds: its prefix holds
   the current plan up to sample ``k + L`` (``L = latency / dt``), and it takes effect there. Its
   wall time (estimate and plan) is measured: the simulation is honest about the computer it
   runs on. One that took longer is counted (``late_replans``) and, by default, takes effect at
   the first sample after it was done (``late``); the next re-plan is given the time this one
   took, with a quarter to spare (up to ``max_latency``). ``late="drop"`` drops a late one
   instead (the next then gets twice the time).
4. **Rebase.** ``rebase`` seconds before a re-plan takes effect, its commands up to there are
   replaced by those committed by then -- the feedback's corrections while it was computed and,
   for a late one, the old plan's commands it came too late for -- and its later commands get
   the smallest change to their steps that leaves the estimated arm's reference model where the
   plan leaves it (the slider's position and speed, the first modes' coordinates: linear in the
   commands, a KKT system of the rest's size; :meth:`ReplanningMPC._rebase_pending`), its
   reference built again. A rebase that would take the planning model past the move's speed,
   acceleration or (relaxed) tip bound -- a late re-plan whose own commands were far from the old
   plan's -- solves the plan again from the commands committed ``resolve`` ahead, then rebases
   that. Without it the commands sent meanwhile were a deviation from the new
   plan, which the filter saw and the QP corrected without regard to the move's end: a soft arm
   whose first re-plan came 35 ms late rang in its second mode and settled 0.7 s later
   (docs/controllers.md, sections 15 and 16). Its wall time is measured too; one slower than
   its lead moves the take-over to the first sample after it is done (``late_rebases``).
5. **Retarget.** The MPC then tracks the new plan (with ``retune``, on a filter and QP designed on
   the estimated arm, ``mpc_for``; by default the nominal ones): its Kalman filter is run again from
   the start against the new reference (the deviation of the plant from the new model's
   prediction), its integral of the slider's deviation starts again from 0, and its QP starts
   from a solution primed for that sample during the re-plan
   (:meth:`~mdfms_ctrl.control.mpc.MPCController.take_over`,
   :meth:`~mdfms_ctrl.control.mpc.MPCController.retarget`,
   :meth:`~mdfms_ctrl.control.mpc.MPCController.restart_integral`).

After ``last`` seconds no new re-plan starts (the move's end is then too close for a plan to
change much, and the feedback finishes the move).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray
from scipy import linalg, optimize

from ..checks import check_integer, check_number
from ..errors import ParameterError
from ..model.closed_loop import Measurement
from ..model.parameters import Design
from ..model.plant import CoupledModel, build_model, linear_model
from .mpc import MPCController, MPCReference, build_reference
from .planner import (
    END_MODES,
    MovePlan,
    drive_command,
    end_state_response,
    plan_fixed_duration,
    residual_amplitude,
    slewed_drive,
    zoh_states,
)

__all__ = ["Arm", "ReplanSettings", "ReplanningMPC"]


LATE_CHOICES = ("when-ready", "drop", "on-time")
"""What :class:`ReplanSettings` ``late`` may be."""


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
        (docs/controllers.md, sections 13 and 15).
    change, refine, confidence, worth
        Leave the nominal plan when the estimated first-mode error is more than ``change``
        (fraction; the estimator's bias on the nominal arm at 0.1 s is 0.3 %) and ``confidence``
        standard deviations from 0, and the plan would leave more than ``worth`` (m) on the
        estimated arm; re-plan again when the estimate moved by more than ``refine`` and as many
        standard deviations, and the same holds.
    offset
        Once re-planned, re-plan again, whatever the estimate, when the commands applied so far
        and the plan's after them would leave the slider more than this from the target (m): the
        feedback's corrections while the last re-plan was computed, which it did not know of.
    band
        The estimate is searched within ``+/- band`` (fraction of the nominal first mode).
    grid
        Spacing of the estimate's first search, before Brent's refinement (fraction).
    tolerance
        Predicted residual a re-plan must leave on its model, m.
    tip_grace
        After the prefix the re-plan's tip bound holds only from this much later, s.
    late
        What happens to a re-plan that took longer than its time (its wall time is measured):
        ``"when-ready"`` (the default) applies it at the first sample after it was done, rebased
        on the commands the old plan sent meanwhile (``rebase``; without, they are a deviation the
        MPC's filter sees and its QP corrects); ``"drop"`` drops it
        (the samples it was to replace are gone); ``"on-time"`` pretends the computer was fast
        enough and applies it where it was planned to take effect (for studies that must not
        depend on the machine's load). The late ones are counted (``late_replans``) in every
        case.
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
        from 4.96 s to 2.43 s (docs/controllers.md, 13).
    max_solves, stretch
        Planning solves per re-plan (each about 0.1 s on this machine's core), and how much
        longer each one is than the last, s.
    pad
        Added to the first re-plan's duration interpolated from the design's curve
        (:data:`~mdfms_ctrl.control.controllers.REPLAN_CURVE`), s: room for the estimate's error and a
        late re-plan. 5 ms settled the Monte Carlo study's first-mode points a little sooner with
        the re-plans on time (p95 1.710 s for 1.720 s) but an arm whose re-plans all come 80 ms
        late in 2.04 s for 1.71 s (tests/test_replanning.py), and a soft arm's feedback fell back
        more often.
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
    band: float = 0.4
    grid: float = 0.025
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
        for name in ("change", "refine", "band", "grid"):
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


def first_prefix(settings: ReplanSettings, dt: float, delay: int) -> int:
    """Samples of the nominal plan the first re-plan keeps: its estimate's time, the latency
    and the MPC's computation delay of ``delay`` samples (for a design that plans the first
    re-plans before the controller exists)."""
    return round(settings.first / dt) + max(1, round(settings.latency / dt)) + delay


def tip_grace_samples(settings: ReplanSettings, dt: float) -> int:
    """Samples after a re-plan's prefix before its tip bound holds (``settings.tip_grace``)."""
    return round(settings.tip_grace / dt)


class Arm(NamedTuple):
    """An arm as the estimator sees it: the first-mode frequency error of the nominal arm's
    stiffness (Young's modulus scaled by ``(1 + error)^2``), the damping ratio of every mode and
    the end-effector mass, kg."""

    error: float
    zeta: float
    mass: float


PRIOR_STRAIN = 1.0
"""Microstrain of output error one prior standard deviation is worth (:meth:`ReplanningMPC.
estimate`)."""
PRIOR_SIGMA = Arm(math.inf, 0.01, 0.04)
"""The priors' standard deviations: none on the stiffness, 0.01 on the damping ratio, 0.04 kg
on the end effector."""

LIMIT_SLACK = 0.02
"""How far (relative) a rebased plan may go past the move's speed and acceleration on the
planning model (:meth:`ReplanningMPC._within_limits`: the MPC tracks it within a few per cent of
them anyway; on time the rebases measured went 1 % past the speed and 1.4 % past the
acceleration, a 35 ms late one 24 % past the speed)."""

_BASE_ZETA = 0.01
"""The damping ratio of the reference model the estimator scales to every arm of one end-effector
mass (:meth:`ReplanningMPC._strain_model`)."""

_STEPS = (1e-4, 1e-4, 1e-4)
"""The estimator's finite-difference steps in each of :class:`Arm`'s fields."""


class _ArmModel(NamedTuple):
    """An arm's model (two-way, V/f), its zero-order-hold matrices at the loop's sample time and
    its tip deflection's output row (:meth:`ReplanningMPC._model`)."""

    arm: Arm
    model: CoupledModel
    a: NDArray
    b: NDArray
    tip: NDArray


class _Response(NamedTuple):
    """An arm's root-strain response for the estimator (:meth:`ReplanningMPC._impulse`)."""

    held: NDArray  # to a unit command held over a sample, per sample from lag 0
    rates: NDArray  # the continuous model's eigenvalues (1/s) that reach the strain
    weights: NDArray  # each one's residue from the supply frequency to the strain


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
        ``distance``, ``v_max``, ``a_max``, ``tip_bound`` and optionally ``j_max`` of the move, and
        ``relaxed_tip_bound``: the bound a re-plan that cannot keep the tip within ``tip_bound``
        (the arm has already swung past it) is made with instead.
    design_modes, reference_modes
        Modes of the planning model and of the reference model (the MPC's prediction).
    padding
        Samples of rest appended to every reference (as the MPC's own).
    mpc_for
        Builds the MPC (filter and QP) of an :class:`Arm` for a reference: with it, each re-plan
        also puts the filter and the QP on the estimated arm (:meth:`MPCController.take_over`);
        without it the nominal MPC tracks every plan.
    settings
        When to estimate and re-plan.

    Attributes
    ----------
    clock, rebase_clock
        The wall clocks a re-plan's and a rebase's time are measured with
        (``time.perf_counter``; a test may put clocks of its own here to make the latency
        deterministic).
    """

    def __init__(self, mpc: MPCController, plan: MovePlan,
                 arm_at: Callable[[Arm], Design], *,
                 move: dict[str, float | None], design_modes: int, reference_modes: int,
                 padding: int,
                 mpc_for: Callable[[Arm, MPCReference], MPCController] | None = None,
                 settings: ReplanSettings | None = None) -> None:
        self.mpc = self._nominal_mpc = mpc
        self._mpc_for = mpc_for
        self.clock: Callable[[], float] = time.perf_counter
        self.rebase_clock: Callable[[], float] = time.perf_counter
        self.dt = mpc.dt
        if abs(plan.dt - self.dt) > 1e-12:
            raise ParameterError(f"the plan's sample time {plan.dt} s is not the MPC's {self.dt} s")
        self.settings = settings or ReplanSettings()
        self._nominal_plan = plan
        self._nominal_reference = mpc.reference
        self._arm_at = arm_at
        self._move = dict(move)
        self._design_modes, self._reference_modes = design_modes, reference_modes
        self._padding = padding
        self._impulses: dict[Arm, _Response] = {}
        self._strain_bases: dict[float, tuple[NDArray, NDArray, NDArray]] = {}  # by mass, kg
        self._models: dict[int, _ArmModel] = {}  # the last arm's, by number of modes
        nominal = arm_at(Arm(0.0, math.nan, math.nan))
        self._zeta = float(nominal.model.damping(1)[0])
        self._mass = float(nominal.arm.tip_mass)
        self._mass_limit = 10 * self._mass + 1.0
        self._drive = slewed_drive(build_model(nominal, modes=design_modes, coupling="two-way",
                                               torque_law="vf"), self.dt)._replace(pole=0.0)
        self._nominal_frequency = float(build_model(nominal, modes=1, coupling="two-way",
                                                    torque_law="vf").arm_frequencies[0])
        s = self.settings
        self._first = round(s.first / self.dt)
        self._every = max(1, round(s.every / self.dt))
        self._last = round(s.last / self.dt)
        self._latency = max(1, round(s.latency / self.dt))
        self._stretch = max(1, round(s.stretch / self.dt))
        self._rebase = None if s.rebase == math.inf else max(1, round(s.rebase / self.dt))
        self._resolve = max(1, round(s.resolve / self.dt))
        self.grace = tip_grace_samples(s, self.dt)
        self._durations: list[tuple[float, float]] = []  # set_durations
        for error in self._grid():  # the first estimate's grid, made at design time (~50 ms)
            self._impulse(Arm(float(error), self._zeta, self._mass))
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
        self.planned = Arm(0.0, self._zeta, self._mass)
        self.estimates: list[tuple[float, Arm, Arm]] = []
        self._samples: int | None = None  # the last re-plan's length that met the tolerance
        self._bound: float | None = None  # the tip bound of the last re-plan
        self.replans: list[dict[str, float]] = []
        self.late_replans = 0
        self.late_rebases = 0
        self._budget = self._latency
        self.replans_applied = 0
        self.failed_replans = 0
        self.solve_times: list[float] = []
        self._strain: list[float] = []
        self._inputs: list[float] = []
        self._pending: _Pending | None = None
        self._k = 0
        self._reached = 0.0  # the drive's frequency at the sample's start (Hz)

    def step(self, t: float, measurement: Measurement) -> float:
        """One sample: a re-plan that is due takes effect, the MPC's step, then maybe a pending
        re-plan's rebase or a new estimate and re-plan (whose wall times count against their
        lead and latency, not this step: work a real controller does beside the loop)."""
        started = time.perf_counter()
        k = self._k
        # a re-plan for sample `at` is tracked from the sample whose command reaches the drive
        # there (`at` itself without a computation delay)
        if self._pending is not None and self._pending.at == k + self.mpc.delay:
            self._apply(self._pending)
            self._pending = None
        u = self.mpc.step(t, measurement)
        self._inputs.append(self._model_input(k))
        self._strain.append(float(measurement.root_strain))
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

    def _model_command(self, k: int) -> float:
        command = self.plan.command
        return float(command[k]) if k < len(command) else 0.0

    def _model_input(self, k: int) -> tuple[float, float, float]:
        """Sample ``k``'s input to the reference model: the held command ``v_k`` in the model's
        terms, and the step ``d`` (Hz) the drive slews through at its start and the time ``tau``
        (s) it takes.

        The drive slews from the frequency it reached, ``f``, to the applied command ``u`` at
        ``rate`` and holds it (:class:`~mdfms_ctrl.model.simulate.FixedStepIntegrator`): against ``u``
        held, the sample loses the ramp ``d (1 - t / tau)`` for ``t < tau``, ``d = u - f``,
        ``tau = |d| / rate`` (:meth:`strain_prediction`). The plan's feedforward ``u_ff`` slews
        too; the level whose hold gives its area over the sample
        (:meth:`~mdfms_ctrl.control.planner.SlewedDrive.held_level` with the pole at 0,
        ``planner.slew_compensated``'s target) is what stands for the plan's model command:
        ``v_k = model command + u - held level of u_ff``."""
        full = self._drive.full
        ff = self.mpc.reference.feedforward
        feedforward = float(ff[min(k, len(ff) - 1)])
        ff_before = float(ff[min(k - 1, len(ff) - 1)]) if k > 0 else 0.0
        step = float(np.clip(self.mpc.applied - self._reached, -full, full))
        self._reached += step
        held = (self._model_command(k) + self._reached
                - self._drive.held_level(feedforward, ff_before))
        return held, step, abs(step) / full * self.dt

    # -- estimate -------------------------------------------------------------------------------

    def _grid(self) -> NDArray:
        return np.arange(-self.settings.band, self.settings.band + 1e-12, self.settings.grid)

    def _impulse(self, arm: Arm, samples: int = 0) -> _Response:
        """The root strain's response of ``arm`` (the reference model) to a unit model command
        held over one sample, sample by sample (for a record of ``samples``, at least to the
        last estimate's), and its continuous modes (the eigenvalues of
        ``A`` and each one's weight from the input to the strain) for the drive's slew
        (:meth:`strain_prediction`).

        Both from one eigendecomposition of the continuous model: with mode ``m``'s eigenvalue
        ``l`` and weight ``w``, the zero-order hold's response is ``h_0 = 0`` and ``h_j = sum_m
        w e^(l dt (j - 1)) (e^(l dt) - 1) / l`` (``dt`` at ``l = 0``), python-control's ZOH model
        (``linear_model(..., dt=dt)``) exactly (tests/test_replanning.py), without a second
        model and eigendecomposition for every arm the fit tries."""
        key = Arm(*(round(float(v), 7) for v in arm))
        known = self._impulses.get(key)
        if known is None or len(known.held) < samples:
            a, b, c = self._strain_model(key)
            rates, basis = np.linalg.eig(a)
            weights = (c @ basis) * np.linalg.solve(basis, b)
            # not the slider's position; of a complex pair the upper one, twice (the strain is
            # the real part of the sum, and LAPACK returns a real matrix's pairs conjugate)
            keep = (np.abs(weights) > 1e-12 * np.abs(weights).max()) & (rates.imag >= 0)
            rates, weights = rates[keep], np.where(rates.imag > 0, 2.0, 1.0)[keep] * weights[keep]
            x = rates * self.dt
            hold = np.where(np.abs(x) < 1e-8, self.dt, np.expm1(x) / np.where(x == 0, 1, rates))
            powers = np.exp(x)[None, :] ** np.arange(max(self._last + 1, samples - 1))[:, None]
            held = np.concatenate([[0.0], np.real(powers @ (weights * hold))])
            self._impulses[key] = _Response(held, rates, weights)
        return self._impulses[key]

    def _strain_model(self, arm: Arm) -> tuple[NDArray, NDArray, NDArray]:
        """``A``, ``b`` (from the supply frequency) and ``c`` (to the root strain) of ``arm``'s
        continuous reference model (V/f, two-way, ``reference_modes`` modes).

        Built once per end-effector mass, at the nominal stiffness and a damping ratio of
        :data:`_BASE_ZETA`, and scaled for the rest: the assumed modes' stiffness is ``E I`` times
        a fixed matrix (:func:`~mdfms_ctrl.model.beam.rayleigh_ritz`) and the mass does not depend on
        ``E``, so Young's modulus times ``(1 + e)^2`` leaves the mode shapes (and with them the
        coupling and the strain gains) as they are and takes every ``omega_i`` to ``(1 + e)
        omega_i``. In ``A`` (docs/model.md, section 4: the rows of ``omega'`` and ``eta''`` are
        ``M^-1 [-diag(omega^2) eta - diag(2 zeta omega) eta']``) the modal stiffness columns then
        scale by ``(1 + e)^2`` and the damping columns by ``(1 + e) zeta / zeta_base``: the same
        matrices as :func:`~mdfms_ctrl.model.plant.build_model` of that arm to rounding
        (tests/test_replanning.py), for a tenth of its cost (the fit tries a dozen arms an
        estimate). An arm with a non-finite damping or mass is built whole."""
        if not (math.isfinite(arm.zeta) and math.isfinite(arm.mass)):
            return self._built_strain_model(arm)
        base = self._strain_bases.get(arm.mass)
        if base is None:
            base = self._built_strain_model(Arm(0.0, _BASE_ZETA, arm.mass))
            self._strain_bases[arm.mass] = base
        a, b, c = base
        n = self._reference_modes
        dynamic = [1, *range(2 + n, 2 + 2 * n)]  # the rows of omega' and eta''
        a = a.copy()
        a[np.ix_(dynamic, range(2, 2 + n))] *= (1 + arm.error) ** 2
        a[np.ix_(dynamic, range(2 + n, 2 + 2 * n))] *= (1 + arm.error) * arm.zeta / _BASE_ZETA
        return a, b, c

    def _built_strain_model(self, arm: Arm) -> tuple[NDArray, NDArray, NDArray]:
        """:meth:`_strain_model` from :func:`~mdfms_ctrl.model.plant.build_model` of the arm."""
        model = build_model(self._arm_at(arm), modes=self._reference_modes,
                            coupling="two-way", torque_law="vf")
        continuous = linear_model(model, supply_freq=0.0)
        b = continuous.B[:, continuous.input_labels.index("supply_freq")]
        c = continuous.C[continuous.output_labels.index("root_strain")]
        return np.asarray(continuous.A), np.asarray(b), np.asarray(c)

    def strain_prediction(self, arm: Arm) -> NDArray:
        """The root strain of ``arm`` under the commands sent so far, in the model's terms, one
        value per sample (:meth:`strain_predictions` of the one arm)."""
        return self.strain_predictions([arm])[0]

    def strain_predictions(self, arms: Sequence[Arm]) -> NDArray:
        """The root strain of each of ``arms`` under the commands sent so far, in the model's
        terms, one row per arm and one value per sample: the held commands ``v_j``
        (:meth:`_model_input`) convolved with the held-sample response, less each sample's slew
        ramp ``d_j (1 - t / tau_j)``.

        The ramp acts on mode ``m`` (eigenvalue ``l``, weight ``w``) at the sample's end as
        ``d_j e^(l dt) int_0^tau e^(-l s) (1 - s / tau) ds = d_j e^(l dt) (x - 1 + e^-x) /
        (l^2 tau)`` with ``x = l tau`` (exact, for every mode however fast), and on the strain
        ``k - j - 1`` samples later through ``w e^(l dt (k - j - 1))``: a first-order recursion
        per mode, every arm's and mode's in one (the modes padded to the most any arm has, with
        weight 0): the estimator's grid and the Jacobian's steps are one evaluation each."""
        n = len(self._strain)
        if n == 0:
            return np.zeros((len(arms), 0))
        inputs = np.asarray(self._inputs, dtype=float).reshape(-1, 3)[:n]
        responses = [self._impulse(arm, n) for arm in arms]
        count, modes = len(responses), max(len(r.rates) for r in responses)
        rates = np.full((count, modes), -1.0 + 0j)  # a padded mode: any rate, weight 0
        weights = np.zeros((count, modes), dtype=complex)
        for i, r in enumerate(responses):
            rates[i, :len(r.rates)], weights[i, :len(r.rates)] = r.rates, r.weights
        held = np.stack([r.held[:n] for r in responses])
        # v convolved with each held response: sum_i h_i v_(k-i), v's lower Toeplitz matrix
        strain = held @ linalg.toeplitz(inputs[:, 0], np.zeros(n)).T
        tau = inputs[:, 2, None, None]
        x = rates * tau  # samples x arms x modes
        decay = np.exp(rates * self.dt)
        # e^(l dt) (x - 1 + e^-x) / (l^2 tau), written without e^-x alone (a fast real pole),
        # and by its series where x is small (0 where the drive did not slew)
        ramp = ((decay * (x - 1) + np.exp(rates * (self.dt - tau)))
                / (rates**2 * np.where(tau > 0, tau, 1.0)))
        small = np.abs(x) < 1e-4
        if small.any():
            series = decay * tau * (0.5 - x / 6 + x * x / 24)
            ramp[small] = series[small]
        kicks = inputs[:, 1, None, None] * ramp
        state = np.zeros((count, modes), dtype=complex)
        seen = np.empty((max(n - 1, 0), count, modes), dtype=complex)
        for j in range(n - 1):  # the state after sample j, seen from j + 1 on
            state = decay * state + kicks[j]
            seen[j] = state
        lost = np.zeros((count, n))
        lost[:, 1:] = np.einsum("jkm,km->kj", seen, weights).real
        return strain - lost

    def _residuals(self, theta: NDArray) -> NDArray:
        return self._residuals_of(np.asarray(theta, dtype=float)[None, :])[0]

    def _residuals_of(self, thetas: NDArray) -> NDArray:
        """The fit's residuals of each arm (a row of ``thetas``), one row each."""
        strain = np.asarray(self._strain)
        ok = np.isfinite(strain)
        # in microstrain: residuals of order one, which least_squares' tolerances expect
        data = 1e6 * (strain - self.strain_predictions([Arm(*t) for t in thetas]))[:, ok]
        # the priors on the damping and the mass, each worth one sample PRIOR_STRAIN off per
        # standard deviation: they hold the first estimates (a few samples, three parameters)
        # near the design, and the record outweighs them within a tenth of a second
        prior = PRIOR_STRAIN * np.column_stack([(thetas[:, 1] - self._zeta) / PRIOR_SIGMA.zeta,
                                                (thetas[:, 2] - self._mass) / PRIOR_SIGMA.mass])
        return np.hstack([data, prior])

    def _jacobian(self, theta: NDArray) -> NDArray:
        """Forward differences of :meth:`_residuals` (absolute steps: the first-mode error is
        often near 0), the point and its steps in one evaluation."""
        theta = np.asarray(theta, dtype=float)
        rows = self._residuals_of(np.vstack([theta, theta + np.diag(_STEPS)]))
        return ((rows[1:] - rows[0]) / np.array(_STEPS)[:, None]).T

    def _output_errors(self, arms: Sequence[Arm]) -> NDArray:
        """:meth:`output_error` of each of ``arms``, in one evaluation."""
        data = self._residuals_of(np.array(arms, dtype=float))[:, :-2]  # without the priors
        return 1e-12 * np.einsum("ij,ij->i", data, data)

    def output_error(self, arm: Arm) -> float:
        """The sum of squared strain errors of ``arm`` over the record so far."""
        return float(self._output_errors([arm])[0])

    def estimate(self) -> tuple[Arm, Arm]:
        """The arm (first-mode error, damping ratio, end-effector mass) that fits the strain
        record best, and the standard deviation of each (module docstring, 1).

        A grid over the first-mode error (``grid`` apart within ``+/- band``, the design's
        damping and mass) starts a bounded Gauss-Newton fit of all three (SciPy
        ``least_squares``); the standard deviations are Gauss-Newton's, ``s^2 (J'J)^-1`` with
        ``s^2`` the residual's variance: lower bounds when the model is not the plant. The mass
        shows in the strain's level (the root moment under an acceleration does not depend on the
        stiffness), the first mode's frequency in its timing."""
        s = self.settings
        grid = self._grid()
        costs = self._output_errors([Arm(float(e), self._zeta, self._mass) for e in grid])
        start = Arm(float(grid[int(np.argmin(costs))]), self._zeta, self._mass)
        best = start.error
        if self.estimates:  # the last estimate, if it fits the record so far better
            last = self.estimates[-1][1]
            if self.output_error(last) < min(costs):
                start = last
        low, high = -s.band, s.band
        fit = optimize.least_squares(
            self._residuals, np.array(start), jac=self._jacobian,
            bounds=([low, 1e-4, 0.0], [high, 0.2, self._mass_limit]),
            x_scale=[0.01, 0.01, 0.01 + 0.1 * self._mass], xtol=1e-5)
        found = Arm(*(float(v) for v in fit.x))
        dof = max(1, fit.fun.size - 2 - 3)
        data = fit.fun[:-2]
        variance = float(data @ data) / dof  # microstrain^2, as the Jacobian's
        try:
            sigma = Arm(*np.sqrt(variance * np.diag(np.linalg.inv(fit.jac.T @ fit.jac))))
        except (np.linalg.LinAlgError, ValueError):
            sigma = Arm(math.inf, math.inf, math.inf)
        if not all(math.isfinite(v) for v in found):
            return Arm(best, self._zeta, self._mass), Arm(math.inf, math.inf, math.inf)
        return found, Arm(*(v if math.isfinite(v) else math.inf for v in sigma))

    def frequency_error(self, arm: Arm) -> float:
        """The first-mode frequency of ``arm`` relative to the nominal one, less 1."""
        model = build_model(self._arm_at(arm), modes=1, coupling="two-way", torque_law="vf")
        return float(model.arm_frequencies[0]) / self._nominal_frequency - 1

    # -- re-plan --------------------------------------------------------------------------------

    def _estimate_and_replan(self, now: int) -> None:
        started = self.clock()
        arm, sigma = self.estimate()
        self.estimates.append((now * self.dt, arm, sigma))
        s = self.settings
        floor = s.refine if self.replans_applied else s.change
        moved = (abs(arm.error - self.planned.error) > max(floor, s.confidence * sigma.error)
                 or abs(arm.mass - self.planned.mass) > max(floor * max(self._mass, 0.01),
                                                            s.confidence * sigma.mass))
        if not (moved or self.replans_applied):
            return  # on the nominal plan only a new estimate re-plans
        residual, offset = self.plan_end(arm)
        # a new estimate whose arm the plan does not suit; or, once the move is on a plan made
        # for the estimated arm, the commands sent so far (the feedback's corrections while the
        # last re-plan was computed) leaving the slider off the target at the plan's end (on
        # the nominal plan the corrections are mostly the plant's difference from the model,
        # and the offset they predict on the model is not the plant's)
        drift = self.replans_applied > 0 and abs(offset) > s.offset
        if not ((moved and residual > s.worth) or drift):
            return
        at = now + self._budget + self.mpc.delay  # the commands up to `at` are sent by then
        if at >= len(self.plan.command) - 1:
            return
        plan = self._replan(arm, at)
        reference = None if plan is None else self._reference(arm, plan, at)
        if plan is None or reference is None:
            self.failed_replans += 1
            return
        successor = None
        frequency_error = self.frequency_error(arm)
        if self._mpc_for is not None and abs(frequency_error) > s.retune:
            successor = self._mpc_for(arm, reference)
            successor.prime_at(at - self.mpc.delay, self.mpc.last_solution)
        wall = self.clock() - started
        record = {"t_s": now * self.dt, "frequency_error": frequency_error,
                  "youngs_modulus_error": arm.error, "damping_ratio": arm.zeta,
                  "tip_mass_kg": arm.mass, "duration_s": plan.duration, "wall_time_s": wall,
                  "applied_at_s": at * self.dt, "tip_bound_m": self._bound,
                  "retuned": float(successor is not None)}
        self.replans.append(record)
        if wall > self._budget * self.dt and s.late != "on-time":
            self.late_replans += 1
            record["late"] = 1.0
            # a slower computer than the budget assumed: the next re-plan is given more time
            cap = max(self._latency, round(s.max_latency / self.dt))
            took = math.ceil(wall / self.dt)
            if s.late == "drop":
                self._budget = min(2 * self._budget, cap)
                record["dropped"] = 1.0
                return
            self._budget = min(cap, max(self._budget, math.ceil(1.25 * took)))
            at = now + took + self.mpc.delay  # its first command is computed once it is done
            if at >= len(plan.command) - 1:
                record["dropped"] = 1.0
                return
            record["applied_at_s"] = at * self.dt
            if successor is not None:  # primed for the sample it now takes over
                successor.prime_at(at - self.mpc.delay, self.mpc.last_solution)
        self._pending = _Pending(at=at, plan=plan, arm=arm, reference=reference, mpc=successor)

    def _rebase_pending(self, pending: _Pending) -> _Pending | None:
        """``pending`` with its plan's commands before its take-over ``at`` replaced by those
        committed now (:meth:`_committed`: the ones applied so far, the feedback's corrections
        in them, then the current plan's), and its commands from ``at`` on corrected by the
        smallest change to their steps (:meth:`_rebased_commands`), with its reference built
        again (settings ``rebase``). If that breaks the move's limits (:meth:`_within_limits`:
        a late re-plan whose own commands were far from the old plan's), the plan is solved
        again from the commands committed ``resolve`` ahead (:meth:`_resolve_pending`), once;
        a re-solved plan whose rebase breaks them is kept as it is. The wall times are recorded
        with the re-plan's (``rebase_wall_time_s``, ``resolve_wall_time_s``); None if, slower
        than its lead, it would take over after the plan's end."""
        started = self.rebase_clock()
        plan, at = pending.plan, pending.at
        committed = self._committed(at)
        if np.array_equal(committed, plan.command[:at]):
            return replace(pending, rebased=True)
        rebased = replace(plan, command=self._rebased_commands(pending.arm, plan.command,
                                                               committed))
        record = self.replans[-1]  # the pending re-plan's (made with it)
        if not self._within_limits(pending.arm, rebased.command, at):
            record["rebase_broke_limits"] = 1.0
            if pending.resolved:
                return replace(pending, rebased=True)
            return self._resolve_pending(pending, started)
        reference = self._reference(pending.arm, rebased, at)
        if reference is None:
            return replace(pending, rebased=True)
        if pending.mpc is not None:
            pending.mpc.reference = reference
        wall = self.rebase_clock() - started
        record["rebase_wall_time_s"] = wall
        return self._when_ready(replace(pending, plan=rebased, reference=reference, rebased=True),
                                wall, self._rebase)

    def _when_ready(self, pending: _Pending, wall: float, lead: int) -> _Pending | None:
        """``pending`` (rebased or solved again within ``wall`` s, ``lead`` samples before it
        takes over), its take-over moved to the first sample after it was done if it was slower
        (``late_rebases``; not with ``late="on-time"``); None past the plan's end."""
        if wall <= lead * self.dt or self.settings.late == "on-time":
            return pending
        self.late_rebases += 1
        at = max(pending.at, self._k + math.ceil(wall / self.dt) + self.mpc.delay)
        record = self.replans[-1]
        if at >= len(pending.plan.command) - 1:
            record["dropped"] = 1.0
            return None
        record["applied_at_s"] = at * self.dt
        if pending.mpc is not None:
            pending.mpc.prime_at(at - self.mpc.delay, self.mpc.last_solution)
        return replace(pending, at=at)

    def _rebased_commands(self, arm: Arm, command: NDArray, committed: NDArray) -> NDArray:
        """``command`` with its first ``len(committed)`` commands ``committed``, and the rest
        changed by the smallest change to their steps that leaves ``arm``'s reference model where
        ``command`` leaves it: the slider's position and speed and the first
        :data:`~mdfms_ctrl.control.planner.END_MODES` modes' coordinates, each linear in the commands
        (an equality-constrained least squares: one KKT system of the rest's size)."""
        at, n = len(committed), len(command)
        change = committed - command[:at]
        kept = self._model(arm, self._reference_modes)
        end = end_state_response(kept.a, kept.b, n)
        modes = kept.model.modes
        kept_modes = min(END_MODES, modes)
        rows = np.vstack([end[:2], end[2:2 + kept_modes],
                          end[2 + modes:2 + modes + kept_modes]
                          / kept.model.arm_frequencies[:kept_modes, None]])
        scale = np.max(np.abs(rows), axis=1, keepdims=True)  # each row of order one
        rows = rows / np.where(scale > 0, scale, 1.0)
        # the smallest change to the plan's own steps: from the last committed command to the
        # plan's first as the plan stepped there, then each step as the plan's, and back to 0
        # after its end (u_M = 0), subject to the end state
        m = n - at
        steps = np.eye(m + 1, m) - np.eye(m + 1, m, k=-1)
        wanted = np.zeros(m + 1)
        wanted[0] = change[-1]
        constraint = rows[:, at:]
        system = np.block([[steps.T @ steps, constraint.T],
                           [constraint, np.zeros((len(rows), len(rows)))]])
        right = np.concatenate([steps.T @ wanted, -(rows[:, :at] @ change)])
        try:
            correction = np.linalg.solve(system, right)[:m]
        except np.linalg.LinAlgError:  # the end rows dependent (a plan too short for them)
            correction = np.linalg.lstsq(system, right, rcond=None)[0][:m]
        return np.concatenate([committed, command[at:] + correction])

    def _within_limits(self, arm: Arm, command: NDArray, at: int) -> bool:
        """Whether ``command`` keeps ``arm``'s planning model within the move's speed,
        acceleration and the planner's slip limit (the rated torque's; to :data:`LIMIT_SLACK`)
        and, from ``at`` plus the tip grace on, its relaxed tip bound, after sample ``at`` (the
        past is what it was)."""
        kept = self._model(arm, self._design_modes)
        states = zoh_states(kept.a, kept.b, command)
        speed = kept.model.ratio * states[at:, 1]
        acceleration = np.diff(speed) / self.dt
        tip = states[at + 1 + self.grace:] @ kept.tip
        drive = kept.model.drive
        slip = 2 * math.pi * command[at:] / drive.pole_pairs - states[at:-1, 1]
        m = self._move
        return bool(np.max(np.abs(speed[1:]), initial=0.0) <= m["v_max"] * (1 + LIMIT_SLACK)
                    and np.max(np.abs(acceleration), initial=0.0)
                    <= m["a_max"] * (1 + LIMIT_SLACK)
                    and np.max(np.abs(slip), initial=0.0)
                    <= drive.rated_torque / drive.vf_gradient * (1 + LIMIT_SLACK)
                    and np.max(np.abs(tip), initial=0.0)
                    <= m.get("relaxed_tip_bound", m["tip_bound"]))

    def _resolve_pending(self, pending: _Pending, started: float) -> _Pending | None:
        """``pending`` solved again (:meth:`_replan`, the same arm, from its length) from the
        commands committed ``resolve`` ahead, to be rebased in turn; ``pending`` unrebased if
        there is no such plan (or no room for it before the plan's end)."""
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
        wall = self.rebase_clock() - started
        self.replans[-1].update(resolve_wall_time_s=wall, applied_at_s=at * self.dt,
                                duration_s=plan.duration)
        return self._when_ready(replace(pending, at=at, plan=plan, reference=reference,
                                        resolved=True), wall, self._resolve)

    def _model(self, arm: Arm, modes: int) -> _ArmModel:
        """``arm``'s model with ``modes`` modes and its ZOH matrices; the last arm's of each size
        is kept (an estimate and its re-plan ask for each several times)."""
        kept = self._models.get(modes)
        if kept is None or kept.arm != arm:
            model = build_model(self._arm_at(arm), modes=modes, coupling="two-way",
                                torque_law="vf")
            sys = linear_model(model, supply_freq=0.0, dt=self.dt)
            kept = self._models[modes] = _ArmModel(
                arm, model, sys.A, sys.B[:, 0], sys.C[sys.output_labels.index("tip_deflection")])
        return kept

    def _planning_model(self, arm: Arm) -> CoupledModel:
        """``arm``'s planning model (the design model's modes)."""
        return self._model(arm, self._design_modes).model

    def _end_model(self, arm: Arm) -> CoupledModel:
        """``arm``'s reference model (the MPC's), on which a re-plan's residual is taken
        (:func:`~mdfms_ctrl.control.planner.plan_fixed_duration`'s ``end_model``)."""
        return self._model(arm, self._reference_modes).model

    def plan_end(self, arm: Arm) -> tuple[float, float]:
        """The residual vibration (m, on ``arm``'s reference model) and the slider's distance
        past the target (m, on its planning model) at the plan's end, under the commands
        applied so far (the feedback's corrections in them, :meth:`_committed`) and the plan's
        after them."""
        commands = self._committed(len(self.plan.command))
        x_end, x_plan = (zoh_states(kept.a, kept.b, commands)[-1] for kept in (
            self._model(arm, self._reference_modes), self._model(arm, self._design_modes)))
        return (residual_amplitude(self._end_model(arm), x_end),
                float(x_plan[0]) - float(self._move["distance"]))

    def _replan(self, arm: Arm, at: int) -> MovePlan | None:
        """The plan on ``arm`` whose first ``at`` commands are those committed (:meth:`_committed`:
        the ones applied so far, then the current plan's).

        The first re-plan starts from the duration the design's curve gives for the arm's
        first-mode frequency error (never shorter than the current plan: a stiffer arm keeps the
        nominal length, within 2 % of its limit already), later ones from the current plan's
        length; a plan that leaves more than the tolerance is tried again ``stretch`` longer, for
        at most ``max_solves`` solves."""
        model = self._planning_model(arm)
        prefix = self._committed(at)
        m = self._move
        samples = len(self.plan.command)
        if self._samples is not None:
            samples = max(samples, self._samples)
        elif self._durations:
            errors, durations = zip(*self._durations, strict=True)
            error = float(model.arm_frequencies[0]) / self._nominal_frequency - 1
            guess = float(np.interp(error, errors, durations)) + self.settings.pad
            samples = max(samples, math.ceil(guess / self.dt - 1e-9))
        bound = m["tip_bound"]
        for _ in range(self.settings.max_solves):
            plan = plan_fixed_duration(model, distance=float(m["distance"]), samples=samples,
                                       dt=self.dt, v_max=float(m["v_max"]),
                                       a_max=float(m["a_max"]), tip_bound=bound,
                                       j_max=m.get("j_max"), prefix=prefix,
                                       tip_grace=self.grace, end_model=self._end_model(arm))
            if plan.feasible and plan.residual <= self.settings.tolerance:
                self._samples, self._bound = samples, bound
                return plan
            if not plan.feasible and bound != m.get("relaxed_tip_bound", bound):
                # the tip has swung too far for the planner's bound (an arm far from the plan's):
                # the MPC's own bound, at the same length, before any longer one
                bound = m["relaxed_tip_bound"]
                continue
            samples += self._stretch
        return None

    def _committed(self, at: int) -> NDArray:
        """The first ``at`` commands of the move in the model's terms: those the drive has
        applied so far, the plan's and the feedback's together (:meth:`_model_input`), then the
        current plan's up to ``at``. A re-plan starts from where the arm is, not from where the
        plan would have put it: the feedback's corrections before a re-plan (an arm far from the
        plan's) were not in the plan's commands, and the re-plan did not know of them (the
        -29 % arm's slider ended the re-plan 0.11 mm past the target, its tip settled)."""
        inputs = np.asarray(self._inputs, dtype=float).reshape(-1, 3)[:at]
        # each sample's held level less the area its slew did not give, d tau / 2 (the ZOH
        # planning model's input of the same frequency-time area)
        past = inputs[:, 0] - inputs[:, 1] * inputs[:, 2] / (2 * self.dt)
        return np.concatenate([past, self.plan.command[len(past):at]])

    def _reference(self, arm: Arm, plan: MovePlan, at: int) -> MPCReference | None:
        """The MPC's reference for ``plan`` taking over at ``at``, or None when its commands would
        ask the drive for more than its breakdown torque on the Kloss curve somewhere
        (:func:`~mdfms_ctrl.control.planner.drive_command` refuses them): the plan is then not taken (a
        failed re-plan, or a rebase not made), and the move goes on on the plan it has."""
        model = self._end_model(arm)
        reference_model = linear_model(model, supply_freq=0.0, dt=self.dt)[:, "supply_freq"]
        try:
            feedforward = drive_command(plan, self._planning_model(arm))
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
        return build_reference(self.mpc.design, reference_model, feedforward, ratio=model.ratio,
                               pole_pairs=model.drive.pole_pairs, dt=self.dt,
                               padding=self._padding, model_command=plan.command)

    def _apply(self, pending: _Pending) -> None:
        self.replans_applied += 1
        if pending.mpc is None:
            self.mpc.retarget(pending.reference)
        else:
            pending.mpc.take_over(self.mpc)
            self.mpc = pending.mpc
        # the integral restarts with the plan: the deviation it wound up tracking a plan made for
        # another arm (a soft, heavy arm lagging the first plans by 1.8 mm for 0.7 s) would hold
        # the slider 0.1 mm past the target at the end (docs/controllers.md, section 13)
        self.mpc.restart_integral()
        self.plan = pending.plan
        self.planned = pending.arm

    def stats(self) -> dict[str, Any]:
        """The MPC's statistics, the estimates, the re-plans (with their wall times)."""
        out = self.mpc.stats()
        times = np.array(self.solve_times) if self.solve_times else np.zeros(1)
        out["step_time_median_s"] = float(np.median(times))
        out["step_time_p99_s"] = float(np.percentile(times, 99))
        out["estimates"] = [{"t_s": t, "youngs_modulus_error": arm.error,
                             "damping_ratio": arm.zeta, "tip_mass_kg": arm.mass,
                             "sigma": sd.error, "sigma_tip_mass_kg": sd.mass}
                            for t, arm, sd in self.estimates]
        out["replans"] = self.replans
        out["late_replans"] = self.late_replans
        out["late_rebases"] = self.late_rebases
        out["failed_replans"] = self.failed_replans
        out["identified_frequency_error"] = self.frequency_error(self.planned)
        out["identified_arm"] = self.planned._asdict()
        out["planned_duration_s"] = self.plan.duration
        return out
