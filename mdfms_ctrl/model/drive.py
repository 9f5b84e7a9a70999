"""The drive train: induction-motor constants, the three torque laws, the screw, the load torque.

Seed Section 2.2 with the corrections of MODEL_NOTES.md (docs/model.md, section 3):

- rated torque ``M_N = P_N / omega_N`` (the seed's ``9550 P_N / n_N`` with P_N in kW is the same
  law with ``60000 / (2 pi)`` rounded to 9550);
- rated slip ``s_N = 1 - n_N / n_1``, ``n_1 = 60 f / p``; critical slip
  ``s_m = s_N (lambda_m + sqrt(lambda_m^2 - 1))`` (Eq. 34);
- motor-shaft inertia ``J_M = J_R + J_b + J_s`` (Eqs. 22-25), with the screw's
  ``J_b = pi rho_b D^4 L_b / 32`` (Eq. 23) and the carried mass reflected through the
  transmission, ``J_s = m r^2`` (Eq. 25 is the case ``r = D/2``, ``m = m_s``);
- load torque of the friction, ``M_fz = (mu m g r + mu0 m g D/2) / eta_t`` (Eqs. 35-38; Eq. 38
  is the case ``r = D/2``).

Torque laws (electromagnetic torque as a function of supply frequency f1 and shaft speed omega):

``seed``
    Eq. 33 with the slip of Eq. 40: ``M = (2 lambda_m M_N / s_m) (1 - p omega / (2 pi f1))``.
    The slip is a fraction of the synchronous speed, so the torque's speed gradient scales with
    ``1 / f1``. Defined for ``f1 > 0`` only.
``vf``
    Constant V/f keeps the air-gap flux, so the small-slip torque is proportional to the slip
    *speed*: ``M = k_vf (2 pi f1 / p - omega)`` with ``k_vf = 2 lambda_m M_N / omega_sm`` and the
    critical slip speed ``omega_sm = s_m 2 pi f_N / p``. Linear time-invariant; equal to ``seed``
    at the rated frequency.
``kloss``
    The full torque-slip curve (Eq. 32 with the stator-resistance term dropped, the Kloss
    formula) on the V/f drive: ``M = 2 lambda_m M_N x / (1 + x^2)``,
    ``x = (2 pi f1 / p - omega) / omega_sm``. Breakdown torque ``lambda_m M_N`` at the critical
    slip speed, valid from standstill; its small-slip limit is ``vf``.
``dq``
    The induction machine with its flux dynamics (:mod:`mdfms_ctrl.model.induction`): the
    simulator integrates its flux linkages; as a torque law (linearisations, quasi-static
    torques) it is its steady state under the flux-holding inverter, the ``kloss`` curve (of
    the nameplate: a stated equivalent circuit changes the dynamic plant only).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import ParameterError
from .parameters import Design

__all__ = [
    "GRAVITY",
    "DriveConstants",
    "drive_constants",
    "electromagnetic_torque",
    "torque_gradients",
]

GRAVITY = 9.80665
"""Standard gravity in m/s^2 (the seed rounds it to 9.8 in Eq. 35)."""

TORQUE_LAWS = ("vf", "seed", "kloss", "dq")


@dataclass(frozen=True)
class DriveConstants:
    """Derived constants of the motor, screw and load (all SI; docs/model.md, section 3).

    Attributes
    ----------
    pole_pairs
        p.
    rated_torque
        ``M_N`` in N m.
    synchronous_speed
        Synchronous shaft speed at the rated frequency, ``2 pi f_N / p``, in rad/s.
    rated_slip
        ``s_N``, dimensionless.
    critical_slip
        ``s_m`` by Eq. 34, dimensionless.
    critical_slip_speed
        ``omega_sm = s_m 2 pi f_N / p`` in rad/s.
    breakdown_torque
        ``lambda_m M_N`` in N m.
    vf_gradient
        ``k_vf = 2 lambda_m M_N / omega_sm``, the small-slip torque per slip speed, in N m s/rad.
    transmission_ratio
        ``r = dy/dphi`` in m/rad.
    rotor_inertia, screw_inertia
        ``J_R`` and ``J_b`` (Eq. 23) in kg m^2.
    carried_mass
        Mass carried by the screw in the model's coupling: the slider alone (one-way, the seed)
        or slider, arm and end effector (two-way), in kg.
    shaft_inertia
        ``J_M = J_R + J_b + carried_mass r^2`` (Eqs. 22-25) in kg m^2: the rigid-body inertia at
        the motor shaft.
    load_torque
        Friction load ``M_fz`` at the shaft while moving (Eq. 38 generalised), in N m.
    drive_time_constant
        ``J_M / k_vf``: the mechanical time constant of the motor on the V/f drive, in s.
    """

    pole_pairs: int
    rated_torque: float
    synchronous_speed: float
    rated_slip: float
    critical_slip: float
    critical_slip_speed: float
    breakdown_torque: float
    vf_gradient: float
    transmission_ratio: float
    rotor_inertia: float
    screw_inertia: float
    carried_mass: float
    shaft_inertia: float
    load_torque: float
    drive_time_constant: float

    @property
    def rated_slip_speed(self) -> float:
        """``M_N / k_vf``, rad/s: the slip speed of the rated torque on the V/f line, the torque
        limit the planner and the MPC hold the drive to."""
        return self.rated_torque / self.vf_gradient


def drive_constants(design: Design, coupling: str | None = None) -> DriveConstants:
    """Derive the drive train's constants from a design (seed Eqs. 22-25, 34, 35-38)."""
    coupling = design.model.coupling if coupling is None else coupling
    motor, screw, slider, arm = design.motor, design.screw, design.slider, design.arm
    p = motor.pole_pairs
    rated_speed = motor.rated_speed_rpm * 2 * math.pi / 60
    rated_torque = motor.rated_power / rated_speed
    synchronous = 2 * math.pi * motor.rated_frequency / p
    rated_slip = 1 - rated_speed / synchronous
    lam = motor.overload_factor
    critical_slip = rated_slip * (lam + math.sqrt(lam * lam - 1))  # Eq. 34
    critical_speed = critical_slip * synchronous
    vf_gradient = 2 * lam * rated_torque / critical_speed
    r = screw.ratio
    screw_inertia = math.pi * screw.density * screw.diameter**4 * screw.length / 32  # Eq. 23
    carried = slider.mass + (arm.mass + arm.tip_mass if coupling == "two-way" else 0.0)
    shaft_inertia = motor.rotor_inertia + screw_inertia + carried * r * r  # Eqs. 22, 25
    normal_force = carried * GRAVITY  # Eq. 36 with N = the carried weight
    load = (slider.friction * normal_force * r
            + screw.friction * normal_force * screw.diameter / 2) / screw.efficiency  # Eq. 38
    if load >= lam * rated_torque:
        raise ParameterError(
            f"the friction load {load:.3g} N m (seed Eq. 38 from slider.mass, slider.friction, "
            f"screw.friction, screw.efficiency) is at or above the motor's breakdown torque "
            f"{lam * rated_torque:.3g} N m: the motor could never move the slider; allowed below "
            f"{lam * rated_torque:.3g} N m")
    return DriveConstants(
        pole_pairs=p,
        rated_torque=rated_torque,
        synchronous_speed=synchronous,
        rated_slip=rated_slip,
        critical_slip=critical_slip,
        critical_slip_speed=critical_speed,
        breakdown_torque=lam * rated_torque,
        vf_gradient=vf_gradient,
        transmission_ratio=r,
        rotor_inertia=motor.rotor_inertia,
        screw_inertia=screw_inertia,
        carried_mass=carried,
        shaft_inertia=shaft_inertia,
        load_torque=load,
        drive_time_constant=shaft_inertia / vf_gradient,
    )


