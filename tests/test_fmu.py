"""The plant as an FMU (mdfms_ctrl.deploy.fmu) checked by an independent FMI implementation:
FMPy's model check and FMPy driving the FMU's C, against the toolbox's own simulator."""

from __future__ import annotations

import shutil
import subprocess
import zipfile

import numpy as np
import pytest
from fmpy import extract, read_model_description, simulate_fmu
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave
from fmpy.validation import validate_fmu

import mdfms_ctrl as mc
from mdfms_ctrl.cli import main
from mdfms_ctrl.control.moves import FeedforwardController
from mdfms_ctrl.control.spec import plant_for
from mdfms_ctrl.deploy.fmu import FMU_INPUTS, FMU_OUTPUTS, export_plant_fmu
from mdfms_ctrl.model.closed_loop import run_closed_loop

pytestmark = pytest.mark.skipif(shutil.which("cc") is None, reason="needs a C compiler")


@pytest.fixture(scope="module")
def seed_fmu(tmp_path_factory):
    out = tmp_path_factory.mktemp("fmu")
    assert main(["export", "--plant", "--format", "fmu", "--out", str(out)]) == 0
    return out / "mdfms_plant.fmu"


def test_the_plant_fmu_passes_fmpys_model_check(seed_fmu):
    assert validate_fmu(str(seed_fmu)) == []
    description = read_model_description(str(seed_fmu))
    assert description.fmiVersion == "2.0" and description.coSimulation is not None
    names = {v.name: v.causality for v in description.modelVariables}
    assert names == {**dict.fromkeys(FMU_INPUTS, "input"), **dict.fromkeys(FMU_OUTPUTS, "output")}
    with zipfile.ZipFile(seed_fmu) as archive:  # the sources travel with the binary
        assert {"sources/mdfms_plant.c", "sources/fmi2Functions.h",
                "binaries/linux64/mdfms_plant.so"} <= set(archive.namelist())


def _run_fmu(fmu, commands, dt, extra):
    """FMPy's FMU2Slave driving the FMU's C: the command held over each sample (outputs read at
    every sample's start, and once after the last)."""
    description = read_model_description(str(fmu))
    refs = {v.name: v.valueReference for v in description.modelVariables}
    folder = extract(str(fmu))
    slave = FMU2Slave(guid=description.guid, unzipDirectory=folder,
                      modelIdentifier=description.coSimulation.modelIdentifier,
                      instanceName="plant")
    slave.instantiate()
    slave.setupExperiment(startTime=0.0)
    slave.enterInitializationMode()
    slave.exitInitializationMode()
    wanted = [refs["slider_pos"], refs["tip_deflection"], refs["motor_speed"]]
    rows, t = [], 0.0
    for k in range(len(commands) + extra):
        rows.append(slave.getReal(wanted))
        slave.setReal([refs["supply_freq"]], [float(commands[k]) if k < len(commands) else 0.0])
        slave.doStep(currentCommunicationPoint=t, communicationStepSize=dt)
        t += dt
    rows.append(slave.getReal(wanted))
    slave.terminate()
    slave.freeInstance()
    shutil.rmtree(folder, ignore_errors=True)
    return np.array(rows)


def test_the_plant_fmu_simulates_the_benchmark_move_as_the_toolbox_does(seed_fmu):
    """The seed's minimum-time plan's commands (the benchmark move) through the FMU and through
    the toolbox's closed-loop simulator of the same plant: slider position and tip deflection
    within 1e-6 m (measured: 3e-15 m), the motor speed within 1e-6 rad/s, for 2 s after the move."""
    design = mc.seed_design()
    spec = mc.MoveSpec.for_design(design)
    setup = mc.make_controller("mpc-plan", design, spec)
    commands, dt = setup.controller.command, setup.controller.dt
    extra = round(2.0 / dt)
    ours = _run_fmu(seed_fmu, commands, dt, extra)
    reference = run_closed_loop(plant_for(design, spec), FeedforwardController(commands, dt),
                                target=spec.distance, duration=(len(commands) + extra) * dt)
    expected = np.vstack([reference.sampled[name] for name in
                          ("slider_pos", "tip_deflection", "motor_speed")]).T
    assert ours.shape == expected.shape
    assert np.max(np.abs(ours[:, :2] - expected[:, :2])) <= 1e-6
    assert np.max(np.abs(ours[:, 2] - expected[:, 2])) <= 1e-6
    assert abs(ours[-1, 0] - spec.distance) < 1e-4  # it did make the move


def test_fmpys_own_simulation_runs_the_fmu(seed_fmu):
    """FMPy's simulate_fmu (its own master algorithm) steps the FMU at 5 ms under a constant
    3 Hz command: the slider moves at the speed the drive's slip allows."""
    result = simulate_fmu(str(seed_fmu), stop_time=1.0, step_size=0.005, output_interval=0.005,
                          start_values={"supply_freq": 3.0}, output=["slider_pos", "motor_speed"])
    speed = result["motor_speed"][-1]
    sync = 2 * np.pi * 3.0 / 2  # pole pairs 2
    assert 0.9 * sync < speed < sync


def test_the_plant_fmu_refuses_a_step_its_internal_step_does_not_divide(seed_fmu):
    with pytest.raises(FMICallException, match="fmi2DoStep"):  # FMPy's on an fmi2Error
        _run_fmu(seed_fmu, [1.0], 0.0025, 0)


