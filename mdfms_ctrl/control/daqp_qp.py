"""The condensed MPC QP on DAQP, the dual active-set solver (Arnström, Bemporad and Axehill, "A
dual active-set solver for embedded quadratic programming using recursive LDL' updates", IEEE
Trans. Autom. Control 67 (2022) 4362-4369; MIT licence), as a second solver beside OSQP.

The QP is the one :class:`~mdfms_ctrl.control.mpc.CondensedMPC` builds, ``min 1/2 x' P x + q' x``
subject to ``l <= A x <= u``, its rows ``[box; rate; soft upper; soft lower; slack >= 0]``. DAQP
takes the box and the slacks' signs as simple bounds on the variables (they are the identity
rows) and the rest as general rows. It is set up once (``daqp.Model``: its factorisation and its
memory); each step updates ``q``, ``l`` and ``u`` only, and the working set of the last solve is
where the next one starts: the active set is carried between samples. An iteration bound
(``max_iter``) ends a solve without a solution, which the MPC then treats as OSQP's (the previous
plan, shifted). Outcomes are named ``DAQP_*`` after DAQP's exit flags.
"""

from __future__ import annotations

from typing import NamedTuple

import daqp
import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

__all__ = ["DAQP_INFINITY", "DAQP_OUTCOMES", "DaqpQP", "DaqpResult"]

DAQP_INFINITY = 1e30
"""DAQP's infinite bound (its ``DAQP_INF``)."""

DAQP_OUTCOMES = {1: "DAQP_SOLVED", 2: "DAQP_SOLVED_SOFT", -1: "DAQP_INFEASIBLE",
                 -2: "DAQP_CYCLING", -3: "DAQP_UNBOUNDED", -4: "DAQP_ITERATION_LIMIT",
                 -5: "DAQP_NONCONVEX", -6: "DAQP_OVERDETERMINED_START"}
"""DAQP's exit flags by name (docs: darnstrom.github.io/daqp/parameters)."""

SOLVED_FLAGS = (1, 2)


class DaqpResult(NamedTuple):
    """One solve: the primal and dual solutions (rows in the OSQP layout's order), the outcome's
    name, the iterations, and whether it is a solution."""

    x: NDArray[np.float64] | None
    y: NDArray[np.float64] | None
    status: str
    iterations: int
    solved: bool


class DaqpQP:
    """The condensed MPC QP set up once on a DAQP workspace (module docstring).

    Parameters
    ----------
    p_upper
        ``P``'s upper triangle (as OSQP is given it).
    a
        ``A``, dense, rows in the OSQP layout.
    simple
        Per variable, the row of ``A`` that is its simple bound (an identity row).
    max_iter
        The iteration bound of a solve.
    """

    def __init__(self, p_upper: sp.spmatrix, a: NDArray[np.float64], simple: NDArray[np.int_],
                 *, max_iter: int) -> None:
        upper = sp.csc_matrix(p_upper).toarray()
        self._h = upper + np.triu(upper, 1).T
        self._simple = np.asarray(simple, dtype=int)
        general = np.setdiff1d(np.arange(a.shape[0]), self._simple)
        self._general = general
        self._a_general = np.ascontiguousarray(a[general])
        self._order = np.concatenate([self._simple, general])  # DAQP's rows in A's numbering
        self._max_iter = max_iter
        self._model: daqp.Model | None = None
        self._q = np.zeros(a.shape[1])
        self._l = np.zeros(a.shape[0])
        self._u = np.zeros(a.shape[0])

    @property
    def hessian(self) -> NDArray[np.float64]:
        """``P``, full and dense, as DAQP is given it (the C export writes it)."""
        return self._h

    @property
    def general_rows(self) -> NDArray[np.float64]:
        """The rows of ``A`` that are not simple bounds, in DAQP's order."""
        return self._a_general

    @property
    def order(self) -> NDArray[np.int_]:
        """DAQP's rows in ``A``'s numbering: the simple bounds first, then the general rows."""
        return self._order

    def _bounds(self) -> tuple[NDArray, NDArray]:
        """``(upper, lower)`` in DAQP's order, infinite ones at :data:`DAQP_INFINITY`."""
        lower = np.minimum(np.maximum(self._l.take(self._order), -DAQP_INFINITY), DAQP_INFINITY)
        upper = np.minimum(np.maximum(self._u.take(self._order), -DAQP_INFINITY), DAQP_INFINITY)
        return upper, lower

    def update(self, q: NDArray, lower: NDArray, upper: NDArray) -> None:
        """This step's ``q``, ``l`` and ``u`` (in the OSQP layout's row order)."""
        self._q[:], self._l[:], self._u[:] = q, lower, upper
        if self._model is not None:
            bupper, blower = self._bounds()
            self._model.update(f=self._q, bupper=bupper, blower=blower)

    def restart(self) -> None:
        """A fresh workspace at the next solve: no working set carried over."""
        self._model = None

    def set_max_iter(self, max_iter: int) -> None:
        """The iteration bound of the next solves."""
        self._max_iter = max_iter
        if self._model is not None:
            self._model.settings = {"iter_limit": int(max_iter)}

    def solve(self) -> DaqpResult:
        """Solve from the working set of the last solve (a fresh workspace: from none)."""
        if self._model is None:
            bupper, blower = self._bounds()
            self._model = daqp.Model()
            self._model.setup(self._h, self._q.copy(), self._a_general, bupper, blower)
            self._model.settings = {"iter_limit": int(self._max_iter)}
        x, _, flag, info = self._model.solve()
        flag = int(flag)
        status = DAQP_OUTCOMES.get(flag, f"DAQP_EXIT_{flag}")
        iterations = int(info.get("iterations", 0)) if isinstance(info, dict) else 0
        if flag not in SOLVED_FLAGS:
            return DaqpResult(None, None, status, iterations, False)
        duals = np.zeros(len(self._order))
        lam = np.asarray(info.get("lam", np.zeros(len(self._order))), dtype=float)
        duals[self._order] = lam[:len(self._order)]
        return DaqpResult(np.array(x, dtype=float), duals, status, iterations, True)
