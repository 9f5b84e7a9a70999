"""Exports: command tables that re-simulate to the same move, and the LQG in C, compiled with the
system compiler and checked step for step against the Python controller, then in closed loop."""

from __future__ import annotations

import ctypes
import json
import math
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

import mdfms_ctrl as mc
from mdfms_ctrl.cli import main
from mdfms_ctrl.control.moves import FeedforwardController
from mdfms_ctrl.deploy.export import export_controller

FLAGS = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-O2"]
needs_cc = pytest.mark.skipif(shutil.which("cc") is None, reason="no C compiler")


def _read_table(path):
    rows = [line for line in path.read_text().splitlines() if not line.startswith("#")]
    assert rows[0] == "t_s,supply_freq_hz"
    return np.array([[float(v) for v in row.split(",")] for row in rows[1:]])


@pytest.mark.parametrize("name", ["unshaped", "zvd", "ei", "mpc-plan"])
def test_command_tables_replay_the_move(seed, tmp_path, name):
    spec = mc.MoveSpec(dt=mc.default_sample_time(name))
    setup = mc.make_controller(name, seed, spec)
    csv_path, = export_controller(setup, seed, spec, fmt="csv", out_dir=tmp_path / "csv")
    json_path, = export_controller(setup, seed, spec, fmt="json", out_dir=tmp_path / "json")
    table = _read_table(csv_path)
    data = json.loads(json_path.read_text())
    np.testing.assert_array_equal(table[:, 1], data["supply_freq_hz"])
    original = mc.simulate_move(setup, seed, spec)
    # the table read back from the file, replayed: the move the controller made, and the one
    # the export says the table makes
    replay = dataclass_replace(setup, FeedforwardController(table[:, 1], spec.dt))
    replayed = mc.simulate_move(replay, seed, spec)
    assert replayed.metrics == original.metrics
    assert data["expected_settling_time_s"] == replayed.metrics.settling_time
    assert len(data["design_sha256"]) == 64 and data["limits"]["max_frequency_hz"] == 100.0
    if name in ("zvd", "ei"):
        assert sum(data["shaper"]["amplitudes"]) == pytest.approx(1.0)


def dataclass_replace(setup, controller):
    import dataclasses

    return dataclasses.replace(setup, controller=controller)


class Recorder:
    """Wraps a controller and records every measurement and command."""

    def __init__(self, inner) -> None:
        self.inner, self.dt = inner, inner.dt
        self.seen: list[tuple[float, float, float]] = []
        self.commands: list[float] = []

    def reset(self) -> None:
        self.seen, self.commands = [], []
        self.inner.reset()

    def step(self, t, measurement):
        u = self.inner.step(t, measurement)
        self.seen.append((t, measurement.slider_pos, measurement.root_strain))
        self.commands.append(u)
        return u

    def stats(self):
        return self.inner.stats()


class CController:
    """The exported C controller behind the toolbox's Controller protocol."""

    def __init__(self, library: ctypes.CDLL, dt: float) -> None:
        self.lib, self.dt = library, dt
        library.mdfms_step.restype = ctypes.c_double
        library.mdfms_step.argtypes = [ctypes.c_double] * 3
        library.mdfms_status.restype = ctypes.c_int

    def reset(self) -> None:
        self.lib.mdfms_init()

    def step(self, t, measurement):
        return self.lib.mdfms_step(t, measurement.slider_pos, measurement.root_strain)

    def stats(self):
        return {"rejected_samples": self.lib.mdfms_status()}


def _build(folder, *extra: str) -> ctypes.CDLL:
    library = folder / "libmdfms_controller.so"
    subprocess.run(["cc", *FLAGS, *extra, "-shared", "-fPIC", "-o", str(library),
                    str(folder / "mdfms_controller.c"), "-lm"], check=True, capture_output=True)
    return ctypes.CDLL(str(library))


