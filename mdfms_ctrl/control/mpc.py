"""Model-predictive control on OSQP: a condensed QP built once, vectors updated every step.

The MPC works, like the LQG, on deviations from a planned move (docs/notes, note 6): the
plan's feedforward ``u_ff`` and the nominal model's prediction of it (slider position and speed,
tip deflection, slip) are known in advance; the MPC chooses the corrections ``du`` over a horizon of
``N`` samples on the augmented design model ``x+ = A x + B du`` (states: the deviation and the
integral of the slider error), minimising::

    sum_{j=1}^{N-1} x_j' Q x_j + x_N' P x_N + R sum du_j^2 + R_d sum (du_j - du_{j-1})^2
    + rho * sum_t s_t

with ``Q``, ``R`` the LQR's and ``P`` its Riccati solution (so without constraints and with
``R_d = 0`` the MPC is the LQR), subject to, in absolute terms (plan plus deviation):

- hard: ``|u_ff + du| <= max_frequency`` and ``|(u_ff + du)_j - (u_ff + du)_{j-1}| <= max_rate dt``;
- soft, with one slack ``s_t >= 0`` per kind ``t`` (an exact L-infinity penalty, so the QP is always
  feasible): ``|tip| <= tip_bound``, the stroke (``0 <= y <= stroke``, mirrored for a move in the
  negative direction) and the linearised torque limit
  ``|2 pi f / p - omega| <= slip_limit`` (the slip speed of the rated torque by default).

The move's own speed and acceleration limits are the plan's (the planner's constraints); the
corrections around the plan are not held to them.

The states are eliminated (``X = S_x x0 + S_u dU``), leaving ``N`` inputs and five slacks; the state
constraints are imposed every ``constraint_stride`` samples. OSQP is set up once; each step only
``q``, ``l`` and ``u`` change, and the solver starts from the previous solution shifted by one
sample. Faults never reach the loop: vectors that are not finite or bounds with ``l > u`` are
refused before OSQP sees them, an exception from OSQP is caught (and the solver set up anew), and a
"solved" solution is used only if it is finite and within every row's bounds to a few times OSQP's
tolerance (:meth:`CondensedMPC.plausible`). A step without a usable solution applies the previous
plan shifted by one sample and is counted with its outcome; a non-finite encoder or strain sample is
not used (the filter predicts through it) and is counted; the returned command is always finite and
within the drive's limits. The stroke row holds the slider on the move's side of its start
(``0 <= y <= stroke`` forward, ``-stroke <= y <= 0`` backward).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
import osqp
import scipy.sparse as sp
from numpy.typing import NDArray

from ..checks import check_integer, check_number
from ..errors import ParameterError
from ..model.closed_loop import Measurement, reachable_command
from .daqp_qp import DaqpQP
from .interior_point import solve_qp
from .lqg import LQGDesign, ModalProjector, RollOff, measurement_update, run_reference
from .moves import PlantResponse

__all__ = [
    "FAULTS",
    "MPC_SOLVERS",
    "SOFT_KINDS",
    "SOLVED",
    "CondensedMPC",
    "MPCController",
    "MPCLimits",
    "MPCReference",
    "MPCSettings",
    "QPTables",
    "build_reference",
]

MPC_SOLVERS = ("osqp", "daqp")
"""The QP solvers the MPC's loop can call (:attr:`MPCSettings.solver`)."""

SOFT_KINDS = ("tip", "stroke", "slip")
"""The soft constraints, one slack each."""

SOLVED = (osqp.SolverStatus.OSQP_SOLVED, osqp.SolverStatus.OSQP_SOLVED_INACCURATE)
"""OSQP's statuses that come with a solution (OSQP's own constants)."""

FAULTS = ("exception", "bounds_crossed", "not_finite", "implausible")
"""What can go wrong around a solve besides OSQP's statuses, as counted in the statistics: OSQP
raised, the bounds had ``l > u`` (refused before OSQP sees them: it prints its error on standard
output), a vector was not finite, or a "solved" solution failed the plausibility check."""

MAX_PLAUSIBLE_SLACK = 1e6
"""A solution whose slack says a soft bound is exceeded a million times its half-width is taken for
garbage (a slider 0.5 m off its plan legitimately needs a slip slack of about 4000)."""


