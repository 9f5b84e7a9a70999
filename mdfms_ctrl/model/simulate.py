"""A fast fixed-step simulator of the nonlinear coupled plant.

The plant is ``x' = A_mech x + b * (M_dc(f1, omega) - M_friction(v) - M_L)`` (see
:mod:`mdfms_ctrl.model.plant`): linear but for one scalar torque. The simulator splits that torque into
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

The ``dq`` law (:mod:`mdfms_ctrl.model.induction`) adds the machine's flux linkages: its torque is
a state's, not a function of the speed, and the mechanics, the arm and the fluxes are integrated
together by the classical Runge-Kutta scheme in sub-steps short against the machine's electrical
time constants and the arm's fastest mode (always compiled: docs/model.md, section 9). The flux
linkages are the integrator's own state (:attr:`FixedStepIntegrator.flux`), magnetised at the
start.

The step runs in two implementations of the same arithmetic: :meth:`FixedStepIntegrator.step`,
plain Python and the readable reference, and :meth:`FixedStepIntegrator.advance`, which runs the
same step compiled with numba (:mod:`mdfms_ctrl.model.compiled_step`) for runs of many steps (the
simulator's and the closed loop's inner loop, about 20 times faster: docs/model.md, section 6) and
the Python step for short ones, unless the compiled loop is loaded (numba's import and the loop's
load cost a short run more than they save: :data:`COMPILED_FROM_STEPS`). The propagators are matrix
exponentials computed in Python (SciPy) and handed to the compiled loop in a table, one entry per
quantised torque gradient, filled when the loop first asks for a level.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Callable

import control as ct
import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import linalg

from ..errors import ParameterError, SolverError
from .drive import electromagnetic_torque
from .induction import InductionMachine
from .plant import FRICTION_SMOOTHING_SPEED, INPUTS, NONLINEAR_OUTPUTS, CoupledModel

__all__ = ["COMPILED_FROM_STEPS", "PLANT_STEP", "FixedStepIntegrator", "compiled_loop_loaded",
           "kloss_levels", "load_compiled_loop", "simulate", "slewed_step", "steps_per_sample"]

PLANT_STEP = 1e-3
"""The closed loop's longest integration step, s (``run_closed_loop``'s ``max_step``): the plant
within a controller's sample, and the drive's slew, are taken at this step."""


def steps_per_sample(dt: float, max_step: float = PLANT_STEP) -> int:
    """How many equal integration steps of at most ``max_step`` a controller's sample of ``dt``
    seconds takes (the closed loop's, the reference strain's and the drive inversion's: one rule,
    so that each steps the plant as the others do)."""
    return max(1, math.ceil(dt / max_step - 1e-9))


_LAW_CODES = {"vf": 0, "kloss": 1}
"""The torque laws the compiled loop knows (``seed``'s gradient changes with every supply frequency,
so each of its steps needs a propagator of its own: it runs in Python)."""

_LEVEL_OFFSET = 4
"""Table index of the Kloss gradient level 0: levels run from -4 (the slope's minimum is -2.5
quanta, at slip 3^(1/2) critical) to 20 (the small-slip gradient)."""

_LEVELS = 25

COMPILED_FROM_STEPS = 50_000
"""Runs of at least this many steps use the compiled loop (:mod:`mdfms_ctrl.model.compiled_step`),
shorter
ones the Python step, unless the compiled loop is loaded in the process already. Importing numba and
loading the loop from its cache take about 0.7 s, the Python step 5-10 us (``move --controller mpc``,
5000 steps: 0.05 s in Python for 0.7 s compiled; docs/model.md, section 6)."""


def compiled_loop_loaded() -> bool:
    """Whether this process has imported the compiled loop (then every run uses it)."""
    return "mdfms_ctrl.model.compiled_step" in sys.modules


def load_compiled_loop() -> Callable[..., tuple[int, float, bool, int]]:
    """The compiled loop, imported (about 0.7 s the first time in a process): for a process that
    will run many short simulations (a sweep's worker, a benchmark), so that they all use it."""
    from .compiled_step import advance_steps

    return advance_steps


def _float_vector(values: ArrayLike) -> NDArray:
    """``values`` as a contiguous float64 vector, without a copy when it already is one."""
    if (isinstance(values, np.ndarray) and values.dtype == np.float64 and values.ndim == 1
            and values.flags.c_contiguous):
        return values
    return np.ascontiguousarray(values, dtype=float).reshape(-1)


def slewed_step(f_applied: float, command: float, max_step: float) -> tuple[float, float]:
    """One step of the drive slewing from ``f_applied`` towards ``command`` (Hz) by at most
    ``max_step`` Hz, linearly in time, then holding it: the frequency it reaches and its mean over
    the step (``command - d |d| / (2 max_step)`` on a step ``d`` it completes, half-way on one it
    cannot). ``compiled_step.advance_steps`` compiles the same rule into the integrator's loop."""
    delta = command - f_applied
    if abs(delta) > max_step:  # slewing all step long: the mean is half-way
        return f_applied + math.copysign(max_step, delta), f_applied + math.copysign(max_step / 2,
                                                                                      delta)
    return command, command - 0.5 * delta * abs(delta) / max_step


class FixedStepIntegrator:
    """Advances the nonlinear plant by fixed steps of ``h`` seconds (ETD2RK, inputs held).

    Parameters
    ----------
    model
        The plant, from :func:`~mdfms_ctrl.model.plant.build_model`.
    h
        Step in s, > 0. 1 ms is accurate to about 1e-5 relative on the seed plant with 6 modes.
    steps
        How many steps the run will take, if known: a run of fewer than
        :data:`COMPILED_FROM_STEPS` steps uses the Python step unless the compiled loop is loaded
        already (:attr:`compiled`). ``None``: a long run.
    """

    def __init__(self, model: CoupledModel, h: float, *, steps: int | None = None) -> None:
        if not (h > 0 and math.isfinite(h)):
            raise ParameterError(f"step h = {h} s must be finite and > 0 s")
        self.model = model
        self.h = float(h)
        self._long_run = steps is None or steps >= COMPILED_FROM_STEPS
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
        n = model.n_states
        self._table_e = np.zeros((_LEVELS, n, n))
        self._table_phi1 = np.zeros((_LEVELS, n))
        self._table_phi2 = np.zeros((_LEVELS, n))
        self._have = np.zeros(_LEVELS, dtype=np.bool_)
        self._consts = np.array([self._two_pi_over_p, self._k_vf, self._slip_speed_critical,
                                 self._two_breakdown, self._quantum, self._ratio, self._friction,
                                 FRICTION_SMOOTHING_SPEED])
        self.flux = np.zeros(4)
        """The ``dq`` law's flux linkages ``[psi_s d, psi_s q, psi_R d, psi_R q]``, V s
        (synchronous frame), magnetised at the start; the last step's torque in
        :attr:`torque`."""
        self.torque = 0.0
        if self._law == "dq":
            machine = InductionMachine.of(model.design, model.drive)
            magnetised = machine.magnetised()
            self.flux = np.array([magnetised[0].real, magnetised[0].imag, magnetised[1].real,
                                  magnetised[1].imag])
            self._dq = machine.constants()
            fastest_mode = float(np.max(np.abs(np.linalg.eigvals(model.a_mech))))
            longest = min(machine.time_step(), 1.0 / max(fastest_mode, 1e-9))
            self._substeps = max(1, math.ceil(self.h / longest - 1e-9))
            self._mech = np.array([self._ratio, self._friction, FRICTION_SMOOTHING_SPEED])
            from .compiled_step import dq_rates
            n = model.n_states
            self.torque = float(dq_rates(np.zeros(n), self.flux, 0.0, 0.0, model.a_mech,
                                         model.b_torque, self._mech, self._dq, np.empty(n),
                                         np.empty(4)))

    def start_from(self, x: NDArray, flux: NDArray, supply_freq: float) -> None:
        """On the ``dq`` law, start from the flux linkages ``flux`` (a run that continues
        another's, with the mechanical state ``x`` and the applied frequency ``supply_freq``,
        Hz): :attr:`flux` and the torque they give there."""
        if self._law != "dq":
            raise ParameterError("flux linkages are the dq law's state only")
        from .compiled_step import dq_rates
        m = self.model
        n = m.n_states
        self.flux = np.array(flux, dtype=float)
        self.torque = float(dq_rates(np.asarray(x, dtype=float), self.flux, float(supply_freq),
                                     0.0, m.a_mech, m.b_torque, self._mech, self._dq,
                                     np.empty(n), np.empty(4)))

    def dq_arguments(self) -> tuple[NDArray, NDArray, NDArray, NDArray, int]:
        """The ``dq`` law's model arguments of the compiled step
        (:func:`~mdfms_ctrl.model.compiled_step.advance_dq_steps`): ``(a, b, mech, dq,
        substeps)``."""
        if self._law != "dq":
            raise ParameterError("the compiled dq step's arguments are the dq law's only")
        m = self.model
        return m.a_mech, m.b_torque, self._mech, self._dq, self._substeps

    @property
    def compiled(self) -> bool:
        """Whether :meth:`advance` runs the compiled loop: for the ``vf`` and ``kloss`` laws, on a
        long run or once the loop is loaded (:data:`COMPILED_FROM_STEPS`). The two agree to
        rounding (tests/test_simulate.py)."""
        return self._law == "dq" or (self._law in _LAW_CODES
                                     and (self._long_run or compiled_loop_loaded()))

    def _torque_and_gradient(self, supply_freq: float, omega: float) -> tuple[float, float]:
        """Electromagnetic torque (N m) and the speed gradient taken into the linear part.

        The same laws as :func:`~mdfms_ctrl.model.drive.electromagnetic_torque`, in scalar arithmetic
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
        slope = self._k_vf * (1.0 - x2) / ((1.0 + x2) * (1.0 + x2))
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
        """The state one step ``h`` later, with the inputs held over the step (``dq``: and the
        flux linkages, :attr:`flux`)."""
        if self._law == "dq":
            x = np.array(x, dtype=float)
            self._advance_dq(x, np.array([float(supply_freq)]), float(supply_freq),
                             np.array([float(load_torque)]), np.empty((len(x), 2)),
                             np.empty(2), np.empty(2), 0, math.inf)
            return x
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

    def _advance_dq(self, x: NDArray, commands: NDArray, f_applied: float, loads: NDArray,
                    states: NDArray, applied: NDArray, torques: NDArray, start: int,
                    max_rate_step: float) -> tuple[float, bool]:
        """The ``dq`` law's steps (:func:`~mdfms_ctrl.model.compiled_step.advance_dq_steps`), ``x``
        and :attr:`flux` updated in place."""
        from .compiled_step import advance_dq_steps
        m = self.model
        done, f_applied, limited, status = advance_dq_steps(
            x, self.flux, commands, float(max_rate_step), float(f_applied), loads, states, applied,
            torques, start, m.a_mech, m.b_torque, self._mech, self._dq, self.h, self._substeps)
        if status == -2:
            raise SolverError(f"the simulated state became non-finite at step {start + done}")
        self.torque = float(torques[start + len(loads)])
        return f_applied, limited

    def advance(self, x: NDArray, commands: ArrayLike, f_applied: float, loads: ArrayLike,
                states: NDArray, applied: NDArray, start: int, *,
                max_rate_step: float = math.inf,
                torques: NDArray | None = None) -> tuple[NDArray, float, bool]:
        """``len(loads)`` steps, the drive slewing the applied frequency to the commands.

        Step ``i`` moves the applied frequency towards ``commands[i]`` at the drive's rate, at
        most ``max_rate_step`` Hz in the step, and advances the plant by :meth:`step` with the
        frequency's mean over the step (the slew is linear in time: from ``f`` to ``c`` in
        ``|c - f| / max_rate_step`` of the step, then held) and the step's load torque
        ``loads[i]`` (N m). Holding the end value instead made the drive lead its slew by up to
        half a step: at 1 ms the tip's motion was 0.44 % of its peak off a 0.05 ms step on a
        ragged move, with the mean 0.003 % (tests/test_simulate.py; docs/notes, note 11).
        Compiled for the ``vf`` and ``kloss`` laws on long runs (:attr:`compiled`).

        Parameters
        ----------
        x
            State at index ``start``.
        commands
            Supply-frequency command of each step, Hz (a number: held over every step).
        f_applied
            The frequency applied before the first step, Hz.
        loads
            Load torque of each step, N m.
        states, applied
            Series written in place: the state and the applied frequency after step ``i`` at
            column/index ``start + 1 + i``.
        start
            Index of ``x`` in the series.
        max_rate_step
            The drive's largest frequency change per step, Hz (``inf``: none).
        torques
            The ``dq`` law's electromagnetic torque after step ``i`` is written at ``start + 1 +
            i`` (N m; other laws: untouched, their torque is the speed's function).

        Returns
        -------
        tuple
            The last state (a new array), the applied frequency after the last step, and whether
            the rate limit acted in any step.
        """
        loads = _float_vector(loads)
        commands = (np.full(len(loads), float(commands)) if np.ndim(commands) == 0
                    else _float_vector(commands))
        if commands.shape != loads.shape:
            raise ParameterError(f"commands ({commands.shape}) and loads ({loads.shape}) must "
                                 "have one value per step")
        if self._law == "dq":
            x = np.array(x, dtype=float)
            if torques is None:
                torques = np.empty(len(applied))
            f_applied, limited = self._advance_dq(x, commands, f_applied, loads, states, applied,
                                                  torques, start, max_rate_step)
            return x, f_applied, limited
        if not self.compiled:
            limited = False
            for i, load in enumerate(loads):
                if not np.isfinite(x).all():  # as the compiled loop: no non-finite state goes on
                    raise SolverError(f"the simulated state became non-finite at step {start + i}")
                limited = limited or abs(commands[i] - f_applied) > max_rate_step
                f_applied, f_mean = slewed_step(f_applied, float(commands[i]), max_rate_step)
                x = self.step(x, f_mean, float(load))
                states[:, start + 1 + i] = x
                applied[start + 1 + i] = f_applied
            return x, f_applied, limited
        advance_steps = load_compiled_loop()
        x = np.array(x, dtype=float)
        law = _LAW_CODES[self._law]
        done, any_limited = 0, False
        while True:
            steps, f_applied, limited, missing = advance_steps(
                x, commands[done:], float(max_rate_step), float(f_applied), loads[done:], states,
                applied, start + done, law, self._consts, self._table_e, self._table_phi1,
                self._table_phi2, self._have, _LEVEL_OFFSET)
            done += steps
            any_limited = any_limited or limited
            if missing == -1:
                return x, f_applied, any_limited
            if missing == -2:
                raise SolverError(f"the simulated state became non-finite at step {start + done}")
            gradient = (self._k_vf if law == 0
                        else (missing - _LEVEL_OFFSET) * self._quantum)
            e, phi1_b, phi2_b = self._propagators(gradient)
            self._table_e[missing], self._table_phi1[missing] = e, phi1_b
            self._table_phi2[missing] = phi2_b
            self._have[missing] = True


def kloss_levels(integrator: FixedStepIntegrator) -> tuple[int, int, tuple[NDArray, NDArray,
                                                                             NDArray]]:
    """Every propagator the compiled loop may ask for on the ``kloss`` law: ``(levels, the
    index of level 0, (E, h phi1 b, h phi2 b) stacked by level)``, level ``i`` the torque
    gradient ``(i - offset)`` quanta (for the plant FMU, which has no Python to ask)."""
    if integrator.model.torque_law != "kloss":
        raise ParameterError("the propagator levels are the kloss law's")
    stacked = [integrator._propagators((level - _LEVEL_OFFSET) * integrator._quantum)
               for level in range(_LEVELS)]
    return _LEVELS, _LEVEL_OFFSET, tuple(np.stack([p[i] for p in stacked]) for i in range(3))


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
    integrator = FixedStepIntegrator(model, dt / substeps, steps=(len(t) - 1) * substeps)
    states = np.empty((model.n_states, len(t)))
    states[:, 0] = x
    torque = np.empty(len(t))  # the dq law's (a state's)
    torque[0] = integrator.torque
    block = max(1, 100_000 // substeps)  # grid intervals per compiled call: bounded memory
    for first in range(0, len(t) - 1, block):
        last = min(first + block, len(t) - 1)
        steps = (last - first) * substeps
        inner = np.empty((model.n_states, steps + 1))
        torques = np.empty(steps + 1)
        x, _, _ = integrator.advance(x, np.repeat(f[first:last], substeps), f[first],
                                     np.repeat(load[first:last], substeps), inner,
                                     np.empty(steps + 1), 0, torques=torques)
        states[:, first + 1:last + 1] = inner[:, substeps::substeps]
        torque[first + 1:last + 1] = torques[substeps::substeps]
    if not np.all(np.isfinite(states)):
        raise SolverError("the simulated state became non-finite")
    outputs = plant_outputs(model, states, f, load,
                            torque=torque if model.torque_law == "dq" else None)
    return ct.TimeResponseData(
        t, outputs, states, np.vstack([f, load]),
        output_labels=list(NONLINEAR_OUTPUTS), state_labels=list(model.state_names),
        input_labels=list(INPUTS), sysname=f"{model.coupling} {model.torque_law} plant",
    )


def plant_outputs(model: CoupledModel, states: NDArray, supply_freq: NDArray,
                  load_torque: NDArray, *, torque: NDArray | None = None) -> NDArray:
    """The nonlinear plant's outputs (rows as ``NONLINEAR_OUTPUTS``) for states over time; the
    ``dq`` law's ``torque`` (N m, one per state) is its integrator's."""
    c_mech, d_torque = model.output_matrices()
    omega = states[1]
    if model.torque_law == "dq":
        if torque is None:
            raise ParameterError("the dq law's outputs need the integrator's torque series")
        torque = np.asarray(torque, dtype=float)
    else:
        torque = electromagnetic_torque(model.torque_law, model.drive, supply_freq, omega)
    net = torque - model.friction_torque(model.ratio * omega) - load_torque
    y = c_mech @ states + np.outer(d_torque, net)
    slip_speed = 2 * math.pi * supply_freq / model.drive.pole_pairs - omega
    return np.vstack([y, torque, slip_speed])