def _settles_as_python_does(setup, spec, library, plants) -> None:
    """The C controller in closed loop with the Python plant settles within 1 ms of Python (the
    loop with the computation delay the controller was designed for)."""
    delay = spec.compute_delay
    for plant in plants:
        python = mc.simulate_move(setup, plant, spec, delay_samples=delay)
        native = mc.simulate_move(dataclass_replace(setup, CController(library, spec.dt)),
                                  plant, spec, delay_samples=delay)
        assert native.metrics.settling_time is not None
        assert abs(native.metrics.settling_time - python.metrics.settling_time) <= 1e-3


@pytest.fixture(scope="module", params=[0, 1], ids=["no-delay", "delay-and-roll-off"])
def lqg_export(seed, tmp_path_factory, request):
    """The LQG exported as C, as designed (no delay), and designed for a one-sample computation
    delay (with it, the strain roll-off)."""
    spec = mc.MoveSpec(dt=mc.default_sample_time("lqg"), compute_delay=request.param)
    setup = mc.make_controller("lqg", seed, spec)
    folder = tmp_path_factory.mktemp("lqg_c")
    export_controller(setup, seed, spec, fmt="c", out_dir=folder)
    return setup, spec, folder


@needs_cc
def test_lqg_in_c_equals_python_step_for_step(seed, lqg_export):
    setup, spec, folder = lqg_export
    recorder = Recorder(setup.controller)
    plant = mc.scale_first_mode(seed, -0.17)  # off nominal: the feedback works
    python = mc.simulate_move(dataclass_replace(setup, recorder), plant, spec,
                              delay_samples=spec.compute_delay)
    library = _build(folder)
    library.mdfms_step.restype = ctypes.c_double
    library.mdfms_step.argtypes = [ctypes.c_double] * 3
    library.mdfms_init()
    commands = [library.mdfms_step(t, pos, strain) for t, pos, strain in recorder.seen]
    np.testing.assert_allclose(commands, recorder.commands, rtol=0, atol=1e-9)
    assert python.metrics.settling_time is not None
    # a NaN strain sample: both predict through it and count it
    library.mdfms_init()
    for t, pos, strain in recorder.seen[:60]:
        library.mdfms_step(t, pos, math.nan if t == recorder.seen[50][0] else strain)
    assert library.mdfms_status() == 1


@needs_cc
def test_lqg_in_c_settles_the_move_in_closed_loop_as_python_does(seed, lqg_export):
    setup, spec, folder = lqg_export
    library = _build(folder)
    _settles_as_python_does(setup, spec, library, (seed, mc.scale_first_mode(seed, 0.23)))


@needs_cc
def test_float32_export_and_cmake_build(seed, tmp_path):
    spec = mc.MoveSpec(dt=mc.default_sample_time("lqg"))
    setup = mc.make_controller("lqg", seed, spec)
    export_controller(setup, seed, spec, fmt="c", out_dir=tmp_path, float32=True)
    assert "typedef float real;" in (tmp_path / "mdfms_controller.c").read_text()
    subprocess.run(["cc", *FLAGS, "-c", str(tmp_path / "mdfms_controller.c"), "-o",
                    str(tmp_path / "x.o")], check=True, capture_output=True)
    if shutil.which("cmake") is None:
        pytest.skip("no cmake")
    build = tmp_path / "build"
    subprocess.run(["cmake", "-S", str(tmp_path), "-B", str(build)], check=True,
                   capture_output=True)
    subprocess.run(["cmake", "--build", str(build)], check=True, capture_output=True)
    assert (build / "libmdfms_controller.a").exists()
    assert (build / "libmdfms_controller.so").exists()


