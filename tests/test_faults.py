"""Solver and sensor faults never poison the loop: each fault is injected into a real closed-loop run
(OSQP raising, a non-solved status, a garbage "solved" solution, bounds with l > u, a NaN strain or
encoder sample); the run completes within the drive's limits, the counters say what happened, and
a one-sample fault leaves the move settling as it does without it."""

from __future__ import annotations

import dataclasses
import math
from types import SimpleNamespace

import numpy as np
import osqp
import pytest

from mdfms_ctrl import Measurement, MoveSpec
from mdfms_ctrl.control.controllers import make_controller, simulate_move
from mdfms_ctrl.control.mpc import CondensedMPC, MPCController

DT = 0.005
FAULT_AT = 50  # the sample (0.25 s, mid-acceleration) at which a one-sample fault is injected


@pytest.fixture(scope="module")
def single(seed):
    """The single-model MPC on OSQP (its own QP, a few seconds to build): the faults below are
    OSQP's outcomes."""
    return make_controller("mpc-bank", seed, MoveSpec(dt=DT, model_bank=(0.0,), mpc_solver="osqp"))


@pytest.fixture(scope="module")
def lqg(seed):
    return make_controller("lqg", seed, MoveSpec(dt=DT))


@pytest.fixture(scope="module")
def bank(seed):
    """A small adaptive bank (three models) for the supervisor's faults."""
    return make_controller("mpc-bank", seed, MoveSpec(dt=DT, model_bank=(-0.1, 0.0, 0.1),
                                                      mpc_solver="osqp"))


@pytest.fixture(scope="module")
def clean_runs(seed, single, lqg, bank):
    """The fault-free run of each controller, to compare with."""
    spec = MoveSpec(dt=DT)
    return {name: simulate_move(setup, seed, spec) for name, setup in
            (("mpc", single), ("lqg", lqg), ("bank", bank))}


class SensorFault:
    """Wraps a controller; at sample ``at`` its measurement has ``field`` replaced by NaN."""

    def __init__(self, inner, field: str, at: int = FAULT_AT) -> None:
        self.inner, self.field, self.at, self.dt = inner, field, at, inner.dt
        self._k = 0

    def reset(self) -> None:
        self._k = 0
        self.inner.reset()

    def step(self, t: float, measurement: Measurement) -> float:
        if self._k == self.at:
            measurement = dataclasses.replace(measurement, **{self.field: math.nan})
        self._k += 1
        return self.inner.step(t, measurement)

    def stats(self):
        return self.inner.stats()


def _on_plan(ctrl, k: int) -> Measurement:
    """What the sensors read at sample ``k`` when the plant follows the MPC's plan exactly."""
    pos, strain = ctrl.reference.measured[:, k]
    return Measurement(slider_pos=float(pos), root_strain=float(strain))


def _within_drive(result, design) -> None:
    """Commands and the applied frequency inside the drive's range and rate."""
    drive = design.drive
    assert np.all(np.isfinite(result.series["command"]))
    assert np.max(np.abs(result.series["command"])) <= drive.max_frequency + 1e-9
    applied = result.series["supply_freq"]
    h = result.series["t"][1] - result.series["t"][0]
    assert np.max(np.abs(np.diff(applied))) <= drive.max_frequency_rate * h * (1 + 1e-9)


def _settles_as_without(result, clean) -> None:
    assert result.metrics.settling_time is not None
    assert abs(result.metrics.settling_time - clean.metrics.settling_time) <= 0.05


@pytest.fixture
def solve_fault(monkeypatch):
    """Make OSQP misbehave on the ``at``-th solve from now: ``kind`` is ``raise``, ``status`` or
    ``garbage``; the real solver runs on every other call (patched on the class: the MPC sets a new
    solver up after an exception)."""
    calls = {"n": 0}
    real_solve = osqp.OSQP.solve

    def arm(kind: str, at: int) -> dict:
        calls["n"] = 0

        def solve(self, *args, **kwargs):
            calls["n"] += 1
            result = real_solve(self, *args, **kwargs)
            if calls["n"] != at:
                return result
            if kind == "raise":
                raise osqp.OSQPException(osqp.SolverError.OSQP_WORKSPACE_NOT_INIT_ERROR)
            if kind == "status":
                info = SimpleNamespace(status_val=int(osqp.SolverStatus.OSQP_MAX_ITER_REACHED),
                                       iter=result.info.iter)
                return SimpleNamespace(x=result.x, y=result.y, info=info)
            garbage = np.random.default_rng(0).standard_normal(len(result.x)) * 1e3
            info = SimpleNamespace(status_val=int(osqp.SolverStatus.OSQP_SOLVED), iter=1)
            return SimpleNamespace(x=garbage, y=result.y, info=info)

        monkeypatch.setattr(osqp.OSQP, "solve", solve)
        return calls

    return arm


@pytest.mark.parametrize(("kind", "outcome"), [("raise", "exception"),
                                               ("status", "OSQP_MAX_ITER_REACHED"),
                                               ("garbage", "implausible")])
