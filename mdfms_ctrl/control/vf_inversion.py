"""The plain V/f inverter's command: a plan made on the V/f line, corrected on the induction
machine over the whole move (docs/controllers.md, "On the dq plant"; docs/notes, note 29).

Under ``drive.inverter = "vf"`` (:mod:`mdfms_ctrl.model.induction`) the stator voltage is
``U_N f / f_N`` plus the boost, and nothing holds the stator flux: at standstill it is the boost's
DC flux, and the voltage has to turn ahead of it before the machine makes torque; at the move's
end the flux relaxes onto the voltage's axis (``L_M / R_s``, 0.142 s on the seed's motor) and
drags the rotor with it. A plan's Kloss command leaves the seed's slider 4.4 mm off its path and
the arm ringing; inverting it sample by sample swings the command to the slew's limits
(:mod:`~mdfms_ctrl.control.drive_inversion`).

The command here is solved on the design model's arm driven by the design's ``dq`` machine (the
plant's compiled step, :func:`~mdfms_ctrl.model.compiled_step.dq_sample_states`), from the plan's
Kloss command, by Gauss-Newton steps in a trust region:

- the unknowns are the command's steps from sample to sample, each within the drive's slew in a
  sample (``max_frequency_rate * dt``);
- from the settling sample ``S`` on, the slider's position error, its speed and the tip's
  deflection, each over its settling tolerance (:class:`~mdfms_ctrl.model.metrics.Tolerances`), are
  the residuals; after ``S`` the command goes on for :data:`FREE_TAIL_TIME_CONSTANTS` of the
  stator's time constant (where it unwinds the flux's angle) and then holds 0 Hz for
  :data:`~mdfms_ctrl.control.drive_inversion.SETTLE_TIME_CONSTANTS` of them, every sample a
  residual;
- before ``S``, the slider's speed, its acceleration from sample to sample and the tip stay within
  the plan's limits: each sample within :data:`NEAR_LIMIT` of a limit is a row of the step's QP,
  its excess over the limit a slack penalised by :data:`VIOLATION_WEIGHT` per unit of the limit
  (so every step's QP is feasible, the current command being a solution);
- each step solves the QP of the trajectory's linearisation (each sample's Jacobian by forward
  differences, :func:`~mdfms_ctrl.model.compiled_step.dq_sample_jacobians`, chained along the
  move; made again every :data:`RELINEARISE` steps) within the trust region, on DAQP (dense, as
  the problem is; damped where it cycles) or, where that fails, Clarabel
  (:func:`~mdfms_ctrl.control.interior_point.solve_qp`); a step that lowers the merit (the
  residuals' squares plus the penalised excesses) is taken;
- a robust plan's band: each arm's residuals too, within :data:`BAND_SHARE` (the band is held
  at the arms it samples only: docs/notes, note 29);
- a shaped move (``track``): the arm's tip before ``S`` kept near its tip on the Kloss plant
  under the Kloss command, in the least squares with :data:`TRACK_WEIGHT` (the shaper's
  robustness is in the arm's motion through the move: docs/notes, note 30).

``S`` is searched: it starts at the plan's end plus the time the voltage takes to turn a quarter
of an electrical period ahead of a standing flux at the drive's slew, ``pi rate t^2 = pi / 2``
(:func:`start_lag`, 32 ms at the seed's 500 Hz/s), goes up by 1, 2, 4... samples while no
command converges (every residual within :data:`CONVERGED_SHARE` of its tolerance, every limit
within :data:`LIMIT_SHARE`, in :data:`MAX_STEPS` steps), and then halves the gap between the
longest length that did not and the shortest that did (down a sample at a time where it started
with a success).
"""

from __future__ import annotations

import hashlib
import math
import warnings
from collections.abc import Sequence
from dataclasses import astuple
from typing import NamedTuple

import daqp
import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from ..errors import FallbackWarning, SolverError
from ..model.compiled_step import dq_sample_jacobians, dq_sample_states
from ..model.metrics import Tolerances
from ..model.plant import CoupledModel, build_model
from ..model.simulate import FixedStepIntegrator, steps_per_sample
from .drive_inversion import SETTLE_TIME_CONSTANTS
from .interior_point import solve_qp
from .moves import simulated_response
from .plan_cache import cache_key, load_arrays, store_arrays

__all__ = ["BAND_SHARE", "CONVERGED_SHARE", "FREE_TAIL_TIME_CONSTANTS", "LIMIT_SHARE",
           "MAX_STEPS", "NEAR_LIMIT", "RELINEARISE", "TRACK_WEIGHT", "VIOLATION_WEIGHT",
           "MoveLimits", "VfCommand", "start_lag", "vf_command"]

