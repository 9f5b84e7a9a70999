"""Two other formulations of the MPC's QP, for tests and benchmarks (never in the control loop).

- :class:`TextbookSparseMPC`: the layout of OSQP's documentation MPC example: states and inputs
  stacked as variables, the dynamics as equality constraints, and the vectors rebuilt with
  ``np.hstack`` every step.
- :class:`CvxpyMPC`: the same problem written plainly in cvxpy with ``Parameter`` objects: the readable
  statement of what :class:`~mdfms_ctrl.control.mpc.CondensedMPC` solves.
- :class:`ProxsuiteMPC`: the condensed QP itself on proxsuite's dense ProxQP (an augmented-Lagrangian
  interior solver), warm-started from its previous result: a third solver beside OSQP and DAQP for
  the benchmarks.

Both take a :class:`~mdfms_ctrl.control.mpc.CondensedMPC` and read its model, weights and constraint
rows, so
the three state one QP: same variables' meaning (the corrections ``du`` and one slack per soft kind),
same cost up to a constant, same constraints.
"""

from __future__ import annotations

import cvxpy as cp
import numpy as np
import osqp
import scipy.sparse as sp
from numpy.typing import NDArray

from .mpc import SOFT_KINDS, CondensedMPC, MPCReference

__all__ = ["CvxpyMPC", "ProxsuiteMPC", "TextbookSparseMPC"]


def _input_offsets(mpc: CondensedMPC, ref: MPCReference, k: int, u_prev: float
                   ) -> tuple[NDArray, NDArray]:
    last = len(ref.feedforward) - 1
    u_ff = ref.feedforward[np.minimum(k + np.arange(mpc.n), last)]
    offset = u_ff - np.concatenate([[u_prev], u_ff[:-1]])
    return u_ff, offset


class TextbookSparseMPC:
    """The QP in the sparse layout of OSQP's MPC example: ``z = [x_0..x_N, du_0..du_{N-1}, s]``."""

    def __init__(self, mpc: CondensedMPC) -> None:
        self.mpc = mpc
        d, st = mpc.design, mpc.settings
        a, b = d.augmented_a, d.augmented_b
        nx, n = mpc.nx, mpc.n
        ns = len(SOFT_KINDS)
        f = mpc.cost_factor
        q_stage = sp.csc_matrix(d.state_weight * f)
        q_final = sp.csc_matrix(d.riccati * f)
        diff = sp.eye(n) - sp.eye(n, k=-1)
        r_block = d.input_weight * f * sp.eye(n) + st.rate_weight * f * (diff.T @ diff)
        self.P = 2 * sp.block_diag([sp.kron(sp.eye(n), q_stage), q_final, r_block,
                                    1e-6 * sp.eye(ns)], format="csc")
        ax = sp.kron(sp.eye(n + 1), -sp.eye(nx)) + sp.kron(sp.eye(n + 1, k=-1), a)
        bu = sp.kron(sp.vstack([sp.csc_matrix((1, n)), sp.eye(n)]), b)
        a_eq = sp.hstack([ax, bu, sp.csc_matrix(((n + 1) * nx, ns))])
        rows = []
        for _kind, step, coeff, du_coeff in mpc.soft_rows:
            row = np.zeros((n + 1) * nx + n + ns)
            for j, c in coeff.items():
                row[j * nx:(j + 1) * nx] += c
            row[(n + 1) * nx + step] += du_coeff
            rows.append(row)
        soft = np.array(rows)
        slack = np.zeros((len(rows), (n + 1) * nx + n + ns))
        for i, (kind, *_rest) in enumerate(mpc.soft_rows):
            slack[i, (n + 1) * nx + n + kind] = mpc.soft_scale[i]
        box = sp.hstack([sp.csc_matrix((n, (n + 1) * nx)), sp.eye(n), sp.csc_matrix((n, ns))])
        rate = sp.hstack([sp.csc_matrix((n, (n + 1) * nx)), diff, sp.csc_matrix((n, ns))])
        slack_rows = sp.hstack([sp.csc_matrix((ns, (n + 1) * nx + n)), sp.eye(ns)])
        self.A = sp.vstack([a_eq, box, rate, sp.csc_matrix(soft - slack), sp.csc_matrix(soft + slack),
                            slack_rows], format="csc")
        self.n_soft = len(rows)
        self.solver = osqp.OSQP()
        self.solver.setup(self.P, np.zeros(self.P.shape[0]), self.A, -np.ones(self.A.shape[0]),
                          np.ones(self.A.shape[0]), verbose=False, eps_abs=st.eps_abs,
                          eps_rel=st.eps_rel, max_iter=st.max_iter, rho=st.rho_admm,
                          polishing=st.polish, check_termination=st.check_termination,
                          warm_starting=True, scaling=st.scaling,
                          adaptive_rho_interval=st.adaptive_rho_interval)

    def step(self, x0: NDArray, du_prev: float, u_prev: float, ref: MPCReference, k: int
             ) -> tuple[int, NDArray]:
        """Rebuild ``q``, ``l``, ``u`` (as the OSQP example does), solve; (status, dU)."""
        mpc, lim = self.mpc, self.mpc.limits
        nx, n, ns = mpc.nx, mpc.n, len(SOFT_KINDS)
        f = mpc.cost_factor
        q = np.hstack([np.zeros((n + 1) * nx), np.zeros(n), np.full(ns, mpc.settings.soft_penalty * f)])
        q[(n + 1) * nx] -= 2 * mpc.settings.rate_weight * f * du_prev
        u_ff, offset = _input_offsets(mpc, ref, k, u_prev)
        step = lim.max_rate * mpc.design.dt
        c_ref = mpc.soft_reference(ref, k)
        l_eq = np.hstack([-x0, np.zeros(n * nx)])
        lower = np.hstack([l_eq, -lim.max_frequency - u_ff, -step - offset,
                           np.full(self.n_soft, -np.inf), mpc.soft_lower - c_ref, np.zeros(ns)])
        upper = np.hstack([l_eq, lim.max_frequency - u_ff, step - offset, mpc.soft_upper - c_ref,
                           np.full(self.n_soft, np.inf), np.full(ns, np.inf)])
        self.solver.update(q=q, l=lower, u=upper)
        result = self.solver.solve(raise_error=False)
        start = (n + 1) * nx
        return int(result.info.status_val), result.x[start:start + n]


