"""The induction machine as a dynamic plant: the Gamma-equivalent circuit, its flux linkages as
states, and the two inverters that feed it (docs/model.md, section 9).

The quasi-static torque laws of :mod:`mdfms_ctrl.model.drive` make the torque follow the slip at
once. This module keeps the machine's flux dynamics. The model is the Gamma-equivalent circuit
(Slemon 1989, "Modelling of induction machines for electric drives", IEEE Trans. Ind. Appl. 25,
1126; the same model as motulator's ``InductionMachine``), written in the synchronous frame, the
frame that turns with the inverter's voltage at the supply frequency ``omega_s = 2 pi f``. In that
frame the voltage is constant while the frequency is, so the states move on the drive's and the
arm's time scales, not at the supply frequency. Peak-valued (amplitude-invariant) complex space
vectors::

    d psi_s / dt = u_s - R_s i_s - j omega_s psi_s
    d psi_R / dt = -R_R i_R - j (omega_s - p omega) psi_R
    i_R = (psi_R - psi_s) / L_sigma,   i_s = psi_s / L_M - i_R
    M = 3/2 p Im(i_s conj(psi_s))

with ``omega`` the shaft's speed (mechanical rad/s) and ``p`` the pole pairs.

Steady state at a held stator flux ``psi`` and slip angular frequency ``omega_r = omega_s - p
omega`` the torque is ``M = 3/2 p psi^2 omega_r R_R / (R_R^2 + (omega_r L_sigma)^2)``, which is
the Kloss curve of :mod:`mdfms_ctrl.model.drive` exactly when ``M_max = 3/4 p psi^2 / L_sigma``
and ``R_R / L_sigma = p omega_sm`` (the critical slip speed in electrical rad/s). The equivalent
circuit a design does not state is taken from that identity (:func:`equivalent_circuit`).

Inverters (``drive.inverter``):

``flux``
    The ideal flux-regulated drive: the stator flux is held at the rated flux at every frequency
    (full IR compensation); the stator flux is not a state. Its steady state is the Kloss law.
``vf``
    A plain V/f inverter: ``U = U_N |f| / f_N + boost`` (line-to-line rms), with no current
    feedback, so that at low frequency the stator resistance takes its share of the voltage.

Both inverters magnetise the machine before the move: the plant starts in the steady state at
standstill under the inverter's zero-frequency output (:meth:`InductionMachine.magnetised`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..errors import ParameterError
from .drive import DriveConstants, drive_constants
from .parameters import Design

__all__ = [
    "DEFAULT_RATED_VOLTAGE",
    "FLUX_STATES",
    "INVERTERS",
    "MAGNETIZING_CURRENT_SHARE",
    "EquivalentCircuit",
    "FluxLinearisation",
    "InductionMachine",
    "equivalent_circuit",
    "flux_linearisation",
    "machine_derivatives",
]

INVERTERS = ("flux", "vf")

DEFAULT_RATED_VOLTAGE = 400.0
"""The rated line-to-line voltage (rms V) taken when ``motor.rated_voltage`` is absent. With the
equivalent circuit estimated from the nameplate only the currents depend on it: every impedance
scales with the voltage squared, so the torque, the speed and the flux dynamics do not."""

MAGNETIZING_CURRENT_SHARE = 0.5
"""The magnetising current over the rotor current at the rated point, when
``motor.magnetizing_inductance`` is absent: the no-load current is then 45 % of the rated stator
current, inside the 30-50 % catalogues give for general-purpose machines of 0.25-5 kW. An
assumption, not a measurement: the key replaces it. The magnetising inductance sets the stator's
flux dynamics under the ``vf`` inverter and the boost's default."""


