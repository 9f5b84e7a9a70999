"""The robust plan's problem in the slider's accelerations, solved by a dense interior-point method.

:func:`~mdfms_ctrl.control.planner.plan_fixed_duration` with a band of arms states the robust plan in the
sparse layout (every state a variable) and hands it to Clarabel; its cones, one per arm and mode
and each dense in the commands, made every iteration cost 40 ms and a cold ``robust-plan`` design
12-26 s (docs/notes, note 19). This module states the same problem in the condensed
form and in the variables that make the drive's limits simple (docs/notes, note 19, derives it):

- the variables are the slider's accelerations ``a_j = r (omega_{j+1} - omega_j) / dt`` (from rest,
  ``a = T u`` with ``T`` the drive's lower-triangular Toeplitz matrix from the command ``u``;
  ``T`` is invertible, its first entry the command's immediate effect on the speed), in units of
  ``a_max``; then ``|a_j| <= a_max`` is a box, the speed ``r omega_j = dt sum_{i<j} a_i`` a cumulative
  sum, the arrival at rest ``sum a = 0``, and the arrival at ``distance`` one dense row;
- the band's cones ``(t_ki, g_ki a) in Q^3`` (``t_ki`` arm ``k``'s mode ``i``'s residual in tolerances,
  ``g_ki`` its two end coordinates per unit acceleration), each arm's ``sum_i t_ki <= w``, and
  ``w >= 1`` with the cost :data:`BAND_PENALTY` ``w``: an exact penalty, so a duration the band
  allows has ``w = 1`` (the plan of the sparse form) and one too short still has a plan, the one
  with the smallest worst residual, which the minimum-time search's secant uses;
- the cost is the sparse form's: the nominal arm's end energy and the smoothing of the commands.

The limits the planned moves stay far from (the command's range and rate, the slip, the stroke,
the tip bound) are checked on the solution, as :func:`~mdfms_ctrl.control.lazy_rows.solve_lazily` does; a
solution that breaks one, or a solve that fails, returns None and the caller solves the sparse
form instead.

The interior-point method is the primal-dual path-following method with Nesterov-Todd scaling and
Mehrotra's predictor-corrector of CVXOPT's ``coneqp`` (Vandenberghe, "The CVXOPT linear and quadratic
cone program solvers", 2010), with its KKT system reduced by hand to the accelerations and ``w``:
one dense Cholesky factorisation of order ``M + 1`` an iteration, the cones' part a rank-``2K``
update formed by one BLAS ``syrk``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import scipy.linalg as la
from numpy.typing import NDArray

from ..errors import ParameterError
from ..model.plant import CoupledModel, impulse_response, linear_model

__all__ = ["BAND_PENALTY", "BandProblem", "ConeSolution", "impulse_response", "solve_band_qp"]

BAND_PENALTY = 1.0
"""Cost of the band's worst residual ``w`` (in tolerances, ``w >= 1``): larger than the multiplier
of any arm's bound at the sparse form's optimum (at most 1e-3 on the seed's plans), so a duration
the band allows has ``w = 1``."""

FEASIBILITY = 1e-9
"""The interior-point method's tolerance on the primal (scaled) and dual residuals."""

SHORT_FEASIBILITY = 1e-7
"""The residuals at which a duration may be found too short (``stop_above``)."""

GAP = 1e-7
"""The relative duality gap at which it stops (the seed's robust plans reach it in 25-30
iterations; near 1e-9 the scaling spans beyond double precision and the residuals grow)."""

LAST_GAP = 5e-5
"""The relative gap of the last feasible iterate accepted when the method stops short of
:data:`GAP` (the plan's residual then holds to 1e-5 of the tolerance)."""

MAX_ITERATIONS = 80
"""Iterations before the method gives up (the seed's robust plans: 20-35)."""

REFINEMENTS = 3
"""Iterative refinements of a KKT solve at most (each until the system's residual is 1e-13 of
its right-hand side)."""

REFINE_BELOW = 1e-3
"""The relative gap below which the KKT solves are refined (above it one solve is accurate
enough: the same iterations without, measured)."""

STEP_FRACTION = 0.99
"""The fraction of the step to the cones' boundary that is taken."""


@dataclass(frozen=True)
class ConeSolution:
    """A solution of :func:`solve_band_qp`: ``a`` (M, scaled accelerations), ``t`` (the cones'
    amplitudes), ``w`` (the worst arm's sum) and the iterations taken."""

    a: NDArray[np.float64]
    t: NDArray[np.float64]
    w: float
    iterations: int


def _soc_scaling(s: NDArray, z: NDArray) -> tuple[NDArray, NDArray, NDArray]:
    """Nesterov-Todd scaling of 3-cones, row by row: ``W`` (n, 3, 3), ``W^-2`` (n, 3, 3) and
    ``lambda = W z = W^-1 s`` (n, 3) (CVXOPT's ``compute_scaling``)."""
    s_norm = np.sqrt(np.maximum(_soc_det(s), 1e-300))
    z_norm = np.sqrt(np.maximum(_soc_det(z), 1e-300))
    s_bar, z_bar = s / s_norm[:, None], z / z_norm[:, None]
    gamma = np.sqrt(np.maximum((1 + np.sum(s_bar * z_bar, axis=1)) / 2, 1e-300))
    w_bar = np.column_stack([s_bar[:, 0] + z_bar[:, 0], s_bar[:, 1:] - z_bar[:, 1:]])
    w_bar /= 2 * gamma[:, None]
    beta = np.sqrt(s_norm / z_norm)
    v = w_bar[:, 1:]
    scaling = np.empty((len(s), 3, 3))
    scaling[:, 0, 0] = w_bar[:, 0]
    scaling[:, 0, 1:] = v
    scaling[:, 1:, 0] = v
    scaling[:, 1:, 1:] = (np.eye(2)[None] + v[:, :, None] * v[:, None, :]
                          / (1 + w_bar[:, 0])[:, None, None])
    scaling *= beta[:, None, None]
    jw = w_bar * np.array([1.0, -1.0, -1.0])
    inverse_square = 2 * jw[:, :, None] * jw[:, None, :] - np.diag([1.0, -1.0, -1.0])[None]
    inverse_square /= (beta**2)[:, None, None]
    lam = np.einsum("nij,nj->ni", scaling, z)
    return scaling, inverse_square, lam


def _soc_det(x: NDArray) -> NDArray:
    """``x_0^2 - |x_1|^2`` of 3-cone rows, as ``(x_0 - |x_1|)(x_0 + |x_1|)`` (no cancellation
    near the boundary)."""
    norm = np.hypot(x[:, 1], x[:, 2])
    return (x[:, 0] - norm) * (x[:, 0] + norm)


def _soc_product(u: NDArray, v: NDArray) -> NDArray:
    """The Jordan product ``u o v`` of 3-cone rows."""
    return np.column_stack([np.sum(u * v, axis=1), u[:, :1] * v[:, 1:] + v[:, :1] * u[:, 1:]])


def _soc_divide(lam: NDArray, r: NDArray) -> NDArray:
    """``x`` with ``lam o x = r`` (3-cone rows, ``lam`` inside the cone)."""
    det = _soc_det(lam)
    x0 = (lam[:, 0] * r[:, 0] - np.sum(lam[:, 1:] * r[:, 1:], axis=1)) / det
    return np.column_stack([x0, (r[:, 1:] - x0[:, None] * lam[:, 1:]) / lam[:, :1]])


def _soc_step(x: NDArray, d: NDArray) -> float:
    """The largest step ``alpha`` (inf if any) with every ``x + alpha d`` in the 3-cone."""
    a = d[:, 0] ** 2 - np.sum(d[:, 1:] ** 2, axis=1)
    b = 2 * (x[:, 0] * d[:, 0] - np.sum(x[:, 1:] * d[:, 1:], axis=1))
    c = _soc_det(x)
    disc = b * b - 4 * a * c
    root = np.sqrt(np.maximum(disc, 0.0))
    with np.errstate(divide="ignore", invalid="ignore"):
        # the smallest positive root of a alpha^2 + b alpha + c (c > 0), in the stable form
        first = np.where(b < 0, 2 * c / (-b + root), (-b - root) / (2 * a))
        second = np.where(b < 0, (-b + root) / (2 * a), 2 * c / (-b - root))
    candidates = np.where(np.isfinite(first) & (first > 0), first, np.inf)
    candidates = np.minimum(candidates, np.where(np.isfinite(second) & (second > 0), second,
                                                 np.inf))
    crosses = (disc >= 0) & ((a < 0) | (b < 0))
    return float(np.min(np.where(crosses, candidates, np.inf), initial=np.inf))


def _lp_step(x: NDArray, d: NDArray) -> float:
    """The largest step with every ``x + alpha d >= 0`` (inf if any)."""
    falling = d < 0
    return float(np.min(-x[falling] / d[falling], initial=np.inf))


@dataclass(frozen=True)
class _Layout:
    """The inequalities of :func:`solve_band_qp` as one vector ``s = h - G x``: the box
    ``1 -+ a`` (2M), the speeds ``1 -+ c L a`` (2M), the dense rows ``bound -+ D a`` (2R), each arm's
    ``w - sum_i t_ki`` (K), ``w - 1`` (1), then the cones ``(t_ki, g_ki a)`` (3 each)."""

    m: int
    rows: int
    arms: int
    cones: int

    @property
    def lp(self) -> int:
        return 4 * self.m + 2 * self.rows + self.arms + 1


def solve_band_qp(p: NDArray, speed_gain: float, equalities: NDArray, targets: NDArray,
                  dense_rows: NDArray, dense_bounds: NDArray, cone_rows: NDArray,
                  arm_of_cone: NDArray, *, penalty: float = BAND_PENALTY,
                  stop_above: float | None = None) -> ConeSolution | None:
    """Solve ``min 1/2 a'Pa + penalty w`` over the scaled accelerations ``a`` (M), the cones'
    amplitudes ``t`` (C) and ``w`` subject to

    - ``E a = targets`` (``equalities``, (2, M)), ``|a| <= 1``,
      ``|speed_gain * cumsum(a)| <= 1`` (the speed after each sample), ``|D a| <= dense_bounds``;
    - ``||cone_rows[c] @ a|| <= t_c`` (``cone_rows`` (C, 2, M)),
      ``sum_{c in arm k} t_c <= w`` (``arm_of_cone``: each cone's arm, 0..K-1, in order), ``w >= 1``.

    ``stop_above``: stop as soon as the optimum's ``w`` is shown to exceed it (a duration too
    short: its ``w`` is then known to the duality gap, enough for the search's secant).

    Returns None when the method does not converge in :data:`MAX_ITERATIONS` (an iterate that
    leaves double precision, overflowing near the boundary of a cone, ends it too: the warnings
    NumPy would print for it are silenced, and no such iterate is returned)."""
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        solution = _solve(p, speed_gain, equalities, targets, dense_rows, dense_bounds,
                          cone_rows, arm_of_cone, penalty, stop_above)
    if solution is None or not (np.all(np.isfinite(solution.a)) and np.all(np.isfinite(solution.t))
                                and math.isfinite(solution.w)):
        return None
    return solution


def _solve(p: NDArray, speed_gain: float, equalities: NDArray, targets: NDArray,
           dense_rows: NDArray, dense_bounds: NDArray, cone_rows: NDArray, arm_of_cone: NDArray,
           penalty: float, stop_above: float | None) -> ConeSolution | None:
    """:func:`solve_band_qp`'s method."""
    m = p.shape[0]
    n_cone = cone_rows.shape[0]
    arms = int(arm_of_cone[-1]) + 1 if n_cone else 0
    layout = _Layout(m=m, rows=dense_rows.shape[0], arms=arms, cones=n_cone)
    arm_start = np.searchsorted(arm_of_cone, np.arange(arms))
    g_flat = cone_rows.reshape(2 * n_cone, m)
    h = np.concatenate([np.ones(4 * m), np.tile(dense_bounds, 2), np.zeros(arms), [-1.0],
                        np.zeros(3 * n_cone)])

    def cumsum_t(y: NDArray) -> NDArray:  # L' y: suffix sums
        return np.cumsum(y[::-1])[::-1]

    def g_times(a: NDArray, t: NDArray, w: float) -> NDArray:
        """``G x`` (so that ``s = h - G x``)."""
        speed = speed_gain * np.cumsum(a)
        dense = dense_rows @ a
        sums = np.add.reduceat(t, arm_start) if arms else np.zeros(0)
        cone = np.empty((n_cone, 3))
        cone[:, 0] = -t
        cone[:, 1:] = -(g_flat @ a).reshape(n_cone, 2)
        return np.concatenate([a, -a, speed, -speed, dense, -dense, sums - w, [-w],
                               cone.ravel()])

    def g_transpose(y: NDArray) -> tuple[NDArray, NDArray, float]:
        """``G' y`` as its ``a``, ``t`` and ``w`` parts."""
        i = 0
        box = y[i:i + m] - y[i + m:i + 2 * m]
        i += 2 * m
        speed = speed_gain * cumsum_t(y[i:i + m] - y[i + m:i + 2 * m])
        i += 2 * m
        r = layout.rows
        dense = dense_rows.T @ (y[i:i + r] - y[i + r:i + 2 * r])
        i += 2 * r
        sums = y[i:i + arms]
        i += arms
        w_part = -float(np.sum(sums)) - float(y[i])
        i += 1
        cone = y[i:].reshape(n_cone, 3)
        a_part = box + speed + dense - g_flat.T @ cone[:, 1:].ravel()
        t_part = sums[arm_of_cone] - cone[:, 0] if n_cone else np.zeros(0)
        return a_part, t_part, w_part

    later = np.maximum.outer(np.arange(m), np.arange(m))  # max(i, j)
    diagonal = np.diag_indices(m)
    e_full = np.hstack([equalities, np.zeros((equalities.shape[0], 1))])
    lp = layout.lp
    e_vector = np.concatenate([np.ones(lp), np.tile([1.0, 0.0, 0.0], n_cone)])

    def factor(d_lp: NDArray, v_cone: NDArray):
        """The reduced KKT matrix's factorisation for the LP weights ``d_lp = z/s`` and the
        cones' ``W^-2`` (docs/notes, note 19), and a solver of the full KKT system."""
        i = 0
        d_box = d_lp[i:i + m] + d_lp[i + m:i + 2 * m]
        i += 2 * m
        d_speed = d_lp[i:i + m] + d_lp[i + m:i + 2 * m]
        i += 2 * m
        r = layout.rows
        d_dense = d_lp[i:i + r] + d_lp[i + r:i + 2 * r]
        i += 2 * r
        d_sum = d_lp[i:i + arms]
        d_w = float(d_lp[i + arms])
        big = np.empty((m + 1, m + 1))  # the reduced matrix over (a, w); k its a-block
        k = big[:m, :m]
        k[...] = p
        k[diagonal] += d_box
        # L' diag(d) L: entry (i, j) is the sum of d over rows >= max(i, j)
        suffix = cumsum_t(d_speed) * speed_gain**2
        k += suffix[later]
        if r:
            k += (dense_rows.T * d_dense) @ dense_rows
        v_tt = v_cone[:, 0, 0]
        v_xt = v_cone[:, 1:, 0]
        schur = v_cone[:, 1:, 1:] - v_xt[:, :, None] * v_xt[:, None, :] / v_tt[:, None, None]
        # schur = L L' (2 x 2, positive semidefinite); the cones' part is sum_c g_c' schur_c g_c
        l00 = np.sqrt(np.maximum(schur[:, 0, 0], 0.0))
        l10 = np.where(l00 > 0, schur[:, 1, 0] / np.where(l00 > 0, l00, 1.0), 0.0)
        l11 = np.sqrt(np.maximum(schur[:, 1, 1] - l10**2, 0.0))
        g0, g1 = cone_rows[:, 0], cone_rows[:, 1]
        c_at = g0 * v_xt[:, :1] + g1 * v_xt[:, 1:]  # the a-t block's columns
        inv_tt = 1.0 / v_tt
        tau = np.add.reduceat(inv_tt, arm_start) if arms else np.zeros(0)
        y_arm = np.add.reduceat(c_at * inv_tt[:, None], arm_start, axis=0) if arms else \
            np.zeros((0, m))
        beta = d_sum / (1 + d_sum * tau)
        # the rank-(2C + K) update sum_c g_c' schur_c g_c + sum_k beta_k y_k y_k' as one syrk of
        # its rows: L_c' g_c per cone, sqrt(beta_k) y_k per arm
        rows = np.empty((2 * n_cone + arms, m))
        np.multiply(l00[:, None], g0, out=rows[:n_cone])
        rows[:n_cone] += l10[:, None] * g1
        np.multiply(l11[:, None], g1, out=rows[n_cone:2 * n_cone])
        np.multiply(np.sqrt(beta)[:, None], y_arm, out=rows[2 * n_cone:])
        if len(rows):
            # (its lower triangle, from the rows' transpose in Fortran order, no copy: the
            # Cholesky factorisation reads no other triangle)
            k += la.blas.dsyrk(1.0, rows.T, trans=0, lower=True)
        big[:m, m] = big[m, :m] = y_arm.T @ (d_sum / (1 + d_sum * tau))
        big[m, m] = d_w + float(np.sum(d_sum / (1 + d_sum * tau)))
        chol = la.cho_factor(big, lower=True, overwrite_a=True, check_finite=False)
        k_inv_e = la.cho_solve(chol, e_full.T, check_finite=False)
        schur_e = la.cho_factor(e_full @ k_inv_e, check_finite=False)

        def solve(bx_a: NDArray, bx_t: NDArray, bx_w: float, by: NDArray, bz: NDArray
                  ) -> tuple[NDArray, NDArray, float, NDArray, NDArray]:
            """``[P A' G'; A 0 0; G 0 -W'W] [dx; dy; dz] = [bx; by; bz]``."""
            vz = np.empty_like(bz)
            vz[:lp] = d_lp * bz[:lp]
            vz[lp:] = np.einsum("cij,cj->ci", v_cone, bz[lp:].reshape(n_cone, 3)).ravel()
            ga, gt, gw = g_transpose(vz)
            ra, rt, rw = bx_a + ga, bx_t + gt, bx_w + gw
            # eliminate t: per arm, T_tt = diag(v_tt) + d_k 11', coupled to a by c_at and to w
            # by -d_k (docs/notes, note 19)
            rt_scaled = rt * inv_tt
            rt_arm = np.add.reduceat(rt_scaled, arm_start) if arms else np.zeros(0)
            rhs = np.empty(m + 1)
            rhs[:m] = ra - c_at.T @ rt_scaled + y_arm.T @ (beta * rt_arm)
            rhs[m] = rw + float(np.sum(d_sum * rt_arm)) - float(
                np.sum(beta * d_sum * tau * rt_arm))
            k_inv_r = la.cho_solve(chol, rhs, check_finite=False)
            dy = la.cho_solve(schur_e, e_full @ k_inv_r - by, check_finite=False)
            x = k_inv_r - k_inv_e @ dy
            da, dw = x[:m], float(x[m])
            # back to t: T_tt dt = rt - c_at da + d_k dw
            rest = rt - c_at @ da + (d_sum * dw)[arm_of_cone]
            rest_scaled = rest * inv_tt
            dt = rest_scaled - inv_tt * (beta * np.add.reduceat(rest_scaled, arm_start))[
                arm_of_cone]
            gx = g_times(da, dt, dw)
            dz = np.empty_like(bz)
            diff = gx - bz
            dz[:lp] = d_lp * diff[:lp]
            dz[lp:] = np.einsum("cij,cj->ci", v_cone, diff[lp:].reshape(n_cone, 3)).ravel()
            return da, dt, dw, dy, dz

        return solve

    def lp_scaling(s: NDArray, z: NDArray):
        return np.sqrt(s / z), np.sqrt(s * z)

    def apply_w(w_lp, w_cone, v):  # W v
        out = np.empty_like(v)
        out[:lp] = w_lp * v[:lp]
        out[lp:] = np.einsum("cij,cj->ci", w_cone, v[lp:].reshape(n_cone, 3)).ravel()
        return out

    def apply_w_inverse(w_lp, w_cone_inv, v):
        out = np.empty_like(v)
        out[:lp] = v[:lp] / w_lp
        out[lp:] = np.einsum("cij,cj->ci", w_cone_inv, v[lp:].reshape(n_cone, 3)).ravel()
        return out

    def product(u, v):
        return np.concatenate([u[:lp] * v[:lp], _soc_product(u[lp:].reshape(-1, 3),
                                                             v[lp:].reshape(-1, 3)).ravel()])

    def divide(lam, r):
        return np.concatenate([r[:lp] / lam[:lp], _soc_divide(lam[lp:].reshape(-1, 3),
                                                             r[lp:].reshape(-1, 3)).ravel()])

    def max_step(x: NDArray, d: NDArray) -> float:
        return min(_lp_step(x[:lp], d[:lp]), _soc_step(x[lp:].reshape(-1, 3),
                                                       d[lp:].reshape(-1, 3)))

    def shift_inside(x: NDArray) -> NDArray:
        """``x`` moved into the cones' interior along ``e`` (CVXOPT's starting point)."""
        cone = x[lp:].reshape(-1, 3)
        lowest = min(float(np.min(x[:lp], initial=np.inf)),
                     float(np.min(cone[:, 0] - np.linalg.norm(cone[:, 1:], axis=1),
                                  initial=np.inf)))
        return x + (1 + max(0.0, -lowest)) * e_vector if lowest < 1e-8 else x.copy()

    def newton_step(r_c: NDArray, residuals: tuple, lam: NDArray, w_lp: NDArray,
                    w_cone: NDArray, solve: Callable, refinements: int) -> tuple:
        """The Newton step for the complementarity ``lambda o (W dz + W^-1 ds) = r_c`` (``da,
        dt, dw, dy, dz, ds``), its KKT solve refined up to ``refinements`` times (near the
        optimum the scaling spans 1e12 and one solve alone left the primal residual at 1e-4)."""
        scaled = divide(lam, r_c)
        rhs = (*(-r for r in residuals[:4]), -residuals[4] - apply_w(w_lp, w_cone, scaled))
        da, dt, dw, dy, dz = solve(*rhs)
        size = math.sqrt(sum(float(np.sum(np.square(r))) for r in rhs))
        for _ in range(refinements):
            ga, gt, gw = g_transpose(dz)
            left = (rhs[0] - (p @ da + equalities.T @ dy + ga), rhs[1] - gt, rhs[2] - gw,
                    rhs[3] - equalities @ da,
                    rhs[4] - (g_times(da, dt, dw) - apply_w(w_lp, w_cone,
                                                            apply_w(w_lp, w_cone, dz))))
            if math.sqrt(sum(float(np.sum(np.square(r))) for r in left)) <= 1e-13 * size:
                break
            fix = solve(*left)
            da, dt, dw, dy, dz = (da + fix[0], dt + fix[1], dw + fix[2], dy + fix[3],
                                  dz + fix[4])
        ds = apply_w(w_lp, w_cone, scaled - apply_w(w_lp, w_cone, dz))
        return da, dt, dw, dy, dz, ds

    # the starting point: the KKT system with W = I (CVXOPT's coneqp)
    solve = factor(np.ones(lp), np.broadcast_to(np.eye(3), (n_cone, 3, 3)).copy())
    a, t, w, y, z = solve(np.zeros(m), np.zeros(n_cone), -penalty, targets, h)
    s = shift_inside(-z)
    z = shift_inside(z)
    # (with W = I the solve's z is G x - h, so s = h - G x = -z before the shift)
    scale_res = max(1.0, float(np.linalg.norm(h)))
    degree = lp + n_cone
    best: tuple[float, ConeSolution] | None = None  # the last iterate within FEASIBILITY
    for iteration in range(1, MAX_ITERATIONS + 1):
        gx = g_times(a, t, w)
        ga, gt, gw = g_transpose(z)
        pa = p @ a
        res_a = pa + equalities.T @ y + ga
        res_t = gt
        res_w = penalty + gw
        res_y = equalities @ a - targets
        res_z = gx + s - h
        gap = float(s @ z)
        cost = 0.5 * float(a @ pa) + penalty * w
        dual = math.sqrt(float(res_a @ res_a + res_t @ res_t) + res_w**2)
        primal = math.sqrt(float(res_y @ res_y + res_z @ res_z)) / scale_res
        if not all(math.isfinite(v) for v in (gap, primal, dual)):
            break
        relative_gap = gap / max(1.0, abs(cost))
        if primal <= FEASIBILITY and dual <= FEASIBILITY:
            best = (relative_gap, ConeSolution(a=a, t=t, w=w, iterations=iteration))
            if relative_gap <= GAP:
                return best[1]
        # the optimum's w is at least the dual bound on the cost less the rest of the cost, taken
        # as the iterate's (twice, for the iterate's error in it): past stop_above, the duration
        # is too short, and w is known to the gap
        rest = max(0.0, cost - penalty * w) / penalty
        if (stop_above is not None and primal <= SHORT_FEASIBILITY
                and dual <= SHORT_FEASIBILITY and (cost - gap) / penalty - 2 * rest > stop_above):
            return ConeSolution(a=a, t=t, w=w, iterations=iteration)
        try:
            w_lp, lam_lp = lp_scaling(s[:lp], z[:lp])
            w_cone, v_cone, lam_cone = _soc_scaling(s[lp:].reshape(-1, 3), z[lp:].reshape(-1, 3))
            w_cone_inv = np.linalg.inv(w_cone)
            solve = factor(z[:lp] / s[:lp], v_cone)
        except np.linalg.LinAlgError:  # the scaling's range beyond double precision
            break
        lam = np.concatenate([lam_lp, lam_cone.ravel()])
        mu = gap / degree

        lam_sq = product(lam, lam)
        residuals = (res_a, res_t, res_w, res_y, res_z)
        refinements = REFINEMENTS if relative_gap < REFINE_BELOW else 0
        affine = newton_step(-lam_sq, residuals, lam, w_lp, w_cone, solve, refinements)
        alpha = min(1.0, max_step(s, affine[5]), max_step(z, affine[4]))
        sigma = max(0.0, min(1.0, 1 - alpha)) ** 3
        ds_scaled = apply_w_inverse(w_lp, w_cone_inv, affine[5])
        dz_scaled = apply_w(w_lp, w_cone, affine[4])
        da, dt, dw, dy, dz, ds = newton_step(
            -lam_sq - product(ds_scaled, dz_scaled) + sigma * mu * e_vector, residuals, lam,
            w_lp, w_cone, solve, refinements)
        alpha = min(1.0, STEP_FRACTION * min(max_step(s, ds), max_step(z, dz)))
        a, t, w, y = a + alpha * da, t + alpha * dt, w + alpha * dw, y + alpha * dy
        s, z = s + alpha * ds, z + alpha * dz
    # no convergence to GAP: the last feasible iterate if its gap is within LAST_GAP
    return best[1] if best is not None and best[0] <= LAST_GAP else None


class BandProblem:
    """The robust plan's problem for every duration up to ``longest`` samples, on ``model`` (the
    nominal arm: its dynamics, limits and end energy) and ``band`` (the arms whose residual is
    bounded): the impulse responses are computed once and each duration's matrices cut from them.
    """

    def __init__(self, model: CoupledModel, band: Sequence[CoupledModel], *, longest: int,
                 dt: float) -> None:
        self.model, self.dt, self.longest = model, dt, longest
        sys = linear_model(model, supply_freq=0.0, dt=dt)
        self.a_matrix, self.b_vector = sys.A, sys.B[:, 0]
        self.tip_row = sys.C[sys.output_labels.index("tip_deflection")]
        self.impulse = impulse_response(self.a_matrix, self.b_vector, longest)  # (longest, nx)
        # a = T u: a_j = r (omega_{j+1} - omega_j) / dt, T's first column
        drive = model.ratio * np.diff(self.impulse[:, 1], prepend=0.0) / dt
        inverse = np.zeros(longest)
        inverse[0] = 1.0 / drive[0]
        for j in range(1, longest):  # T's inverse is lower-triangular Toeplitz too
            inverse[j] = -(drive[1:j + 1] @ inverse[j - 1::-1]) / drive[0]
        self.inverse_column = inverse
        # the band's arms' modal end coordinates per unit command, all arms at once: (arms,
        # longest, modes, 2), eta_i and eta_i' / omega_i (planner._end_amplitudes)
        systems = [linear_model(arm, supply_freq=0.0, dt=dt) for arm in band]
        self.gains = [np.abs(np.asarray(arm.tip_gain, dtype=float)) for arm in band]
        if band:
            modes = band[0].modes
            if any(arm.modes != modes for arm in band):
                raise ParameterError("the band's arms must have the same number of modes")
            response = impulse_response(np.stack([s.A for s in systems]),
                                np.stack([s.B[:, 0] for s in systems]), longest)
            frequencies = np.stack([arm.arm_frequencies for arm in band])[:, None, :]
            self.rows = np.stack([response[:, :, 2:2 + modes],
                                  response[:, :, 2 + modes:2 + 2 * modes] / frequencies], axis=3)
        else:
            self.rows = np.zeros((0, longest, 0, 2))

    def inverse_drive(self, samples: int) -> NDArray:
        """``T^-1`` for ``samples`` samples (u = T^-1 a)."""
        column = self.inverse_column[:samples]
        return la.toeplitz(column, np.zeros(samples))

    def end_response(self, samples: int) -> NDArray:
        """The nominal arm's state after ``samples`` per unit command at each: (nx, samples)."""
        return self.impulse[samples - 1::-1].T

    def arm_rows(self, samples: int) -> tuple[list[NDArray], NDArray]:
        """The band's arms' tip gains and their modes' end rows per unit command, (arms, modes,
        2, samples) (:func:`~mdfms_ctrl.control.planner._end_amplitudes` for this duration)."""
        return self.gains, np.transpose(self.rows[:, samples - 1::-1], (0, 2, 3, 1))