@dataclass(frozen=True)
class MPCSettings:
    """Horizon, weights and OSQP settings (docs/notes, note 6, for how they were chosen).

    OSQP's settings (``eps_abs`` .. ``adaptive_rho``) are its own; ``adaptive_rho_interval = 0`` is
    OSQP's automatic choice: 25 measured 165 us median against 269 us on the benchmark move, but on
    the plant 30 % off the single-model MPC then settled at 4.0 s instead of 3.2 s.
    """

    horizon_samples: int = 50
    """Prediction horizon ``N``, samples (``MoveSpec.mpc_horizon`` and ``--horizon`` state it in
    seconds)."""
    rate_weight: float = 0.0
    """``R_d``, weight on the change of the correction, per Hz^2 (0: the MPC is the LQR when no
    constraint is active)."""
    soft_penalty: float = 1e4
    """``rho``, cost per unit of relative constraint violation (exact when large enough)."""
    constraint_stride: int = 5
    """State constraints are imposed at every ``constraint_stride``-th predicted sample."""
    eps_abs: float = 1e-4
    eps_rel: float = 1e-4
    max_iter: int = 1000
    rho_admm: float = 0.1
    polish: bool = False
    check_termination: int = 5
    scaling: int = 10
    adaptive_rho_interval: int = 0
    cost_scale: bool = True
    """Divide the cost by the largest diagonal entry of its Hessian (the same solution; OSQP
    converges in fewer iterations)."""
    adaptive_rho: bool = True
    """OSQP's step-size adaptation every few iterations (deterministic: by iteration count, not by
    time); the C export's generated solver adapts it the same way."""
    solver: str = "osqp"
    """The QP solver in the loop: ``"osqp"`` (ADMM, the settings above) or ``"daqp"`` (the dual
    active-set solver, :mod:`~mdfms_ctrl.control.daqp_qp`: exact to its tolerances, the working
    set carried between samples, ``max_iter`` its iteration bound)."""

    def __post_init__(self) -> None:
        check_integer("MPC setting horizon_samples", self.horizon_samples, low=2, high=1000,
                      unit="samples")
        check_integer("MPC setting constraint_stride", self.constraint_stride, low=1,
                      high=self.horizon_samples, unit="samples")
        check_integer("MPC setting max_iter", self.max_iter, low=1, high=10**7)
        check_integer("MPC setting check_termination", self.check_termination, low=0)
        check_integer("MPC setting scaling", self.scaling, low=0, high=100)
        check_integer("MPC setting adaptive_rho_interval", self.adaptive_rho_interval, low=0)
        for name in ("rate_weight", "soft_penalty", "eps_abs", "eps_rel"):
            check_number(f"MPC setting {name}", getattr(self, name), low=0)
        check_number("MPC setting rho_admm", self.rho_admm, low=0, low_open=True)
        if self.solver not in MPC_SOLVERS:
            raise ParameterError(f"MPC setting solver = {self.solver!r} is not one of "
                                 + ", ".join(f'"{r}"' for r in MPC_SOLVERS))
        for name in ("polish", "cost_scale", "adaptive_rho"):
            if not isinstance(getattr(self, name), bool):
                raise ParameterError(f"MPC setting {name} = {getattr(self, name)!r} must be "
                                     "True or False")


@dataclass(frozen=True)
class MPCLimits:
    """The limits the MPC respects (SI): drive, move and arm.

    Attributes
    ----------
    max_frequency, max_rate
        Drive limits, Hz and Hz/s (hard).
    stroke
        Slider travel, m: ``0 <= y <= stroke`` (soft).
    tip_bound
        ``|tip deflection| <= tip_bound``, m (soft).
    slip_limit
        ``|slip speed| <= slip_limit``, rad/s: the linearised torque limit (soft).
    direction
        ``+1`` for a move in the positive direction (``0 <= y <= stroke``), ``-1`` for a move in
        the negative one (``-stroke <= y <= 0``): the slider starts at one end of its travel.
    """

    max_frequency: float
    max_rate: float
    stroke: float
    tip_bound: float
    slip_limit: float
    direction: int = 1

    def __post_init__(self) -> None:
        for name, unit in (("max_frequency", "Hz"), ("max_rate", "Hz/s"), ("stroke", "m"),
                           ("tip_bound", "m"), ("slip_limit", "rad/s")):
            check_number(f"MPC limit {name}", getattr(self, name), unit, low=0, low_open=True)
        if self.direction not in (1, -1) or isinstance(self.direction, bool):
            raise ParameterError(f"MPC limit direction = {self.direction!r} must be 1 or -1")

    @property
    def stroke_interval(self) -> tuple[float, float]:
        """The slider's allowed positions ``(low, high)``, m, relative to the start."""
        return (0.0, self.stroke) if self.direction > 0 else (-self.stroke, 0.0)


@dataclass(frozen=True)
class MPCReference:
    """The plan: feedforward and the nominal model's prediction of it, one value per sample.

    All arrays have the same length; past their end the plan holds its last value (at rest).
    """

    feedforward: NDArray[np.float64]
    """The supply-frequency command the drive is sent, Hz."""
    slider_pos: NDArray[np.float64]
    """The reference model's slider position, m."""
    slider_vel: NDArray[np.float64]
    """Its slider speed, m/s."""
    slider_accel: NDArray[np.float64]
    """Its slider acceleration, m/s^2."""
    tip: NDArray[np.float64]
    """Its tip deflection, m."""
    slip: NDArray[np.float64]
    """Its slip speed ``2 pi f / p - omega``, rad/s."""
    measured: NDArray[np.float64]
    """What the sensors would read on it: slider position and root strain, shape ``(2, L)``."""
    states: NDArray[np.float64]
    """Its states, shape ``(n, L)``."""

    @property
    def soft_table(self) -> NDArray[np.float64]:
        """Rows in the order of :data:`SOFT_KINDS` (tip, stroke, slip), computed once."""
        table = self.__dict__.get("_soft_table")
        if table is None:
            table = np.vstack([self.tip, self.slider_pos, self.slip])
            object.__setattr__(self, "_soft_table", table)
        return table


class QPTables(NamedTuple):
    """The condensed QP's fixed data (:attr:`CondensedMPC.tables`): what an export writes, from
    which each sample's ``q``, ``l`` and ``u`` follow (:meth:`CondensedMPC.qp_vectors`)."""

    p: sp.csc_matrix
    """The cost's Hessian, its upper triangle (scaled by ``cost_factor``)."""
    a: sp.csc_matrix
    """The constraint matrix: box, rate, soft upper, soft lower, slacks."""
    q_setup: NDArray
    """The linear cost OSQP is set up with."""
    q_constant: NDArray
    """The slacks' linear cost."""
    linear_x: NDArray
    """``q[:N] = 2 linear_x x0`` from the state deviation."""
    soft_gx: NDArray
    soft_kind: NDArray
    soft_step: NDArray
    soft_lower: NDArray
    soft_upper: NDArray
    rows: tuple[slice, slice, slice, slice]
    """The rows of the box, the rate, the soft upper and the soft lower bounds."""