@dataclass(frozen=True)
class EquivalentCircuit:
    """The Gamma-equivalent circuit of the motor (SI) and where each value came from.

    Attributes
    ----------
    stator_resistance, rotor_resistance
        ``R_s`` and ``R_R``, ohm.
    leakage_inductance, magnetizing_inductance
        ``L_sigma`` and ``L_M``, H.
    rated_flux
        The stator flux's amplitude at the rated voltage and frequency, ``sqrt(2/3) U_N / (2 pi
        f_N)``, V s (peak-valued).
    rated_voltage
        ``U_N``, line-to-line rms V.
    pole_pairs
        ``p``.
    estimated
        The design keys that were estimated, not stated (empty: all four stated).
    """

    stator_resistance: float
    rotor_resistance: float
    leakage_inductance: float
    magnetizing_inductance: float
    rated_flux: float
    rated_voltage: float
    pole_pairs: int
    estimated: tuple[str, ...]

    @property
    def rotor_time_constant(self) -> float:
        """``L_sigma / R_R``, s: the time constant of the rotor flux at a held stator flux."""
        return self.leakage_inductance / self.rotor_resistance


def equivalent_circuit(design: Design, constants: DriveConstants | None = None) -> EquivalentCircuit:
    """The design's equivalent circuit: the ``[motor]`` keys where stated, else the estimates.

    The estimates reproduce the design's Kloss curve in the steady state at the rated flux
    (module docstring): ``L_sigma = 3/4 p psi_N^2 / M_max`` and ``R_R = p omega_sm L_sigma``;
    ``L_M`` makes the magnetising current :data:`MAGNETIZING_CURRENT_SHARE` of the rotor current
    at the rated slip; ``R_s = R_R`` (the usual first guess without a test: the stator resistance
    only changes the ``vf`` inverter's low-frequency torque and its boost).
    """
    motor = design.motor
    c = constants or drive_constants(design)
    voltage = motor.rated_voltage or DEFAULT_RATED_VOLTAGE
    p = c.pole_pairs
    flux = math.sqrt(2.0 / 3.0) * voltage / (2 * math.pi * motor.rated_frequency)
    estimated = []
    leakage = motor.leakage_inductance
    if leakage is None:
        leakage = 0.75 * p * flux**2 / c.breakdown_torque
        estimated.append("motor.leakage_inductance")
    rotor = motor.rotor_resistance
    if rotor is None:
        rotor = p * c.critical_slip_speed * leakage
        estimated.append("motor.rotor_resistance")
    magnetizing = motor.magnetizing_inductance
    if magnetizing is None:
        slip = p * c.synchronous_speed * c.rated_slip  # electrical rad/s at the rated point
        rotor_current = slip * flux / math.hypot(rotor, slip * leakage)
        magnetizing = flux / (MAGNETIZING_CURRENT_SHARE * rotor_current)
        estimated.append("motor.magnetizing_inductance")
    stator = motor.stator_resistance
    if stator is None:
        stator = rotor
        estimated.append("motor.stator_resistance")
    return EquivalentCircuit(stator_resistance=stator, rotor_resistance=rotor,
                             leakage_inductance=leakage, magnetizing_inductance=magnetizing,
                             rated_flux=flux, rated_voltage=voltage, pole_pairs=p,
                             estimated=tuple(estimated))


def machine_derivatives(psi: NDArray, u_s: complex, omega_s: float, omega: float,
                        circuit: EquivalentCircuit, *, held_flux: bool) -> tuple[NDArray, float]:
    """The flux linkages' rates ``[d psi_s, d psi_R]`` (V) and the torque (N m) in the
    synchronous frame (module docstring): the readable reference of the compiled step.

    ``psi`` holds ``[psi_s, psi_R]`` (complex, V s); ``u_s`` the stator voltage (V, peak
    phase); ``omega_s`` the supply's angular frequency (electrical rad/s); ``omega`` the shaft
    speed (mechanical rad/s). With ``held_flux`` (the ``flux`` inverter) ``psi_s`` is held and its
    rate is zero.
    """
    psi_s, psi_r = complex(psi[0]), complex(psi[1])
    i_r = (psi_r - psi_s) / circuit.leakage_inductance
    i_s = psi_s / circuit.magnetizing_inductance - i_r
    d_psi_s = 0j if held_flux else u_s - circuit.stator_resistance * i_s - 1j * omega_s * psi_s
    slip = omega_s - circuit.pole_pairs * omega
    d_psi_r = -circuit.rotor_resistance * i_r - 1j * slip * psi_r
    torque = 1.5 * circuit.pole_pairs * (i_s * psi_s.conjugate()).imag
    return np.array([d_psi_s, d_psi_r]), torque


