"""The MPC's check of a solver's answer, compiled with numba: one pass over the QP's rows instead of
two dozen array operations a sample (about 60 us a sample on a 455-row QP, a tenth of the MPC's
step). In a module of its own so that numba is imported only by an MPC that solves
(:meth:`~mdfms_ctrl.control.mpc.CondensedMPC.plausible` states the rule).
"""

from __future__ import annotations

import math

import numba
import numpy as np

__all__ = ["rows_within_bounds"]


@numba.njit(cache=True)
def rows_within_bounds(rows: np.ndarray, lower: np.ndarray, upper: np.ndarray, eps_abs: float,
                       eps_rel: float) -> bool:  # pragma: no cover (compiled)
    """Whether every row value lies within its bounds to ``10 (eps_abs + eps_rel s) + 1e-6``,
    ``s`` the largest of the row's magnitude and its finite bounds' (a NaN row never does)."""
    for i in range(rows.shape[0]):
        value, low, high = rows[i], lower[i], upper[i]
        scale = abs(value)
        if math.isfinite(low):
            scale = max(scale, abs(low))
        if math.isfinite(high):
            scale = max(scale, abs(high))
        slack = 10.0 * (eps_abs + eps_rel * scale) + 1e-6
        if not (value >= low - slack and value <= high + slack):
            return False
    return True