class CvxpyMPC:
    """The QP in cvxpy, with Parameters for everything that changes from step to step."""

    def __init__(self, mpc: CondensedMPC, *, solver: str = "OSQP") -> None:
        self.mpc = mpc
        d, st = mpc.design, mpc.settings
        a, b = d.augmented_a, d.augmented_b[:, 0]
        nx, n, ns = mpc.nx, mpc.n, len(SOFT_KINDS)
        f = mpc.cost_factor
        self.x0 = cp.Parameter(nx)
        self.du_prev = cp.Parameter()
        self.box_low, self.box_high = cp.Parameter(n), cp.Parameter(n)
        self.rate_low, self.rate_high = cp.Parameter(n), cp.Parameter(n)
        self.soft_ref = cp.Parameter(len(mpc.soft_rows))
        x = cp.Variable((nx, n + 1))
        du = cp.Variable(n)
        s = cp.Variable(ns)
        cost = 0
        q_half = _psd_sqrt(d.state_weight * f)
        p_half = _psd_sqrt(d.riccati * f)
        for j in range(1, n):
            cost += cp.sum_squares(q_half @ x[:, j])
        cost += cp.sum_squares(p_half @ x[:, n])
        cost += d.input_weight * f * cp.sum_squares(du)
        rate = cp.hstack([du[0] - self.du_prev, du[1:] - du[:-1]])
        cost += st.rate_weight * f * cp.sum_squares(rate)
        cost += st.soft_penalty * f * cp.sum(s) + 1e-6 * cp.sum_squares(s)
        constraints = [x[:, 0] == self.x0]
        constraints += [x[:, j + 1] == a @ x[:, j] + b * du[j] for j in range(n)]
        constraints += [du >= self.box_low, du <= self.box_high]
        constraints += [cp.hstack([du[0], du[1:] - du[:-1]]) >= self.rate_low,
                        cp.hstack([du[0], du[1:] - du[:-1]]) <= self.rate_high]
        constraints += [s >= 0]
        for i, (kind, step, coeff, du_coeff) in enumerate(mpc.soft_rows):
            value = self.soft_ref[i] + sum(c @ x[:, j] for j, c in coeff.items())
            if du_coeff:
                value = value + du_coeff * du[step]
            margin = mpc.soft_scale[i] * s[kind]
            constraints += [value <= mpc.soft_upper[i] + margin,
                            value >= mpc.soft_lower[i] - margin]
        self.du, self.slack = du, s
        self.problem = cp.Problem(cp.Minimize(cost), constraints)
        self.solver = solver
        self.settings = dict(eps_abs=st.eps_abs, eps_rel=st.eps_rel, max_iter=st.max_iter,
                             polishing=st.polish) if solver == "OSQP" else {}

    def step(self, x0: NDArray, du_prev: float, u_prev: float, ref: MPCReference, k: int
             ) -> tuple[str, NDArray]:
        """Set the parameters, solve; (cvxpy status, dU)."""
        mpc, lim = self.mpc, self.mpc.limits
        u_ff, offset = _input_offsets(mpc, ref, k, u_prev)
        step = lim.max_rate * mpc.design.dt
        self.x0.value = x0
        self.du_prev.value = du_prev
        self.box_low.value = -lim.max_frequency - u_ff
        self.box_high.value = lim.max_frequency - u_ff
        self.rate_low.value = -step - offset
        self.rate_high.value = step - offset
        self.soft_ref.value = mpc.soft_reference(ref, k)
        self.problem.solve(solver=self.solver, warm_start=True, **self.settings)
        return str(self.problem.status), np.asarray(self.du.value)