@dataclass(frozen=True)
class InductionMachine:
    """The motor and its inverter: what the dynamic plant integrates.

    Attributes
    ----------
    circuit
        The equivalent circuit (:func:`equivalent_circuit`).
    inverter
        ``"flux"`` or ``"vf"`` (module docstring).
    boost
        The ``vf`` inverter's voltage at zero frequency, line-to-line rms V (``drive.boost``;
        default: the magnetising current's IR drop, ``sqrt(3/2) R_s psi_N / L_M``).
    rated_frequency
        ``f_N``, Hz.
    """

    circuit: EquivalentCircuit
    inverter: str
    boost: float
    rated_frequency: float

    @classmethod
    def of(cls, design: Design, constants: DriveConstants | None = None) -> InductionMachine:
        """The design's motor and inverter (``motor`` and ``drive`` keys)."""
        circuit = equivalent_circuit(design, constants)
        inverter = design.drive.inverter or "flux"
        if inverter not in INVERTERS:
            raise ParameterError(f"drive.inverter = {inverter!r} is not one of "
                                 + ", ".join(INVERTERS))
        boost = design.drive.boost
        if boost is None:
            boost = (math.sqrt(1.5) * circuit.stator_resistance * circuit.rated_flux
                     / circuit.magnetizing_inductance)
        return cls(circuit=circuit, inverter=inverter, boost=boost,
                   rated_frequency=design.motor.rated_frequency)

    @property
    def held_flux(self) -> bool:
        """Whether the inverter holds the stator flux (``flux``)."""
        return self.inverter == "flux"

    def voltage(self, supply_freq: float) -> float:
        """The ``vf`` inverter's stator voltage, peak phase V, along the frame's real axis."""
        line = self.circuit.rated_voltage * abs(supply_freq) / self.rated_frequency + self.boost
        return math.sqrt(2.0 / 3.0) * line

    def magnetised(self) -> NDArray[np.complex128]:
        """``[psi_s, psi_R]`` at standstill in the steady state of the inverter's zero-frequency
        output: the rated flux (``flux``), or the boost's DC current through ``L_M`` (``vf``)."""
        c = self.circuit
        flux = (c.rated_flux if self.held_flux
                else self.voltage(0.0) / c.stator_resistance * c.magnetizing_inductance)
        return np.array([flux, flux], dtype=complex)

    def steady_torque(self, slip: float, flux: float | None = None) -> float:
        """The steady-state torque (N m) at the slip angular frequency ``slip`` (electrical
        rad/s) and a held stator flux amplitude (V s; default the rated flux)."""
        c = self.circuit
        flux = c.rated_flux if flux is None else flux
        return (1.5 * c.pole_pairs * flux**2 * slip * c.rotor_resistance
                / (c.rotor_resistance**2 + (slip * c.leakage_inductance) ** 2))

    def constants(self) -> NDArray[np.float64]:
        """The compiled step's constants (:func:`mdfms_ctrl.model.compiled_step.advance_dq_steps`)."""
        c = self.circuit
        return np.array([c.stator_resistance, c.rotor_resistance, c.leakage_inductance,
                         c.magnetizing_inductance, float(c.pole_pairs), c.rated_flux,
                         1.0 if self.held_flux else 0.0, self.voltage(0.0),
                         math.sqrt(2.0 / 3.0) * c.rated_voltage / self.rated_frequency])

    def time_step(self) -> float:
        """The longest step the dynamic plant's integration takes, s: a tenth of the fastest of
        the rotor time constant and the stator's transient one ``L_sigma / (R_s + R_R)``, and at
        most 0.1 ms."""
        c = self.circuit
        fastest = c.leakage_inductance / (c.stator_resistance + c.rotor_resistance)
        return min(1e-4, 0.1 * fastest)


