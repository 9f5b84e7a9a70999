"""The supply frequencies that make the induction machine of the ``dq`` law give a planned torque:
the drive-aware command of an open-loop plan (docs/controllers.md, "On the dq plant").

A plan is made on the V/f model, where the torque is ``k_vf`` times the slip speed at once. On the
``dq`` plant (:mod:`mdfms_ctrl.model.induction`) the torque is a state's: it follows the slip with
the rotor flux's time constant, and under the plain V/f inverter the stator flux's angle and size
move with the frequency too. The command here inverts the machine along the plan, sample by
sample: with the shaft on the plan's speed (linear between the samples' starts), the machine's
fluxes carried from sample to sample and the drive slewing as the plant's does, each sample's
command is the one under which the torque at the sample's end is the curve through the V/f
model's sample means, placed at the samples' middles. Its sample means are then the plan's
smoothed by ``[1, 2, 1] / 4``: the same torque impulse in all and at the same times, so the
mechanics make the plan's motion, as the Kloss compensation of
:func:`~mdfms_ctrl.control.planner.drive_command` does for the static curve. (Matching each
sample's mean within the sample instead is a dead-beat inverse of the rotor flux's lag: its
commands alternate and grow to the slew's limits.) The samples after the plan's end hold the
shaft at rest while the fluxes settle (:data:`SETTLE_TIME_CONSTANTS`).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray
from scipy import optimize

from ..model.compiled_step import advance_dq_steps
from ..model.induction import InductionMachine
from ..model.plant import CoupledModel
from ..model.simulate import steps_per_sample

__all__ = ["SETTLE_TIME_CONSTANTS", "dq_command"]

SETTLE_TIME_CONSTANTS = 5.0
"""Samples are added after the plan's end for this many of the machine's slowest electrical time
constants (the rotor's ``L_sigma / R_R``; under the ``vf`` inverter the stator's ``L_M / R_s``),
commanding the torque that holds the shaft at rest while the fluxes settle."""


class _Sample(NamedTuple):
    """One sample of the inversion: the machine and the drive as the plant steps them, the shaft
    prescribed (``x = [acceleration, speed, torque's integral]``, ``x1' = x0``, ``x2' =
    torque``; no friction: the plan's torque is the net one)."""

    constants: NDArray[np.float64]
    steps: int
    h: float
    substeps: int
    max_df: float
    a: NDArray[np.float64]
    b: NDArray[np.float64]
    mech: NDArray[np.float64]

    @classmethod
    def of(cls, machine: InductionMachine, rate: float, dt: float) -> _Sample:
        steps = steps_per_sample(dt)
        h = dt / steps
        a = np.zeros((3, 3))
        a[1, 0] = 1.0
        return cls(constants=machine.constants(), steps=steps, h=h,
                   substeps=max(1, math.ceil(h / machine.time_step() - 1e-9)), max_df=rate * h,
                   a=a, b=np.array([0.0, 0.0, 1.0]), mech=np.array([1.0, 0.0, 1.0]))

    def run(self, command: float, speed: float, accel: float, flux: NDArray[np.float64],
            f_applied: float) -> tuple[float, NDArray[np.float64], float]:
        """The torque (N m) at the sample's end under ``command`` (Hz), the fluxes and the
        applied frequency there."""
        x = np.array([accel, speed, 0.0])
        flux = flux.copy()
        n = self.steps
        torques = np.empty(n + 1)
        _, f_end, _, _ = advance_dq_steps(
            x, flux, np.full(n, command), self.max_df, f_applied, np.zeros(n),
            np.empty((3, n + 1)), np.empty(n + 1), torques, 0, self.a, self.b, self.mech,
            self.constants, self.h, self.substeps)
        return float(torques[n]), flux, f_end


def dq_command(model: CoupledModel, speeds: NDArray[np.float64], torques: NDArray[np.float64],
               dt: float) -> NDArray[np.float64]:
    """The commands (Hz, one per sample of ``dt`` s) under which the design's ``dq`` machine,
    magnetised at rest, gives each sample the mean torque ``torques[k]`` (N m) while the shaft
    runs from ``speeds[k]`` to ``speeds[k + 1]`` (rad/s; ``len(speeds) = len(torques) + 1``);
    then samples at rest (module docstring). A torque out of the drive's reach in a sample takes
    the slew's limit."""
    machine = InductionMachine.of(model.design, model.drive)
    drive = model.design.drive
    sample = _Sample.of(machine, drive.max_frequency_rate, dt)
    c = machine.circuit
    slowest = (c.rotor_time_constant if machine.held_flux
               else max(c.rotor_time_constant, c.magnetizing_inductance / c.stator_resistance))
    rest = math.ceil(SETTLE_TIME_CONSTANTS * slowest / dt)
    speeds = np.concatenate([speeds, np.zeros(rest)])
    # the torque wanted at each sample's end: the curve through the samples' means at their
    # middles (a sample's mean matched within it makes the commands alternate)
    means = np.concatenate([torques, np.zeros(rest + 1)])
    torques = 0.5 * (means[:-1] + means[1:])

    magnetised = machine.magnetised()
    flux = np.array([magnetised[0].real, magnetised[0].imag, magnetised[1].real,
                     magnetised[1].imag])
    commands = np.empty(len(torques))
    f_applied, reach, limit = 0.0, drive.max_frequency_rate * dt, drive.max_frequency
    for k, wanted in enumerate(torques):
        speed, accel = speeds[k], (speeds[k + 1] - speeds[k]) / dt

        def miss(command: float, speed: float = speed, accel: float = accel,
                 flux: NDArray = flux, f_applied: float = f_applied,
                 wanted: float = wanted) -> float:
            return sample.run(command, speed, accel, flux, f_applied)[0] - wanted

        low, high = max(-limit, f_applied - reach), min(limit, f_applied + reach)
        if miss(low) >= 0:
            command = low
        elif miss(high) <= 0:
            command = high
        else:
            command = optimize.brentq(miss, low, high, xtol=1e-10, rtol=1e-12)
        _, flux, f_applied = sample.run(command, speed, accel, flux, f_applied)
        commands[k] = command
    return commands