def _psd_sqrt(m: NDArray) -> NDArray:
    """A square root ``R`` with ``R^T R = m`` of a symmetric PSD matrix."""
    values, vectors = np.linalg.eigh(0.5 * (m + m.T))
    return (vectors * np.sqrt(np.clip(values, 0, None))).T


PROXSUITE_INFINITY = 1e20
"""The bound proxsuite is given for an infinite one."""


class ProxsuiteMPC:
    """The condensed QP of a :class:`~mdfms_ctrl.control.mpc.CondensedMPC` on proxsuite's dense
    ProxQP: the same ``P``, ``A`` and each step's ``q``, ``l``, ``u``, its tolerances the MPC's,
    warm-started from the previous result."""

    def __init__(self, mpc: CondensedMPC) -> None:
        import proxsuite

        self.mpc = mpc
        p, a = mpc.matrices
        upper = p.toarray()
        hessian = upper + np.triu(upper, 1).T
        dense = a.toarray()
        self.qp = proxsuite.proxqp.dense.QP(mpc.n_vars, 0, dense.shape[0])
        self.qp.settings.eps_abs = mpc.settings.eps_abs
        self.qp.settings.eps_rel = mpc.settings.eps_rel
        self.qp.settings.max_iter = mpc.settings.max_iter
        self.qp.settings.initial_guess = (
            proxsuite.proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT)
        self._hessian, self._c = hessian, dense
        self._ready = False

    def step(self, x0: NDArray, du_prev: float, u_prev: float, ref: MPCReference, k: int
             ) -> tuple[str, NDArray]:
        """The MPC's vectors at sample ``k``, solved; (proxsuite's status, dU)."""
        q, lower, upper = self.mpc.qp_vectors(x0, du_prev, u_prev, ref, k)
        lower = np.clip(lower, -PROXSUITE_INFINITY, PROXSUITE_INFINITY)
        upper = np.clip(upper, -PROXSUITE_INFINITY, PROXSUITE_INFINITY)
        if not self._ready:
            self.qp.init(self._hessian, q, None, None, self._c, lower, upper)
            self._ready = True
        else:
            self.qp.update(g=q, l=lower, u=upper)
        self.qp.solve()
        return str(self.qp.results.info.status), np.array(self.qp.results.x[: self.mpc.n])