FREE_TAIL_TIME_CONSTANTS = 1.0
"""The command stays free this many stator time constants (``L_M / R_s``) after the settling
sample, for the flux's angle to be unwound within the tolerances."""

CONVERGED_SHARE = 0.1
"""A command has converged when every residual is within this share of its tolerance..."""

BAND_SHARE = 0.5
"""... on the band's arms (a robust plan's) within this share: the plan itself leaves them up to
0.93 of the tolerance on the V/f line."""

LIMIT_SHARE = 1e-3
"""... and the slider's speed and acceleration and the tip within this share over their limits."""

NEAR_LIMIT = 0.8
"""A sample is a row of the step's QP when its speed, acceleration or tip is over this share of
the limit."""

VIOLATION_WEIGHT = 1e4
"""The merit's weight on a limit's excess, per unit of the limit (against the squares of
residuals in units of their tolerances: an excess of 0.1 % weighs as a residual of 3 tolerances)."""

MAX_STEPS = 15
"""The Gauss-Newton steps a settling sample is given (the seed's lengths that converged took 9-11;
one that did not, 30 and more)."""

RELINEARISE = 3
"""The steps taken on one linearisation of the trajectory before it is made again (a
linearisation is most of a step's cost)."""

TRACK_WEIGHT = 0.02
"""For a shaped move: the least squares' weight on the design arm's tip, before the settling
sample, apart from its tip on the Kloss plant under the Kloss command (delayed by the samples the
correction adds), per settling tolerance. Corrected at the move's end alone, a shaped move's arm
rings through the move (the start's lag excites it) and the end cancels it on the nominal arm
only: ZVD on the seed's arms 10 % off left 6.7 and 5.2 mm (0.45 and 0.48 on the Kloss plant), on
the long steel arm 15.5 and 8.6 mm (2.31 and 1.55); with this weight 0.48 and 0.55, 2.44 and 1.72,
the nominal moves 1.3 and 1.9 % longer than on the Kloss plant. Chosen on those two designs
(0.005 and 0.01 kept less of the shaper's robustness, 0.04 made the seed's move 17 % longer):
measured, not a rule of the design (docs/notes, note 30)."""

_FREE = 1e30
"""DAQP's bound for "none"."""


class MoveLimits(NamedTuple):
    """The plan's move and limits: distance (m), speed (m/s), acceleration (m/s^2), tip bound
    (m)."""

    distance: float
    v_max: float
    a_max: float
    tip_bound: float


class VfCommand(NamedTuple):
    """The corrected command (Hz per sample), its settling sample's time (s) and the Gauss-Newton
    steps it took in all."""

    command: NDArray[np.float64]
    settle_time: float
    steps: int


def _first_mode_period(model: CoupledModel) -> float:
    """The arm's first-mode period, s."""
    return 2 * math.pi / float(model.arm_frequencies[0])


def start_lag(rate: float) -> float:
    """The time (s) a voltage slewing at ``rate`` Hz/s from 0 Hz takes to turn a quarter of an
    electrical period ahead of a standing flux: ``pi rate t^2 = pi / 2``."""
    return math.sqrt(1.0 / (2.0 * rate))


class _Machine:
    """The design model's arm driven by its ``dq`` machine, sampled every ``dt``: trajectories,
    their sensitivities to the command, and the outputs the residuals take."""

    def __init__(self, model: CoupledModel, modes: int, dt: float) -> None:
        dq_model = build_model(model.design, modes=modes, coupling=model.coupling,
                               torque_law="dq")
        self.steps = steps_per_sample(dt)
        integrator = FixedStepIntegrator(dq_model, dt / self.steps)
        self.arguments = integrator.dq_arguments()
        self.h = integrator.h
        self.max_df = model.design.drive.max_frequency_rate * self.h
        n = dq_model.n_states
        self.start = np.concatenate([np.zeros(n), integrator.flux, [0.0]])
        nz = n + 5
        self.speed = np.zeros(nz)
        self.speed[1] = dq_model.ratio
        self.tip = np.zeros(nz)
        self.tip[dq_model.coordinates] = dq_model.tip_gain

    def states(self, commands: NDArray) -> NDArray:
        """``[x, psi, f_applied]`` at every sample's start and the last one's end."""
        out = np.empty((len(commands) + 1, len(self.start)))
        a, b, mech, dq, substeps = self.arguments
        failed = dq_sample_states(self.start, commands, self.max_df, a, b, mech, dq, self.h,
                                  self.steps, substeps, out)
        if failed != -1:
            raise SolverError(f"the dq machine's state became non-finite at sample {failed}")
        return out

    def sensitivities(self, states: NDArray, commands: NDArray) -> NDArray:
        """``d z[k] / d commands[j]`` for every sample ``k`` (axis 0) and command ``j``."""
        count, nz = len(commands), states.shape[1]
        jac_state, jac_command = np.empty((count, nz, nz)), np.empty((count, nz))
        a, b, mech, dq, substeps = self.arguments
        failed = dq_sample_jacobians(states[:-1], commands, self.max_df, a, b, mech, dq, self.h,
                                     self.steps, substeps, jac_state, jac_command)
        if failed != -1:
            raise SolverError(f"the dq machine's state became non-finite at sample {failed}")
        out = np.zeros((count + 1, nz, count))
        for k in range(count):
            out[k + 1] = jac_state[k] @ out[k]
            out[k + 1, :, k] += jac_command[k]
        return out


