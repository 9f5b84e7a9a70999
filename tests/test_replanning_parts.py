"""The re-planner's parts, each alone: the latency policy (mdfms_ctrl.control.latency), the pure
re-plan and rebase steps (mdfms_ctrl.control.rebase) against independent references, and the
estimator's range and memory (mdfms_ctrl.control.estimation)."""

from __future__ import annotations

import math

import control as ct
import cvxpy as cp
import numpy as np
import pytest

import mdfms_ctrl as mc
from mdfms_ctrl.control.estimation import MAX_KEPT_RESPONSES, Arm, ArmEstimator
from mdfms_ctrl.control.latency import ReplanLatency, Schedule, model_clock
from mdfms_ctrl.control.planned import PLAN_MARGIN, plan_for_move
from mdfms_ctrl.control.planner import END_MODES
from mdfms_ctrl.control.rebase import (
    ArmModels,
    MoveBounds,
    committed_commands,
    rebased_commands,
    within_move_limits,
)
from mdfms_ctrl.control.replanning import ReplanSettings, estimator_band
from mdfms_ctrl.control.spec import design_model, move_band
from mdfms_ctrl.model.plant import linear_model
from mdfms_ctrl.model.simulate import slewed_step

DESIGN = mc.seed_design()
SPEC = mc.MoveSpec(dt=0.005).for_controller("mpc-replan", mc.seed_design())  # the seed's defaults
DT = SPEC.dt


def _arm_at(design):
    def arm_at(arm: Arm) -> mc.Design:
        scaled = mc.scale_first_mode(design, arm.error)
        changes = {}
        if math.isfinite(arm.zeta):
            changes["model.damping_ratio"] = arm.zeta
        if math.isfinite(arm.mass):
            changes["arm.tip_mass"] = arm.mass
        return scaled.replace(**changes) if changes else scaled
    return arm_at


# -- latency ---------------------------------------------------------------------------------


def _latency(late="when-ready", clock="wall"):
    return ReplanLatency(DT, latency=0.15, max_latency=0.6, late=late, clock=clock)


def test_the_model_clock_meets_every_deadline():
    latency = _latency(clock="model")
    assert latency.clock is model_clock and latency.rebase_clock is model_clock
    wall = latency.clock() - latency.clock()
    assert latency.replan_done(10, wall, delay=1, end=500) == Schedule(10 + 30 + 1, False)
    assert latency.rebase_done(100, 95, wall, 5, delay=1, end=500) == Schedule(100, False)
    assert (latency.late_replans, latency.late_rebases, latency.budget) == (0, 0, 30)


def test_a_late_replan_is_applied_when_ready_and_the_next_given_its_time():
    latency = _latency()
    # 0.2 s for a 0.15 s budget: ready 40 samples on, the next given 1.25 x 40 = 50 samples
    assert latency.replan_done(10, 0.2, delay=1, end=500) == Schedule(10 + 40 + 1, True)
    assert (latency.late_replans, latency.budget) == (1, 50)
    assert latency.replan_done(10, 1.0, delay=0, end=500) == Schedule(210, True)
    assert latency.budget == 120  # capped at max_latency
    assert latency.replan_done(480, 0.7, delay=0, end=500).at is None  # ready after the end
    latency.reset()
    assert (latency.late_replans, latency.budget) == (0, 30)


def test_a_late_replan_is_dropped_or_applied_on_time_by_its_policy():
    drop = _latency("drop")
    assert drop.replan_done(10, 0.2, delay=0, end=500) == Schedule(None, True)
    assert (drop.late_replans, drop.budget) == (1, 60)
    on_time = _latency("on-time")
    assert on_time.replan_done(10, 0.2, delay=0, end=500) == Schedule(40, False)
    assert on_time.late_replans == 0


def test_a_slow_rebase_moves_its_take_over():
    latency = _latency()
    assert latency.rebase_done(100, 95, 0.02, 5, delay=0, end=500) == Schedule(100, False)
    assert latency.rebase_done(100, 95, 0.04, 5, delay=1, end=500) == Schedule(95 + 8 + 1, True)
    assert latency.late_rebases == 1
    assert latency.rebase_done(498, 495, 0.04, 2, delay=0, end=500).at is None


# -- the pure steps ---------------------------------------------------------------------------


@pytest.fixture(scope="module")
def nominal_plan():
    return plan_for_move(design_model(DESIGN, SPEC), SPEC)