def test_one_bad_solve_falls_back_and_the_move_settles(seed, single, clean_runs, solve_fault,
                                                       kind, outcome, capsys):
    single.controller.reset()  # builds nothing: the priming solve is made at construction
    solve_fault(kind, at=FAULT_AT + 1)
    result = simulate_move(single, seed, MoveSpec(dt=DT))
    stats = result.controller_stats
    assert stats["fallbacks"] == 1
    assert stats["solver_outcomes"][outcome] == 1
    _within_drive(result, seed)
    _settles_as_without(result, clean_runs["mpc"])
    assert capsys.readouterr().out == ""  # nothing printed on standard output


def test_fallback_is_the_shifted_plan(single, solve_fault):
    ctrl = single.controller
    ctrl.reset()
    for k in range(10):
        ctrl.step(k * DT, _on_plan(ctrl, k))
    assert ctrl.fallbacks == 0
    plan, u_prev = ctrl._plan.copy(), ctrl._u_prev
    solve_fault("status", at=1)
    u = ctrl.step(10 * DT, _on_plan(ctrl, 10))
    assert ctrl.fallbacks == 1
    step = ctrl.limits.max_rate * DT
    expected = float(ctrl.reference.feedforward[10]) + plan[1]
    expected = min(max(expected, u_prev - step), u_prev + step)
    assert u == pytest.approx(expected, rel=1e-12, abs=1e-12)


def test_crossed_bounds_never_reach_osqp(seed, single, clean_runs, monkeypatch, capsys):
    ctrl = single.controller
    ctrl.reset()
    real_vectors = CondensedMPC.qp_vectors
    calls = {"n": 0}

    def crossed(self, *args):
        q, lower, upper = real_vectors(self, *args)
        calls["n"] += 1
        if calls["n"] == FAULT_AT + 1:
            lower, upper = lower.copy(), upper.copy()
            lower[0], upper[0] = upper[0] + 1.0, lower[0]  # l > u in the first box row
        return q, lower, upper

    updates = []
    real_update = osqp.OSQP.update

    def watched_update(self, **kwargs):
        if "l" in kwargs and "u" in kwargs:
            updates.append(bool(np.any(kwargs["l"] > kwargs["u"])))
        return real_update(self, **kwargs)

    monkeypatch.setattr(CondensedMPC, "qp_vectors", crossed)
    monkeypatch.setattr(osqp.OSQP, "update", watched_update)
    result = simulate_move(single, seed, MoveSpec(dt=DT))
    stats = result.controller_stats
    assert stats["solver_outcomes"]["bounds_crossed"] == 1 and stats["fallbacks"] == 1
    assert not any(updates)  # OSQP never saw l > u
    assert capsys.readouterr().out == ""
    _within_drive(result, seed)
    _settles_as_without(result, clean_runs["mpc"])


@pytest.mark.parametrize("field", ["root_strain", "slider_pos"])
@pytest.mark.parametrize("name", ["mpc", "lqg", "bank"])
def test_one_nan_sensor_sample_is_rejected_and_the_move_settles(seed, single, lqg, bank, clean_runs,
                                                                name, field):
    setup = {"mpc": single, "lqg": lqg, "bank": bank}[name]
    faulty = dataclasses.replace(setup, controller=SensorFault(setup.controller, field))
    result = simulate_move(faulty, seed, MoveSpec(dt=DT))
    stats = result.controller_stats
    assert stats["rejected_samples"] == 1
    assert stats.get("fallbacks", 0) == 0
    _within_drive(result, seed)
    _settles_as_without(result, clean_runs[name])


def test_a_nan_strain_sample_leaves_the_estimate_finite(single):
    ctrl = single.controller
    ctrl.reset()
    for k in range(60):
        measurement = _on_plan(ctrl, k)
        if k == 50:
            measurement = dataclasses.replace(measurement, root_strain=math.nan)
        ctrl.step(k * DT, measurement)
    assert np.all(np.isfinite(ctrl._x))
    assert ctrl.fallbacks == 0 and ctrl.rejected_samples == 1


def test_infeasible_start_is_solved_with_the_slacks(single):
    # the slider measured beyond the stroke: the stroke row cannot hold, and the exact penalty's
    # slack must carry it (a solved QP, no fallback, the violation reported)
    # (an iteration budget for this extreme start: the test is of feasibility, not of speed)
    settings = dataclasses.replace(single.controller.qp.settings, max_iter=20000)
    ctrl = MPCController(single.lqg, single.controller.reference, single.controller.limits,
                         settings, pole_pairs=2, ratio=0.005)
    u = ctrl.step(0.0, Measurement(slider_pos=1.2, root_strain=0.0))
    assert np.isfinite(u) and abs(u) <= ctrl.limits.max_rate * DT  # from rest, one rate step
    stats = ctrl.stats()
    assert stats["fallbacks"] == 0
    assert set(stats["solver_outcomes"]) <= {"OSQP_SOLVED", "OSQP_SOLVED_INACCURATE"}
    assert stats["max_relative_violation"]["stroke"] > 0.1