class CondensedMPC:
    """The condensed QP of the module docstring, set up once in OSQP.

    ``PRIME_ITERATIONS`` bounds a cold first solve (made only when the interior-point solve that
    warm-starts it at its optimum finds none).

    Parameters
    ----------
    design
        The LQG design whose augmented model, weights and Riccati solution the MPC uses.
    limits, settings
        Constraints and settings.
    pole_pairs, ratio
        Of the drive: for the slip and speed rows.
    """

    PRIME_ITERATIONS = 20000

    def __init__(self, design: LQGDesign, limits: MPCLimits, settings: MPCSettings, *,
                 pole_pairs: int, ratio: float) -> None:
        self.design, self.limits, self.settings = design, limits, settings
        a, b = design.augmented_a, design.augmented_b
        n, big_n = a.shape[0], settings.horizon_samples
        self.nx, self.n = n, big_n
        # stacked predictions X~ = [x_0; ...; x_N] = sx x0 + su dU
        powers = [np.eye(n)]
        for _ in range(big_n):
            powers.append(a @ powers[-1])
        sx = np.vstack(powers)
        impulse = np.array([(power @ b)[:, 0] for power in powers[:big_n]])  # row m: A^m b
        su = np.zeros(((big_n + 1) * n, big_n))
        for j in range(1, big_n + 1):  # block (j, i) is A^(j-1-i) b
            su[j * n:(j + 1) * n, :j] = impulse[j - 1::-1].T
        self._sx, self._su = sx, su
        # cost
        # the block diagonal Q~ = diag(0, Q, ..., Q, P) applied block by block: Q~ su and Q~ sx
        weighted_u, weighted_x = np.zeros_like(su), np.zeros_like(sx)
        for j in range(1, big_n + 1):
            block = slice(j * n, (j + 1) * n)
            weight = design.riccati if j == big_n else design.state_weight
            weighted_u[block] = weight @ su[block]
            weighted_x[block] = weight @ sx[block]
        diff = np.eye(big_n) - np.eye(big_n, k=-1)
        hessian = su.T @ weighted_u + design.input_weight * np.eye(big_n)
        hessian += settings.rate_weight * diff.T @ diff
        self._linear_x = su.T @ weighted_x  # q = 2 (linear_x x0 - R_d du_prev e_0)
        # soft rows: value = ref + gx x0 + gu dU
        c_plant = design.plant.C
        labels = design.plant.output_labels
        tip_row = np.append(c_plant[labels.index("tip_deflection")], 0.0)
        omega = np.zeros(n)
        omega[1] = 1.0
        pos = np.zeros(n)
        pos[0] = 1.0
        stride = settings.constraint_stride
        later = list(range(stride, big_n + 1, stride))
        earlier = list(range(0, big_n, stride))
        rows_x, rows_u, kinds, steps = [], [], [], []

        self.soft_rows: list[tuple[int, int, dict[int, NDArray], float]] = []

        def add(kind: str, step: int, coeff: dict[int, NDArray], du_coeff: float = 0.0) -> None:
            self.soft_rows.append((SOFT_KINDS.index(kind), step, coeff, du_coeff))
            x_row, u_row = np.zeros(n), np.zeros(big_n)
            for j, c in coeff.items():  # the row's blocks of the stacked predictions only
                x_row += c @ sx[j * n:(j + 1) * n]
                u_row += c @ su[j * n:(j + 1) * n]
            rows_x.append(x_row)
            if du_coeff:
                u_row[step] += du_coeff
            rows_u.append(u_row)
            kinds.append(SOFT_KINDS.index(kind))
            steps.append(step)

        for j in later:
            add("tip", j, {j: tip_row})
            add("stroke", j, {j: pos})
        for j in earlier:
            add("slip", j, {j: -omega}, du_coeff=2 * math.pi / pole_pairs)
        gx, gu = np.array(rows_x), np.array(rows_u)
        self._soft_gx, self._soft_kind, self._soft_step = gx, np.array(kinds), np.array(steps)
        lim = limits
        stroke_low, stroke_high = lim.stroke_interval
        lower = {"tip": -lim.tip_bound, "stroke": stroke_low, "slip": -lim.slip_limit}
        upper = {"tip": lim.tip_bound, "stroke": stroke_high, "slip": lim.slip_limit}
        self._soft_lower = np.array([lower[SOFT_KINDS[k]] for k in kinds])
        self._soft_upper = np.array([upper[SOFT_KINDS[k]] for k in kinds])
        scale = 0.5 * (self._soft_upper - self._soft_lower)
        n_soft, n_slack = len(kinds), len(SOFT_KINDS)
        slack_cols = np.zeros((n_soft, n_slack))
        slack_cols[np.arange(n_soft), self._soft_kind] = scale
        # constraint matrix: [box; rate; soft upper; soft lower; slack >= 0]
        a_rows = np.vstack([
            np.hstack([np.eye(big_n), np.zeros((big_n, n_slack))]),
            np.hstack([diff, np.zeros((big_n, n_slack))]),
            np.hstack([gu, -slack_cols]),
            np.hstack([gu, slack_cols]),
            np.hstack([np.zeros((n_slack, big_n)), np.eye(n_slack)]),
        ])
        self.n_rows = a_rows.shape[0]
        self.n_vars = big_n + n_slack
        self.cost_factor = 1.0 / float(np.max(np.diag(hessian))) if settings.cost_scale else 1.0
        hessian = hessian * self.cost_factor
        self._linear_x = self._linear_x * self.cost_factor
        p_full = np.zeros((self.n_vars, self.n_vars))
        p_full[:big_n, :big_n] = 2 * hessian
        p_full[big_n:, big_n:] = 2e-6 * np.eye(n_slack)  # keeps the KKT system regular
        self._p = sp.csc_matrix(np.triu(p_full))
        self._a = sp.csc_matrix(a_rows)
        self._a_dense = a_rows  # for the plausibility check: a dense product beats scipy's here
        self._q = np.zeros(self.n_vars)
        self._q[big_n:] = settings.soft_penalty * self.cost_factor
        self._l = np.empty(self.n_rows)
        self._u = np.empty(self.n_rows)
        self._l[-n_slack:] = 0.0
        self._u[-n_slack:] = np.inf
        i0, i1, i2, i3 = big_n, 2 * big_n, 2 * big_n + n_soft, 2 * big_n + 2 * n_soft
        self._slices = (slice(0, i0), slice(i0, i1), slice(i1, i2), slice(i2, i3))
        self._l[i1:i2] = -np.inf
        self._u[i2:i3] = np.inf
        # the q OSQP is set up with, always the same: its cost scaling depends on it, and a solver
        # set up with the last sample's q after a run would not repeat the first run
        self.q_setup = self._q.copy()
        self._setup_solver()
        self._last_good: tuple[NDArray | None, NDArray | None] = (None, None)
        self._steps_inputs = np.arange(big_n)
        self.hessian = hessian  # (scaled) cost Hessian in dU, for the reference layouts
        self.soft_lower, self.soft_upper, self.soft_scale = (self._soft_lower, self._soft_upper,
                                                             scale)

    @property
    def tables(self) -> QPTables:
        """The QP's fixed data, as an export writes it (module docstring)."""
        return QPTables(p=self._p, a=self._a, q_setup=self.q_setup,
                        q_constant=self._q[self.n:].copy(), linear_x=self._linear_x,
                        soft_gx=self._soft_gx, soft_kind=self._soft_kind,
                        soft_step=self._soft_step, soft_lower=self._soft_lower,
                        soft_upper=self._soft_upper, rows=self._slices)

    @property
    def daqp(self) -> DaqpQP | None:
        """The QP as DAQP is given it (what a C export on DAQP writes); None on OSQP."""
        return self._daqp if self.settings.solver == "daqp" else None

    # ------------------------------------------------------------------
    def _setup_solver(self) -> None:
        """(Re)create the OSQP solver: a fresh one has no warm-start or adaptive-rho history."""
        self._pending_start: tuple[NDArray, NDArray] | None = None
        settings = self.settings
        if settings.solver == "daqp":  # the box and the slacks' signs are its simple bounds
            n_slack = len(SOFT_KINDS)
            simple = np.concatenate([np.arange(self.n),
                                     np.arange(self.n_rows - n_slack, self.n_rows)])
            self._daqp = DaqpQP(self._p, self._a_dense, simple, max_iter=settings.max_iter)
            return
        self._solver = osqp.OSQP()
        self._solver.setup(self._p, self.q_setup, self._a, -np.ones(self.n_rows),
                           np.ones(self.n_rows), verbose=False, eps_abs=settings.eps_abs,
                           eps_rel=settings.eps_rel, max_iter=settings.max_iter,
                           rho=settings.rho_admm, polishing=settings.polish,
                           check_termination=settings.check_termination, warm_starting=True,
                           scaling=settings.scaling, adaptive_rho=settings.adaptive_rho,
                           adaptive_rho_interval=settings.adaptive_rho_interval)

    def soft_reference(self, ref: MPCReference, k: int) -> NDArray:
        """The plan's value of each soft row at sample ``k``."""
        last = len(ref.feedforward) - 1
        return _soft_reference(ref, self._soft_kind, np.minimum(k + self._soft_step, last))

    def qp_vectors(self, x0: NDArray, du_prev: float, u_prev: float, ref: MPCReference, k: int
                   ) -> tuple[NDArray, NDArray, NDArray]:
        """``q``, ``l``, ``u`` of the QP at sample ``k`` from the state deviation ``x0``."""
        big_n = self.n
        q = self._q
        q[:big_n] = 2 * (self._linear_x @ x0)
        q[0] -= 2 * self.settings.rate_weight * self.cost_factor * du_prev
        last = len(ref.feedforward) - 1
        idx = np.minimum(k + self._steps_inputs, last)
        u_ff = ref.feedforward[idx]
        lim = self.limits
        box, rate, upper, lower = self._slices
        self._l[box] = -lim.max_frequency - u_ff
        self._u[box] = lim.max_frequency - u_ff
        previous_ff = np.concatenate([[u_prev], u_ff[:-1]])
        step = lim.max_rate * self.design.dt
        offset = u_ff - previous_ff
        offset[0] = u_ff[0] - u_prev  # the first row is du_0 alone: u_ff[k] + du_0 - u_prev
        self._l[rate] = -step - offset
        self._u[rate] = step - offset
        ref_rows = _soft_reference(ref, self._soft_kind, np.minimum(k + self._soft_step, last))
        moved = ref_rows + self._soft_gx @ x0
        self._u[upper] = self._soft_upper - moved
        self._l[lower] = self._soft_lower - moved
        return q, self._l, self._u

    def solve(self, q: NDArray, lower: NDArray, upper: NDArray, warm: NDArray | None
              ) -> tuple[str, NDArray | None, int]:
        """Update the vectors, warm-start, solve: ``(outcome, solution, iterations)``.

        ``outcome`` is OSQP's status name (``"OSQP_SOLVED"`` ...) or one of :data:`FAULTS`; the
        solution is ``None`` unless the outcome is in :data:`SOLVED` and it passed
        :meth:`plausible`. Nothing here raises for a numerical fault, and OSQP never sees vectors
        it would refuse (it would print on standard output).
        """
        self.last_duals = None
        if not (np.all(np.isfinite(q)) and not np.any(np.isnan(lower))
                and not np.any(np.isnan(upper))):
            return "not_finite", None, 0
        if np.any(lower > upper):
            return "bounds_crossed", None, 0
        if self.settings.solver == "daqp":
            return self._solve_daqp(q, lower, upper)
        try:
            solver = self._live_solver()
            solver.update(q=q, l=lower, u=upper)
            if warm is not None:
                solver.warm_start(x=warm)
            result = solver.solve(raise_error=False)
            status = osqp.SolverStatus(int(result.info.status_val))
            iterations = int(result.info.iter)
        except (osqp.OSQPException, ValueError, RuntimeError, ArithmeticError):
            # a solver in an unknown state is replaced, warm-started at the last good solution
            self.restart(self._last_good[0], self._last_good[1])
            return "exception", None, 0
        if status not in SOLVED:
            return status.name, None, iterations
        solution = None if result.x is None else np.asarray(result.x, dtype=float)
        if solution is None or not self.plausible(solution, lower, upper):
            return "implausible", None, iterations
        self.last_duals = result.y
        self._last_good = (solution, np.asarray(result.y, dtype=float))
        return status.name, solution, iterations

    def _solve_daqp(self, q: NDArray, lower: NDArray, upper: NDArray
                    ) -> tuple[str, NDArray | None, int]:
        """:meth:`solve` on DAQP (its working set is its warm start)."""
        if self._pending_start is not None:
            self._pending_start = None
            self._daqp.restart()
        try:
            self._daqp.update(q, lower, upper)
            result = self._daqp.solve()
        except (ValueError, RuntimeError, ArithmeticError):
            self._daqp.restart()
            return "exception", None, 0
        if not result.solved or result.x is None:
            return result.status, None, result.iterations
        if not self.plausible(result.x, lower, upper):
            return "implausible", None, result.iterations
        self.last_duals = result.y
        self._last_good = (result.x, result.y)
        return result.status, result.x, result.iterations

    def plausible(self, solution: NDArray, lower: NDArray, upper: NDArray) -> bool:
        """Whether a "solved" solution is one: finite, of the right size, within every row's
        bounds to a few times OSQP's tolerance (the drive's limits and the predicted tip and
        stroke with their slacks), with slacks that are not absurd."""
        from .qp_checks import rows_within_bounds  # numba: imported by an MPC that solves

        if solution.shape != (self.n_vars,) or not np.isfinite(solution).all():
            return False
        slacks = solution[self.n:]
        if slacks.size and not (slacks.min() >= -1e-3 and slacks.max() <= MAX_PLAUSIBLE_SLACK):
            return False
        st = self.settings  # each row within its bounds to 10 (eps_abs + eps_rel scale) + 1e-6
        return bool(rows_within_bounds(self._a_dense @ solution, _as_float(lower),
                                       _as_float(upper), float(st.eps_abs), float(st.eps_rel)))

    def restart(self, x: NDArray | None, y: NDArray | None) -> None:
        """A fresh solver warm-started at primal ``x`` and dual ``y`` (zeros where ``None``), set
        up when it is next used (:meth:`_live_solver`): the resets of a bank's members, most of
        which never take over, cost nothing (OSQP's setup factors the KKT matrix: 4-5 ms)."""
        self._pending_start = (np.zeros(self.n_vars) if x is None else np.array(x, dtype=float),
                               np.zeros(self.n_rows) if y is None else np.array(y, dtype=float))

    def _live_solver(self) -> osqp.OSQP:
        """The OSQP solver, set up and warm-started now if a :meth:`restart` is pending."""
        if self._pending_start is not None:
            x, y = self._pending_start
            self._setup_solver()
            self._solver.warm_start(x=x, y=y)
        return self._solver

    def warm_at_optimum(self, q: NDArray, lower: NDArray, upper: NDArray) -> bool:
        """Warm-start the next solve at the QP's exact optimum and its duals (interior point,
        :func:`~mdfms_ctrl.control.interior_point.solve_qp`); False, nothing changed, if it found
        none."""
        if self.settings.solver == "daqp":  # an active-set solve is exact: nothing to start
            return False
        exact = solve_qp(self._p, q, self._a, lower, upper)
        if exact.x is None or exact.duals is None or not exact.full_accuracy:
            return False
        self._live_solver().warm_start(x=exact.x, y=exact.duals)
        return True

    def warm(self, x: NDArray, y: NDArray | None) -> None:
        """Warm-start the next solve at primal ``x`` and dual ``y`` (zeros where ``None``; DAQP
        starts from its working set instead)."""
        if self.settings.solver == "daqp":
            return
        self._live_solver().warm_start(x=x, y=np.zeros(self.n_rows) if y is None else y)

    def set_max_iter(self, max_iter: int) -> None:
        """Change the solver's iteration limit (the matrices stay)."""
        if self.settings.solver == "daqp":
            self._daqp.set_max_iter(max_iter)
            return
        self._live_solver().update_settings(max_iter=max_iter)

    @property
    def matrices(self) -> tuple[sp.csc_matrix, sp.csc_matrix]:
        """The QP's ``P`` (upper triangle) and ``A``, for inspection and the reference layouts."""
        return self._p, self._a