def test_the_slewing_drives_mean_is_its_area_and_the_plan_follows_the_applied(nominal_plan):
    """slewed_step's mean (the level a re-plan takes for each sample applied) against the slewing
    drive's frequency integrated on a fine grid; committed_commands continues with the plan."""
    rate, sub = DESIGN.drive.max_frequency_rate, 2000
    full = rate * DT
    rng = np.random.default_rng(5)
    commands = np.cumsum(rng.uniform(-2.0, 2.0, 30))
    f, levels, areas = 0.0, [], []
    t = (np.arange(sub) + 0.5) * DT / sub
    for command in commands:
        step = float(np.clip(command - f, -full, full))
        areas.append(np.mean(np.where(t < abs(step) / rate, f + np.sign(step) * rate * t,
                                      f + step)))
        f, mean = slewed_step(f, float(command), full)
        levels.append(mean)
    np.testing.assert_allclose(levels, areas, atol=1e-6 * np.abs(areas).max())
    got = committed_commands(np.array(levels), nominal_plan.command, 40)
    np.testing.assert_array_equal(got[:30], levels)
    np.testing.assert_array_equal(got[30:], nominal_plan.command[30:40])


def _zoh_end(kept, command):
    """The end state of ``command`` on the arm's ZOH model, by python-control."""
    sys = ct.ss(kept.a, kept.b[:, None], np.eye(len(kept.b)), 0, DT)
    u = np.concatenate([command, [0.0]])
    return ct.forced_response(sys, T=DT * np.arange(len(u)), U=u, return_x=True).states[:, -1]


def test_a_rebase_keeps_the_end_state_with_the_smallest_change_of_steps(nominal_plan):
    """rebased_commands against python-control (the end state it keeps: the slider's position
    and speed, the first END_MODES modes' coordinates) and cvxpy/Clarabel (the same objective:
    the smallest change to the plan's steps)."""
    arm = Arm(-0.13, 0.012, 0.06)
    kept = ArmModels(_arm_at(DESIGN), DT)(arm, SPEC.reference_modes)
    command, at = nominal_plan.command, 60
    committed = command[:at] + 0.2 * np.sin(np.arange(at) / 7)
    rebased = rebased_commands(kept, command, committed)
    np.testing.assert_array_equal(rebased[:at], committed)
    n = kept.model.modes
    kept_rows = [0, 1, *range(2, 2 + END_MODES), *range(2 + n, 2 + n + END_MODES)]
    before, after = _zoh_end(kept, command), _zoh_end(kept, rebased)
    scale = np.abs(_zoh_end(kept, np.ones_like(command)))  # each state's size
    np.testing.assert_allclose(after[kept_rows], before[kept_rows], atol=1e-9 * scale.max())
    # the smallest change to the steps, by cvxpy
    rest = cp.Variable(len(command) - at)
    full = cp.hstack([committed, command[at:] + rest])
    original = np.concatenate([command, [0.0]])
    steps = cp.hstack([full, np.zeros(1)])[1:] - cp.hstack([full, np.zeros(1)])[:-1]
    wanted = original[1:] - original[:-1]
    ends = np.stack([np.linalg.matrix_power(kept.a, len(command) - 1 - j) @ kept.b
                     for j in range(len(command))], axis=1)[kept_rows]
    problem = cp.Problem(cp.Minimize(cp.sum_squares(steps[at - 1:] - wanted[at - 1:])),
                         [ends @ full == ends @ command])
    problem.solve(solver=cp.CLARABEL)
    ours = np.concatenate([rebased, [0.0]])
    ours_cost = float(np.sum((np.diff(ours)[at - 1:] - wanted[at - 1:]) ** 2))
    assert ours_cost == pytest.approx(problem.value, rel=1e-5)


def test_within_move_limits_sees_a_plan_past_the_speed(nominal_plan):
    kept = ArmModels(_arm_at(DESIGN), DT)(Arm(0.0, 0.01, DESIGN.arm.tip_mass), SPEC.design_modes)
    move = MoveBounds(distance=SPEC.distance, v_max=SPEC.v_max, a_max=SPEC.a_max,
                      tip_bound=PLAN_MARGIN * SPEC.tip_bound, relaxed_tip_bound=SPEC.tip_bound)
    assert within_move_limits(kept, nominal_plan.command, 10, move=move, grace=0, dt=DT)
    faster = 1.1 * nominal_plan.command  # 10 % over the speed the plan reaches
    assert not within_move_limits(kept, faster, 10, move=move, grace=0, dt=DT)
    slower = MoveBounds(*move[:1], 0.9 * SPEC.v_max, *move[2:])
    assert not within_move_limits(kept, nominal_plan.command, 10, move=slower, grace=0, dt=DT)


