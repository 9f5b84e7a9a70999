"""The plan cache (mdfms_ctrl.control.plan_cache): what is read back is the plan that solving gives.

Each case ends in the right plan, compared to the bit with one solved in a cache of its own: a damaged
file of every kind, a missing folder, a folder the process cannot write, two processes planning the
same problem at once, and a full cache (least recently used first out).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
import zipfile

import numpy as np
import pytest

import mdfms_ctrl.control.limits as limits
import mdfms_ctrl.control.plan_cache as plan_cache
import mdfms_ctrl.control.planner as planner
from mdfms_ctrl.cli import main
from mdfms_ctrl.model.plant import build_model
from mdfms_ctrl.threads import thread_pools

PROBLEM = {"distance": 0.2, "dt": 0.01, "v_max": 0.15, "a_max": 2.0, "tip_bound": 6e-3}


@pytest.fixture(scope="module")
def model(seed):
    return build_model(seed, modes=2, coupling="two-way", torque_law="vf")


@pytest.fixture(scope="module")
def solved(model, tmp_path_factory):
    """The problem's plan, solved in a cache of its own."""
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("MDFMS_CACHE_DIR", str(tmp_path_factory.mktemp("solved")))
        return planner.minimum_time_plan(model, **PROBLEM)


def _same(plan, reference):
    np.testing.assert_array_equal(plan.command, reference.command)
    assert (plan.duration, plan.residual, plan.feasible, plan.band_residual) == (
        reference.duration, reference.residual, reference.feasible, reference.band_residual)


def _files(folder):
    return sorted(p.name for p in (folder / "plans").iterdir()) if (folder / "plans").is_dir() else []


def _no_search(monkeypatch):
    def planned_again(*args, **kwargs):
        raise AssertionError("planned again")

    monkeypatch.setattr(planner, "_search_minimum_time", planned_again)


def test_a_plan_is_kept_and_read_back_to_the_bit(model, solved, tmp_path, monkeypatch):
    monkeypatch.setenv("MDFMS_CACHE_DIR", str(tmp_path))
    _same(planner.minimum_time_plan(model, **PROBLEM), solved)
    assert len(_files(tmp_path)) == 1
    _no_search(monkeypatch)
    _same(planner.minimum_time_plan(model, **PROBLEM), solved)
    for changed in ({**PROBLEM, "a_max": 1.9}, {**PROBLEM, "tolerance": 1e-5},
                    {**PROBLEM, "guess": 1.7}):  # another problem, or another search
        with pytest.raises(AssertionError, match="planned again"):
            planner.minimum_time_plan(model, **changed)
    heavier = build_model(model.design.replace(**{"arm.tip_mass": 0.06}), modes=2,
                          coupling="two-way", torque_law="vf")
    with pytest.raises(AssertionError, match="planned again"):  # another design
        planner.minimum_time_plan(heavier, **PROBLEM)


