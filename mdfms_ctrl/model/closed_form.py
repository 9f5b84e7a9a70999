"""The seed's closed-form responses, corrected, as references for the one-way model.

In the one-way model (the seed's) the slider's acceleration drives each modal coordinate of the
arm independently (docs/model.md, Eq. M10)::

    eta_i'' + 2 zeta omega_i eta_i' + omega_i^2 eta_i = -g_i y''(t)

whose solution from given initial conditions is the Duhamel integral (seed Eq. 15, with
``1 / (m_i beta_i)`` in front of the integral, which the seed's ``xi_i / K_i`` is not). The
functions here evaluate it in closed form for the seed's three motions:

- the motor's start on a constant supply frequency, where the ``seed`` and ``vf`` laws give a
  first-order shaft equation (Eq. 41) and an exponentially decaying acceleration (Eq. 42,
  corrected: ``phi'' = (2 pi f1 alpha / p - gamma) e^{-alpha t}``, not ``alpha^2``), and the arm's
  response to it (Eqs. 43-44, integrated anew: Eq. 44's bracket does not follow from Eq. 43);
- a constant slider velocity switched on at t = 0 (Eq. 47): the arm starts undeformed and at rest
  in space, so its velocity relative to the slider is ``-v`` (an impulsive start);
- a constant slider acceleration from rest (Eq. 50, with ``a xi / K`` where the seed prints
  ``a xi / (beta K)``).

All return modal coordinates ``eta`` of shape ``(modes, len(t))``; :func:`tip_deflection` maps
them to the tip.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import ParameterError
from .plant import CoupledModel

__all__ = [
    "MotorStart",
    "modal_response_constant_accel",
    "modal_response_exponential_accel",
    "modal_response_velocity_start",
    "motor_start",
    "tip_deflection",
]


@dataclass(frozen=True)
class MotorStart:
    """The motor's start from rest on a constant supply frequency (seed Eqs. 41-42, corrected).

    ``J_M omega' = c2 - c1 omega - M_fz`` with ``c2 = c1 * 2 pi f1 / p``, so
    ``omega(t) = omega_inf (1 - e^{-alpha t})`` and
    ``omega'(t) = omega_inf alpha e^{-alpha t}``.

    Attributes
    ----------
    alpha
        ``c1 / J_M`` in 1/s (the seed's alpha).
    final_speed
        ``omega_inf = (c2 - M_fz) / c1`` in rad/s.
    initial_accel
        ``omega'(0) = (2 pi f1 / p) alpha - gamma`` in rad/s^2, ``gamma = M_fz / J_M``.
    """

    alpha: float
    final_speed: float
    initial_accel: float

    def speed(self, t: ArrayLike) -> NDArray[np.float64]:
        """Shaft speed omega(t) in rad/s."""
        return self.final_speed * -np.expm1(-self.alpha * np.asarray(t, dtype=float))

    def accel(self, t: ArrayLike) -> NDArray[np.float64]:
        """Shaft acceleration omega'(t) in rad/s^2 (Eq. 42, corrected)."""
        return self.initial_accel * np.exp(-self.alpha * np.asarray(t, dtype=float))


def _require_one_way(model: CoupledModel) -> None:
    if model.coupling != "one-way":
        raise ParameterError(
            f"coupling = {model.coupling!r}: the closed forms hold for the one-way model only"
        )


def motor_start(model: CoupledModel, supply_freq: float) -> MotorStart:
    """The one-way model's motor start on ``supply_freq`` Hz (laws ``seed`` and ``vf``)."""
    _require_one_way(model)
    if model.torque_law not in ("seed", "vf"):
        raise ParameterError(
            f"torque_law = {model.torque_law!r}: the start has a closed form for the linear laws "
            "seed and vf only"
        )
    if not (supply_freq > 0 and math.isfinite(supply_freq)):
        raise ParameterError(f"supply_freq = {supply_freq} Hz must be finite and > 0 Hz")
    c = model.drive
    sync = 2 * math.pi * supply_freq / c.pole_pairs
    # Eq. 41's speed coefficient for the seed law; the V/f law's gradient otherwise
    c1 = 2 * c.breakdown_torque / c.critical_slip / sync if model.torque_law == "seed" else (
        c.vf_gradient)
    alpha = c1 / c.shaft_inertia
    gamma = c.load_torque / c.shaft_inertia
    return MotorStart(alpha=alpha, final_speed=sync - c.load_torque / c1,
                      initial_accel=sync * alpha - gamma)


def _modal_constants(model: CoupledModel) -> tuple[NDArray, NDArray, NDArray]:
    omega = model.arm_frequencies[:, None]
    zeta = model.design.model.damping_ratio
    return omega, zeta * omega, omega * math.sqrt(1 - zeta * zeta)


def modal_response_exponential_accel(
    model: CoupledModel, t: ArrayLike, amplitude: float, alpha: float
) -> NDArray[np.float64]:
    """Modal response, from rest, to a slider acceleration ``amplitude * exp(-alpha t)``.

    This is the arm's part of the motor start (seed Eqs. 43-44): with ``y'' = r phi''`` pass
    ``amplitude = r * MotorStart.initial_accel`` and ``alpha = MotorStart.alpha``.
    The particular solution ``C e^{-alpha t}``, ``C = -g A / (alpha^2 - 2 zeta omega alpha +
    omega^2)``, plus the damped free vibration that cancels it at t = 0.
    """
    _require_one_way(model)
    t = np.asarray(t, dtype=float)[None, :]
    omega, sigma, omega_d = _modal_constants(model)
    g = model.modal_coupling[:, None]
    c = -g * amplitude / (alpha * alpha - 2 * sigma * alpha + omega * omega)
    free = np.exp(-sigma * t) * (-c * np.cos(omega_d * t)
                                 + c * (alpha - sigma) / omega_d * np.sin(omega_d * t))
    return c * np.exp(-alpha * t) + free


def modal_response_constant_accel(
    model: CoupledModel, t: ArrayLike, accel: float
) -> NDArray[np.float64]:
    """Modal response, from rest, to a constant slider acceleration (seed Eq. 50, corrected)."""
    _require_one_way(model)
    t = np.asarray(t, dtype=float)[None, :]
    omega, sigma, omega_d = _modal_constants(model)
    static = -model.modal_coupling[:, None] * accel / omega**2
    decay = np.exp(-sigma * t) * (np.cos(omega_d * t) + sigma / omega_d * np.sin(omega_d * t))
    return static * (1 - decay)


def modal_response_velocity_start(
    model: CoupledModel, t: ArrayLike, velocity: float
) -> NDArray[np.float64]:
    """Modal response to a slider velocity switched on at t = 0 (seed Eq. 47).

    Initial conditions (the seed gives none): the arm is undeformed, ``w(x, 0) = 0``, and at rest
    in space, so ``dw/dt(x, 0) = -v`` relative to the slider; projected on the modes,
    ``eta(0) = 0`` and ``eta'(0) = -g v`` (docs/model.md, Eq. M12). Then Eq. 47's free vibration
    with ``B_1 = 0`` and ``B_2 = -g v / omega_d``.
    """
    _require_one_way(model)
    t = np.asarray(t, dtype=float)[None, :]
    _, sigma, omega_d = _modal_constants(model)
    g = model.modal_coupling[:, None]
    return -g * velocity / omega_d * np.exp(-sigma * t) * np.sin(omega_d * t)


def tip_deflection(model: CoupledModel, eta: NDArray[np.float64]) -> NDArray[np.float64]:
    """Tip deflection ``w(L, t) = sum_i W_i(L) q_i`` (seed Eq. 2) from modal coordinates, in m."""
    return model.tip_gain @ eta
