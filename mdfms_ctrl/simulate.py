"""A fast fixed-step simulator of the nonlinear coupled plant.

The plant is ``x' = A_mech x + b * (M_dc(f1, omega) - M_friction(v) - M_L)`` (see
:mod:`mdfms_ctrl.plant`): linear but for one scalar torque. The simulator splits that torque into
a linear part ``-g omega`` (``g`` the torque law's largest speed gradient, which makes the motor's
millisecond pole part of the exactly integrated linear system) and a bounded remainder, and
integrates with the second-order exponential Runge-Kutta scheme ETD2RK (Cox and Matthews 2002,
J. Comput. Phys. 176, 430; docs/model.md, section 6)::

    a      = E x_n + h phi1(hA) b N(x_n)
    x_n+1  = a + h phi2(hA) b (N(a) - N(x_n))

with ``E = exp(hA)``, ``phi1(z) = (e^z - 1)/z``, ``phi2(z) = (e^z - 1 - z)/z^2`` from one matrix
exponential of an augmented matrix. For the ``vf`` and ``seed`` laws at a held supply frequency the
remainder is constant in the speed, and the step is exact for the motor; the arm's modes are always
integrated exactly. Inputs are held over each step (zero-order hold).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import control as ct
import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import linalg

from .drive import electromagnetic_torque
from .errors import ParameterError, SolverError
from .plant import FRICTION_SMOOTHING_SPEED, INPUTS, NONLINEAR_OUTPUTS, CoupledModel

__all__ = ["FixedStepIntegrator", "simulate"]


class FixedStepIntegrator:
    """Advances the nonlinear plant by fixed steps of ``h`` seconds (ETD2RK, inputs held).

    Parameters
    ----------
    model
        The plant, from :func:`~mdfms_ctrl.plant.build_model`.
    h
        Step in s, > 0. 1 ms is accurate to about 1e-5 relative on the seed plant with 6 modes.
    """

    def __init__(self, model: CoupledModel, h: float) -> None:
        if not (h > 0 and math.isfinite(h)):
            raise ParameterError(f"step h = {h} s must be finite and > 0 s")
        self.model = model
        self.h = float(h)
        self._cache: dict[float, tuple[NDArray, NDArray, NDArray]] = {}
        self._law = model.torque_law
        self._p = model.drive.pole_pairs
        self._ratio = model.ratio
        self._friction = model.drive.load_torque
        c = model.drive
        self._two_pi_over_p = 2 * math.pi / c.pole_pairs
        self._k_vf = c.vf_gradient
        self._seed_gain = 2 * c.breakdown_torque / c.critical_slip  # Eq. 33's slope per unit slip
        self._slip_speed_critical = c.critical_slip_speed
        self._two_breakdown = 2 * c.breakdown_torque
        self._quantum = c.vf_gradient / 20

    def _torque_and_gradient(self, supply_freq: float, omega: float) -> tuple[float, float]:
        """Electromagnetic torque (N m) and the speed gradient taken into the linear part.

        The same laws as :func:`~mdfms_ctrl.drive.electromagnetic_torque`, in scalar arithmetic
        for speed. The gradient is exact for ``vf`` and for ``seed`` at the held frequency; for
        ``kloss`` it is the local one rounded to 1/20 of the small-slip gradient, so that few
        propagators are ever computed.
        """
        sync = self._two_pi_over_p * supply_freq
        if self._law == "vf":
            return self._k_vf * (sync - omega), self._k_vf
        if self._law == "seed":
            gradient = self._seed_gain / sync
            return self._seed_gain * (1.0 - omega / sync), gradient
        x = (sync - omega) / self._slip_speed_critical
        x2 = x * x
        torque = self._two_breakdown * x / (1.0 + x2)
        slope = self._k_vf * (1.0 - x2) / (1.0 + x2) ** 2
        return torque, round(slope / self._quantum) * self._quantum

    def _propagators(self, gradient: float) -> tuple[NDArray, NDArray, NDArray]:
        cached = self._cache.get(gradient)
        if cached is not None:
            return cached
        m = self.model
        n = m.n_states
        a = m.a_mech.copy()
        a[:, 1] -= m.b_torque * gradient
        aug = np.zeros((n + 2, n + 2))
        aug[:n, :n] = a * self.h
        aug[:n, n] = m.b_torque * self.h
        aug[n, n + 1] = 1.0
        big = linalg.expm(aug)
        # blocks of exp(aug): E = exp(hA), h phi1(hA) b and h phi2(hA) b
        result = (big[:n, :n], big[:n, n].copy(), big[:n, n + 1].copy())
        if len(self._cache) > 256:
            self._cache.clear()
        self._cache[gradient] = result
        return result

    def step(self, x: NDArray, supply_freq: float, load_torque: float = 0.0) -> NDArray:
        """The state one step ``h`` later, with the inputs held over the step."""
        omega = float(x[1])
        torque, gradient = self._torque_and_gradient(supply_freq, omega)
        e, phi1_b, phi2_b = self._propagators(gradient)
        ratio, friction, smoothing = self._ratio, self._friction, FRICTION_SMOOTHING_SPEED
        n0 = (torque - friction * math.tanh(ratio * omega / smoothing) - load_torque
              + gradient * omega)
        a = e @ x + phi1_b * n0
        omega_a = float(a[1])
        torque_a, _ = self._torque_and_gradient(supply_freq, omega_a)
        n1 = (torque_a - friction * math.tanh(ratio * omega_a / smoothing) - load_torque
              + gradient * omega_a)
        return a + phi2_b * (n1 - n0)


def simulate(
    model: CoupledModel,
    t: ArrayLike,
    supply_freq: ArrayLike | Callable[[float], float],
    load_torque: ArrayLike | float = 0.0,
    x0: ArrayLike | None = None,
    *,
    max_step: float = 1e-3,
) -> ct.TimeResponseData:
    """Simulate the nonlinear plant on a uniform time grid, inputs held between grid points.

    Parameters
    ----------
    model
        The plant.
    t
        Uniform, increasing time grid in s, starting anywhere.
    supply_freq
        Supply frequency in Hz: an array on ``t`` or a function of time (sampled on ``t``).
    load_torque
        Extra load at the shaft in N m: a scalar or an array on ``t``.
    x0
        Initial state (default: at rest, arm undeformed).
    max_step
        Largest internal step in s; each grid interval is split into equal steps below it.

    Returns
    -------
    control.TimeResponseData
        Outputs ``slider_pos`` ... ``tip_accel``, ``motor_torque``, ``slip_speed``; the states;
        the inputs. Signals index by name, e.g. ``resp.outputs[resp.output_labels.index(...)]``.

    Raises
    ------
    SolverError
        If the state becomes non-finite.
    """
    t = np.asarray(t, dtype=float)
    if t.ndim != 1 or len(t) < 2 or not np.all(np.isfinite(t)):
        raise ParameterError("t must be a finite 1-D time grid with at least two points")
    dt = t[1] - t[0]
    if dt <= 0 or not np.allclose(np.diff(t), dt, rtol=1e-9, atol=1e-12):
        raise ParameterError("t must be uniform and increasing")
    f = np.array([supply_freq(ti) for ti in t]) if callable(supply_freq) else (
        np.broadcast_to(np.asarray(supply_freq, dtype=float), t.shape).copy())
    load = np.broadcast_to(np.asarray(load_torque, dtype=float), t.shape).copy()
    if not (np.all(np.isfinite(f)) and np.all(np.isfinite(load))):
        raise ParameterError("supply_freq and load_torque must be finite")
    if model.torque_law == "seed" and np.any(f <= 0):
        raise ParameterError(
            f"supply_freq = {f.min():g} Hz: the seed torque law (Eq. 33 with Eq. 40) needs a "
            "supply frequency > 0 Hz; use torque_law vf or kloss from standstill"
        )
    x = np.zeros(model.n_states) if x0 is None else np.array(x0, dtype=float)
    if x.shape != (model.n_states,):
        raise ParameterError(f"x0 must have {model.n_states} states, not shape {x.shape}")
    substeps = max(1, math.ceil(dt / max_step - 1e-9))
    integrator = FixedStepIntegrator(model, dt / substeps)
    states = np.empty((model.n_states, len(t)))
    states[:, 0] = x
    for k in range(len(t) - 1):
        for _ in range(substeps):
            x = integrator.step(x, f[k], load[k])
        states[:, k + 1] = x
    if not np.all(np.isfinite(states)):
        raise SolverError("the simulated state became non-finite")
    outputs = plant_outputs(model, states, f, load)
    return ct.TimeResponseData(
        t, outputs, states, np.vstack([f, load]),
        output_labels=list(NONLINEAR_OUTPUTS), state_labels=list(model.state_names),
        input_labels=list(INPUTS), sysname=f"{model.coupling} {model.torque_law} plant",
    )


def plant_outputs(model: CoupledModel, states: NDArray, supply_freq: NDArray,
                  load_torque: NDArray) -> NDArray:
    """The nonlinear plant's outputs (rows as ``NONLINEAR_OUTPUTS``) for states over time."""
    c_mech, d_torque = model.output_matrices()
    omega = states[1]
    torque = electromagnetic_torque(model.torque_law, model.drive, supply_freq, omega)
    net = torque - model.friction_torque(model.ratio * omega) - load_torque
    y = c_mech @ states + np.outer(d_torque, net)
    slip_speed = 2 * math.pi * supply_freq / model.drive.pole_pairs - omega
    return np.vstack([y, torque, slip_speed])
