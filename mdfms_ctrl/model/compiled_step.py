"""The simulator's inner loop compiled with numba: the ETD2RK step of
:meth:`mdfms_ctrl.model.simulate.FixedStepIntegrator.step` with the drive's slew, for runs of many steps.

The same arithmetic as the Python step (docs/model.md, section 6), in a module of its own so that
numba is imported only by a run that uses it: importing numba and loading the compiled loop from
its cache take about 0.7 s, the Python step 5-10 us a step (:data:`mdfms_ctrl.model.simulate.
COMPILED_FROM_STEPS`). The propagators come in a table from Python, one per quantised torque
gradient, ``level_offset`` the index of gradient level 0.

:func:`advance_dq_steps` is the dynamic induction machine's plant (the ``dq`` law,
:mod:`mdfms_ctrl.model.induction`): the mechanics, the arm and the flux linkages integrated together
by the classical fourth-order Runge-Kutta scheme in sub-steps (docs/model.md, section 9).
"""

from __future__ import annotations

import math

import numba
import numpy as np

__all__ = ["advance_dq_steps", "advance_steps", "dq_rates", "motor_torque"]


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


@numba.njit(cache=True)
def dq_rates(x, psi, supply_freq, load, a, b, mech, dq, dx, dpsi):  # pragma: no cover
    """The rates of the mechanical state ``x`` and the flux linkages ``psi`` (``[psi_s d, psi_s q,
    psi_R d, psi_R q]``, V s, synchronous frame) written into ``dx`` and ``dpsi``; returns the
    electromagnetic torque, N m. The equations of :mod:`mdfms_ctrl.model.induction` in real
    arithmetic; ``mech = [ratio, friction, smoothing]``, ``dq`` from
    :meth:`~mdfms_ctrl.model.induction.InductionMachine.constants`."""
    r_s, r_r, leakage, magnetizing = dq[0], dq[1], dq[2], dq[3]
    p, flux, held, u_zero, u_per_hz = dq[4], dq[5], dq[6], dq[7], dq[8]
    omega = x[1]
    omega_s = 2.0 * math.pi * supply_freq
    if held > 0.5:
        psd, psq = flux, 0.0
    else:
        psd, psq = psi[0], psi[1]
    ird = (psi[2] - psd) / leakage
    irq = (psi[3] - psq) / leakage
    isd = psd / magnetizing - ird
    isq = psq / magnetizing - irq
    torque = 1.5 * p * (isq * psd - isd * psq)
    if held > 0.5:
        dpsi[0] = 0.0
        dpsi[1] = 0.0
    else:
        u_s = u_zero + u_per_hz * abs(supply_freq)
        dpsi[0] = u_s - r_s * isd + omega_s * psq
        dpsi[1] = -r_s * isq - omega_s * psd
    slip = omega_s - p * omega
    dpsi[2] = -r_r * ird + slip * psi[3]
    dpsi[3] = -r_r * irq - slip * psi[2]
    net = torque - mech[1] * math.tanh(mech[0] * omega / mech[2]) - load
    n = x.shape[0]
    for r in range(n):
        acc = 0.0
        for c in range(n):
            acc += a[r, c] * x[c]
        dx[r] = acc + b[r] * net
    return torque


@numba.njit(cache=True)
def advance_dq_steps(x, psi, commands, max_df, f_applied, loads, states, applied, torques, start,
                     a, b, mech, dq, h, substeps):  # pragma: no cover
    """Steps of ``h`` seconds from ``x`` and ``psi`` (both updated in place), the drive slewing to
    each command as :func:`advance_steps` does and its mean frequency held over the step, each
    step ``substeps`` Runge-Kutta sub-steps. Writes the state, the applied frequency and the
    torque after step ``i`` at ``start + 1 + i``. Returns ``(steps done, applied frequency,
    rate-limited, status)``: status -1 when every step was done, -2 when the state stopped
    being finite."""
    n = x.shape[0]
    k = h / substeps
    dx1, dx2, dx3, dx4 = np.empty(n), np.empty(n), np.empty(n), np.empty(n)
    dp1, dp2, dp3, dp4 = np.empty(4), np.empty(4), np.empty(4), np.empty(4)
    xt, pt = np.empty(n), np.empty(4)
    limited = False
    for i in range(loads.shape[0]):
        delta = commands[i] - f_applied
        if abs(delta) > max_df:
            f_next = f_applied + (max_df if delta > 0 else -max_df)
            f_mean = f_applied + 0.5 * (max_df if delta > 0 else -max_df)
            limited = True
        else:
            f_next = commands[i]
            f_mean = f_next - 0.5 * delta * abs(delta) / max_df
        f_applied = f_next
        load = loads[i]
        for _ in range(substeps):
            dq_rates(x, psi, f_mean, load, a, b, mech, dq, dx1, dp1)
            for r in range(n):
                xt[r] = x[r] + 0.5 * k * dx1[r]
            for r in range(4):
                pt[r] = psi[r] + 0.5 * k * dp1[r]
            dq_rates(xt, pt, f_mean, load, a, b, mech, dq, dx2, dp2)
            for r in range(n):
                xt[r] = x[r] + 0.5 * k * dx2[r]
            for r in range(4):
                pt[r] = psi[r] + 0.5 * k * dp2[r]
            dq_rates(xt, pt, f_mean, load, a, b, mech, dq, dx3, dp3)
            for r in range(n):
                xt[r] = x[r] + k * dx3[r]
            for r in range(4):
                pt[r] = psi[r] + k * dp3[r]
            dq_rates(xt, pt, f_mean, load, a, b, mech, dq, dx4, dp4)
            for r in range(n):
                x[r] += k / 6.0 * (dx1[r] + 2.0 * dx2[r] + 2.0 * dx3[r] + dx4[r])
            for r in range(4):
                psi[r] += k / 6.0 * (dp1[r] + 2.0 * dp2[r] + 2.0 * dp3[r] + dp4[r])
        torque = dq_rates(x, psi, f_mean, load, a, b, mech, dq, dx1, dp1)
        if not (math.isfinite(torque) and math.isfinite(x[0]) and math.isfinite(x[1])):
            return i, f_applied, limited, -2
        for r in range(n):
            states[r, start + 1 + i] = x[r]
        applied[start + 1 + i] = f_applied
        torques[start + 1 + i] = torque
    return loads.shape[0], f_applied, limited, -1


