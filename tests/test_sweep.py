"""Sweeps: grids and samples, failed points recorded (memory and dead workers included, bugs not
dressed up as failures), and a real Dask LocalCluster giving the same numbers as local processes."""

from __future__ import annotations

import json
import multiprocessing
from pathlib import Path

import numpy as np
import pytest

from mdfms_ctrl import ParameterError
from mdfms_ctrl.cli import main
from mdfms_ctrl.studies.sweep import grid_points, parse_axis, run_sweep, sample_points


def test_axes_grid_and_samples():
    axis = parse_axis("arm.youngs_modulus=150e9:250e9:3")
    assert axis.values() == [150e9, 200e9, 250e9]
    grid = grid_points([axis, parse_axis("arm.tip_mass=0.01:0.05:2")])
    assert len(grid) == 6 and grid[0] == {"arm.youngs_modulus": 150e9, "arm.tip_mass": 0.01}
    a = sample_points([axis], 5, seed=1)
    assert a == sample_points([axis], 5, seed=1) != sample_points([axis], 5, seed=2)
    assert all(150e9 <= p["arm.youngs_modulus"] <= 250e9 for p in a)
    with pytest.raises(ParameterError, match="START:STOP:COUNT"):
        parse_axis("arm.length=1")


def test_failed_point_is_recorded_and_the_sweep_goes_on(seed):
    points = [{"arm.tip_mass": 0.05}, {"arm.tip_mass": -1.0}, {"arm.tip_mass": 0.02}]
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(2) as pool:
        result = run_sweep(seed, points, controller="zv", metric="residual_vibration",
                           executor=pool)
    assert [("error" in r) for r in result.rows] == [False, True, False]
    assert "arm.tip_mass" in result.rows[1]["error"]
    assert result.rows[0]["value"] < 1e-4


@pytest.mark.slow  # a LocalCluster and its sweep: 16 s (the executors test below starts one too)
def test_dask_local_cluster_gives_the_local_numbers(seed):
    distributed = pytest.importorskip("dask.distributed")
    points = grid_points([parse_axis("arm.youngs_modulus=170e9:230e9:4")])
    local = run_sweep(seed, points, controller="ei", metric="residual_vibration", workers=2)
    # ":0": a free port for the scheduler's HTTP routes (with None they still bind 8787, and
    # two test runs at once collide: "Port 8787 is already in use")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=":0") as cluster, \
            distributed.Client(cluster) as client:
        remote = run_sweep(seed, points, controller="ei", metric="residual_vibration",
                           executor=client.get_executor())
        assert len(client.scheduler_info()["workers"]) == 2
    assert local.values() == remote.values()
    assert all(v is not None for v in local.values())


def test_sweep_command_writes_csv_json_png(tmp_path, capsys):
    out = tmp_path / "zv"
    assert main(["sweep", "--param", "arm.youngs_modulus=180e9:210e9:3", "--param",
                 "arm.tip_mass=0.03:0.06:2", "--controller", "zv", "--metric",
                 "residual_vibration", "--out", str(out), "--json"]) == 0
    payload = json.loads(capsys.readouterr().out)
    assert payload["points"] == 6 and payload["failed"] == 0
    data = np.loadtxt(tmp_path / "zv.csv", delimiter=",", skiprows=1, usecols=(0, 1, 2))
    assert data.shape == (6, 3)
    import matplotlib.image as mpimg

    assert mpimg.imread(tmp_path / "zv.png").std() > 0.01


def test_sweep_bad_input_exits_2(capsys, tmp_path):
    assert main(["sweep", "--param", "arm.lenght=1:2:3", "--controller", "zv",
                 "--out", str(tmp_path / "x")]) == 2
    assert "did you mean 'length'" in capsys.readouterr().err
    assert main(["sweep", "--param", "arm.length=0.7:0.9:2", "--controller", "zv", "--metric",
                 "speed", "--out", str(tmp_path / "x")]) == 2


