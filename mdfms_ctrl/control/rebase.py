"""The re-planner's pure steps: a move under way, its committed commands, a re-plan of its rest, the
rebase of a re-plan onto the commands sent meanwhile, and the check of a plan against the move's
limits (:mod:`~mdfms_ctrl.control.replanning` puts them together).

Every function here takes the arm's models (:class:`ArmModel`, from :class:`ArmModels`) and plain
arrays, and returns arrays or plans: each can be checked alone against an independent reference.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray
from scipy import linalg

from ..model.parameters import Design
from ..model.plant import CoupledModel, build_model, linear_model, zoh_states
from .estimation import Arm
from .planner import (
    END_MODES,
    MovePlan,
    end_state_response,
    plan_fixed_duration,
    residual_amplitude,
)

__all__ = [
    "LIMIT_SLACK",
    "ArmModel",
    "ArmModels",
    "MoveBounds",
    "Replan",
    "committed_commands",
    "plan_end",
    "rebased_commands",
    "replan_rest",
    "within_move_limits",
]

LIMIT_SLACK = 0.02
"""How far (relative) a rebased plan may go past the move's speed and acceleration on the
planning model (:func:`within_move_limits`: the MPC tracks it within a few per cent of them
anyway; on time the rebases measured went 1 % past the speed and 1.4 % past the acceleration, a
35 ms late one 24 % past the speed)."""


class MoveBounds(NamedTuple):
    """The move a re-plan must make: ``distance`` (m), ``v_max`` (m/s), ``a_max`` (m/s^2), the
    planner's ``tip_bound`` (m), the ``relaxed_tip_bound`` (m) a re-plan that cannot keep the tip
    within ``tip_bound`` is made with instead (the arm has already swung past it), and the jerk
    ``j_max`` (m/s^3; None: not bounded)."""

    distance: float
    v_max: float
    a_max: float
    tip_bound: float
    relaxed_tip_bound: float
    j_max: float | None = None


class ArmModel(NamedTuple):
    """An arm's model (two-way, V/f), its zero-order-hold matrices at the loop's sample time and
    its tip-deflection row."""

    arm: Arm
    model: CoupledModel
    a: NDArray
    b: NDArray
    tip: NDArray


class ArmModels:
    """The models of arms (:class:`ArmModel`) on the torque law ``law`` (``"vf"`` or ``"dq"``),
    the last arm's of each size kept (an estimate and its re-plan ask for each several times)."""

    def __init__(self, arm_at: Callable[[Arm], Design], dt: float, law: str = "vf") -> None:
        self._arm_at, self.dt, self.law = arm_at, dt, law
        self._kept: dict[int, ArmModel] = {}

    def __call__(self, arm: Arm, modes: int) -> ArmModel:
        """``arm``'s model with ``modes`` modes."""
        kept = self._kept.get(modes)
        if kept is None or kept.arm != arm:
            model = build_model(self._arm_at(arm), modes=modes, coupling="two-way",
                                torque_law=self.law)
            sys = linear_model(model, supply_freq=0.0, dt=self.dt)
            kept = self._kept[modes] = ArmModel(
                arm, model, sys.A, sys.B[:, 0], sys.C[sys.output_labels.index("tip_deflection")])
        return kept


def committed_commands(applied: NDArray, plan_command: NDArray, at: int) -> NDArray:
    """The first ``at`` commands of the move in the model's terms: ``applied``, the level of each
    sample applied so far whose hold gives the drive's frequency-time area over it (the ZOH
    planning model's input; :func:`~mdfms_ctrl.model.simulate.slewed_step`'s mean), then the
    current plan's up to ``at``.

    A re-plan starts from where the arm is, not from where the plan would have put it: the
    feedback's corrections before a re-plan (an arm far from the plan's) were not in the plan's
    commands (the -29 % arm's slider ended the re-plan 0.11 mm past the target, its tip settled,
    before this)."""
    past = np.asarray(applied, dtype=float)[:at]
    return np.concatenate([past, plan_command[len(past):at]])


def plan_end(reference: ArmModel, planning: ArmModel, commands: NDArray,
             distance: float) -> tuple[float, float]:
    """The residual vibration (m, on the reference model) and the slider's distance past the
    target (m, on the planning model) at the end of ``commands``."""
    x_end, x_plan = (zoh_states(kept.a, kept.b, commands)[-1] for kept in (reference, planning))
    return residual_amplitude(reference.model, x_end), float(x_plan[0]) - distance


