"""The simulator's inner loop compiled with numba: the ETD2RK step of
:meth:`mdfms_ctrl.model.simulate.FixedStepIntegrator.step` with the drive's slew, for runs of many steps.

The same arithmetic as the Python step (docs/model.md, section 6), in a module of its own so that
numba is imported only by a run that uses it: importing numba and loading the compiled loop from
its cache take about 0.7 s, the Python step 5-10 us a step (:data:`mdfms_ctrl.model.simulate.
COMPILED_FROM_STEPS`). The propagators come in a table from Python, one per quantised torque
gradient, ``level_offset`` the index of gradient level 0.
"""

from __future__ import annotations

import math

import numba
import numpy as np

__all__ = ["advance_steps", "motor_torque"]


@numba.njit(cache=True)
def motor_torque(law: int, sync: float, omega: float, k_vf: float, slip_speed_critical: float,
                 two_breakdown: float) -> float:
    """The electromagnetic torque, N m (``vf``: Eq. 38's slope; ``kloss``: docs/model.md, 3)."""
    if law == 0:
        return k_vf * (sync - omega)
    x = (sync - omega) / slip_speed_critical
    return two_breakdown * x / (1.0 + x * x)


@numba.njit(cache=True)
def advance_steps(x, commands, max_df, f_applied, loads, states, applied, start, law, consts,
                  table_e, table_phi1, table_phi2, have, level_offset):  # pragma: no cover
    """Up to ``len(loads)`` steps from ``x``
    (:meth:`~mdfms_ctrl.model.simulate.FixedStepIntegrator.advance`).

    Returns ``(steps done, applied frequency, rate-limited, missing level)``; ``missing level`` is
    the table index of a propagator not yet in the table (the caller computes it and calls again),
    -1 when every step was done, -2 when the state stopped being finite.
    """
    two_pi_over_p, k_vf, slip_crit, two_breakdown = consts[0], consts[1], consts[2], consts[3]
    quantum, ratio, friction, smoothing = consts[4], consts[5], consts[6], consts[7]
    n = x.shape[0]
    a = np.empty(n)
    limited = False
    for i in range(loads.shape[0]):
        delta = commands[i] - f_applied
        f_next = f_applied
        step_limited = False
        if abs(delta) > max_df:  # slewing all step long: the mean is half-way
            f_next = f_applied + (max_df if delta > 0 else -max_df)
            f_mean = f_applied + 0.5 * (max_df if delta > 0 else -max_df)
            step_limited = True
        else:  # the command reached in |delta| / max_df of the step, then held
            f_next = commands[i]
            f_mean = f_next - 0.5 * delta * abs(delta) / max_df
        sync = two_pi_over_p * f_mean
        omega = x[1]
        if law == 0:
            level = 0
            gradient = k_vf
        else:
            xs = (sync - omega) / slip_crit
            x2 = xs * xs
            slope = k_vf * (1.0 - x2) / ((1.0 + x2) * (1.0 + x2))
            ratio_q = slope / quantum
            if not (-level_offset <= ratio_q <= table_e.shape[0] - 1 - level_offset):
                return i, f_applied, limited, -2  # not finite (or outside the law's range)
            q = round(ratio_q)
            level = q + level_offset
            gradient = q * quantum
        if not have[level]:
            return i, f_applied, limited, level
        f_applied = f_next
        limited = limited or step_limited
        load = loads[i]
        torque = motor_torque(law, sync, omega, k_vf, slip_crit, two_breakdown)
        n0 = (torque - friction * math.tanh(ratio * omega / smoothing) - load + gradient * omega)
        e = table_e[level]
        phi1 = table_phi1[level]
        phi2 = table_phi2[level]
        for r in range(n):
            acc = 0.0
            for c in range(n):
                acc += e[r, c] * x[c]
            a[r] = acc + phi1[r] * n0
        omega_a = a[1]
        torque_a = motor_torque(law, sync, omega_a, k_vf, slip_crit, two_breakdown)
        n1 = (torque_a - friction * math.tanh(ratio * omega_a / smoothing) - load
              + gradient * omega_a)
        for r in range(n):
            x[r] = a[r] + phi2[r] * (n1 - n0)
            states[r, start + 1 + i] = x[r]
        applied[start + 1 + i] = f_applied
    return loads.shape[0], f_applied, limited, -1
