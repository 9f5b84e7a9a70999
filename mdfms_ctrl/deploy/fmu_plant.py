"""A controller against a plant you bring: an FMI 2.0 co-simulation FMU in the loop (docs/deploy.md,
"Controllers against an FMU plant").

The FMU is stepped over each controller sample in the toolbox's own loop's internal steps
(:data:`MAX_STEP`), the command held over the sample, as :func:`~mdfms_ctrl.model.closed_loop.
run_closed_loop` holds it, by FMPy (``pip install fmpy``): its outputs at each sample's start are
read through the same sensor models, the same noise stream and the same computation delay, and the
run's series and metrics are taken on the same grid. The FMU must have the input ``supply_freq``
(Hz; ``load_torque``, N m, too where a load is given) and the outputs ``slider_pos``,
``slider_vel``, ``tip_deflection``, ``root_strain``, ``motor_speed`` and ``motor_torque``;
``tip_accel`` where the sensors have an accelerometer, and ``slip_speed`` where it has it (the
toolbox's own plant FMU, :mod:`~mdfms_ctrl.deploy.fmu`, has all of them).

What the loop cannot see inside the FMU it takes from the design the controller was made for: the
encoder's resolution (the screw's ratio) and the critical slip the peak slip is a share of; an FMU
without ``slip_speed`` has its slip from the *commanded* supply frequency (its drive slews inside
it: on a move that steps its command, the peak slip is then off). ``supply_freq`` in the run's
series is the command.
"""

from __future__ import annotations

import math
import shutil
from collections.abc import Callable
from pathlib import Path

import numpy as np

from ..checks import check_number
from ..control.spec import ControllerSetup, MoveSpec
from ..errors import ParameterError, SolverError
from ..model.closed_loop import ClosedLoopResult, Measurement, Sensors
from ..model.metrics import Tolerances, move_metrics
from ..model.parameters import Design
from ..model.plant import build_model

__all__ = ["FMU_PLANT_INPUTS", "FMU_PLANT_OUTPUTS", "MAX_STEP", "simulate_move_on_fmu"]

MAX_STEP = 1e-3
"""The longest communication step, s: each controller sample is stepped in ``ceil(dt / 1 ms)``
equal steps, the toolbox's own loop's internal grid (its ``max_step``), on which the run's
series and metrics are taken."""

FMU_PLANT_INPUTS = ("supply_freq",)
"""The inputs a plant FMU must have (``load_torque`` too where a load is given)."""

FMU_PLANT_OUTPUTS = ("slider_pos", "slider_vel", "tip_deflection", "root_strain", "motor_speed",
                     "motor_torque")
"""The outputs a plant FMU must have (``tip_accel`` too with an accelerometer)."""