def _as_float(values: NDArray) -> NDArray[np.float64]:
    """``values`` as contiguous float64 (what the compiled check is compiled for)."""
    return np.ascontiguousarray(values, dtype=np.float64)


def _soft_reference(ref: MPCReference, kinds: NDArray, index: NDArray) -> NDArray:
    return ref.soft_table[kinds, index]


def build_reference(design: LQGDesign, reference_model, feedforward: NDArray, *, ratio: float,
                    pole_pairs: int, dt: float, padding: int,
                    model_command: NDArray | None = None,
                    strain: NDArray | None = None,
                    response: PlantResponse | None = None) -> MPCReference:
    """Run the plan through the nominal reference model and tabulate what the constraints need.

    ``model_command`` is the command that produces the planned motion on the (V/f) reference model,
    when the ``feedforward`` sent to the drive differs from it (a Kloss-compensated plan).
    ``strain`` is the root strain the filter is to expect over its first samples in place of the
    reference model's (:func:`~mdfms_ctrl.control.moves.simulated_strain`: the nonlinear model's
    under the feedforward); past them, and for the slider's position throughout, the reference
    model's (the position it is to reach, the arm at rest).

    ``response`` replaces the slider's position as well, in what the filter expects and in what
    the constraints bound, and the tip deflection: the nonlinear plant's response to the
    ``feedforward`` (:func:`~mdfms_ctrl.control.moves.simulated_response`), over its samples. It
    is for a feedforward corrected on the plant itself (the plain V/f inverter's,
    :func:`~mdfms_ctrl.control.planned.played_command`), whose path is the plant's, not the
    reference model's: there a filter told to expect the reference model's path would take the
    difference for a deviation and steer the move off the corrected command.
    """
    ff = np.concatenate([np.asarray(feedforward, dtype=float), np.zeros(padding)])
    driven = ff if model_command is None else np.concatenate(
        [np.asarray(model_command, dtype=float), np.zeros(padding)])
    states, measured = run_reference(reference_model, driven)
    if strain is not None:
        expected = min(len(strain), measured.shape[1])
        measured[1, :expected] = np.asarray(strain, dtype=float)[:expected]
    labels = reference_model.output_labels
    c = reference_model.C
    outputs = c @ states[:, :-1]
    pos = outputs[labels.index("slider_pos")]
    speed = outputs[labels.index("motor_speed")]
    tip = outputs[labels.index("tip_deflection")]
    vel = ratio * speed
    accel = np.append(np.diff(vel) / dt, 0.0)
    slip = 2 * math.pi * driven / pole_pairs - speed
    if response is not None:
        known = min(len(response.slider_pos), len(pos))
        pos, tip = pos.copy(), tip.copy()
        pos[:known] = response.slider_pos[:known]
        tip[:known] = response.tip[:known]
        measured[0, :known] = pos[:known]
        measured[1, :known] = response.strain[:known]
    return MPCReference(feedforward=ff, slider_pos=pos, slider_vel=vel, slider_accel=accel,
                        tip=tip, slip=slip, measured=measured[:, :-1], states=states[:, :-1])