# -- the estimator ----------------------------------------------------------------------------


def _estimator(design, band):
    return ArmEstimator(_arm_at(design), dt=DT, modes=SPEC.reference_modes, band=band,
                        grid=band / 16, samples=161)


def test_the_estimators_memory_is_bounded_and_reset_forgets_the_fits_arms():
    estimator = _estimator(DESIGN, 0.4)
    grid = len(estimator.search_grid())
    for i in range(MAX_KEPT_RESPONSES + 40):
        estimator.held_response(Arm(-0.1 + 1e-5 * i, 0.01, 0.05))
    assert len(estimator._responses) == grid + MAX_KEPT_RESPONSES
    estimator.reset()
    assert len(estimator._responses) == grid  # the design's grid stays
    assert estimator.inputs == [] and estimator.strain == []


@pytest.mark.parametrize("uncertainty", [0.5, 0.6])
def test_the_estimator_searches_the_band_the_design_states(uncertainty):
    """A design that states +/-50 % (or 60 %) makes the re-planner's estimator search beyond it;
    the strain of a move on an arm that far off is fitted to that arm (the old fixed +/-40 %
    pinned the estimate at its edge)."""
    design = DESIGN.replace(**{"model.first_mode_uncertainty": uncertainty})
    spec = mc.MoveSpec(dt=DT)
    band = estimator_band(move_band(design, spec))
    assert band == pytest.approx(min(0.89, 4 / 3 * uncertainty))
    setup = mc.make_controller("mpc-replan", design, spec,
                               replan_settings=ReplanSettings(first=5.0, last=5.0))
    assert setup.controller.estimator.band == pytest.approx(band)
    error = -0.95 * uncertainty
    mc.simulate_move(setup, mc.scale_first_mode(design, error), spec)
    estimator = setup.controller.estimator
    estimator.keep_first(round(0.6 / DT))
    found, _ = estimator.estimate()
    assert found.error == pytest.approx(error, abs=0.01)
    assert not estimator.at_range_edge(found)


def _record_plan_start(estimator, design) -> None:
    """Feed the estimator the first 60 samples of ``design``'s plan and the root strain its
    linear model predicts for them."""
    model = mc.build_model(design, modes=SPEC.reference_modes, coupling="two-way",
                           torque_law="vf")
    sys = linear_model(model, supply_freq=0.0, dt=DT)[:, "supply_freq"]
    command = plan_for_move(design_model(design, SPEC), SPEC).command[:60]
    strain = ct.forced_response(sys, T=DT * np.arange(60), U=command).outputs[
        sys.output_labels.index("root_strain")]
    for u, s in zip(command, strain, strict=True):
        estimator.record(float(u), 0.0, 0.0, float(s))


@pytest.mark.parametrize("damping", [0.0, 0.3])
def test_the_estimator_starts_inside_its_range_for_any_design_damping(damping):
    """The seed's undamped arm (Eq. 15) and a heavily damped one: the fit's damping range holds
    the design's, so an estimate starts inside it (the old [1e-4, 0.2] ended in SciPy's
    "x0 is infeasible")."""
    design = DESIGN.replace(**{"model.damping_ratio": damping})
    estimator = _estimator(design, 0.4)
    assert estimator.zeta == damping
    _record_plan_start(estimator, design)
    found, _ = estimator.estimate()
    assert found.zeta == pytest.approx(damping, abs=0.01)
    assert found.error == pytest.approx(0.0, abs=0.005)


def test_a_last_estimate_a_rounding_past_the_range_edge_starts_the_fit_on_the_edge():
    """A last estimate on the band's edge, one rounding outside it (0.4 less 1e-16 against a
    band of 0.39999999999999997; seen on the dq plant under the plain V/f inverter), starts the
    next fit on the edge instead of ending the move in SciPy's "x0 is infeasible"."""
    estimator = _estimator(DESIGN, 0.4)
    _record_plan_start(estimator, DESIGN)
    past = np.nextafter(estimator.band, 1.0)
    assert past > estimator.band
    estimator.output_error = lambda arm: -1.0  # the last estimate fits best: the fit starts there
    found, _ = estimator.estimate(Arm(float(past), 0.01, 0.05))
    assert abs(found.error) <= estimator.band