def rebased_commands(kept: ArmModel, command: NDArray, committed: NDArray) -> NDArray:
    """``command`` with its first ``len(committed)`` commands ``committed``, and the rest changed
    by the smallest change to their steps that leaves ``kept``'s model where ``command`` leaves it:
    the slider's position and speed and the first :data:`~mdfms_ctrl.control.planner.END_MODES`
    modes' coordinates, each linear in the commands (an equality-constrained least squares).

    With ``S`` the steps' matrix (below), ``C`` the end rows on the rest and ``d`` what the
    committed change moves them by, the change ``c`` solves ``S'S c + C' l = S' w``, ``C c = d``.
    ``S'S`` is tridiagonal (2 on its diagonal, -1 beside it), so ``c = T^-1 (S' w - C' l)`` with
    one banded solve of the rest's length for ``S' w`` and each end row, and ``l`` from the small
    system ``C T^-1 C' l = C T^-1 S' w - d`` (Schur's complement): linear in the rest's length,
    where the dense system of its size took a quarter of a second on the stiff arm's 1100-sample
    moves. Where the end rows are dependent (a plan too short for them) the whole system is
    solved by least squares."""
    at, n = len(committed), len(command)
    change = committed - command[:at]
    end = end_state_response(kept.a, kept.b, n)
    modes = kept.model.modes
    kept_modes = min(END_MODES, modes)
    rows = np.vstack([end[:2], end[2:2 + kept_modes],
                      end[2 + modes:2 + modes + kept_modes]
                      / kept.model.arm_frequencies[:kept_modes, None]])
    scale = np.max(np.abs(rows), axis=1, keepdims=True)  # each row of order one
    rows = rows / np.where(scale > 0, scale, 1.0)
    # the smallest change to the plan's own steps: from the last committed command to the plan's
    # first as the plan stepped there, then each step as the plan's, and back to 0 after its end
    # (u_M = 0), subject to the end state: S (m + 1 x m) takes c to its steps, w = (change, 0..)
    m = n - at
    constraint, target = rows[:, at:], -(rows[:, :at] @ change)
    banded = np.vstack([np.full(m, -1.0), np.full(m, 2.0)])  # S'S, upper form
    right = np.zeros((m, 1 + len(rows)))
    right[0, 0] = change[-1]  # S' w
    right[:, 1:] = constraint.T
    solved = linalg.solveh_banded(banded, right)
    free, through = solved[:, 0], solved[:, 1:]  # T^-1 S' w, T^-1 C'
    schur = constraint @ through
    try:
        multipliers = np.linalg.solve(schur, constraint @ free - target)
        if not np.all(np.isfinite(multipliers)):
            raise np.linalg.LinAlgError("not finite")
    except np.linalg.LinAlgError:  # the end rows dependent: the whole system, least squares
        steps = np.eye(m + 1, m) - np.eye(m + 1, m, k=-1)
        system = np.block([[steps.T @ steps, constraint.T],
                           [constraint, np.zeros((len(rows), len(rows)))]])
        whole = np.concatenate([right[:, 0], target])
        correction = np.linalg.lstsq(system, whole, rcond=None)[0][:m]
        return np.concatenate([committed, command[at:] + correction])
    return np.concatenate([committed, command[at:] + free - through @ multipliers])


def within_move_limits(kept: ArmModel, command: NDArray, at: int, *, move: MoveBounds,
                       grace: int, dt: float) -> bool:
    """Whether ``command`` keeps ``kept``'s planning model within the move's speed, acceleration
    and the planner's slip limit (the rated torque's; to :data:`LIMIT_SLACK`) and, from ``at`` plus
    ``grace`` samples on, its relaxed tip bound, after sample ``at`` (the past is what it was)."""
    states = zoh_states(kept.a, kept.b, command)
    speed = kept.model.ratio * states[at:, 1]
    acceleration = np.diff(speed) / dt
    tip = states[at + 1 + grace:] @ kept.tip
    drive = kept.model.drive
    slip = 2 * math.pi * command[at:] / drive.pole_pairs - states[at:-1, 1]
    return bool(np.max(np.abs(speed[1:]), initial=0.0) <= move.v_max * (1 + LIMIT_SLACK)
                and np.max(np.abs(acceleration), initial=0.0) <= move.a_max * (1 + LIMIT_SLACK)
                and np.max(np.abs(slip), initial=0.0)
                <= drive.rated_slip_speed * (1 + LIMIT_SLACK)
                and np.max(np.abs(tip), initial=0.0) <= move.relaxed_tip_bound)


class Replan(NamedTuple):
    """A re-plan that met its tolerance (:func:`replan_rest`), its length in samples and the tip
    bound it was made with (m)."""

    plan: MovePlan
    samples: int
    tip_bound: float


def replan_rest(planning: CoupledModel, end_model: CoupledModel, prefix: NDArray, *,
                move: MoveBounds, samples: int, dt: float, grace: int, tolerance: float,
                max_solves: int, stretch: int) -> Replan | None:
    """The plan of ``samples`` samples whose first commands are ``prefix`` (the committed ones)
    and whose residual on ``end_model`` is within ``tolerance`` (m), on the planning model; tried
    again ``stretch`` samples longer each time it leaves more, for at most ``max_solves`` solves.
    An infeasible plan under the move's tip bound (the tip has swung too far for it: an arm far
    from the plan's) is tried again under the relaxed bound, at the same length, before any longer
    one. None if no plan meets the tolerance."""
    bound = move.tip_bound
    for _ in range(max_solves):
        plan = plan_fixed_duration(planning, distance=move.distance, samples=samples, dt=dt,
                                   v_max=move.v_max, a_max=move.a_max, tip_bound=bound,
                                   j_max=move.j_max, prefix=prefix, tip_grace=grace,
                                   end_model=end_model)
        if plan.feasible and plan.residual <= tolerance:
            return Replan(plan, samples, bound)
        if not plan.feasible and bound != move.relaxed_tip_bound:
            bound = move.relaxed_tip_bound
            continue
        samples += stretch
    return None