@pytest.mark.parametrize(("argv", "fragment"), [
    (["--controller", "lqr", "--format", "c"], "full state"),
    (["--controller", "lqr", "--format", "csv"], "full state"),
    (["--controller", "zv", "--format", "c"], "command table"),
    (["--controller", "lqg", "--format", "csv"], "feedback controller"),
    (["--controller", "mpc-bank", "--format", "csv"], "feedback controller"),
    (["--controller", "mpc", "--format", "json"], "export mpc-bank"),
    (["--controller", "mpc-replan", "--format", "json"], "plans on line"),
    (["--controller", "lqr", "--format", "json", "--delay", "1"], "computation delay"),
    (["--controller", "lqg", "--format", "c", "--delay", "-1"], "--delay"),
])
def test_bad_combinations_are_refused_with_one_line(argv, fragment, tmp_path, capsys):
    assert main(["export", *argv, "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and fragment in err[0]
    assert not (tmp_path / "x").exists()


def test_export_command_writes_the_files(tmp_path, capsys):
    assert main(["export", "--controller", "lqg", "--format", "json", "--out", str(tmp_path),
                 "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    data = json.loads((tmp_path / "lqg.json").read_text())
    assert out["files"] == [str(tmp_path / "lqg.json")]
    assert len(data["kx"]) == len(data["a"]) and data["sample_time_s"] == 0.005


def _qp_vectors_from_tables(member, x0, du_prev, u_prev, k):
    """``q``, ``l``, ``u`` rebuilt from the exported tables alone (docs/deploy.md, section 4)."""
    qp, ref, lim = member["qp"], member["reference"], member["limits"]
    n, rows = qp["horizon"], qp["rows"]
    ff = np.array(ref["feedforward"])
    last = len(ff) - 1
    q = np.concatenate([2 * np.array(qp["linear_x"]) @ x0, qp["q_constant"]])
    q[0] -= 2 * qp["rate_q"] * du_prev
    u_ff = ff[np.minimum(k + np.arange(n), last)]
    lower, upper = np.empty(qp["n_rows"]), np.empty(qp["n_rows"])
    box, rate = slice(*rows["box"]), slice(*rows["rate"])
    lower[box], upper[box] = -lim["max_frequency_hz"] - u_ff, lim["max_frequency_hz"] - u_ff
    offset = u_ff - np.concatenate([[u_prev], u_ff[:-1]])
    step = lim["max_rate_hz_s"] * member["dt"]
    lower[rate], upper[rate] = -step - offset, step - offset
    soft = np.array(ref["soft"])[qp["soft_kind"], np.minimum(k + np.array(qp["soft_step"]), last)]
    moved = soft + np.array(qp["soft_gx"]) @ x0
    high, low = slice(*rows["soft_upper"]), slice(*rows["soft_lower"])
    upper[high], lower[high] = np.array(qp["soft_upper"]) - moved, -np.inf
    lower[low], upper[low] = np.array(qp["soft_lower"]) - moved, np.inf
    lower[slice(*rows["slacks"])], upper[slice(*rows["slacks"])] = 0.0, np.inf
    return q, lower, upper


def test_mpc_tables_rebuild_every_members_qp_and_its_solution(seed, tmp_path):
    """The MPC's JSON export has what a target needs: from the tables alone, each member's QP
    vectors at recorded samples of a closed-loop run equal the Python controller's, and OSQP set
    up from the exported matrices finds the Python controller's solution."""
    import osqp
    import scipy.sparse as sp

    spec = mc.MoveSpec(dt=0.005, model_bank=(-0.1, 0.0, 0.1), mpc_solver="osqp")
    setup = mc.make_controller("mpc-bank", seed, spec)
    export_controller(setup, seed, spec, fmt="json", out_dir=tmp_path)
    data = json.loads((tmp_path / "mpc.json").read_text())
    assert [m["first_mode_error"] for m in data["members"]] == [-0.1, 0.0, 0.1]
    for table, member in zip(data["members"], setup.controller.members, strict=True):
        estimator, roll_off = table["estimator"], member.design.roll_off  # the bank's default
        for name, matrix in zip("abcd", roll_off, strict=True):
            np.testing.assert_array_equal(estimator[f"roll_off_{name}"], matrix)
        np.testing.assert_array_equal(estimator["raw_strain_row"], member.design.raw_strain_row)
    assert data["supervisor"]["window_s"] == 0.1
    recorded = []
    for index, member in enumerate(setup.controller.members):
        original = member.qp.qp_vectors

        def recording(x0, du_prev, u_prev, ref, k, original=original, index=index):
            out = original(x0, du_prev, u_prev, ref, k)
            recorded.append((index, x0.copy(), du_prev, u_prev, k, *(v.copy() for v in out)))
            return out

        member.qp.qp_vectors = recording
    for error in (-0.07, 0.08):  # arms between the members: each side's member takes over
        mc.simulate_move(setup, mc.scale_first_mode(seed, error), spec, duration=1.0)
    assert {r[0] for r in recorded} == {0, 1, 2}
    for index, x0, du_prev, u_prev, k, q, lower, upper in recorded[::25]:
        table = data["members"][index]
        got = _qp_vectors_from_tables(table, x0, du_prev, u_prev, k)
        for mine, theirs in zip(got, (q, lower, upper), strict=True):
            np.testing.assert_allclose(mine, theirs, rtol=1e-12, atol=1e-12)
    index, x0, du_prev, u_prev, k, q, lower, upper = recorded[len(recorded) // 2]
    table = data["members"][index]
    csc = {name: sp.csc_matrix((np.array(m["data"]), np.array(m["indices"]),
                                np.array(m["indptr"])), shape=tuple(m["shape"]))
           for name, m in (("P", table["qp"]["P"]), ("A", table["qp"]["A"]))}
    settings = {k: v for k, v in table["qp"]["osqp"].items() if k != "polish"}
    solver = osqp.OSQP()
    solver.setup(csc["P"], q, csc["A"], lower, upper, verbose=False,
                 polishing=table["qp"]["osqp"]["polish"], warm_starting=False,
                 **{k: v for k, v in settings.items() if k != "rho_admm"},
                 rho=settings["rho_admm"])
    solver.update_settings(eps_abs=1e-9, eps_rel=1e-9, max_iter=200000)
    ours = solver.solve(raise_error=False).x
    member = setup.controller.members[index]
    member.qp.set_max_iter(200000)
    member.qp._solver.update_settings(eps_abs=1e-9, eps_rel=1e-9)
    _, theirs, _ = member.qp.solve(q, lower, upper, None)
    assert theirs is not None
    np.testing.assert_allclose(ours[:5], theirs[:5], atol=1e-6)  # the first corrections, Hz


@pytest.fixture(scope="module", params=[
    "daqp", pytest.param("roll-off", marks=pytest.mark.slow),
    pytest.param("no roll-off", marks=pytest.mark.slow),
    pytest.param("delay", marks=pytest.mark.slow),
    pytest.param("daqp delay", marks=pytest.mark.slow)])
def mpc_export(seed, tmp_path_factory, request):
    """The single-model MPC and its C export, on OSQP's generated solver: the default (the strain
    roll-off, ``BANK_ROLL_OFF``), without the roll-off, and designed for a one-sample computation
    delay (with the roll-off); and on the vendored DAQP, without and with the delay."""
    spec = mc.MoveSpec(dt=mc.default_sample_time("mpc-bank"), model_bank=(0.0,),
                       strain_roll_off=0.0 if request.param == "no roll-off" else None,
                       compute_delay=1 if "delay" in request.param else 0,
                       mpc_solver="daqp" if "daqp" in request.param else "osqp")
    setup = mc.make_controller("mpc-bank", seed, spec)
    assert (setup.lqg.roll_off is not None) == (request.param != "no roll-off")
    assert setup.controller.delay == spec.compute_delay
    folder = tmp_path_factory.mktemp("mpc_c")
    files = export_controller(setup, seed, spec, fmt="c", out_dir=folder)
    library = _build_all(folder) if shutil.which("cc") else None  # once: compiling takes seconds
    return setup, spec, files, library


def _build_all(folder) -> ctypes.CDLL:
    """Every C file of the folder, with the required flags and nothing but -lm."""
    library = folder / "libmdfms_controller.so"
    sources = sorted(str(p) for p in folder.glob("*.c"))
    subprocess.run(["cc", *FLAGS, "-shared", "-fPIC", "-o", str(library), *sources, "-lm"],
                   check=True, capture_output=True)
    return ctypes.CDLL(str(library))


@needs_cc
def test_mpc_in_c_equals_python_step_for_step(seed, mpc_export):
    """OSQP's generated solver (or the vendored DAQP) in the exported loop against the Python MPC
    on the same solver on a recorded off-nominal run (the loop delayed as the controller was
    designed for): the same commands to 1e-6 Hz (OSQP's tolerances rule; DAQP's measured 2e-14),
    a NaN sample predicted through and counted."""
    setup, spec, files, library = mpc_export
    solver_files = ({"daqp.c", "api.h", "DAQP_LICENSE"} if spec.mpc_solver == "daqp"
                    else {"mdfms_workspace.c", "osqp.h"})
    assert {"mdfms_controller.h", "mdfms_controller.c", "CMakeLists.txt", "mpc.json",
            *solver_files} <= {f.name for f in files}
    recorder = Recorder(setup.controller)
    plant = mc.scale_first_mode(seed, -0.12)  # off nominal: the constraints and feedback act
    python = mc.simulate_move(dataclass_replace(setup, recorder), plant, spec,
                              delay_samples=spec.compute_delay)
    assert python.controller_stats["fallbacks"] == 0
    controller = CController(library, spec.dt)
    controller.reset()
    commands = [library.mdfms_step(t, pos, strain) for t, pos, strain in recorder.seen]
    np.testing.assert_allclose(commands, recorder.commands, rtol=0, atol=1e-6)
    assert library.mdfms_status() == 0
    # a NaN strain sample: both predict through it, and count it with any fallback it causes
    from mdfms_ctrl.model.closed_loop import Measurement

    controller.reset()
    python_mpc = setup.controller
    python_mpc.reset()
    for t, pos, strain in recorder.seen[:80]:
        strain = math.nan if t == recorder.seen[40][0] else strain
        mine = library.mdfms_step(t, pos, strain)
        theirs = python_mpc.step(t, Measurement(slider_pos=pos, root_strain=strain))
        assert mine == pytest.approx(theirs, abs=1e-6)
    stats = python_mpc.stats()
    assert stats["rejected_samples"] == 1
    assert library.mdfms_status() == stats["rejected_samples"] + stats["fallbacks"]


@needs_cc
def test_mpc_in_c_settles_the_move_in_closed_loop_as_python_does(seed, mpc_export):
    """On the seed and a stiffer arm for the default export; the variants, whose commands equal
    Python's step for step above, on the stiffer arm alone."""
    setup, spec, _, library = mpc_export
    default = (setup.lqg.roll_off is not None and spec.compute_delay == 0
               and spec.mpc_solver == "osqp")
    plants = (seed, mc.scale_first_mode(seed, 0.09)) if default else (
        mc.scale_first_mode(seed, 0.09),)
    _settles_as_python_does(setup, spec, library, plants)


@pytest.mark.parametrize("plant_modes", [6, 4])
def test_lqr_tables_give_its_commands_from_the_plant_state(seed, tmp_path, plant_modes):
    """The full-state LQR as JSON: from its tables alone and the recorded plant states, the
    commands of an off-nominal run to 1e-9 Hz, on the spec's plant (its ``plant_modes``)."""
    spec = mc.MoveSpec(dt=mc.default_sample_time("lqr"), plant_modes=plant_modes)
    setup = mc.make_controller("lqr", seed, spec)
    path, = export_controller(setup, seed, spec, fmt="json", out_dir=tmp_path)
    data = json.loads(path.read_text())
    assert data["plant_modes"] == plant_modes
    assert np.array(data["plant_projection"]).shape[1] == 2 + 2 * plant_modes
    states, commands = [], []

    class Recorder:
        dt = spec.dt

        def reset(self):
            setup.controller.reset()

        def step(self, t, measurement):
            states.append(measurement.plant_state.copy())
            commands.append(setup.controller.step(t, measurement))
            return commands[-1]

        def stats(self):
            return {}

    mc.simulate_move(dataclass_replace(setup, Recorder()), mc.scale_first_mode(seed, 0.11), spec)
    kx, kz, pos = np.array(data["kx"]), data["kz"], np.array(data["position_row"])
    ff, ref = np.array(data["feedforward"]), np.array(data["reference_states"])
    plant, reference = np.array(data["plant_projection"]), np.array(data["reference_projection"])
    step = data["max_rate"] * data["dt"]
    z = u_prev = 0.0
    for k, (state, expected) in enumerate(zip(states, commands, strict=True)):
        x_dev = plant @ state - reference @ ref[:, min(k, ref.shape[1] - 1)]
        u_ff = ff[k] if k < len(ff) else 0.0
        requested = u_ff - kx @ x_dev - kz * z
        u = min(max(requested, u_prev - step, -data["max_frequency"]), u_prev + step,
                data["max_frequency"])
        if u == requested:
            z += data["dt"] * (pos @ x_dev)
        u_prev = u
        assert u == pytest.approx(expected, abs=1e-9)


@needs_cc
def test_short_horizon_mpc_in_c_equals_python(seed, tmp_path):
    """The MPC with a 0.15 s horizon (the C step under 50 us on this machine, docs/deploy.md):
    its C export repeats the Python controller's commands on a recorded off-nominal run. Without
    the roll-off (the full-horizon tests above have it): with it the C and the numpy filter round
    differently in the last bit, and OSQP's 1e-4 termination made one command of 1012 differ by
    1.06e-6 Hz, over this test's 1e-6."""
    spec = mc.MoveSpec(dt=mc.default_sample_time("mpc-bank"), model_bank=(0.0,), mpc_horizon=0.15,
                       strain_roll_off=0.0, mpc_solver="osqp")
    setup = mc.make_controller("mpc-bank", seed, spec)
    assert setup.controller.qp.n == 30
    export_controller(setup, seed, spec, fmt="c", out_dir=tmp_path)
    recorder = Recorder(setup.controller)
    python = mc.simulate_move(dataclass_replace(setup, recorder), mc.scale_first_mode(seed, 0.14),
                              spec)
    assert python.metrics.settling_time is not None
    library = _build_all(tmp_path)
    CController(library, spec.dt).reset()
    commands = [library.mdfms_step(t, pos, strain) for t, pos, strain in recorder.seen]
    np.testing.assert_allclose(commands, recorder.commands, rtol=0, atol=1e-6)


def test_an_export_replaces_an_earlier_one_and_leaves_none_of_its_files(tmp_path, capsys):
    """Twice into one folder: the second replaces the first (it failed on OSQP's generated file
    before); another controller over it: none of the earlier export's files left behind (the
    LQG's C beside OSQP's sources, before); a user's file beside an export: refused."""
    out = tmp_path / "machine"
    mpc = ["export", "--controller", "mpc-bank", "--model-bank", "0", "--format", "c", "--out",
           str(out), "--json"]
    assert main(mpc) == 0
    first = json.loads(capsys.readouterr().out)["files"]
    assert main(mpc) == 0
    assert sorted(json.loads(capsys.readouterr().out)["files"]) == sorted(first)
    assert main(["export", "--controller", "lqg", "--format", "c", "--out", str(out),
                 "--json"]) == 0
    lqg = {Path(f).name for f in json.loads(capsys.readouterr().out)["files"]}
    assert {p.name for p in out.iterdir()} == lqg | {"mdfms-export.json"}
    assert not any(name.startswith("osqp") for name in lqg)
    (out / "wiring.txt").write_text("a user's note")
    assert main(["export", "--controller", "zv", "--format", "csv", "--out", str(out)]) == 2
    assert "wiring.txt" in capsys.readouterr().err and (out / "wiring.txt").exists()


def test_a_payload_change_after_the_run_ends_is_refused(capsys):
    assert main(["move", "--controller", "zv", "--payload-change", "30:0.1"]) == 2
    err = capsys.readouterr().err
    assert "after the run's end" in err and len(err.strip().splitlines()) == 1