class _Problem:
    """The residuals, the limits and their linearisation for one settling sample: the limits on
    the first machine's arm (the design's), the residuals on every machine's (a band's arms
    after it)."""

    def __init__(self, machines: list[_Machine], limits: MoveLimits, settle: int, hold: int,
                 dt: float, tracked: NDArray | None = None) -> None:
        """``hold``: the samples at 0 Hz after the steps (the free tail after ``settle`` is the
        steps' own length); ``tracked``: the tip the design arm's is to keep near before
        ``settle`` (:data:`TRACK_WEIGHT`), at samples ``1..settle``."""
        self.machines, self.limits, self.settle, self.dt = machines, limits, settle, dt
        self.hold, self.tracked = hold, tracked
        tol = Tolerances()
        self.outputs = [np.vstack([np.eye(len(m.start))[0] / tol.position, m.speed / tol.velocity,
                                   m.tip / tol.tip]) for m in machines]
        self.offset = np.array([limits.distance / tol.position, 0.0, 0.0])

    def evaluate(self, steps: NDArray, *, linearise: bool) -> dict[str, NDArray]:
        """The residuals (every arm's, one after the other; ``worst``: each arm's largest), and
        the limits' values (with their derivatives by the steps)."""
        commands = np.concatenate([np.cumsum(steps), np.zeros(self.hold)])
        s, n = self.settle, len(steps)
        residuals, derivatives, worst = [], [], []
        out: dict[str, NDArray] = {}
        for index, (machine, outputs) in enumerate(zip(self.machines, self.outputs, strict=True)):
            states = machine.states(commands)
            residual = (states[s:] @ outputs.T - self.offset).ravel()
            worst.append(float(np.max(np.abs(residual))))
            residuals.append(residual)
            if index == 0:
                out["speed"] = states[1:s + 1] @ machine.speed
                out["tip"] = states[1:s + 1] @ machine.tip
                if self.tracked is not None:  # after the residuals that converge (worst)
                    residuals.append(TRACK_WEIGHT * (out["tip"] - self.tracked) / Tolerances().tip)
            if linearise:
                # by the commands, then by the steps (a command is the sum of the steps before it)
                sens = machine.sensitivities(states, commands)[:, :, :n]
                sens = np.cumsum(sens[:, :, ::-1], axis=2)[:, :, ::-1]
                derivatives.append(np.einsum("ij,kjn->kin", outputs, sens[s:]).reshape(-1, n))
                if index == 0:
                    out["d_speed"] = np.einsum("j,kjn->kn", machine.speed, sens[1:s + 1])
                    out["d_tip"] = np.einsum("j,kjn->kn", machine.tip, sens[1:s + 1])
                    if self.tracked is not None:
                        derivatives.append(TRACK_WEIGHT * out["d_tip"] / Tolerances().tip)
                    out["d_accel"] = np.diff(out["d_speed"], axis=0, prepend=0.0) / self.dt
        out["accel"] = np.diff(out["speed"], prepend=0.0) / self.dt
        out["residual"], out["worst"] = np.concatenate(residuals), np.array(worst)
        if linearise:
            out["d_residual"] = np.vstack(derivatives)
        return out

    def excess(self, values: dict[str, NDArray]) -> NDArray:
        """The speed's, the acceleration's and the tip's largest excess over their limits, in
        units of the limit."""
        lim = self.limits
        return np.array([max(0.0, float(np.max(np.abs(values[key]))) / bound - 1.0)
                         for key, bound in (("speed", lim.v_max), ("accel", lim.a_max),
                                            ("tip", lim.tip_bound))])

    def merit(self, values: dict[str, NDArray]) -> float:
        r = values["residual"]
        return float(r @ r) + VIOLATION_WEIGHT * float(self.excess(values).sum())

    def converged(self, values: dict[str, NDArray]) -> bool:
        worst = values["worst"]
        return (worst[0] <= CONVERGED_SHARE and bool(np.all(worst[1:] <= BAND_SHARE))
                and bool(np.all(self.excess(values) <= LIMIT_SHARE)))

    def step(self, steps: NDArray, values: dict[str, NDArray], radius: float,
             reach: float) -> NDArray | None:
        """The QP's change of the steps within ``radius`` (Hz), or None when it fails: DAQP
        (dense, as the problem is), Clarabel where DAQP stops without a solution."""
        n = len(steps)
        jr, r = values["d_residual"], values["residual"]
        hessian = np.zeros((n + 3, n + 3))
        hessian[:n, :n] = 2.0 * (jr.T @ jr)
        scale = max(1.0, float(np.trace(hessian)) / n)
        hessian[np.diag_indices(n + 3)] += 2e-9 * scale  # the steps no residual sees
        q = np.concatenate([2.0 * (jr.T @ r), VIOLATION_WEIGHT * np.ones(3)])
        rows, upper = [], []
        lim = self.limits
        for column, (key, bound) in enumerate((("speed", lim.v_max), ("accel", lim.a_max),
                                               ("tip", lim.tip_bound))):
            value = values[key]
            near = np.abs(value) > NEAR_LIMIT * bound
            side = np.sign(value[near])  # side (value + d value) <= bound (1 + slack)
            row = np.zeros((int(near.sum()), n + 3))
            row[:, :n] = side[:, None] * values[f"d_{key}"][near] / bound
            row[:, n + column] = -1.0
            rows.append(row)
            upper.append(1.0 - side * value[near] / bound)
        general = np.vstack(rows)
        high = np.concatenate([np.minimum(reach - steps, radius), np.full(3, _FREE)])
        low = np.concatenate([np.maximum(-reach - steps, -radius), np.zeros(3)])
        row_high = np.concatenate(upper)
        for damping in (0.0, 1e-6):  # DAQP cycles now and then: damped, it goes through
            x, _, flag, _ = daqp.solve(hessian / scale + damping * np.eye(n + 3), q / scale,
                                       general, np.concatenate([high, row_high]),
                                       np.concatenate([low, np.full(len(row_high), -_FREE)]),
                                       np.zeros(n + 3 + len(row_high), dtype=np.int32))
            if flag >= 0:
                return np.asarray(x)[:n]
        a = sp.vstack([sp.csc_matrix(general), sp.eye(n + 3, format="csc")], format="csc")
        solution = solve_qp(sp.csc_matrix(hessian), q, a,
                            np.concatenate([np.full(len(row_high), -np.inf), low]),
                            np.concatenate([row_high, np.where(high >= _FREE, np.inf, high)]))
        return None if solution.x is None else solution.x[:n]