def test_sweep_runs_the_controllers_default_sample_time(seed):
    # the LQG at 5 ms, as `move` runs it: on an arm 20 % low it settles (2.58 s); at 10 ms it
    # does not (docs/notes, note 5)
    from concurrent.futures import ThreadPoolExecutor

    from mdfms_ctrl.control.controllers import make_controller, simulate_move
    from mdfms_ctrl.control.spec import MoveSpec

    with ThreadPoolExecutor(max_workers=1) as pool:
        result = run_sweep(seed, [{"arm.youngs_modulus": 197e9 * 0.8**2}], controller="lqg",
                           metric="settling_time", executor=pool)
    spec = MoveSpec(dt=0.005)
    plant = seed.replace(**{"arm.youngs_modulus": 197e9 * 0.8**2})
    direct = simulate_move(make_controller("lqg", seed, spec), plant, spec).metrics.settling_time
    assert direct is not None
    assert result.rows[0]["value"] == pytest.approx(direct, abs=1e-9)


def test_points_run_concurrently_in_threads_give_the_sequential_numbers(seed):
    # each thread designs its own nominal controller: a shared one would mix two runs' states
    from concurrent.futures import ThreadPoolExecutor

    points = [{"arm.tip_mass": m} for m in (0.01, 0.02, 0.03, 0.04, 0.05, 0.06, 0.07, 0.08)]
    results = []
    for threads in (1, 4):
        with ThreadPoolExecutor(threads) as pool:
            results.append(run_sweep(seed, points, controller="zv", metric="residual_vibration",
                                     executor=pool))
    # the same numbers to the bit: one BLAS thread in the process for the whole sweep (a limit
    # set only inside the worker threads did not hold for the others: 2e-13 apart, 1 run in 10-20)
    sequential = [r["value"] for r in results[0].rows]
    threaded = [r["value"] for r in results[1].rows]
    assert all(value is not None for value in sequential + threaded)
    assert threaded == sequential


@pytest.mark.slow
def test_the_re_planning_mpc_gives_the_same_files_on_every_executor(seed, tmp_path):
    """The default ``mpc`` (estimating and re-planning during the move, on the model clock) over
    arms that make it re-plan: the same CSV and JSON, byte for byte, on one thread, two threads,
    two processes, a Dask LocalCluster of two worker processes, and again on two threads."""
    from concurrent.futures import ThreadPoolExecutor

    distributed = pytest.importorskip("dask.distributed")
    points = [{"arm.youngs_modulus": 197e9 * (1 + e) ** 2} for e in (-0.17, 0.0, 0.12)]

    def files(name, **executor):
        result = run_sweep(seed, points, controller="mpc", metric="settling_time", **executor)
        assert sum(1 for row in result.rows if row.get("value")) == len(points)
        written = result.write(tmp_path / name)
        return [Path(f).read_bytes() for f in written if not f.endswith(".png")]

    runs = {}
    for threads in (1, 2):
        with ThreadPoolExecutor(threads) as pool:
            runs[f"threads{threads}"] = files(f"threads{threads}", executor=pool)
    runs["processes"] = files("processes", workers=2)
    # ":0": a free port for the scheduler's HTTP routes (with None they still bind 8787, and
    # two test runs at once collide: "Port 8787 is already in use")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=":0") as cluster, \
            distributed.Client(cluster) as client:
        runs["dask"] = files("dask", executor=client.get_executor())
    with ThreadPoolExecutor(2) as pool:
        runs["again"] = files("again", executor=pool)
    first = runs.pop("threads1")
    assert len(first) == 2
    for name, got in runs.items():
        assert got == first, name


