"""Quadratic programs (and second-order cones) to high accuracy, with Clarabel (interior point).

Two kinds of problem are solved here: the planner's long-horizon QPs (one whole move, solved once,
where an interior-point method converges in tens of iterations and ADMM, OSQP, needs hundreds of
thousands: docs/notes, note 7), and the first QP of each MPC, whose exact optimum and duals
warm-start OSQP (a cold OSQP solve of it took 1,500 iterations and stopped at the size of the
answer away from it: docs/notes, note 17).

The problem is OSQP's form, ``min 1/2 x'Px + q'x`` subject to ``lower <= A x <= upper``, plus
optional second-order cones; the duals come back in OSQP's convention (``P x + q + A' y = 0``,
``y > 0`` where the upper bound holds, ``y < 0`` at the lower), ready for ``OSQP.warm_start``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import clarabel
import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

__all__ = ["QPSolution", "solve_qp"]

CERTAIN = frozenset({"Solved", "PrimalInfeasible", "DualInfeasible"})
"""Clarabel's outcomes taken from a solve without iterative refinement (any other: solved again
with it)."""


RETRY_EQUILIBRATION = 50
"""Clarabel's equilibration passes on a second attempt (the first takes its default, 10)."""


class QPSolution(NamedTuple):
    """A solution of :func:`solve_qp`.

    Attributes
    ----------
    x
        The primal solution, or None when there is none (infeasible, or the solver failed).
    duals
        The multipliers of the rows of ``A`` in OSQP's convention, or None with ``x``.
    full_accuracy
        False when Clarabel stopped "almost solved", at its reduced tolerances (about 1e-4).
    """

    x: NDArray | None
    duals: NDArray | None
    full_accuracy: bool


def solve_qp(p: sp.spmatrix, q: NDArray, a: sp.spmatrix, lower: NDArray, upper: NDArray,
             cones: Sequence[sp.spmatrix] = (), offsets: Sequence[NDArray] = ()) -> QPSolution:
    """``min 1/2 x'Px + q'x`` s.t. ``lower <= A x <= upper`` and every ``G x + h`` of ``cones``
    and ``offsets`` (``h = 0`` without) in the second-order cone (first entry >= the norm of the
    rest). ``P`` may be full or its upper triangle; infinite bounds are left out.
    """
    lower, upper = np.asarray(lower, dtype=float), np.asarray(upper, dtype=float)
    a = sp.csr_matrix(a)
    equal = lower == upper
    finite_upper = ~equal & np.isfinite(upper)
    finite_lower = ~equal & np.isfinite(lower)
    # the equalities, the upper bounds and the negated lower bounds, picked in one indexing
    order = np.concatenate([np.flatnonzero(equal), np.flatnonzero(finite_upper),
                            np.flatnonzero(finite_lower)])
    sign = np.ones(len(order))
    sign[len(order) - int(finite_lower.sum()):] = -1.0
    picked = a[order]
    picked.data *= np.repeat(sign, np.diff(picked.indptr))
    a_cone = sp.vstack([picked, *(-g for g in cones)], format="csc") if cones else picked.tocsc()
    b_cone = np.concatenate([upper[equal], upper[finite_upper], -lower[finite_lower],
                             *(offsets or [np.zeros(g.shape[0]) for g in cones])])
    kinds = [clarabel.ZeroConeT(int(equal.sum())),
             clarabel.NonnegativeConeT(int(finite_upper.sum() + finite_lower.sum()))]
    kinds += [clarabel.SecondOrderConeT(g.shape[0]) for g in cones]
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    # the default 10 equilibration passes first (50 took 6 of a planning QP's 13 ms of set-up,
    # which holds the GIL: docs/notes, note 21); with a lead screw the rows' scales differ by
    # orders of magnitude and 10 may stop with a numerical error: the second attempt below
    # takes 50 (measured)
    # one thread: with Clarabel's default (all cores) a robust plan's solve took 3 times as long on
    # 2 cores (measured, docs/notes, note 11); shorter steps than the default 0.99 keep the
    # cones' solves from stopping "almost solved" short of the answer (measured)
    settings.max_threads = 1
    if cones:
        settings.max_step_fraction = 0.95
    # first without iterative refinement of the KKT solves (half the time on a planning QP, the
    # same plans to the solver's accuracy: docs/notes, note 17); Clarabel's termination tests
    # the iterate's own residuals, so a "Solved" or an infeasibility certificate holds without
    # it, and any other outcome is solved again with the refinement (the default)
    settings.iterative_refinement_enable = False
    upper_p = sp.triu(p, format="csc")
    solution = clarabel.DefaultSolver(upper_p, q, a_cone, b_cone, kinds, settings).solve()
    status = str(solution.status)
    if status not in CERTAIN:
        settings.iterative_refinement_enable = True
        settings.equilibrate_max_iter = RETRY_EQUILIBRATION
        solution = clarabel.DefaultSolver(upper_p, q, a_cone, b_cone, kinds, settings).solve()
        status = str(solution.status)
    x = np.asarray(solution.x)
    if not np.all(np.isfinite(x)) or status not in ("Solved", "AlmostSolved"):
        return QPSolution(None, None, False)
    z = np.asarray(solution.z)
    n_equal, n_upper, n_lower = int(equal.sum()), int(finite_upper.sum()), int(finite_lower.sum())
    duals = np.zeros(len(lower))
    duals[equal] = z[:n_equal]
    duals[finite_upper] += z[n_equal:n_equal + n_upper]
    duals[finite_lower] -= z[n_equal + n_upper:n_equal + n_upper + n_lower]
    return QPSolution(x, duals, status == "Solved")