def _solve(problem: _Problem, start: NDArray, reach: float) -> tuple[NDArray, bool, int]:
    """Gauss-Newton steps from ``start`` (the command's steps), the trajectory linearised again
    every :data:`RELINEARISE` accepted steps and after a step that a stale linearisation
    proposed and the merit refused: the last steps, whether they converged, and the steps
    taken."""
    steps = start.copy()
    values = problem.evaluate(steps, linearise=True)
    merit, age = problem.merit(values), 0
    radius = 0.5 * reach
    for taken in range(MAX_STEPS):
        if problem.converged(values):
            return steps, True, taken
        change = problem.step(steps, values, radius, reach)
        if change is None:
            radius *= 0.3
            continue
        trial = steps + change
        trial_values = problem.evaluate(trial, linearise=False)
        trial_merit = problem.merit(trial_values)
        if trial_merit < merit:
            age += 1
            steps, merit = trial, trial_merit
            if age >= RELINEARISE:
                values, age = problem.evaluate(steps, linearise=True), 0
            else:  # the last linearisation's derivatives with this step's values
                values = {**{k: v for k, v in values.items() if k.startswith("d_")},
                          **trial_values}
            radius = max(radius, 2.0 * float(np.max(np.abs(change))))
        elif age:
            values, age = problem.evaluate(steps, linearise=True), 0
        else:
            radius = 0.3 * float(np.max(np.abs(change)))
        if radius < 1e-6 * reach:
            break
    return steps, problem.converged(values), MAX_STEPS


def _warn_not_converged() -> None:
    warnings.warn("the plain V/f inverter's command did not converge within a first-mode "
                  "period of the plan's end: the Kloss command is played", FallbackWarning,
                  stacklevel=3)


