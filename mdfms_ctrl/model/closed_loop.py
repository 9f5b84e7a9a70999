"""The closed-loop simulation: a sampled controller on the nonlinear plant, through real sensors
and a rate-limited drive.

The loop, every controller sample ``k`` (time ``t_k = k dt``):

1. the sensors read the plant: the motor encoder (finite counts per revolution, converted to slider
   position), the root strain gauge (with seeded Gaussian noise), optionally a tip accelerometer;
2. ``controller.step(t_k, measurement)`` returns the supply-frequency command in Hz;
3. the command is held for ``dt`` (sample-and-hold) and clipped to the drive's range; the drive
   slews the applied frequency towards it at no more than ``max_frequency_rate``;
4. the plant (:meth:`~mdfms_ctrl.model.simulate.FixedStepIntegrator.advance`, the compiled loop)
   advances in internal steps of at most ``max_step``, with the load-torque disturbance.

A command that is not finite is refused with :class:`~mdfms_ctrl.errors.SolverError`: controllers
fall back to a safe command themselves and never return NaN.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from ..checks import check_array, check_integer, check_number
from ..errors import ParameterError, SolverError
from .metrics import MoveMetrics, Tolerances, move_metrics
from .plant import NONLINEAR_OUTPUTS, CoupledModel, build_model, state_projection
from .simulate import PLANT_STEP, FixedStepIntegrator, plant_outputs, steps_per_sample

__all__ = [
    "MAX_SIMULATION_STEPS",
    "ClosedLoopResult",
    "Controller",
    "Measurement",
    "Sensors",
    "check_load",
    "reachable_command",
    "run_closed_loop",
]


def reachable_command(u: float, u_prev: float, max_frequency: float, max_step: float) -> float:
    """The command ``u`` (Hz) as the drive can reach it within one sample from ``u_prev``: within
    its range ``+/- max_frequency`` and within ``max_step`` (Hz, its slew rate times the sample
    time) of ``u_prev``. The feedback controllers send what this returns, so that their filters
    predict with the command the drive applies (``u_prev`` is one such, inside the range)."""
    return min(max(u, u_prev - max_step, -max_frequency), u_prev + max_step, max_frequency)


MAX_SIMULATION_STEPS = 2_000_000
"""The most internal integration steps of one run (2000 s at 1 ms; about 0.5 GB of series for the
6-mode plant): a cap against durations or steps that would need gigabytes."""


@dataclass(frozen=True)
class Measurement:
    """What the controller sees at one sample.

    Attributes
    ----------
    slider_pos
        Slider position from the motor encoder, m (quantised to one count).
    root_strain
        Root surface strain from the strain gauge, dimensionless, with noise.
    tip_accel
        End-effector acceleration from the accelerometer, m/s^2, with noise; ``None`` without one.
    plant_state
        The simulated plant's true state, for full-state (LQR) designs only; a real controller
        has no such signal.
    """

    slider_pos: float
    root_strain: float
    tip_accel: float | None = None
    plant_state: NDArray[np.float64] | None = None


@runtime_checkable
class Controller(Protocol):
    """A sampled controller: reset, then one supply-frequency command (Hz) per sample."""

    dt: float
    """Sample time in s."""

    def reset(self) -> None:
        """Return to the initial state (before a run)."""

    def step(self, t: float, measurement: Measurement) -> float:
        """The supply-frequency command in Hz for the sample at time ``t``."""

    def stats(self) -> dict[str, Any]:
        """Controller statistics for the run (solve times, fallbacks, ...)."""


@dataclass(frozen=True)
class Sensors:
    """Sensor models.

    Attributes
    ----------
    encoder_counts
        Motor-encoder counts per revolution (quantisation of the motor angle).
    strain_noise
        Standard deviation of the strain-gauge noise (strain).
    accelerometer
        Whether a tip accelerometer is fitted.
    accel_noise
        Standard deviation of its noise, m/s^2.
    seed
        Seed of the noise generator: equal seeds give equal runs.
    strain_gain
        The strain gauge's gain and sign relative to the true root surface strain (a rig's gauge
        is known to about 10 %; identification fits it, docs/identification.md).
    """

    encoder_counts: int = 4096
    strain_noise: float = 1e-7
    accelerometer: bool = False
    accel_noise: float = 0.01
    seed: int = 0
    strain_gain: float = 1.0

    def __post_init__(self) -> None:
        check_integer("encoder_counts", self.encoder_counts, low=1, high=2**31,
                      unit="counts/rev")
        object.__setattr__(self, "strain_noise",
                           check_number("strain_noise", self.strain_noise, low=0, high=1.0))
        object.__setattr__(self, "accel_noise",
                           check_number("accel_noise", self.accel_noise, "m/s^2", low=0,
                                        high=1e4))
        if not isinstance(self.accelerometer, bool):
            raise ParameterError(f"accelerometer = {self.accelerometer!r} must be True or False")
        check_integer("seed", self.seed, low=0, high=2**63 - 1)
        gain = check_number("strain_gain", self.strain_gain, low=-10, high=10)
        if abs(gain) < 0.1:
            raise ParameterError(f"strain_gain = {gain:g} is outside the allowed range: "
                                 "0.1 <= |strain_gain| <= 10")
        object.__setattr__(self, "strain_gain", gain)

    def encoder_resolution(self, ratio: float) -> float:
        """Slider travel per encoder count, m."""
        return 2 * math.pi * ratio / self.encoder_counts

    def read(self, rng: np.random.Generator, resolution: float, slider_pos: float,
             root_strain: float, tip_accel: float | None = None
             ) -> tuple[float, float, float | None]:
        """What the sensors give for the plant's true signals: the encoder's position (quantised
        to ``resolution``, m), the gauge's strain and, with an accelerometer, its acceleration
        (``tip_accel`` then needed), each with its noise drawn from ``rng`` in that order (the
        simulator's and an FMU plant's loops read through this one function)."""
        strain = self.strain_gain * root_strain + self.strain_noise * rng.standard_normal()
        accel = None
        if self.accelerometer:
            if tip_accel is None:
                raise ParameterError("an accelerometer needs the tip's acceleration")
            accel = tip_accel + self.accel_noise * rng.standard_normal()
        return resolution * round(slider_pos / resolution), strain, accel


@dataclass
class ClosedLoopResult:
    """A closed-loop run: series on the internal grid, series at controller samples, and metrics.

    ``series`` holds, on the internal grid ``t``: ``supply_freq`` (applied, Hz), ``command`` (Hz),
    ``motor_speed`` (rad/s), ``slider_pos`` (m), ``slider_vel`` (m/s), ``tip_deflection`` (m),
    ``root_strain``, ``motor_torque`` (N m), ``slip_speed`` (rad/s), ``load_torque`` (N m), and
    what a recorder reads through the same sensors on that grid, ``meas_slider_pos`` (m),
    ``meas_root_strain`` and, with an accelerometer, ``meas_tip_accel`` (m/s^2) (noise of its own;
    :func:`mdfms_ctrl.rig.records.record_from_result`). ``sampled`` holds the plant's signals at the
    controller's samples (``sampled["t"]``) and the ``meas_*`` channels the controller saw.
    """

    name: str
    dt: float
    target: float
    series: dict[str, NDArray[np.float64]]
    sampled: dict[str, NDArray[np.float64]]
    metrics: MoveMetrics
    frequency_limit_hits: int
    rate_limit_hits: int
    controller_stats: dict[str, Any] = field(default_factory=dict)
    sampled_states: NDArray[np.float64] | None = None
    """The plant's state at each controller sample (columns; after a payload change in the new
    plant's coordinates): where a run that continues this one starts (``initial_state``)."""
    sampled_fluxes: NDArray[np.float64] | None = None
    """On the ``dq`` law, the machine's flux linkages at each controller sample (columns,
    :attr:`~mdfms_ctrl.model.simulate.FixedStepIntegrator.flux`): a continuing run's
    ``initial_flux``; None on the other laws."""

    def warnings(self) -> list[str]:
        """What went wrong inside the controller during the run, one sentence each: solver
        fallbacks (with the solver's outcomes) and sensor samples it could not use."""
        stats = self.controller_stats
        out = []
        if stats.get("fallbacks"):
            outcomes = ", ".join(f"{k} x{v}" for k, v in stats.get("solver_outcomes", {}).items()
                                 if k not in ("OSQP_SOLVED", "OSQP_SOLVED_INACCURATE",
                                              "DAQP_SOLVED", "DAQP_SOLVED_SOFT"))
            out.append(f"{self.name}: {stats['fallbacks']} steps fell back to the previous plan "
                       f"({outcomes or 'no solution'})")
        if stats.get("rejected_samples"):
            out.append(f"{self.name}: {stats['rejected_samples']} sensor samples were not finite "
                       "and were not used (the estimate was predicted through them)")
        radius = stats.get("dq_loop_spectral_radius")
        if radius is not None and radius >= 1.0:
            why = ("it was designed on the quasi-static torque law"
                   if stats.get("dq_loop_design_law", "vf") == "vf" else
                   "it was designed on those dynamics with fewer modes than the plant's")
            out.append(f"{self.name}: its feedback's linear loop on the plant with the induction "
                       f"machine's flux dynamics is unstable (spectral radius {radius:.4f} at "
                       f"standstill): {why}")
        if stats.get("estimates_at_range_edge"):
            out.append(f"{self.name}: {stats['estimates_at_range_edge']} arm estimates at the edge "
                       f"of the estimator's range (+/-{100 * stats['estimator_band']:.0f} % "
                       "first-mode error): the arm may be farther off than the move's band says "
                       "(model.first_mode_uncertainty)")
        return out

    def as_json(self, *, with_series: bool = True) -> dict[str, Any]:
        """The result as the ``move`` command's JSON (docs/cli.md)."""
        metrics = self.metrics.as_json()
        metrics["frequency_limit_hits"] = self.frequency_limit_hits
        metrics["rate_limit_hits"] = self.rate_limit_hits
        out: dict[str, Any] = {"controller": self.name, "sample_time_s": self.dt,
                               "target_m": self.target, "metrics": metrics,
                               "controller_stats": self.controller_stats,
                               "warnings": self.warnings()}
        if with_series:
            s = self.sampled
            out["series"] = {"t": s["t"].tolist(), "supply_freq_hz": s["supply_freq"].tolist(),
                             "slider_pos_m": s["slider_pos"].tolist(),
                             "tip_deflection_m": s["tip_deflection"].tolist()}
        return out