class MPCController:
    """The MPC in the loop: Kalman filter on deviations, condensed QP on OSQP, safe fallback.

    Parameters
    ----------
    design
        LQG design (filter, model, weights, Riccati solution).
    reference
        The plan, from :func:`build_reference`.
    limits, settings
        Constraints and MPC settings.
    pole_pairs, ratio
        Drive constants.
    full_state
        Use the plant's true state (``Measurement.plant_state``) instead of the filter.
    prime
        Solve the first sample's QP at construction (to warm-start it); not for an MPC that
        takes over a move under way (:meth:`take_over`).

    The design's computation delay ``d`` (``design.delay``: the command computed from sample
    ``k``'s measurement reaches the drive at sample ``k + d``; the commands in flight meanwhile are
    known) is predicted across: the QP plans from sample ``k + d`` on, from the filter's estimate
    carried through them. With a strain roll-off (``design.roll_off``) the strain's deviation from
    the plan passes the roll-off filter before the Kalman filter sees it (docs/notes, note 14).
    """

    def __init__(self, design: LQGDesign, reference: MPCReference, limits: MPCLimits,
                 settings: MPCSettings, *, pole_pairs: int, ratio: float,
                 full_state: bool = False, prime: bool = True) -> None:
        self.design = design
        self.dt = design.dt
        self.delay = design.delay
        self.reference = reference
        self.limits = limits
        self.qp = CondensedMPC(design, limits, settings, pole_pairs=pole_pairs, ratio=ratio)
        self.full_state = full_state
        self._projector: ModalProjector | None = None
        n = design.plant.nstates
        self._a, self._b, self._c, self._m = design.filter_matrices
        self._n = n
        self._primed = self._prime() if prime else None
        if not prime:
            self._primed_duals = None
        self.reset()

    def _prime(self, k: int = 0, warm: NDArray | None = None) -> NDArray | None:
        """Solve sample ``k``'s QP (on the plan, no deviation) once, to warm-start that sample:
        the first at construction, or the one where this MPC takes over (:meth:`prime_at`, from
        ``warm``, a solution of a QP of the same shape)."""
        k += self.delay  # the first sample this MPC's commands reach
        u = self.feedforward(k - 1) if k > 0 else 0.0
        q, lower, upper = self.qp.qp_vectors(np.zeros(self._n + 1), 0.0, u, self.reference, k)
        usable = warm is not None and len(warm) == self.qp.n_vars
        # from another MPC's solution, the loop's iterations; otherwise from the QP's optimum (an
        # interior-point solve: then a few OSQP iterations), or cold with many, when it has none
        exact = not usable and self.qp.warm_at_optimum(q, lower, upper)
        big = self.qp.settings.max_iter if usable or exact else CondensedMPC.PRIME_ITERATIONS
        self.qp.set_max_iter(big)
        _, solution, _ = self.qp.solve(q, lower, upper, warm if usable else None)
        self.qp.set_max_iter(self.qp.settings.max_iter)
        ok = solution is not None and self.qp.last_duals is not None
        self._primed_duals = np.array(self.qp.last_duals, dtype=float) if ok else None
        return solution.copy() if ok else None

    def reset(self) -> None:
        """Estimator, integral, plan and statistics back to the start."""
        self._x = np.zeros(self._n)
        self._z = 0.0
        self._k = 0
        self._du_prev = 0.0
        self._u_prev = 0.0
        self._in_flight = [0.0] * self.delay  # computed, not yet at the drive (at rest at first)
        self._roll_off = self.design.roll_off_filter()
        self._plan: NDArray | None = None
        self._solution: NDArray | None = None if self._primed is None else self._primed.copy()
        self.fallbacks = 0
        self.inaccurate = 0
        self.rejected_samples = 0
        self.outcomes: dict[str, int] = {}
        self.solve_times: list[float] = []
        self.iterations: list[int] = []
        self.max_slack = np.zeros(len(SOFT_KINDS))
        self._fresh_warm = False
        self._measured: list[NDArray] = []  # what the filter saw and the commands the drive
        self._sent: list[float] = []  # applied, for retarget()
        # the solver's own warm-start state goes back to the primed solution: equal runs
        self.qp.restart(self._primed, self._primed_duals)

    def estimate(self, measurement: Measurement) -> NDArray:
        """The deviation state after this sample's measurement (filtered, or the plant's own)."""
        k = min(self._k, self.reference.measured.shape[1] - 1)
        if self.full_state:
            if measurement.plant_state is None:
                raise ParameterError("full_state MPC needs Measurement.plant_state")
            if self._projector is None:
                if self.design.model is None:
                    raise ParameterError("full_state MPC needs an LQG design with its model")
                self._projector = ModalProjector(self.design.model)
            deviation = (self._projector(measurement.plant_state)
                         - self._projector(self.reference.states[:, k]))
            return np.concatenate([deviation, np.zeros(self._n - len(deviation))])  # roll-off
        measured = np.array([measurement.slider_pos, measurement.root_strain], dtype=float)
        if len(self._measured) == self._k:
            self._measured.append(measured)
        if not np.all(np.isfinite(measured)):  # a sensor fault: predict through the sample
            self.rejected_samples += 1
        return self._corrected(self._x, measured, self.reference, k, self._roll_off)

    def _corrected(self, x: NDArray, measured: NDArray, reference: MPCReference, k: int,
                   roll_off: RollOff | None) -> NDArray:
        """The filter's measurement update of ``x`` at sample ``k`` against ``reference``
        (:func:`~mdfms_ctrl.control.lqg.measurement_update`: ``x`` itself for a sample that is not
        finite; ``roll_off`` filters the strain's deviation)."""
        expected = reference.measured[:, min(k, reference.measured.shape[1] - 1)]
        return measurement_update(self.design, x, measured - expected, roll_off)

    def _predicted(self, x_post: NDArray, z: float, u: float, reference: MPCReference, k: int
                   ) -> tuple[NDArray, float, float]:
        """The filter's time update after the command ``u`` at sample ``k``: the next deviation,
        the integral and the correction ``du`` relative to ``reference``'s feedforward."""
        du = u - float(reference.feedforward[min(k, len(reference.feedforward) - 1)])
        return self._a @ x_post + self._b * du, z + self.dt * float(x_post[0]), du

    def command(self, x_post: NDArray) -> float:
        """Solve this sample's QP from ``x_post`` (or fall back); the command in Hz, within limits.

        With a computation delay the QP starts ``delay`` samples ahead, from ``x_post`` predicted
        through the commands in flight, and the command is the one for that sample."""
        x, z, k, du_prev, u_prev = x_post, self._z, self._k, self._du_prev, self._u_prev
        for u_flight in self._in_flight:
            x, z, du_prev = self._predicted(x, z, u_flight, self.reference, k)
            k, u_prev = k + 1, u_flight
        x0 = np.append(x, z)
        q, lower, upper = self.qp.qp_vectors(x0, du_prev, u_prev, self.reference, k)
        warm = None
        if self._solution is not None:
            warm = self._solution.copy()
            if self._k > 0 and not self._fresh_warm:  # shift the previous plan by one sample (a
                warm[: self.qp.n - 1] = self._solution[1: self.qp.n]  # primed one is for k)
            self._fresh_warm = False
        outcome, solution, iterations = self.qp.solve(q, lower, upper, warm)
        self.iterations.append(iterations)
        self.outcomes[outcome] = self.outcomes.get(outcome, 0) + 1
        if solution is not None:
            if outcome == osqp.SolverStatus.OSQP_SOLVED_INACCURATE.name:
                self.inaccurate += 1
            self._solution = solution
            self._plan = solution[: self.qp.n].copy()
            self.max_slack = np.maximum(self.max_slack, solution[self.qp.n:])
            du = float(self._plan[0])
        else:
            self.fallbacks += 1
            du = self._shifted_plan()
        lim = self.limits
        return reachable_command(self.feedforward(k) + du, u_prev, lim.max_frequency,
                                 lim.max_rate * self.dt)

    def feedforward(self, k: int) -> float:
        """The plan's command at sample ``k`` (its last value past the end)."""
        return float(self.reference.feedforward[min(k, len(self.reference.feedforward) - 1)])

    def advance(self, x_post: NDArray, u: float) -> float:
        """Send the command ``u`` and predict the next sample's deviation after the command the
        drive applies now (``u`` itself without a delay, else the oldest in flight): returned."""
        if self.delay:
            self._in_flight.append(u)
            u = self._in_flight.pop(0)
        self._x, self._z, du = self._predicted(x_post, self._z, u, self.reference, self._k)
        self._du_prev, self._u_prev = du, u
        self._sent.append(u)
        self._k += 1
        return u

    @property
    def applied(self) -> float:
        """The command the drive applied at the last sample (Hz; 0 before the first)."""
        return self._sent[-1] if self._sent else 0.0

    @property
    def sent(self) -> NDArray[np.float64]:
        """The commands the drive applied so far, one per sample (Hz; a copy)."""
        return np.array(self._sent, dtype=float)

    @property
    def primed_start(self) -> tuple[NDArray, NDArray] | None:
        """The first sample's QP solution and duals this MPC starts from (what an export's solver
        is warm-started with), or None when that QP had no solution."""
        if self._primed is None or self._primed_duals is None:
            return None
        return self._primed, self._primed_duals

    @property
    def last_solution(self) -> NDArray | None:
        """The last QP's solution (the warm start an MPC taking the move over begins from;
        None before the first solve)."""
        return self._solution

    def prime_at(self, k: int, warm: NDArray | None = None) -> None:
        """Warm-start step ``k``'s QP (on the plan; with a computation delay it plans from drive
        sample ``k + delay``): for an MPC built with ``prime=False`` that will :meth:`take_over`
        a move at step ``k`` (``warm``: the running MPC's last solution, from which the solve
        starts)."""
        self._primed = self._prime(k, warm)
        if self._primed is not None:
            self.qp.warm(self._primed, self._primed_duals)

    def take_over(self, previous: MPCController) -> None:
        """Continue the move ``previous`` was running, on this MPC's model and reference: its
        record of measurements and commands, its counters and its last QP solution (a warm
        start, when the QPs are of the same size), then :meth:`retarget` to this reference."""
        self._measured = list(previous._measured)
        self._sent = list(previous._sent)
        self._k = previous._k
        self._u_prev = previous._u_prev
        if previous.delay != self.delay:
            raise ParameterError(f"an MPC with a {self.delay}-sample delay cannot take over from "
                                 f"one with {previous.delay}")
        self._in_flight = list(previous._in_flight)
        self.fallbacks, self.inaccurate = previous.fallbacks, previous.inaccurate
        self.rejected_samples = previous.rejected_samples
        self.outcomes = dict(previous.outcomes)
        self.solve_times, self.iterations = list(previous.solve_times), list(previous.iterations)
        self.max_slack = previous.max_slack.copy()
        if self._primed is not None:  # primed for this sample (prime_at): its solution starts it
            self._solution = self._primed.copy()
            self.qp.warm(self._primed, self._primed_duals)
        else:
            same = (previous._solution is not None and previous.qp.n_vars == self.qp.n_vars
                    and previous.qp.n_rows == self.qp.n_rows)
            self._solution = previous._solution.copy() if same else None
        self._fresh_warm = self._primed is not None
        self.retarget(self.reference)

    def retarget(self, reference: MPCReference) -> None:
        """Track another plan from the next sample on (a re-plan of the rest of the move,
        :mod:`mdfms_ctrl.control.replanning`): the filter is run again over every sample so far against
        the new reference, so its deviation is the plant's from the new plan's prediction."""
        if self.full_state or len(self._measured) != self._k or len(self._sent) != self._k:
            raise ParameterError("retarget needs the filtered MPC between two samples")
        x, z, du = np.zeros(self._n), 0.0, 0.0
        roll_off = self.design.roll_off_filter()
        for k, (measured, u) in enumerate(zip(self._measured, self._sent, strict=True)):
            x, z, du = self._predicted(self._corrected(x, measured, reference, k, roll_off), z,
                                       u, reference, k)
        self.reference = reference
        self._x, self._z, self._du_prev = x, z, du
        self._roll_off = roll_off

    def restart_integral(self) -> None:
        """Start the integral of the slider's deviation again from 0 (after :meth:`retarget`
        to a plan made from the state the move has reached: what the old plan's deviation wound
        up is not an offset the new plan has to hold)."""
        self._z = 0.0

    def step(self, t: float, measurement: Measurement) -> float:
        """One sample: estimate, solve the QP (or fall back), return the command in Hz."""
        started = time.perf_counter()
        x_post = self.estimate(measurement)
        u = self.command(x_post)
        self.advance(x_post, u)
        self.solve_times.append(time.perf_counter() - started)
        return u

    def _shifted_plan(self) -> float:
        """The previous plan's next correction (0 if there is none); the plan is shifted."""
        if self._plan is None or len(self._plan) < 2:
            return 0.0
        self._plan = np.append(self._plan[1:], 0.0)
        return float(self._plan[0])

    def stats(self) -> dict[str, Any]:
        """Solve-time percentiles, iterations, fallbacks, inaccurate solves, rejected sensor
        samples, the count of every solve outcome (OSQP's statuses and :data:`FAULTS`), largest
        slacks."""
        times = np.array(self.solve_times) if self.solve_times else np.zeros(1)
        return {
            "step_time_median_s": float(np.median(times)),
            "step_time_p99_s": float(np.percentile(times, 99)),
            "iterations_median": float(np.median(self.iterations)) if self.iterations else 0.0,
            "fallbacks": self.fallbacks,
            "inaccurate_solves": self.inaccurate,
            "rejected_samples": self.rejected_samples,
            "solver_outcomes": dict(sorted(self.outcomes.items())),
            "max_relative_violation": dict(zip(SOFT_KINDS, self.max_slack.tolist(), strict=True)),
        }