def vf_command(model: CoupledModel, command: NDArray, dt: float, limits: MoveLimits, *,
               modes: int, band: Sequence[CoupledModel] = (),
               track: bool = False) -> VfCommand | None:
    """The plain V/f inverter's command of a plan whose Kloss command is ``command`` (Hz per
    sample of ``dt`` s), on ``model``'s design with a ``modes``-mode arm and the design's ``dq``
    machine (module docstring), and on ``band``'s arms (each model with its own modes: a robust
    plan's) within :data:`BAND_SHARE`; or None, with a warning, when no settling sample within a
    first-mode period of the plan's end converges (the caller keeps the Kloss command).
    ``track``: the arm's tip kept near its tip on the Kloss plant under ``command`` through the
    move, in the least squares (:data:`TRACK_WEIGHT`: a shaped move's).

    The settling samples tried: the module docstring's search."""
    drive = model.design.drive
    machines = [_Machine(model, modes, dt), *(_Machine(arm, arm.modes, dt) for arm in band)]
    arguments = [[m.arguments[0].tolist(), m.arguments[1].tolist(), m.tip.tolist()]
                 for m in machines]
    _, _, mech, dq, substeps = machines[0].arguments
    key = cache_key({"vf_command": hashlib.sha256(np.ascontiguousarray(command).tobytes())
                     .hexdigest(), "dt": dt, "limits": list(limits), "arms": arguments,
                     "mech": mech.tolist(), "dq": dq.tolist(), "substeps": substeps,
                     "steps": machines[0].steps, "rate": drive.max_frequency_rate,
                     "track": TRACK_WEIGHT if track else None,
                     "solver": [MAX_STEPS, RELINEARISE, CONVERGED_SHARE, BAND_SHARE, LIMIT_SHARE,
                                NEAR_LIMIT, VIOLATION_WEIGHT, FREE_TAIL_TIME_CONSTANTS],
                     "tolerances": list(astuple(Tolerances()))})
    stored = load_arrays(key, ("command", "settle_time", "steps"))
    if stored is not None:
        if not len(stored["command"]):  # a search that did not converge, stored as such
            _warn_not_converged()
            return None
        return VfCommand(stored["command"], float(stored["settle_time"]), int(stored["steps"]))
    reference_tip = None
    if track:  # the Kloss plant's, run on past the command's end (at 0 Hz)
        kloss = build_model(model.design, modes=modes, coupling="two-way", torque_law="kloss")
        after = np.zeros(math.ceil(_first_mode_period(model) / dt))
        reference_tip = simulated_response(kloss, np.concatenate([command, after]), dt).tip
    stator = dq[3] / dq[0]  # L_M / R_s
    free = math.ceil(FREE_TAIL_TIME_CONSTANTS * stator / dt)
    hold = math.ceil(SETTLE_TIME_CONSTANTS * stator / dt)
    reach = (1.0 - 1e-3) * drive.max_frequency_rate * dt
    end = len(command)
    latest = end + math.ceil(_first_mode_period(model) / dt)
    first = end + round(start_lag(drive.max_frequency_rate) / dt)
    best: tuple[NDArray, int] | None = None
    failed, total = end - 1, 0  # the longest length known not to converge
    settle, up = first, 1
    while end <= settle <= latest:
        # each length from the Kloss command's steps (from the last one that converged, a
        # sample shorter, the seed's search took fewer steps but stopped 2 samples later)
        padded = np.concatenate([command, np.zeros(settle + free - end)])
        start = np.clip(np.diff(padded, prepend=0.0), -reach, reach)
        tracked = None
        if reference_tip is not None:  # delayed by the samples the correction adds
            k = np.arange(1, settle + 1) - (settle - end)
            tracked = np.where(k < 0, 0.0, reference_tip[np.clip(k, 0, len(reference_tip) - 1)])
        problem = _Problem(machines, limits, settle, hold, dt, tracked)
        steps, ok, taken = _solve(problem, start, reach)
        total += taken
        if ok:
            best = (np.cumsum(steps), settle)
        else:
            failed = settle
        if best is None:  # up by 1, 2, 4... samples from the first guess
            settle, up = first + up, 2 * up
        elif best[1] - failed > 1:  # halving the gap to the shortest length that converged
            settle = (failed + best[1]) // 2 if failed >= end else best[1] - 1
        else:
            break
    if best is None:
        store_arrays(key, {"command": np.zeros(0), "settle_time": -1.0, "steps": total})
        _warn_not_converged()
        return None
    result = VfCommand(best[0], best[1] * dt, total)
    store_arrays(key, {"command": result.command, "settle_time": result.settle_time,
                       "steps": result.steps})
    return result