class _FmuPlant:
    """One instance of the FMU, its variables by name, stepped one sample at a time."""

    def __init__(self, path: Path) -> None:
        try:
            from fmpy import extract, read_model_description
            from fmpy.fmi2 import FMU2Slave
        except ImportError:  # pragma: no cover - fmpy is a test dependency
            raise ParameterError("--plant-fmu needs FMPy: pip install fmpy") from None
        if not path.is_file():
            raise ParameterError(f"--plant-fmu = {str(path)!r}: no such file")
        try:
            description = read_model_description(str(path))
        except Exception as exc:  # FMPy raises several kinds on a file that is not an FMU
            raise ParameterError(f"--plant-fmu = {str(path)!r} is not an FMU FMPy reads: "
                                 f"{exc}") from None
        if description.fmiVersion != "2.0" or description.coSimulation is None:
            raise ParameterError(f"--plant-fmu = {str(path)!r} is not an FMI 2.0 co-simulation "
                                 f"FMU (FMI {description.fmiVersion})")
        self.refs = {v.name: v.valueReference for v in description.modelVariables}
        missing = [n for n in (*FMU_PLANT_INPUTS, *FMU_PLANT_OUTPUTS) if n not in self.refs]
        if missing:
            raise ParameterError(f"--plant-fmu = {str(path)!r} lacks the variables "
                                 f"{', '.join(missing)}: a plant FMU has the inputs "
                                 f"{', '.join(FMU_PLANT_INPUTS)} and the outputs "
                                 f"{', '.join(FMU_PLANT_OUTPUTS)}")
        self.outputs = [n for n in (*FMU_PLANT_OUTPUTS, "tip_accel", "slip_speed")
                        if n in self.refs]
        self._folder = extract(str(path))
        self._slave = FMU2Slave(guid=description.guid, unzipDirectory=self._folder,
                                modelIdentifier=description.coSimulation.modelIdentifier,
                                instanceName="plant")
        self._slave.instantiate()
        self._slave.setupExperiment(startTime=0.0)
        self._slave.enterInitializationMode()
        self._slave.exitInitializationMode()
        self._wanted = [self.refs[n] for n in self.outputs]
        self.t = 0.0

    def read(self) -> dict[str, float]:
        """The outputs now."""
        return dict(zip(self.outputs, self._slave.getReal(self._wanted), strict=True))

    def step(self, supply_freq: float, load_torque: float, dt: float) -> None:
        """Hold the inputs over one sample."""
        names, values = ["supply_freq"], [supply_freq]
        if "load_torque" in self.refs:
            names.append("load_torque")
            values.append(load_torque)
        self._slave.setReal([self.refs[n] for n in names], values)
        try:
            self._slave.doStep(currentCommunicationPoint=self.t, communicationStepSize=dt)
        except Exception as exc:  # FMPy's FMICallException and kin: the FMU refused the step
            raise SolverError(f"the plant FMU refused a step of {dt:g} s at t = {self.t:g} s "
                              f"({exc}); the toolbox's own plant FMU steps in whole internal "
                              "steps: export it for the controller's sample time (export "
                              "--plant --format fmu --ts DT)") from None
        self.t += dt

    def close(self) -> None:
        self._slave.terminate()
        self._slave.freeInstance()
        shutil.rmtree(self._folder, ignore_errors=True)