FLUX_STATES = ("psi_s_d", "psi_s_q", "psi_r_d", "psi_r_q")
"""The flux linkages' names as states of the linearised ``dq`` plant (V s, synchronous frame; the
``flux`` inverter's plant has the rotor's two only)."""


@dataclass(frozen=True)
class FluxLinearisation:
    """The machine's flux equations (M20-M23, docs/model.md section 9) linearised about steady
    operation at a supply frequency and a shaft speed, in real coordinates.

    Attributes
    ----------
    names
        The flux states (:data:`FLUX_STATES`, or the rotor's two under the ``flux`` inverter).
    flux
        The steady fluxes, V s.
    a
        ``d(flux rates) / d(flux)``.
    speed_column, frequency_column
        ``d(flux rates) / d omega`` (per rad/s of the shaft) and ``d(flux rates) / d f`` (per Hz;
        at 0 Hz the plain inverter's voltage is taken for a small positive frequency).
    torque_row
        ``dM / d(flux)``, N m per V s.
    torque
        The steady torque, N m.
    """

    names: tuple[str, ...]
    flux: NDArray[np.float64]
    a: NDArray[np.float64]
    speed_column: NDArray[np.float64]
    frequency_column: NDArray[np.float64]
    torque_row: NDArray[np.float64]
    torque: float


def flux_linearisation(machine: InductionMachine, supply_freq: float,
                       speed: float) -> FluxLinearisation:
    """The flux equations about their steady state at ``supply_freq`` (Hz) and the shaft's
    ``speed`` (rad/s): the rates are affine in the fluxes and bilinear in the speed and the
    frequency, so the steady state is one linear solve and central differences are exact to
    rounding (:class:`FluxLinearisation`)."""
    held = machine.held_flux
    names = FLUX_STATES[2:] if held else FLUX_STATES
    c = machine.circuit

    def rates(v: NDArray, f: float, w: float) -> tuple[NDArray, float]:
        psi_s = complex(c.rated_flux) if held else complex(v[0], v[1])
        psi_r = complex(v[-2], v[-1])
        u_s = machine.voltage(f if f != 0 else 1e-9)
        d, torque = machine_derivatives(np.array([psi_s, psi_r]), u_s, 2 * math.pi * f, w, c,
                                        held_flux=held)
        out = [d[1].real, d[1].imag] if held else [d[0].real, d[0].imag, d[1].real, d[1].imag]
        return np.array(out), torque

    n = len(names)
    offset, _ = rates(np.zeros(n), supply_freq, speed)
    a = np.column_stack([rates(e, supply_freq, speed)[0] - offset for e in np.eye(n)])
    flux = np.linalg.solve(a, -offset)
    _, torque = rates(flux, supply_freq, speed)
    step_w = 1e-3 * max(1.0, abs(speed))
    speed_column = (rates(flux, supply_freq, speed + step_w)[0]
                    - rates(flux, supply_freq, speed - step_w)[0]) / (2 * step_w)
    step_f = 1e-3 * max(1.0, abs(supply_freq))
    low = supply_freq - step_f if supply_freq != 0 else 0.0
    frequency_column = ((rates(flux, supply_freq + step_f, speed)[0] - rates(flux, low, speed)[0])
                        / (supply_freq + step_f - low))
    step_psi = 1e-6 * max(1.0, float(np.max(np.abs(flux))))
    torque_row = np.array([(rates(flux + step_psi * e, supply_freq, speed)[1]
                            - rates(flux - step_psi * e, supply_freq, speed)[1]) / (2 * step_psi)
                           for e in np.eye(n)])
    return FluxLinearisation(names=names, flux=flux, a=a, speed_column=speed_column,
                             frequency_column=frequency_column, torque_row=torque_row,
                             torque=float(torque))