def test_the_plant_fmu_builds_with_the_strict_flags(tmp_path):
    """The FMU's C as shipped builds with -std=c99 -Wall -Wextra -Werror -O2 (the export does
    the same; here again from the archive's sources, so that what a user rebuilds builds)."""
    fmu = export_plant_fmu(mc.seed_design(), tmp_path)
    with zipfile.ZipFile(fmu) as archive:
        archive.extractall(tmp_path / "unpacked")
    sources = tmp_path / "unpacked" / "sources"
    built = subprocess.run(["cc", "-std=c99", "-Wall", "-Wextra", "-Werror", "-O2", "-fPIC",
                            "-shared", "-o", str(tmp_path / "again.so"),
                            str(sources / "mdfms_plant.c"), "-lm"], capture_output=True, text=True)
    assert built.returncode == 0, built.stderr


def test_exported_for_a_sample_time_the_fmu_steps_as_the_toolbox_does(tmp_path):
    """A family machine whose ZV runs at 12.5 ms, not a whole number of milliseconds: the FMU
    exported with that sample time (`--ts`) takes the toolbox's sub-step of it (thirteen of
    0.96 ms) and gives its simulator's motion to 1e-6 m; the 1 ms FMU refuses the step."""
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "designs" / "machines" / "aluminium-fine-lead.toml"
    design = mc.load_design(path)
    spec = mc.MoveSpec.for_design(design)
    setup = mc.make_controller("zv", design, spec)
    commands, dt = setup.controller.command, setup.controller.dt
    assert dt == pytest.approx(0.0125)
    assert main(["export", "--plant", "--format", "fmu", "--ts", str(dt), "--design", str(path),
                 "--out", str(tmp_path / "fmu")]) == 0
    extra = round(1.0 / dt)
    ours = _run_fmu(tmp_path / "fmu" / "mdfms_plant.fmu", commands, dt, extra)
    reference = run_closed_loop(plant_for(design, spec), FeedforwardController(commands, dt),
                                target=spec.distance, duration=(len(commands) + extra) * dt)
    expected = np.vstack([reference.sampled[name] for name in
                          ("slider_pos", "tip_deflection", "motor_speed")]).T
    assert np.max(np.abs(ours[:, :2] - expected[:, :2])) <= 1e-6
    plain = export_plant_fmu(design, tmp_path / "plain")
    with pytest.raises(FMICallException):
        _run_fmu(plain, commands[:2], dt, 0)


@pytest.mark.parametrize("name", ["lqg", "mpc-plan"])
def test_a_controller_against_the_plant_fmu_moves_as_on_the_toolboxs_plant(seed_fmu, name):
    """The round trip: the seed's LQG (feedback through the FMU's outputs, the sensors' noise
    included) and its plan, run against the design's own plant FMU, give the toolbox's run:
    slider position, tip deflection and motor speed to 1e-6 (measured 1e-13), the same metrics."""
    from mdfms_ctrl.deploy.fmu_plant import simulate_move_on_fmu

    design = mc.seed_design()
    spec = mc.MoveSpec.for_design(design)
    setup = mc.make_controller(name, design, spec)
    ours = mc.simulate_move(setup, design, spec)
    theirs = simulate_move_on_fmu(setup, seed_fmu, design, spec)
    for key in ("slider_pos", "tip_deflection", "motor_speed", "slip_speed"):
        assert theirs.series[key].shape == ours.series[key].shape
        assert np.max(np.abs(theirs.series[key] - ours.series[key])) <= 1e-6, key
    assert theirs.metrics.settling_time == ours.metrics.settling_time
    assert theirs.metrics.peak_torque == pytest.approx(ours.metrics.peak_torque, abs=1e-9)


def test_move_plant_fmu_equals_move(seed_fmu, capsys):
    """``move --plant-fmu`` on the design's FMU reports what ``move`` does, to 1e-6 m."""
    import json

    def run(*extra: str) -> dict:
        assert main(["move", "--controller", "lqg", "--json", *extra]) == 0
        return json.loads(capsys.readouterr().out)

    plain, fmu = run(), run("--plant-fmu", str(seed_fmu))
    assert fmu["plant"] == {"fmu": str(seed_fmu)}
    for key, value in plain["metrics"].items():
        if isinstance(value, float):
            assert fmu["metrics"][key] == pytest.approx(value, abs=1e-6), key
    assert fmu["distance_to_limits"] == pytest.approx(plain["distance_to_limits"], abs=1e-6)


@pytest.mark.parametrize(("extra", "fragment"), [
    (["--plant-fmu", "missing.fmu"], "no such file"),
    (["--plant-fmu", "{not_an_fmu}"], "not an FMU"),
    (["--plant-fmu", "{fmu}", "--plant-set", "arm.tip_mass=0.1"], "--plant-set has no effect"),
    (["--plant-fmu", "{fmu}", "--ts", "0.0025"], "export it for the controller's sample time"),
])
def test_move_plant_fmu_refuses_in_one_line(seed_fmu, tmp_path, capsys, extra, fragment):
    bad = tmp_path / "bad.fmu"
    bad.write_text("not a zip")
    extra = [e.format(fmu=seed_fmu, not_an_fmu=bad) for e in extra]
    status = main(["move", "--controller", "lqg", *extra])
    err = capsys.readouterr().err.strip()
    assert status in (2, 3) and fragment in err and "Traceback" not in err
    assert len(err.splitlines()) == 1