def check_load(plant: CoupledModel, value: float, t: float = 0.0) -> float:
    """``value`` (N m at the shaft) if the motor can still turn against it and the friction, or
    :class:`~mdfms_ctrl.errors.ParameterError` (the load, with the friction, at or above the
    breakdown torque: the motor would stall)."""
    drive = plant.drive
    headroom = drive.breakdown_torque - drive.load_torque
    if abs(value) >= headroom:
        raise ParameterError(
            f"load_torque = {value:g} N m at t = {t:g} s with the friction {drive.load_torque:.3g} "
            f"N m reaches the motor's breakdown torque {drive.breakdown_torque:.3g} N m: the "
            f"motor stalls; allowed |load_torque| < {headroom:.3g} N m")
    return value


def run_closed_loop(
    plant: CoupledModel,
    controller: Controller,
    *,
    target: float,
    duration: float,
    sensors: Sensors = Sensors(),
    load_torque: float | Callable[[float], float] = 0.0,
    max_step: float = PLANT_STEP,
    tolerances: Tolerances | None = None,
    name: str = "controller",
    delay_samples: int = 0,
    payload_change: tuple[float, float] | None = None,
    initial_state: NDArray[np.float64] | None = None,
    initial_supply: float = 0.0,
    initial_flux: NDArray[np.float64] | None = None,
) -> ClosedLoopResult:
    """Run ``controller`` on the nonlinear ``plant`` from rest (or ``initial_state``) for
    ``duration`` seconds.

    Parameters
    ----------
    plant
        The simulated plant (typically Kloss law, two-way coupling, 6 modes).
    controller
        Any object with the :class:`Controller` protocol.
    target
        Slider target position in m (for the metrics).
    duration
        Length of the run in s.
    sensors
        Sensor models and noise seed.
    load_torque
        Load-torque disturbance at the shaft in N m, constant or a function of time; it must stay
        finite and, with the friction, below the motor's breakdown torque.
    max_step
        Largest internal integration step in s.
    tolerances
        Settling tolerances of the metrics.
    name
        Name of the run (the controller's name in reports).
    delay_samples
        Computation delay: the command computed at sample ``k`` reaches the drive at sample
        ``k + delay_samples`` (the previous command is held meanwhile). 0: at once.
    payload_change
        ``(t, mass)``: at the first sample at or after ``t`` s the end effector's mass becomes
        ``mass`` kg (a part picked, or dropped), unknown to the controller. The arm's deflection
        and its rate are carried onto the new plant's modes by mass-orthogonal projection
        (:func:`~mdfms_ctrl.model.plant.state_projection`): the picked part is taken at rest.
    initial_state, initial_supply
        The plant's state at ``t = 0`` (its ``n_states``, the slider position in the run's own
        frame) and the drive's applied frequency there, Hz (a run that continues another one, as
        a cycle's segments do: :attr:`ClosedLoopResult.sampled_states`). Default: at rest.
    initial_flux
        On the ``dq`` law, the machine's flux linkages at ``t = 0`` (four, V s:
        :attr:`ClosedLoopResult.sampled_fluxes`), which a run from ``initial_state`` needs there;
        default: magnetised at standstill.
    """
    dt = check_number("controller sample time dt", controller.dt, "s", low=0, low_open=True)
    duration = check_number("duration", duration, "s", low=dt, low_open=True)
    target = check_number("target", target, "m")
    max_step = check_number("max_step", max_step, "s", low=0, low_open=True)
    samples = round(duration / dt)
    delay = check_integer("delay_samples", delay_samples, low=0, high=100, unit="samples")
    change_at = None
    if payload_change is not None:
        try:
            change_time, change_mass = payload_change
        except (TypeError, ValueError):
            raise ParameterError(f"payload_change = {payload_change!r} must be (time s, mass kg)"
                                 ) from None
        change_time = check_number("payload change time", change_time, "s", low=0)
        changed = plant.design.replace(**{"arm.tip_mass": check_number(
            "payload change mass", change_mass, "kg", low=0, high=100)})
        new_plant = build_model(changed, modes=plant.modes, coupling=plant.coupling,
                                torque_law=plant.torque_law)
        change_at = math.ceil(change_time / dt - 1e-9)
    substeps = steps_per_sample(dt, max_step)
    if samples * substeps > MAX_SIMULATION_STEPS:
        raise ParameterError(
            f"duration = {duration:g} s at dt = {dt:g} s and max_step = {max_step:g} s needs "
            f"{samples * substeps:.3g} integration steps: at most {MAX_SIMULATION_STEPS:.3g} "
            "(shorten the duration or lengthen the steps)")
    if not isinstance(sensors, Sensors):
        raise ParameterError(f"sensors = {sensors!r} is not a Sensors")
    h = dt / substeps
    integrator = FixedStepIntegrator(plant, h, steps=samples * substeps)
    drive = plant.design.drive
    max_f, max_df = drive.max_frequency, drive.max_frequency_rate * h
    rng = np.random.default_rng(sensors.seed)
    resolution = sensors.encoder_resolution(plant.ratio)
    if callable(load_torque):
        def load_fn(t: float) -> float:
            value = load_torque(t)
            if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(
                    value):
                raise ParameterError(f"load_torque(t) returned {value!r} at t = {t:g} s: a "
                                     "finite torque in N m is needed")
            return check_load(plant, float(value), t)
        constant_loads = None
    else:
        constant = check_load(plant, check_number("load_torque", load_torque, "N m"))

        def load_fn(t: float) -> float:
            return constant
        constant_loads = np.full(substeps, constant)
    n_int = samples * substeps + 1
    states = np.empty((plant.n_states, n_int))
    applied = np.empty(n_int)
    command_series = np.empty(n_int)
    loads = np.empty(n_int)
    torques = np.zeros(n_int)  # the dq law's electromagnetic torque (a state's)
    torques[0] = integrator.torque
    x = np.zeros(plant.n_states)
    if initial_flux is not None and plant.torque_law != "dq":
        raise ParameterError(f"initial_flux is for the dq law; model.torque_law = "
                             f"{plant.torque_law!r} has no fluxes")
    if initial_state is not None:
        if plant.torque_law == "dq" and initial_flux is None:
            raise ParameterError("initial_state on the dq law needs initial_flux (the machine's "
                                 "flux linkages in that state; ClosedLoopResult.sampled_fluxes)")
        x = check_array("initial_state", initial_state).copy()
        if x.shape != (plant.n_states,):
            raise ParameterError(f"initial_state has {x.size} entries: the plant has "
                                 f"{plant.n_states} states")
    states[:, 0] = x
    f_applied = check_number("initial_supply", initial_supply, "Hz")
    supply_at_start = f_applied
    if initial_flux is not None:
        flux = check_array("initial_flux", initial_flux, "V s").copy()
        if flux.shape != (4,):
            raise ParameterError(f"initial_flux has {flux.size} entries: the dq law has 4 "
                                 "(psi_s d, psi_s q, psi_R d, psi_R q)")
        integrator.start_from(x, flux, f_applied)
        torques[0] = integrator.torque
    fluxes = np.empty((4, samples + 1)) if plant.torque_law == "dq" else None
    if fluxes is not None:
        fluxes[:, 0] = integrator.flux
    freq_hits = rate_hits = 0
    strain_row = plant.output_matrices()[0][4]
    seen = np.full((3, samples + 1), np.nan)  # what the controller saw: encoder, strain, accel
    controller.reset()
    command = 0.0
    pending = [0.0] * delay  # commands computed but not yet at the drive
    held = np.empty(substeps)  # the command held over one sample's internal steps
    segments = [(0, plant)]  # (first internal index, plant model) for the outputs

    def read(x: NDArray, f_applied: float, load_now: float) -> tuple[float, float, float | None]:
        """The encoder (quantised), the gauge and the accelerometer (noisy) on the plant in use."""
        accel = None
        if sensors.accelerometer:
            accel = float(plant_outputs(plant, x[:, None], np.array([f_applied]),
                                        np.array([load_now]),
                                        torque=np.array([integrator.torque]))[5, 0])
        return sensors.read(rng, resolution, float(x[0]), float(strain_row @ x), accel)

    j = 0
    for k in range(samples):
        t_k = k * dt
        if change_at is not None and k == change_at:
            x = state_projection(plant, new_plant) @ x
            states[:, j] = x  # this sample in the new plant's coordinates, as its outputs are
            plant = new_plant
            flux = integrator.flux  # the machine is the same: its fluxes carry over
            integrator = FixedStepIntegrator(plant, h, steps=samples * substeps)
            integrator.flux = flux
            strain_row = plant.output_matrices()[0][4]
            segments.append((j, plant))
        load_now = float(load_fn(t_k))
        position, strain, accel = read(x, f_applied, load_now)
        measured = Measurement(slider_pos=position, root_strain=strain, tip_accel=accel,
                               plant_state=x)
        seen[:, k] = (position, strain, math.nan if accel is None else accel)
        command = float(controller.step(t_k, measured))
        if not math.isfinite(command):
            raise SolverError(f"controller {name!r} returned a non-finite command at t = {t_k:g} s")
        if delay:
            pending.append(command)
            command = pending.pop(0)
        if abs(command) > max_f:
            freq_hits += 1
            command = math.copysign(max_f, command)
        step_loads = (constant_loads if constant_loads is not None
                      else np.array([load_fn((j + i) * h) for i in range(substeps)]))
        held.fill(command)
        x, f_applied, limited = integrator.advance(x, held, f_applied, step_loads, states,
                                                   applied, j, max_rate_step=max_df,
                                                   torques=torques)
        command_series[j + 1:j + 1 + substeps] = command
        loads[j + 1:j + 1 + substeps] = step_loads
        load_now = float(step_loads[-1])
        j += substeps
        rate_hits += limited
        if fluxes is not None:
            fluxes[:, k + 1] = integrator.flux
    applied[0], command_series[0], loads[0] = (supply_at_start, command_series[1],
                                               float(load_fn(0.0)))
    if not np.all(np.isfinite(states)):
        raise SolverError("the closed-loop state became non-finite")
    t = np.arange(n_int) * h
    bounds = [start for start, _model in segments[1:]] + [n_int]
    outputs = np.hstack([plant_outputs(model, states[:, start:stop], applied[start:stop],
                                       loads[start:stop], torque=torques[start:stop])
                         for (start, model), stop in zip(segments, bounds, strict=True)])
    names = list(NONLINEAR_OUTPUTS)
    series = {"t": t, "supply_freq": applied, "command": command_series, "load_torque": loads}
    for key in ("motor_speed", "slider_pos", "slider_vel", "tip_deflection", "root_strain",
                "motor_torque", "slip_speed"):
        series[key] = outputs[names.index(key)]
    # the recorder: the same sensors read on the internal grid, with noise of their own (the
    # controller's noise stream is untouched), for records of the run (mdfms_ctrl.rig.records)
    recorder = np.random.default_rng([sensors.seed, 1])
    series["meas_slider_pos"] = resolution * np.round(series["slider_pos"] / resolution)
    series["meas_root_strain"] = (sensors.strain_gain * series["root_strain"]
                                  + sensors.strain_noise * recorder.standard_normal(n_int))
    if sensors.accelerometer:
        series["meas_tip_accel"] = (outputs[names.index("tip_accel")]
                                    + sensors.accel_noise * recorder.standard_normal(n_int))
    sampled = {key: value[::substeps] for key, value in series.items()
               if not key.startswith("meas_")}
    sampled_states = states[:, ::substeps].copy()
    # the last sample (after the run: no controller saw it) as the sensors read it
    position, strain, accel = read(x, f_applied, load_now)
    seen[:, -1] = (position, strain, math.nan if accel is None else accel)
    sampled["meas_slider_pos"] = seen[0]
    sampled["meas_root_strain"] = seen[1]
    if sensors.accelerometer:
        sampled["meas_tip_accel"] = seen[2]
    metrics = move_metrics(t, series["slider_pos"], series["slider_vel"],
                           series["tip_deflection"], series["motor_torque"], series["slip_speed"],
                           target=target, critical_slip_speed=plant.drive.critical_slip_speed,
                           tolerances=tolerances or Tolerances())
    stats = controller.stats() if hasattr(controller, "stats") else {}
    return ClosedLoopResult(name=name, dt=dt, target=target, series=series, sampled=sampled,
                            metrics=metrics, frequency_limit_hits=freq_hits,
                            rate_limit_hits=int(rate_hits), controller_stats=stats,
                            sampled_states=sampled_states, sampled_fluxes=fluxes)