@numba.njit(cache=True)
def _dq_sample(z, command, n, max_df, a, b, mech, dq, h, steps, substeps, out, x, psi, commands,
               loads, states, applied, torques):  # pragma: no cover
    """One sample of ``steps`` steps from ``z = [x, psi, f_applied]`` under ``command`` (Hz),
    the state after it written into ``out``; returns the status of :func:`advance_dq_steps`."""
    for r in range(n):
        x[r] = z[r]
    for r in range(4):
        psi[r] = z[n + r]
    for i in range(steps):
        commands[i] = command
    _, f_applied, _, status = advance_dq_steps(x, psi, commands, max_df, z[n + 4], loads, states,
                                               applied, torques, 0, a, b, mech, dq, h, substeps)
    for r in range(n):
        out[r] = x[r]
    for r in range(4):
        out[n + r] = psi[r]
    out[n + 4] = f_applied
    return status


@numba.njit(cache=True)
def dq_sample_jacobians(starts, commands, max_df, a, b, mech, dq, h, steps, substeps,
                        jac_state, jac_command):  # pragma: no cover
    """The ``dq`` plant's sample-to-sample map ``z -> z'`` (``z = [x, psi, f_applied]``, each
    sample ``steps`` steps of :func:`advance_dq_steps` under one command) differentiated at each
    sample's start ``starts[k]`` and command ``commands[k]`` by forward differences (steps of
    1e-6 of the value, at least 1e-6): ``dz'/dz`` into ``jac_state[k]``, ``dz'/dcommand`` into
    ``jac_command[k]``. Returns -1, or the first sample whose state stopped being finite."""
    nz = starts.shape[1]
    n = nz - 5
    plus, base, z = np.empty(nz), np.empty(nz), np.empty(nz)
    x, psi, held = np.empty(n), np.empty(4), np.empty(steps)
    loads = np.zeros(steps)
    states, applied, torques = np.empty((n, steps + 1)), np.empty(steps + 1), np.empty(steps + 1)
    for k in range(commands.shape[0]):
        for r in range(nz):
            z[r] = starts[k, r]
        if _dq_sample(z, commands[k], n, max_df, a, b, mech, dq, h, steps, substeps, base, x,
                      psi, held, loads, states, applied, torques) != -1:
            return k
        for i in range(nz + 1):
            c = commands[k]
            kept = z[i] if i < nz else c
            delta = 1e-6 * max(1.0, abs(kept))
            if i < nz:
                z[i] = kept + delta
            else:
                c = kept + delta
            s1 = _dq_sample(z, c, n, max_df, a, b, mech, dq, h, steps, substeps, plus, x, psi,
                            held, loads, states, applied, torques)
            if i < nz:
                z[i] = kept
            if s1 != -1:
                return k
            for r in range(nz):
                if i < nz:
                    jac_state[k, r, i] = (plus[r] - base[r]) / delta
                else:
                    jac_command[k, r] = (plus[r] - base[r]) / delta
    return -1


@numba.njit(cache=True)
def dq_sample_states(start, commands, max_df, a, b, mech, dq, h, steps, substeps,
                     out):  # pragma: no cover
    """The ``dq`` plant's state ``z = [x, psi, f_applied]`` at every sample's end from ``start``
    under one command per sample (``out[0] = start``, ``out[k + 1]`` after sample ``k``).
    Returns -1, or the first sample whose state stopped being finite."""
    nz = start.shape[0]
    n = nz - 5
    x, psi, held = np.empty(n), np.empty(4), np.empty(steps)
    loads = np.zeros(steps)
    states, applied, torques = np.empty((n, steps + 1)), np.empty(steps + 1), np.empty(steps + 1)
    for r in range(nz):
        out[0, r] = start[r]
    for k in range(commands.shape[0]):
        status = _dq_sample(out[k], commands[k], n, max_df, a, b, mech, dq, h, steps, substeps,
                            out[k + 1], x, psi, held, loads, states, applied, torques)
        if status != -1:
            return k
    return -1