def _check_law(law: str) -> None:
    if law not in TORQUE_LAWS:
        raise ParameterError(f"torque_law = {law!r} is not one of " + ", ".join(TORQUE_LAWS))


def electromagnetic_torque(
    law: str, constants: DriveConstants, supply_freq: ArrayLike, speed: ArrayLike
) -> NDArray[np.float64]:
    """Electromagnetic torque M_dc (N m) of a torque law at supply frequency (Hz) and speed (rad/s).

    Raises
    ------
    ParameterError
        For the ``seed`` law at a supply frequency <= 0, where Eq. 40's slip is undefined.
    """
    _check_law(law)
    f = np.asarray(supply_freq, dtype=float)
    w = np.asarray(speed, dtype=float)
    p = constants.pole_pairs
    if law == "seed":
        if np.any(f <= 0):
            raise ParameterError(
                f"supply_freq = {np.min(f):g} Hz: the seed torque law (Eq. 33 with Eq. 40) needs "
                "a supply frequency > 0 Hz; use torque_law vf or kloss from standstill"
            )
        slip = 1 - p * w / (2 * math.pi * f)  # Eq. 40
        return 2 * constants.breakdown_torque / constants.critical_slip * slip  # Eq. 33
    slip_speed = 2 * math.pi * f / p - w
    if law == "vf":
        return constants.vf_gradient * slip_speed
    x = slip_speed / constants.critical_slip_speed  # kloss, and dq's steady state
    return 2 * constants.breakdown_torque * x / (1 + x * x)


def torque_gradients(
    law: str, constants: DriveConstants, supply_freq: float, speed: float
) -> tuple[float, float]:
    """Partial derivatives of M_dc: (dM/d supply_freq in N m/Hz, dM/d speed in N m s/rad)."""
    _check_law(law)
    p = constants.pole_pairs
    if law == "seed":
        if supply_freq <= 0:
            raise ParameterError(
                f"supply_freq = {supply_freq:g} Hz: the seed torque law needs a supply frequency "
                "> 0 Hz for its linearisation"
            )
        gain = 2 * constants.breakdown_torque / constants.critical_slip
        d_speed = -gain * p / (2 * math.pi * supply_freq)
        d_freq = gain * p * speed / (2 * math.pi * supply_freq**2)
        return d_freq, d_speed
    if law == "vf":
        slope = constants.vf_gradient
    else:
        x = (2 * math.pi * supply_freq / p - speed) / constants.critical_slip_speed
        slope = constants.vf_gradient * (1 - x * x) / (1 + x * x) ** 2
    return slope * 2 * math.pi / p, -slope