def test_every_threaded_point_runs_on_one_blas_thread(seed, monkeypatch):
    """The mechanism of the bit-equal threaded sweep: every point, on any worker thread, sees one
    BLAS thread (a limit set only in the worker threads let some see two)."""
    from concurrent.futures import ThreadPoolExecutor

    import mdfms_ctrl.studies.sweep as sweep
    from mdfms_ctrl.threads import thread_pools

    seen = []
    real = sweep._evaluate

    def watched(*args):
        seen.append({pool["num_threads"] for pool in thread_pools().info()})
        return real(*args)

    monkeypatch.setattr(sweep, "_evaluate", watched)
    points = [{"arm.tip_mass": m} for m in np.linspace(0.01, 0.08, 16)]
    with ThreadPoolExecutor(4) as pool:
        run_sweep(seed, points, controller="unshaped", metric="move_time", executor=pool)
    assert len(seen) == 16 and all(threads == {1} for threads in seen)


def _failing_at(monkeypatch, mass: float, fault):
    """Make the sweep's simulation call ``fault()`` at the point with tip mass ``mass`` (worker
    processes are forked, so they inherit the patch)."""
    import mdfms_ctrl.studies.sweep as sweep

    real = sweep.simulate_move

    def simulate(setup, plant, spec, **kwargs):
        if abs(plant.arm.tip_mass - mass) < 1e-12:
            fault()
        return real(setup, plant, spec, **kwargs)

    monkeypatch.setattr(sweep, "simulate_move", simulate)


POINTS = [{"arm.tip_mass": m} for m in (0.03, 0.04, 0.05)]


def _out_of_memory():
    raise MemoryError("injected: 8 GiB needed")


def test_a_point_out_of_memory_is_recorded_and_every_other_point_written(seed, monkeypatch):
    from concurrent.futures import ThreadPoolExecutor

    _failing_at(monkeypatch, 0.04, _out_of_memory)
    with ThreadPoolExecutor(2) as pool:
        result = run_sweep(seed, POINTS, controller="zv", metric="residual_vibration",
                           executor=pool)
    assert [row["point"] for row in result.rows] == POINTS  # in point order
    assert "MemoryError" in result.rows[1]["error"]
    assert result.rows[0]["value"] is not None and result.rows[2]["value"] is not None


def test_a_bug_inside_a_point_stops_the_sweep_with_its_traceback(seed, monkeypatch):
    from concurrent.futures import ThreadPoolExecutor

    def bug():
        raise TypeError("injected programming error")

    _failing_at(monkeypatch, 0.04, bug)
    with ThreadPoolExecutor(2) as pool, pytest.raises(TypeError, match="injected"):
        run_sweep(seed, POINTS, controller="zv", metric="residual_vibration", executor=pool)


forked = pytest.mark.skipif(multiprocessing.get_start_method() != "fork",
                            reason="the fault is patched into forked worker processes")


@forked
def test_a_worker_process_that_dies_loses_only_its_point(seed, monkeypatch):
    import os

    _failing_at(monkeypatch, 0.04, lambda: os._exit(9))  # the process dies, as under the OOM killer
    result = run_sweep(seed, POINTS, controller="zv", metric="residual_vibration", workers=2)
    assert [row["point"] for row in result.rows] == POINTS
    assert "worker process died" in result.rows[1]["error"]
    assert result.rows[0]["value"] is not None and result.rows[2]["value"] is not None


@forked
def test_sweep_command_with_failed_points_writes_them_and_exits_1(seed, monkeypatch, tmp_path,
                                                                  capsys):
    _failing_at(monkeypatch, 0.04, _out_of_memory)
    out = tmp_path / "mem"
    status = main(["sweep", "--param", "arm.tip_mass=0.03:0.05:3", "--controller", "zv",
                   "--workers", "1", "--out", str(out)])
    captured = capsys.readouterr()
    assert status == 1
    assert "3 points, 1 failed" in captured.out
    assert "1 of 3 sweep points failed" in captured.err
    rows = (tmp_path / "mem.csv").read_text().splitlines()
    assert len(rows) == 4 and "MemoryError" in rows[2]