def simulate_move_on_fmu(setup: ControllerSetup, fmu: str | Path, design: Design,
                         spec: MoveSpec, *, sensors: Sensors | None = None,
                         duration: float | None = None,
                         load_torque: float | Callable[[float], float] = 0.0,
                         delay_samples: int = 0, tolerances: Tolerances | None = None
                         ) -> ClosedLoopResult:
    """Run a controller setup against the plant FMU ``fmu`` (module docstring), as
    :func:`~mdfms_ctrl.control.controllers.simulate_move` runs it on the toolbox's plant.

    ``design`` is the design the controller was made for: its screw's ratio sets the encoder's
    resolution and its drive the critical slip (the FMU's own parameters are its own). On the
    toolbox's own plant FMU of the same design the positions equal ``simulate_move``'s to 1e-6 m
    (tests/test_fmu.py).
    """
    sensors = sensors or Sensors()
    if not isinstance(sensors, Sensors):
        raise ParameterError(f"sensors = {sensors!r} is not a Sensors")
    controller, dt = setup.controller, setup.controller.dt
    settle = (setup.spec or spec.for_controller(setup.name, design)).settle_time
    assert settle is not None  # a spec for a controller has it
    run_for = setup.planned_duration + settle if duration is None else duration
    run_for = check_number("duration", run_for, "s", low=dt, low_open=True)
    samples = round(run_for / dt)
    model = build_model(design, modes=spec.plant_modes, coupling="two-way", torque_law="kloss")
    resolution = sensors.encoder_resolution(model.ratio)
    per_hz = 2 * math.pi / model.drive.pole_pairs  # motor rad/s per supply Hz
    rng = np.random.default_rng(sensors.seed)
    if callable(load_torque):
        load_fn = load_torque
    else:
        constant = check_number("load_torque", load_torque, "N m")

        def load_fn(t: float) -> float:
            return constant
    plant = _FmuPlant(Path(fmu))
    if sensors.accelerometer and "tip_accel" not in plant.outputs:
        plant.close()
        raise ParameterError(f"the plant FMU {str(fmu)!r} has no output tip_accel for the "
                             "accelerometer")
    if load_fn(0.0) != 0.0 and "load_torque" not in plant.refs:
        plant.close()
        raise ParameterError(f"the plant FMU {str(fmu)!r} has no input load_torque for the load")
    substeps = max(1, math.ceil(dt / MAX_STEP - 1e-9))  # the toolbox's loop's internal grid
    h = dt / substeps
    n_int = samples * substeps + 1
    rows: list[dict[str, float]] = [plant.read()]
    commands, loads = np.zeros(n_int), np.zeros(n_int)
    seen = np.full((3, samples + 1), np.nan)
    pending = [0.0] * delay_samples

    def sense(out: dict[str, float]) -> tuple[float, float, float | None]:
        """The encoder (quantised), the gauge and the accelerometer (noisy), as the toolbox's."""
        return sensors.read(rng, resolution, out["slider_pos"], out["root_strain"],
                            out.get("tip_accel"))

    controller.reset()
    try:
        for k in range(samples):
            position, strain, accel = sense(rows[-1])
            seen[:, k] = (position, strain, math.nan if accel is None else accel)
            command = float(controller.step(k * dt, Measurement(
                slider_pos=position, root_strain=strain, tip_accel=accel)))
            if not math.isfinite(command):
                raise SolverError(f"controller {setup.name!r} returned a non-finite command at "
                                  f"t = {k * dt:g} s")
            if delay_samples:
                pending.append(command)
                command = pending.pop(0)
            for i in range(substeps):
                j = k * substeps + i
                load = check_number("load_torque(t)", load_fn(j * h), "N m")
                plant.step(command, load, h)
                rows.append(plant.read())
                commands[j + 1], loads[j + 1] = command, load
    finally:
        plant.close()
    position, strain, accel = sense(rows[-1])  # the last sample, after the run
    seen[:, -1] = (position, strain, math.nan if accel is None else accel)
    series = {name: np.array([row[name] for row in rows]) for name in plant.outputs}
    if not all(np.all(np.isfinite(v)) for v in series.values()):
        raise SolverError("the plant FMU's outputs became non-finite")
    commands[0], loads[0] = commands[1], float(load_fn(0.0))
    series["t"] = np.arange(n_int) * h
    series["command"] = commands
    series["supply_freq"] = commands  # the drive's applied frequency is inside the FMU
    series["load_torque"] = loads
    if "slip_speed" not in series:  # from the command: the FMU's drive slews inside it
        series["slip_speed"] = per_hz * commands - series["motor_speed"]
    sampled = {key: value[::substeps] for key, value in series.items()}
    sampled.update(meas_slider_pos=seen[0], meas_root_strain=seen[1])
    if sensors.accelerometer:
        sampled["meas_tip_accel"] = seen[2]
    metrics = move_metrics(series["t"], series["slider_pos"], series["slider_vel"],
                           series["tip_deflection"], series["motor_torque"],
                           series["slip_speed"], target=spec.distance,
                           critical_slip_speed=model.drive.critical_slip_speed,
                           tolerances=tolerances or Tolerances())
    max_f = design.drive.max_frequency
    stats = controller.stats() if hasattr(controller, "stats") else {}
    return ClosedLoopResult(name=setup.name, dt=dt, target=spec.distance, series=series,
                            sampled=sampled, metrics=metrics,
                            frequency_limit_hits=int(np.sum(np.abs(commands[1::substeps])
                                                            > max_f)),
                            rate_limit_hits=0, controller_stats=stats)