def _damage(path, kind):
    good = path.read_bytes()
    if kind == "truncated":
        path.write_bytes(good[: len(good) // 2])
    elif kind == "foreign":
        path.write_bytes(b"not a plan")
    elif kind == "empty":
        path.write_bytes(b"")
    elif kind == "missing_array":
        with zipfile.ZipFile(path, "w") as archive:
            archive.writestr("command.npy", b"")
    elif kind == "not_finite":
        np.savez(path, command=np.array([1.0, np.nan]), dt=0.01, residual=0.0, feasible=True,
                 band_residual=0.0)
    elif kind == "wrong_shape":
        np.savez(path, command=np.ones((2, 2)), dt=0.01, residual=0.0, feasible=True,
                 band_residual=0.0)
    elif kind == "pickled":
        np.save(path.with_suffix(""), np.array([{"a": 1}], dtype=object), allow_pickle=True)
        os.replace(path.with_suffix(".npy"), path)


@pytest.mark.parametrize("kind", ["truncated", "foreign", "empty", "missing_array", "not_finite",
                                  "wrong_shape", "pickled"])
def test_a_damaged_file_is_planned_again_and_replaced(model, solved, tmp_path, monkeypatch, kind):
    monkeypatch.setenv("MDFMS_CACHE_DIR", str(tmp_path))
    planner.minimum_time_plan(model, **PROBLEM)
    (path,) = (tmp_path / "plans").glob("*.npz")
    _damage(path, kind)
    _same(planner.minimum_time_plan(model, **PROBLEM), solved)
    _no_search(monkeypatch)  # replaced by a good file
    _same(planner.minimum_time_plan(model, **PROBLEM), solved)
    assert _files(tmp_path) == [path.name]


def test_a_missing_folder_is_made(model, solved, tmp_path, monkeypatch):
    monkeypatch.setenv("MDFMS_CACHE_DIR", str(tmp_path / "not" / "yet"))
    _same(planner.minimum_time_plan(model, **PROBLEM), solved)
    assert len(_files(tmp_path / "not" / "yet")) == 1


def test_a_folder_that_cannot_be_made_only_turns_the_cache_off(model, solved, tmp_path,
                                                               monkeypatch):
    blocker = tmp_path / "a-file"
    blocker.write_text("in the way")
    monkeypatch.setenv("MDFMS_CACHE_DIR", str(blocker))
    _same(planner.minimum_time_plan(model, **PROBLEM), solved)
    assert blocker.read_text() == "in the way"


_PLAN_AND_PRINT = textwrap.dedent("""
    import json, sys
    import mdfms_ctrl as mc
    from mdfms_ctrl.control.planner import minimum_time_plan
    model = mc.build_model(mc.seed_design(), modes=2, coupling="two-way", torque_law="vf")
    plan = minimum_time_plan(model, **json.loads(sys.argv[1]))
    print(json.dumps({"command": plan.command.tolist(), "residual": plan.residual}))
""")


def _without_file_override() -> None:
    """In a child of root: drop the capabilities that let root write where file modes forbid it
    (CAP_DAC_OVERRIDE, CAP_DAC_READ_SEARCH, CAP_FOWNER) from the bounding set before it runs
    Python, so the folder's mode holds for it as for any user."""
    import ctypes

    libc = ctypes.CDLL(None, use_errno=True)
    for capability in (1, 2, 3):
        if libc.prctl(24, capability, 0, 0, 0) != 0:  # PR_CAPBSET_DROP
            raise OSError(ctypes.get_errno(), "prctl(PR_CAPBSET_DROP) failed")


def _plan_in_a_process(env, *, read_only=False):
    drop = _without_file_override if read_only and os.geteuid() == 0 else None
    return subprocess.Popen([sys.executable, "-c", _PLAN_AND_PRINT, json.dumps(PROBLEM)],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=drop)


def _finished(process):
    out, err = process.communicate(timeout=300)
    assert process.returncode == 0, err
    return json.loads(out)


def test_a_read_only_folder_gives_the_plan_and_is_left_as_it_was(solved, tmp_path):
    """A cache the process can read and not write (root's child without the capabilities that
    override file modes, when the tests run as root): it plans, and the folder is left as it was."""
    folder = tmp_path / "cache"
    (folder / "plans").mkdir(parents=True)
    (folder / "plans" / "other.npz").write_bytes(b"someone else's")
    for path in (folder, folder / "plans"):
        path.chmod(0o555)
    env = {**os.environ, "MDFMS_CACHE_DIR": str(folder)}
    try:
        got = _finished(_plan_in_a_process(env, read_only=True))
    finally:
        for path in (folder, folder / "plans"):
            path.chmod(0o755)
    np.testing.assert_array_equal(got["command"], solved.command)
    assert _files(folder) == ["other.npz"]


def test_two_processes_planning_at_once_both_get_the_plan(solved, tmp_path):
    env = {**os.environ, "MDFMS_CACHE_DIR": str(tmp_path)}
    first, second = _plan_in_a_process(env), _plan_in_a_process(env)
    for got in (_finished(first), _finished(second)):
        np.testing.assert_array_equal(got["command"], solved.command)
    (name,) = _files(tmp_path)  # one plan, no temporary file left
    assert not name.startswith(".")


def test_a_failed_write_leaves_no_temporary_file(tmp_path, monkeypatch):
    monkeypatch.setenv("MDFMS_CACHE_DIR", str(tmp_path))

    def disk_full(*args, **kwargs):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(np, "savez", disk_full)
    assert plan_cache.store_arrays("k", {"command": np.ones(3)}) is False
    assert _files(tmp_path) == []


def test_the_least_recently_used_plans_go_first_when_the_cache_is_full(tmp_path, monkeypatch):
    monkeypatch.setenv("MDFMS_CACHE_DIR", str(tmp_path))
    arrays = {"command": np.ones(1000)}
    for key in "abc":
        assert plan_cache.store_arrays(key, arrays)
    size = (tmp_path / "plans" / "a.npz").stat().st_size
    for age, key in enumerate("cab"):  # c oldest, then a, then b
        os.utime(tmp_path / "plans" / f"{key}.npz", (1e9 + age, 1e9 + age))
    assert plan_cache.load_arrays("c", ("command",)) is not None  # c used now: newest
    monkeypatch.setenv("MDFMS_CACHE_MAX_MB", str(3.5 * size / 1e6))
    assert plan_cache.store_arrays("d", arrays)  # four do not fit: a goes
    assert _files(tmp_path) == ["b.npz", "c.npz", "d.npz"]
    assert plan_cache.cache_usage().files == 3


def test_the_key_holds_the_code_the_solvers_and_the_blas_threads(monkeypatch):
    problem = {"distance": 0.2}
    key = plan_cache.cache_key(problem)
    assert key == plan_cache.cache_key(dict(problem))
    with thread_pools().limit(limits=1):
        one = plan_cache.cache_key(problem)
    with thread_pools().limit(limits=2):
        two = plan_cache.cache_key(problem)
    threads = {pool["num_threads"] for pool in thread_pools().info()}
    assert (one != two) == (threads != {1})  # on a one-core machine the same pools
    monkeypatch.setattr(plan_cache, "_code_hash", lambda: "changed planning code")
    assert plan_cache.cache_key(problem) != key
    monkeypatch.setattr(plan_cache, "_code_hash", lambda: None)  # source unreadable: no cache
    assert plan_cache.cache_key(problem) is None


def test_a_controller_searches_each_plan_once_whatever_blas_threads_its_caller_runs(
        seed, tmp_path, monkeypatch):
    """``mpc-plan``'s design modes are validated by planning the move (the spec's rule), and the
    controller then takes that plan from the cache. Both under the design's one BLAS thread: the
    key holds the threads, and with the rule's plan made under the caller's (two on this
    machine) every design searched the plan twice (the stiff arm of designs/machines: 20 plans,
    25 s; once, 10)."""
    from mdfms_ctrl import MoveSpec, make_controller

    monkeypatch.setenv("MDFMS_CACHE_DIR", str(tmp_path))
    searched: list[int] = []
    original = planner._search_minimum_time

    def counting(model, **kwargs):
        searched.append(model.modes)
        return original(model, **kwargs)

    monkeypatch.setattr(planner, "_search_minimum_time", counting)
    with thread_pools().limit(limits=2):
        setup = make_controller("mpc-plan", seed, MoveSpec.for_design(seed))
    assert searched == [setup.spec.design_modes]


def test_the_cache_command_shows_and_clears_it(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("MDFMS_CACHE_DIR", str(tmp_path))
    for key in "ab":
        plan_cache.store_arrays(key, {"command": np.ones(10)})
    assert main(["cache", "--json"]) == 0
    shown = json.loads(capsys.readouterr().out)
    assert shown["plans"] == 2 and shown["folder"] == str(tmp_path / "plans")
    assert main(["cache", "--clear"]) == 0
    assert "removed 2 files" in capsys.readouterr().out and _files(tmp_path) == []
    monkeypatch.setenv("MDFMS_CACHE_MAX_MB", "lots")
    assert main(["cache"]) == 2
    assert "MDFMS_CACHE_MAX_MB = 'lots'" in capsys.readouterr().err
    monkeypatch.setenv("MDFMS_NO_CACHE", "1")
    assert plan_cache.plan_cache_dir() is None


def test_the_machine_limits_are_kept_and_read_back_without_solving(model, tmp_path, monkeypatch):
    monkeypatch.setenv("MDFMS_CACHE_DIR", str(tmp_path))
    move = {"distance": 0.2, "v_max": 0.15, "a_max": 2.0, "tip_bound": 6e-3, "stroke": 0.5}
    solved = limits.machine_limits(model, **move)
    assert len(_files(tmp_path)) == 1

    def solved_again(*args, **kwargs):
        raise AssertionError("solved again")

    with monkeypatch.context() as patch:
        patch.setattr(limits, "_solve_limits", solved_again)
        assert limits.machine_limits(model, **move) == solved
        with pytest.raises(AssertionError, match="solved again"):  # another move: its own key
            limits.machine_limits(model, **{**move, "tip_bound": 5e-3})
    (tmp_path / "plans" / _files(tmp_path)[0]).write_bytes(b"not a zip")
    assert limits.machine_limits(model, **move) == solved  # a damaged file: solved again
