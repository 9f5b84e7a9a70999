"""The MPC: three formulations of one QP agree, the unconstrained MPC is the LQR, constraints hold,
violations are reported, failures fall back safely (tests/test_faults.py injects each fault); the
planner; the adaptive MPC's supervisor; closed-loop results; moves in both directions."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

from mdfms_ctrl import Measurement, MoveSpec, ParameterError, Sensors, SolverError, build_model
from mdfms_ctrl.control.adaptive import AdaptiveMPC, SupervisorSettings
from mdfms_ctrl.control.controllers import make_controller, simulate_move
from mdfms_ctrl.control.mpc import CondensedMPC, MPCController, MPCLimits, MPCSettings
from mdfms_ctrl.control.mpc_reference import CvxpyMPC, TextbookSparseMPC
from mdfms_ctrl.control.planner import minimum_time_plan, plan_fixed_duration, rigid_minimum_time
from mdfms_ctrl.control.spec import MODEL_BANK, scale_first_mode
from mdfms_ctrl.model.plant import linear_model

DT = 0.005
TIGHT = dict(eps_abs=1e-9, eps_rel=1e-9, max_iter=200000, polish=True)


@pytest.fixture(scope="module")
def setup(seed):
    """The default MPC: the adaptive bank."""
    return make_controller("mpc-bank", seed, MoveSpec(dt=DT))


@pytest.fixture(scope="module")
def single(seed):
    """The single-model MPC (a bank of the nominal model alone) on OSQP, the C export's solver
    (the tests of DAQP make their own from it)."""
    return make_controller("mpc-bank", seed, MoveSpec(dt=DT, model_bank=(0.0,), mpc_solver="osqp"))


@pytest.fixture(scope="module")
def zv_settling(seed):
    spec = MoveSpec(dt=0.01)
    return simulate_move(make_controller("zv", seed, spec), seed, spec).metrics.settling_time


def _state_scales(lqg, plant: list[float], integrator: float) -> np.ndarray:
    """Typical sizes of the QP's state: the deviation model's (``plant``), the strain roll-off's
    (the strain those give; the default MPC has it) and the integrator's."""
    extra = lqg.plant.nstates - len(plant)
    strain = float(np.abs(lqg.raw_strain_row[:len(plant)]) @ np.asarray(plant))
    return np.array([*plant, *[strain] * extra, integrator])


def _random_case(rng, ctrl, nx):
    scales = _state_scales(ctrl.design, [3e-3, 0.5, 3e-3, 3e-2], 3e-4)
    x0 = rng.standard_normal(nx) * scales[:nx]
    k = int(rng.integers(0, 300))
    du_prev = 0.2 * rng.standard_normal()
    u_prev = float(ctrl.reference.feedforward[max(k - 1, 0)]) + du_prev
    return x0, du_prev, u_prev, k


def test_condensed_textbook_and_cvxpy_agree(single):
    ctrl = single.controller
    qp = CondensedMPC(single.lqg, ctrl.limits,
                      MPCSettings(horizon_samples=30, rate_weight=1e-3, **TIGHT),
                      pole_pairs=2, ratio=0.005)
    textbook, readable = TextbookSparseMPC(qp), CvxpyMPC(qp, solver="CLARABEL")
    rng = np.random.default_rng(7)
    for _ in range(4):
        x0, du_prev, u_prev, k = _random_case(rng, ctrl, qp.nx)
        status, z, _ = qp.solve(*qp.qp_vectors(x0, du_prev, u_prev, ctrl.reference, k), None)
        assert status == "OSQP_SOLVED"
        status_tb, du_tb = textbook.step(x0, du_prev, u_prev, ctrl.reference, k)
        status_cv, du_cv = readable.step(x0, du_prev, u_prev, ctrl.reference, k)
        assert status_tb == 1 and status_cv == "optimal"
        scale = max(1.0, np.abs(du_cv).max())
        np.testing.assert_allclose(z[:qp.n], du_cv, atol=1e-6 * scale)
        # the textbook layout's ADMM runs on states and inputs together: measured up to 3.2e-6
        # from the interior-point answer on these draws (the roll-off's states in the model)
        np.testing.assert_allclose(du_tb, du_cv, atol=1e-5 * scale)


def test_the_mpcs_first_solve_is_primed_at_the_qps_optimum(single, seed):
    """Each MPC solves its first sample's QP at construction to warm-start the loop: from the
    QP's interior-point optimum and duals, then OSQP, whose answer is the cvxpy statement's (a
    cold OSQP start stopped 0.017 Hz off, the size of the answer, after 1,500 iterations)."""
    for ctrl in (single.controller, MPCController(
            single.lqg, single.controller.reference, single.controller.limits,
            MPCSettings(horizon_samples=40), pole_pairs=2, ratio=0.005)):
        k = ctrl.delay
        u = ctrl.feedforward(k - 1) if k > 0 else 0.0
        x0 = np.zeros(ctrl.qp.nx)
        status, du = CvxpyMPC(ctrl.qp, solver="CLARABEL").step(x0, 0.0, u, ctrl.reference, k)
        assert status == "optimal"
        assert ctrl._primed is not None and ctrl._primed_duals is not None
        np.testing.assert_allclose(ctrl._primed[:ctrl.qp.n], du, atol=1e-6)
        q, lower, upper = ctrl.qp.qp_vectors(x0, 0.0, u, ctrl.reference, k)
        ctrl.qp.restart(ctrl._primed, ctrl._primed_duals)  # from the primed pair: solved at once
        outcome, again, iterations = ctrl.qp.solve(q, lower, upper, None)
        assert outcome == "OSQP_SOLVED" and iterations <= ctrl.qp.settings.check_termination
        np.testing.assert_allclose(again, ctrl._primed, atol=1e-6)


def test_unconstrained_mpc_with_riccati_terminal_is_the_lqr(single):
    lqg = single.lqg
    loose = MPCLimits(max_frequency=1e6, max_rate=1e9, stroke=1e6, tip_bound=1e6, slip_limit=1e6)
    qp = CondensedMPC(lqg, loose, MPCSettings(horizon_samples=25, rate_weight=0.0, **TIGHT),
                      pole_pairs=2, ratio=0.005)
    rng = np.random.default_rng(3)
    for _ in range(3):
        x0 = rng.standard_normal(qp.nx) * _state_scales(lqg, [1e-3, 0.1, 1e-3, 1e-2], 1e-4)
        status, z, _ = qp.solve(*qp.qp_vectors(x0, 0.0, 0.0, single.controller.reference, 400),
                                None)
        assert status == "OSQP_SOLVED"
        assert z[0] == pytest.approx(-(lqg.gain @ x0)[0], rel=1e-6, abs=1e-9)


def test_nominal_move_beats_zv_within_the_tip_bound(seed, setup, zv_settling):
    spec = MoveSpec(dt=DT).for_controller("mpc-bank", seed)
    result = simulate_move(setup, seed, spec)
    m = result.metrics
    assert m.settling_time <= zv_settling
    assert m.peak_tip_deflection <= 1.05 * spec.tip_bound
    f = result.series["supply_freq"]
    assert np.max(np.abs(f)) <= seed.drive.max_frequency
    stats = result.controller_stats
    assert stats["fallbacks"] == 0
    assert set(stats["max_relative_violation"]) == {"tip", "stroke", "slip"}
    assert stats["step_time_median_s"] > 0  # (its speed is a benchmark's: benchmarks/)


def test_single_model_mpc_is_one_controller(single):
    assert isinstance(single.controller, MPCController)


def _between_design_points(count: int, seed: int = 2026) -> list[float]:
    """First-mode errors drawn uniformly in -30..+30 % (seeded), redrawn while within 0.3 % of a
    bank member or of a node of the 1.25 % grid designs/mpc.py measures: arms the bank was not
    designed on (as designs/robustness.py draws them)."""
    rng = np.random.default_rng(seed)
    nodes = np.concatenate([np.asarray(MODEL_BANK), np.arange(-0.3, 0.3001, 0.0125)])
    points: list[float] = []
    while len(points) < count:
        error = float(rng.uniform(-0.3, 0.3))
        if np.min(np.abs(nodes - error)) >= 0.003:
            points.append(error)
    return points


@pytest.mark.parametrize("error", _between_design_points(10))
def test_adaptive_mpc_settles_within_2_8_s_over_30_percent(seed, setup, error):
    # the criterion, on arms between the bank's members and the grid's nodes (measured
    # 1.57-2.04 s on these ten; designs/mpc.py's grid: worst 2.41 s at -16.25 %, a node)
    spec = MoveSpec(dt=DT)
    result = simulate_move(setup, scale_first_mode(seed, error), spec, duration=5.0)
    assert result.metrics.settling_time is not None and result.metrics.settling_time <= 2.8
    assert result.controller_stats["fallbacks"] == 0


def test_single_model_mpc_alone_is_slower_30_percent_off(seed, single):
    # why the bank exists (docs/notes, note 8): measured 6.75 s at -30 % with the
    # bank's strain roll-off (BANK_ROLL_OFF, 5 Hz), 3.22 s without it; the bank 1.99 s
    spec = MoveSpec(dt=DT)
    result = simulate_move(single, scale_first_mode(seed, -0.3), spec, duration=9.0)
    assert result.metrics.settling_time is not None
    assert result.metrics.settling_time > 2.8


def test_supervisor_identifies_a_member_and_commits(seed, setup):
    spec = MoveSpec(dt=DT)
    ctrl = setup.controller
    assert isinstance(ctrl, AdaptiveMPC) and ctrl.frequency_errors == list(MODEL_BANK)
    simulate_move(setup, scale_first_mode(seed, -0.2), spec, duration=2.0)
    stats = ctrl.stats()
    assert stats["identified_frequency_error"] == -0.2
    assert all(s["t_s"] < ctrl.settings.window for s in stats["switches"])
    simulate_move(setup, seed, spec, duration=2.0)  # the nominal arm: the nominal member stays
    assert ctrl.stats()["switches"] == [] and ctrl.active_error == 0.0


def test_supervisor_identifies_through_ten_times_the_strain_noise(seed, setup):
    # 1e-6 strain noise (the default sensor has 1e-7): the same member, on other noise seeds too
    spec = MoveSpec(dt=DT)
    for noise_seed in (1, 2):
        sensors = Sensors(strain_noise=1e-6, seed=noise_seed)
        simulate_move(setup, scale_first_mode(seed, -0.2), spec, sensors=sensors, duration=1.0)
        assert setup.controller.active_error == -0.2


def test_bank_and_supervisor_settings_are_validated(setup):
    with pytest.raises(ParameterError, match="model_bank"):
        MoveSpec(model_bank=(-0.1, 0.1))
    with pytest.raises(ParameterError, match="model_bank"):
        MoveSpec(model_bank=(0.0, 0.0))
    with pytest.raises(ParameterError, match="window"):
        SupervisorSettings(window=-1.0)
    with pytest.raises(ParameterError, match="strain_scale"):
        SupervisorSettings(strain_scale=0.0)
    members = setup.controller.members
    with pytest.raises(ParameterError, match="nominal"):
        AdaptiveMPC(members[:1], [0.1], [None])


def _fresh(single, **settings):
    ctrl = single.controller
    return MPCController(single.lqg, ctrl.reference, ctrl.limits,
                         dataclasses.replace(ctrl.qp.settings, **settings), pole_pairs=2,
                         ratio=0.005)


def test_forced_solver_failure_falls_back_to_the_shifted_plan(single):
    ctrl = _fresh(single, max_iter=1)
    commands = [ctrl.step(k * DT, Measurement(slider_pos=1e-3 * k, root_strain=1e-6))
                for k in range(40)]
    assert ctrl.fallbacks > 0
    outcomes = ctrl.stats()["solver_outcomes"]
    assert ctrl.fallbacks == sum(v for k, v in outcomes.items()
                                 if k not in ("OSQP_SOLVED", "OSQP_SOLVED_INACCURATE"))
    assert np.all(np.isfinite(commands))
    limits = ctrl.limits
    assert np.max(np.abs(commands)) <= limits.max_frequency
    assert np.max(np.abs(np.diff([0.0, *commands]))) <= limits.max_rate * DT + 1e-12


def test_bad_settings_are_refused():
    with pytest.raises(ParameterError, match="horizon"):
        MPCSettings(horizon_samples=1)
    with pytest.raises(ParameterError, match="constraint_stride"):
        MPCSettings(horizon_samples=10, constraint_stride=20)


def test_planner_minimum_time_and_gap_to_rigid(seed, zv_settling):
    model = build_model(seed, modes=2, coupling="two-way", torque_law="vf")
    plan = minimum_time_plan(model, distance=0.2, dt=DT, v_max=0.15, a_max=2.0, tip_bound=6e-3)
    rigid = rigid_minimum_time(0.2, 0.15, 2.0)
    assert rigid == pytest.approx(0.2 / 0.15 + 0.15 / 2.0)
    assert rigid < plan.duration < zv_settling
    assert plan.feasible and plan.residual <= 2e-5
    shorter = plan_fixed_duration(model, distance=0.2, samples=round(plan.duration / DT) - 1,
                                  dt=DT, v_max=0.15, a_max=2.0, tip_bound=6e-3)
    assert not (shorter.feasible and shorter.residual <= 2e-5)  # one sample is the resolution
    spec = MoveSpec(dt=DT)
    result = simulate_move(make_controller("mpc-plan", seed, spec), seed, spec)
    assert result.metrics.settling_time <= zv_settling
    assert result.metrics.peak_tip_deflection <= 6e-3 * 1.05


def _stub_planner(left: Callable[[int], float], calls: list[int]) -> Callable[[int], Any]:
    """A stand-in for the planning QP: the plan of ``n`` samples leaves ``left(n)`` (m; infinite:
    no plan), and ``calls`` records the lengths asked for."""
    from mdfms_ctrl.control.planner import MovePlan

    def solve(n: int) -> MovePlan:
        calls.append(n)
        residual = left(n)
        return MovePlan(np.zeros(n), DT, n * DT, residual, math.isfinite(residual))

    return solve


def test_the_minimum_time_search_finds_what_trying_every_length_finds():
    """The search (secant on the failing plans' residuals, widening, bisection) against the
    first passing length found by trying every one, on residual curves of several shapes: the
    planner's near-linear fall, convex and concave ones, a plateau, infeasible short lengths,
    and a curve that falls in steps; from guesses on both sides and none."""
    from mdfms_ctrl.control.planner import _fewest_good_samples

    tolerance, lo, hi = 2e-5, 280, 380
    shapes = {
        "linear": lambda short: 400e-6 * short + 15e-6,
        "convex": lambda short: 30e-6 * short**2 + 15e-6,
        "concave": lambda short: 2e-3 * math.sqrt(short) + 1e-6,
        "plateau": lambda short: 5e-3 if short > 3 else 25e-6,
        "steps": lambda short: 1e-3 * (1 + short // 7),
    }
    rng = np.random.default_rng(12)
    for name, shape in shapes.items():
        for _ in range(12):
            answer = int(rng.integers(lo + 1, hi + 1))
            cut = int(rng.integers(lo, answer))  # shorter plans have no solution

            def left(n: int, answer: int = answer, cut: int = cut, shape=shape) -> float:
                if n < cut:
                    return math.inf
                return 1e-7 if n >= answer else max(shape(answer - n), 1.01 * tolerance)

            calls: list[int] = []
            solve = _stub_planner(left, calls)
            truth = next(n for n in range(lo + 1, hi + 1) if solve(n).residual <= tolerance)
            for start in (hi, answer, int(rng.integers(lo + 1, hi)), answer - 1, answer + 1):
                calls.clear()
                assert _fewest_good_samples(solve, tolerance, lo, hi, min(start, hi)) == truth
                assert len(calls) <= 16, (name, start, truth, calls)  # bisection of 100: 7-8
    calls = []
    never = _stub_planner(lambda n: 1e-3, calls)
    assert _fewest_good_samples(never, tolerance, lo, hi, 300) is None
    assert calls[-1] == hi  # no pass: the longest was tried
    # the planner's residuals fall near-linearly: from a guess 36 samples short (the soft end of
    # the bank from the nominal duration) the secant takes 5 solves (widening and bisection: 12)
    calls.clear()
    linear = _stub_planner(lambda n: 1e-7 if n >= 348 else shapes["linear"](348 - n), calls)
    assert _fewest_good_samples(linear, tolerance, lo, hi, 312) == 348
    assert len(calls) <= 5, calls


def test_a_secant_refuted_by_a_pass_is_not_tried_again_until_another_plan_fails():
    """The short aluminium arm's soft bank member: a plateau (1.18 and 1.17 mm at 719 and 720
    samples) whose secant reaches past the answer, then a cliff to the answer at 729. Once the
    plan one below the secant's pass has passed too, the same failures' secant is not asked
    again: the search bisects, and never tries the length just below a pass that follows
    another pass (it did twice, 9 plans; now 8)."""
    from itertools import pairwise

    from mdfms_ctrl.control.planner import _fewest_good_samples

    tolerance, answer = 2e-5, 729
    calls: list[int] = []

    def left(n: int) -> float:
        if n >= answer:
            return 1e-7
        return 28.5e-6 if n == answer - 1 else 1.1758e-3 - 5.3e-6 * (n - 719)

    solve = _stub_planner(left, calls)
    assert _fewest_good_samples(solve, tolerance, 700, 795, 719) == answer
    passed = [n for n in calls if left(n) <= tolerance]
    assert calls[:3] == [719, 720, 795], calls  # the secant's jump past the answer
    below_a_pass = [n for a, n in pairwise(calls) if left(a) <= tolerance and n == a - 1]
    assert not below_a_pass, calls
    assert len(calls) <= 8 and len(passed) <= 4, calls


def test_a_floor_near_the_answer_takes_the_search_there_from_a_guess_that_passed():
    """A first plan that passes far over the answer (the stiff arm's default guess: 31 samples)
    sends the search to the floor it is given, asked for once and only then, and from there the
    answer is the one found without it, in fewer plans, whether the floor is a little under the
    answer, on it or a little over it."""
    from mdfms_ctrl.control.planner import _fewest_good_samples

    tolerance, lo, hi, answer = 2e-5, 1150, 1257, 1156
    calls: list[int] = []
    solve = _stub_planner(lambda n: 1e-7 if n >= answer else 400e-6 * (answer - n) + 15e-6,
                          calls)
    assert _fewest_good_samples(solve, tolerance, lo, hi, answer + 31) == answer
    widening = len(calls)
    assert widening >= 8, calls  # 1187, 1186, 1184, 1180, 1172, 1156, then bisection
    for floor in range(answer - 5, answer + 6):
        asked: list[int] = []

        def at_floor(floor: int = floor, asked: list[int] = asked) -> int:
            asked.append(floor)
            return floor

        calls.clear()
        assert _fewest_good_samples(solve, tolerance, lo, hi, answer + 31,
                                    floor=at_floor) == answer
        assert asked == [floor] and calls[1] == floor
        # from under the answer upward, then the secant; from over it, down 1, 2, 4... samples
        assert len(calls) <= (5 if floor <= answer + 2 else 7) < widening, (floor, calls)
    # a first plan that fails never asks for the floor
    calls.clear()
    assert _fewest_good_samples(solve, tolerance, lo, hi, answer - 2,
                                floor=lambda: pytest.fail("asked")) == answer


def test_a_guess_at_or_below_the_rigid_minimum_starts_the_search_one_sample_above_it(
        seed, monkeypatch):
    """Not at the longest length (where such a guess used to send the search: the stiff arm's
    soft bank member tried 1257, 1203, 1176... for a 1159-sample answer)."""
    from mdfms_ctrl.control import planner

    model = build_model(seed, modes=2, coupling="two-way", torque_law="vf")
    spec = MoveSpec.for_design(seed)
    tried: list[int] = []
    original = planner.plan_fixed_duration

    def counting(*args: Any, **kwargs: Any) -> Any:
        tried.append(kwargs["samples"])
        return original(*args, **kwargs)

    monkeypatch.setattr(planner, "plan_fixed_duration", counting)
    monkeypatch.setenv("MDFMS_NO_CACHE", "1")
    rigid = rigid_minimum_time(spec.distance, spec.v_max, spec.a_max)
    plan = minimum_time_plan(model, distance=spec.distance, dt=0.01, v_max=spec.v_max,
                             a_max=spec.a_max, guess=rigid - 0.1)
    assert tried[0] == math.floor(rigid / 0.01) + 1
    assert plan.duration > rigid


def test_a_planning_solve_that_fails_without_refinement_is_solved_with_it(seed, monkeypatch):
    """The planning QP is solved first without Clarabel's iterative refinement and with its
    default equilibration; an outcome other than solved or infeasible (here forced:
    "NumericalError") is solved again with refinement and more equilibration passes: the plan is
    then that solve's, to the bit. Without the failure, one first solve, within solver accuracy
    of the second's plan (the residual to 0.01 um; the commands differ in the cost's flat
    directions, within 5 % of the peak command: docs/notes, note 17)."""
    import clarabel

    import mdfms_ctrl.control.interior_point as interior_point

    model = build_model(seed, modes=2, coupling="two-way", torque_law="vf")
    problem = {"distance": 0.2, "samples": 314, "dt": DT, "v_max": 0.15, "a_max": 2.0,
               "tip_bound": 6e-3}
    real, refinements = clarabel.DefaultSolver, []

    class Recording:
        fail_unrefined = False
        always_refine = False

        def __init__(self, *args):
            if self.always_refine:  # the second attempt's settings from the first
                args[-1].iterative_refinement_enable = True
                args[-1].equilibrate_max_iter = interior_point.RETRY_EQUILIBRATION
            self._refine = args[-1].iterative_refinement_enable
            refinements.append(self._refine)
            self._solver = real(*args)

        def solve(self):
            solution = self._solver.solve()
            if self._refine or not self.fail_unrefined:
                return solution
            return type("Failed", (), {"status": "NumericalError", "x": solution.x})()

    monkeypatch.setattr(interior_point.clarabel, "DefaultSolver", Recording)
    unrefined = plan_fixed_duration(model, **problem)
    assert refinements == [False]
    Recording.always_refine = True
    refined = plan_fixed_duration(model, **problem)
    Recording.always_refine, Recording.fail_unrefined = False, True
    refinements.clear()
    fallback = plan_fixed_duration(model, **problem)
    assert refinements == [False, True]
    np.testing.assert_array_equal(fallback.command, refined.command)
    assert fallback.residual == refined.residual and fallback.feasible
    assert unrefined.feasible and refined.residual <= 2e-5
    assert unrefined.residual == pytest.approx(refined.residual, abs=1e-8)
    peak = np.max(np.abs(refined.command))
    assert np.max(np.abs(unrefined.command - refined.command)) <= 0.05 * peak


def test_planner_refuses_the_impossible(seed):
    model = build_model(seed, modes=2, coupling="two-way", torque_law="vf")
    with pytest.raises(SolverError, match="no plan"):
        minimum_time_plan(model, distance=0.2, dt=DT, v_max=0.15, a_max=2.0, longest=1.2)


def test_planner_and_mpc_on_a_lead_screw(seed):
    # a real ball screw (10 mm lead): rows of very different scales, which once stopped the
    # interior-point solver with a numerical error
    design = seed.replace(**{"screw.transmission": "lead", "screw.lead": 0.01})
    spec = MoveSpec(dt=DT, model_bank=(-0.1, 0.0, 0.1))
    setup = make_controller("mpc-bank", design, spec)
    assert setup.plan.feasible and setup.plan.residual < 2e-5
    result = simulate_move(setup, design, spec)
    assert result.metrics.settling_time is not None


def test_planned_move_on_a_lead_screw_settles_open_loop(seed):
    # the plan is computed on the V/f model; its Kloss-compensated command arrives on the Kloss plant
    design = seed.replace(**{"screw.transmission": "lead", "screw.lead": 0.01})
    spec = MoveSpec(dt=DT)
    result = simulate_move(make_controller("mpc-plan", design, spec), design, spec)
    assert result.metrics.settling_time is not None
    assert abs(result.metrics.final_position_error) < 2e-5


def test_a_bank_model_without_a_plan_is_named(seed):
    # an arm 85 % low in frequency has no plan within one of its periods: the error says which model
    with pytest.raises(SolverError, match=r"bank's model -85\.0 %.*model_bank"):
        make_controller("mpc-bank", seed, MoveSpec(dt=DT, model_bank=(0.0, -0.85)))


def test_s_curve_plan_holds_the_jerk_limit(seed):
    # the plan's command run through the design model: slider acceleration and its rate stay within
    # a_max and j_max (the trapezoid's plan jumps its acceleration within one sample)
    from mdfms_ctrl.control.planned import plan_for_move
    from mdfms_ctrl.control.spec import design_model
    from mdfms_ctrl.model.plant import linear_model

    for profile, j_max, jerk_bound in (("trapezoid", 40.0, None), ("s-curve", 10.0, 10.0)):
        spec = MoveSpec(dt=DT, profile=profile, j_max=j_max)
        model = design_model(seed, spec)
        plan = plan_for_move(model, spec)
        sys = linear_model(model, supply_freq=0.0, dt=DT)
        x, speeds = np.zeros(sys.A.shape[0]), [0.0]
        for u in plan.command:
            x = sys.A @ x + sys.B[:, 0] * u
            speeds.append(x[1])
        accel = np.diff(model.ratio * np.array(speeds)) / DT
        jerk = np.diff(np.concatenate([[0.0], accel, [0.0]])) / DT
        assert np.max(np.abs(accel)) <= 2.0 + 1e-6
        if jerk_bound is None:
            assert np.max(np.abs(jerk)) > 100.0
        else:
            assert np.max(np.abs(jerk)) <= jerk_bound * (1 + 1e-6)
            # no shorter than the rigid s-curve move: the trapezoid plus a_max / j_max
            assert plan.duration >= rigid_minimum_time(0.2, 0.15, 2.0) + 2.0 / j_max


@pytest.mark.parametrize(("limit", "value"), [("slip_limit", 1.5), ("max_rate", 0.4)])
def test_a_limit_left_out_of_the_first_solve_holds_when_the_plan_reaches_it(seed, limit, value):
    """The slip and the command's rate are left out of the planner's first solve (the seed's
    plans stay within 35 % and 30 % of them) and checked on its solution: tightened below what
    a 1.6 s plan uses (1.67 rad/s of slip, 0.52 Hz per sample), the plan is solved again with them
    and holds them, checked on python-control's simulation of the plan; the plan without the
    tightened limit breaks it (the check can fail)."""
    from mdfms_ctrl.control.spec import design_model

    design = seed
    kwargs: dict = {}
    if limit == "slip_limit":
        kwargs["slip_limit"] = value
    else:
        design = seed.replace(**{"drive.max_frequency_rate": value / DT})
    model = design_model(design, MoveSpec(dt=DT))
    problem = dict(distance=0.2, samples=320, dt=DT, v_max=0.15, a_max=2.0, tip_bound=0.006)
    sys = linear_model(model, supply_freq=0.0, dt=DT)

    def used(plan) -> float:
        """The slip speed (rad/s) or the command's step per sample (Hz) the plan reaches."""
        if limit == "max_rate":
            return float(np.max(np.abs(np.diff(np.concatenate([[0.0], plan.command, [0.0]])))))
        x, slip = np.zeros(sys.A.shape[0]), []
        for u in plan.command:
            slip.append(2 * np.pi * u / model.drive.pole_pairs - x[1])
            x = sys.A @ x + sys.B[:, 0] * u
        return float(np.max(np.abs(slip)))

    free = plan_fixed_duration(design_model(seed, MoveSpec(dt=DT)), **problem)
    held = plan_fixed_duration(model, **problem, **kwargs)
    assert free.feasible and held.feasible and held.residual < 2e-5
    assert used(free) > 1.05 * value
    assert used(held) <= value * (1 + 1e-6)


def _stiff_fast_plan_problem():
    """The stiff, fast arm of designs/machines (8.2 Hz, a 25 mm lead, 0.6 m): its design model
    and its plan's keywords (:func:`~mdfms_ctrl.control.planned.plan_for_move`'s), sampled at
    1 ms (its default is 1.5 ms: these plans and the rows they break are the 1 ms grid's)."""
    from pathlib import Path

    import mdfms_ctrl as mc
    from mdfms_ctrl.control.planned import PLAN_MARGIN
    from mdfms_ctrl.control.spec import design_model

    design = mc.load_design(Path(__file__).resolve().parents[1] / "designs" / "machines"
                            / "stiff-fast.toml")
    spec = dataclasses.replace(MoveSpec.for_design(design).for_controller("mpc-plan", design),
                               dt=0.001)
    return design, spec, design_model(design, spec), dict(
        distance=spec.distance, dt=spec.dt, v_max=spec.v_max, a_max=spec.a_max,
        tip_bound=PLAN_MARGIN * spec.tip_bound)


def test_a_plan_that_breaks_a_left_out_row_is_solved_with_that_row_not_all(monkeypatch):
    """The stiff, fast arm's 1.160 s plan, solved without the left-out limits, ends with a step
    to rest past the drive's slew (0.505 Hz against 0.5 Hz in a sample). Solved again with every
    row, the interior-point solver stops with a numerical error (the slip's rows, nearly the
    acceleration's, both near their bounds): no plan. With the row it broke taken in, a plan
    that keeps every limit: the command's range and rate on its samples, the slip, the stroke,
    the speed and the acceleration on python-control's simulation of it."""
    from mdfms_ctrl.control import lazy_rows, planner

    design, spec, model, problem = _stiff_fast_plan_problem()
    samples = 1160
    plan = plan_fixed_duration(model, samples=samples, **problem)
    assert plan.feasible and plan.residual <= planner.PLAN_TOLERANCE
    with monkeypatch.context() as patch:
        patch.setattr(lazy_rows, "LAZY_ROUNDS", 1)  # straight to every row: the premise
        assert not plan_fixed_duration(model, samples=samples, **problem).feasible
    _assert_within_every_limit(plan.command, design, spec, model)


def _assert_within_every_limit(command, design, spec, model) -> None:
    """A plan's commands keep every limit of its QP: the command's range and rate on its
    samples, the slip, the stroke, the speed and the acceleration on python-control's
    simulation of them; and the drive's slew is reached (the row these plans break)."""
    drive, tol = design.drive, 1 + 1e-6
    assert np.abs(command).max() <= drive.max_frequency * tol
    steps = np.diff(np.concatenate([[0.0], command, [0.0]]))
    assert np.abs(steps).max() <= drive.max_frequency_rate * spec.dt * tol
    assert np.abs(steps).max() >= drive.max_frequency_rate * spec.dt * (1 - 1e-3)
    sys = linear_model(model, supply_freq=0.0, dt=spec.dt)
    x, slip, position, speed = np.zeros(sys.A.shape[0]), [], [], [0.0]
    for u in command:
        slip.append(2 * np.pi * u / model.drive.pole_pairs - x[1])
        x = sys.A @ x + sys.B[:, 0] * u
        position.append(x[0])
        speed.append(model.ratio * x[1])
    assert np.abs(slip).max() <= model.drive.rated_slip_speed * tol
    assert min(position) >= -1e-9 and max(position) <= design.screw.length
    assert np.abs(speed).max() <= spec.v_max * tol
    assert np.abs(np.diff(speed)).max() / spec.dt <= spec.a_max * tol


def test_a_search_carries_the_rows_a_plan_broke_into_its_next_plans_first_solve(monkeypatch):
    """The stiff, fast arm's plans break the drive's slew at the command's first steps and its
    last step to rest. Its 1161-sample plan takes those rows in (two solves: without them, then
    with the rows it broke); carried into the 1160-sample plan of the same search, they solve it
    at once (two solves without them), to a plan within every limit and within the planner's
    tolerance, as without them."""
    from mdfms_ctrl.control import planner
    from mdfms_ctrl.control.lazy_rows import CarriedRows

    design, spec, model, problem = _stiff_fast_plan_problem()
    solves: list[int] = []
    original = planner._interior_point

    def counted(*qp):
        solves.append(1)
        return original(*qp)

    monkeypatch.setattr(planner, "_interior_point", counted)
    alone = plan_fixed_duration(model, samples=1160, **problem)
    assert len(solves) == 2
    carried = CarriedRows()
    plan_fixed_duration(model, samples=1161, carried=carried, **problem)
    assert carried.labels  # the rows it took in
    solves.clear()
    plan = plan_fixed_duration(model, samples=1160, carried=carried, **problem)
    assert len(solves) == 1
    assert plan.feasible and plan.residual <= planner.PLAN_TOLERANCE
    assert alone.feasible and alone.residual <= planner.PLAN_TOLERANCE
    _assert_within_every_limit(plan.command, design, spec, model)


@pytest.mark.parametrize("distance", [0.2, -0.2])
def test_moves_in_both_directions_keep_the_stroke_row_slack(seed, distance):
    # the stroke row follows the move's side of the start; with 0 <= y <= stroke for a backward
    # move the slack was active all move long (relative violation 0.5) and the move never settled
    spec = MoveSpec(dt=DT, distance=distance, model_bank=(0.0,))
    result = simulate_move(make_controller("mpc-bank", seed, spec), seed, spec)
    assert result.metrics.settling_time is not None and result.metrics.settling_time <= 1.56
    assert result.controller_stats["max_relative_violation"]["stroke"] < 1e-6
    assert abs(result.metrics.final_position_error) <= 1e-4


def test_every_bank_member_is_linearly_stable_around_its_own_arm(seed, setup):
    # the unconstrained MPC's law is its LQG's (the Riccati terminal cost): each member's filter
    # and gain in closed loop with the linear 6-mode plant, on plants within 25 % of the member's
    # own first-mode error, at errors off every bank member and grid node (a 2.5 % grid shifted by
    # 0.9 %). (Far from its arm a member can be unstable in narrow windows: the +30 % member on a
    # plant at -19.2..-19.0 %, spectral radius 1.00005; docs/notes, note 10.)
    from mdfms_ctrl.control.lqg import closed_loop_spectral_radius

    errors = np.arange(-0.45, 0.451, 0.025) + 0.009
    for member, own in zip(setup.controller.members, setup.controller.frequency_errors,
                           strict=True):
        for error in errors[np.abs(errors - own) <= 0.25]:
            radius = closed_loop_spectral_radius(member.design,
                                                 scale_first_mode(seed, float(error)))
            assert radius < 1, (own, error, radius)


def test_robust_plan_settles_arms_between_its_samples_open_loop(seed):
    """robust-plan on arms that are none of its sampled arms (0.626 % apart over +/-31 %): at the
    band's edges and midway between samples, on the 6-mode nonlinear Kloss plant, every move
    settles by the plan's end, open loop; the plan is shorter than the adaptive bank's worst case
    (2.41 s)."""
    from mdfms_ctrl.control.planned import ROBUST_EDGE, ROBUST_SPACING

    spec = MoveSpec(dt=0.005)
    setup = make_controller("robust-plan", seed, spec)
    duration = setup.planned_duration
    assert rigid_minimum_time(0.2, 0.15, 2.0) + 0.4 < duration <= 2.15
    reach = 0.3 + ROBUST_EDGE  # the seed design's stated first-mode uncertainty
    samples = np.linspace(-reach, reach, round(2 * reach / ROBUST_SPACING) + 1)
    middles = 0.5 * (samples[1:] + samples[:-1])  # the arms farthest from the design's
    between = [middles[np.argmin(np.abs(middles - e))] for e in (-0.27, -0.17, 0.0, 0.11, 0.25)]
    for error in (-0.3, *between, 0.3):
        assert np.min(np.abs(samples - error)) > 2e-3  # not a design point
        result = simulate_move(setup, scale_first_mode(seed, error), spec,
                               duration=duration + 3.0)
        assert result.metrics.settling_time is not None, error
        assert result.metrics.settling_time <= duration + 1e-3, error


@pytest.mark.slow  # a payload bank's design and its run: 8 s
def test_payload_bank_settles_a_picked_part_it_was_not_told_of(seed):
    """Pick-and-place: the end effector picks a part at the start of the move (0.05 -> 0.15 kg,
    the first mode 13 % lower and its shape changed), the controller not told. The E-scaled bank
    alone takes 2.44 s; with the candidate masses in the bank (``payload_bank``) the supervisor
    finds the 0.15 kg model and the move settles within the target's 1.9 s; the nominal move and
    the first-mode-error behaviour are unchanged."""
    spec = MoveSpec(dt=0.005, payload_bank=(0.1, 0.15))
    setup = make_controller("mpc-bank", seed, spec)
    picked = simulate_move(setup, seed, spec, payload_change=(0.0, 0.15))
    assert picked.metrics.settling_time is not None and picked.metrics.settling_time <= 1.9
    assert picked.controller_stats["identified_frequency_error"] < -0.1
    nominal = simulate_move(setup, seed, spec)
    assert nominal.metrics.settling_time <= 1.56
    assert nominal.controller_stats["identified_frequency_error"] == 0.0


def test_band_plan_leaves_each_arm_within_its_tolerance_exactly(seed):
    """The robust plan's QP (second-order cones on each sampled arm's residual): simulated on
    each arm's discrete model with python-control, independently of the planner's rows, every
    arm's residual at the end is within the tolerance, the worst one at it (the cones are exact:
    the octagons before them stopped up to 8 % short), and two samples less has no plan."""
    import control

    from mdfms_ctrl.control.planner import residual_amplitude

    errors = (-0.2, -0.1, 0.0, 0.1, 0.2)
    band = [build_model(scale_first_mode(seed, e), modes=2, coupling="two-way", torque_law="vf")
            for e in errors]
    problem = dict(distance=0.1, dt=0.01, v_max=0.15, a_max=2.0, tip_bound=6e-3)
    plan = minimum_time_plan(band[2], tolerance=5e-5, band=band, **problem)
    assert plan.feasible
    residuals = []
    for arm in band:
        sys = linear_model(arm, supply_freq=0.0, dt=0.01)
        n = len(plan.command)
        inputs = np.zeros((sys.ninputs, n + 1))
        inputs[sys.input_labels.index("supply_freq"), :n] = plan.command
        response = control.forced_response(sys, T=np.arange(n + 1) * 0.01, U=inputs,
                                           return_x=True)
        residuals.append(residual_amplitude(arm, response.states[:, n]))
    assert max(residuals) <= 5e-5 * (1 + 1e-6)
    assert max(residuals) >= 5e-5 * (1 - 1e-4)  # the worst arm at the tolerance: exact cones
    assert plan.band_residual == pytest.approx(max(residuals), rel=1e-6)
    shorter = plan_fixed_duration(band[2], samples=len(plan.command) - 2, band=band,
                                  band_tolerance=5e-5, **problem)
    assert not shorter.feasible


def test_controllers_are_designed_on_one_blas_thread(seed, monkeypatch):
    """make_controller limits BLAS to one thread while it designs (its own threads share the
    cores) and gives the process its pools back afterwards."""
    from threadpoolctl import threadpool_info

    import mdfms_ctrl.control.controllers as controllers

    def blas_threads() -> list[int]:
        return [pool["num_threads"] for pool in threadpool_info() if pool["user_api"] == "blas"]

    before, during = blas_threads(), []
    design_controller = controllers._design_controller

    def recording(*args, **kwargs):
        during.extend(blas_threads())
        return design_controller(*args, **kwargs)

    monkeypatch.setattr(controllers, "_design_controller", recording)
    make_controller("zv", seed, MoveSpec(dt=0.01))
    assert during and set(during) == {1}
    assert blas_threads() == before


def test_daqp_solves_the_condensed_qp_as_the_cvxpy_statement_does(single):
    """The condensed QP on DAQP (the dual active-set solver) against the readable cvxpy statement
    solved by Clarabel, an interior-point method: the same corrections to 1e-6 on random states
    and samples; the second solve of the same QP starts from the working set and takes no
    iteration beyond it."""
    ctrl = single.controller
    qp = CondensedMPC(single.lqg, ctrl.limits,
                      MPCSettings(horizon_samples=30, rate_weight=1e-3, solver="daqp"),
                      pole_pairs=2, ratio=0.005)
    readable = CvxpyMPC(qp, solver="CLARABEL")
    rng = np.random.default_rng(7)
    for _ in range(4):
        x0, du_prev, u_prev, k = _random_case(rng, ctrl, qp.nx)
        vectors = qp.qp_vectors(x0, du_prev, u_prev, ctrl.reference, k)
        status, z, _ = qp.solve(*[v.copy() for v in vectors], None)
        assert status == "DAQP_SOLVED"
        status_cv, du_cv = readable.step(x0, du_prev, u_prev, ctrl.reference, k)
        assert status_cv == "optimal"
        np.testing.assert_allclose(z[:qp.n], du_cv, atol=1e-6 * max(1.0, np.abs(du_cv).max()))
        again, z_again, iterations = qp.solve(*qp.qp_vectors(x0, du_prev, u_prev,
                                                               ctrl.reference, k), None)
        assert again == "DAQP_SOLVED" and iterations <= 1
        np.testing.assert_allclose(z_again, z, atol=1e-9)


def test_the_mpc_on_daqp_settles_the_seed_move_as_on_osqp(seed, single):
    """The single-model MPC with DAQP in the loop settles the nominal seed move within a sample
    of the same MPC on OSQP, never falling back."""
    spec = MoveSpec(dt=DT)
    on_osqp = simulate_move(single, seed, spec)
    daqp_setup = dataclasses.replace(single, controller=_fresh(single, solver="daqp"))
    on_daqp = simulate_move(daqp_setup, seed, spec)
    assert on_daqp.controller_stats["fallbacks"] == 0
    assert set(on_daqp.controller_stats["solver_outcomes"]) == {"DAQP_SOLVED"}
    assert abs(on_daqp.metrics.settling_time - on_osqp.metrics.settling_time) <= DT + 1e-9


def test_a_daqp_solve_stopped_by_its_iteration_bound_falls_back(single):
    """DAQP bounded to one iteration: the steps it cannot finish fall back to the shifted plan
    and are counted by DAQP's outcome; every command finite and within the drive's limits."""
    ctrl = _fresh(single, solver="daqp", max_iter=1)
    commands = [ctrl.step(k * DT, Measurement(slider_pos=1e-3 * k, root_strain=1e-6))
                for k in range(40)]
    outcomes = ctrl.stats()["solver_outcomes"]
    assert ctrl.fallbacks > 0 and outcomes.get("DAQP_ITERATION_LIMIT", 0) == ctrl.fallbacks
    assert np.all(np.isfinite(commands))
    assert np.max(np.abs(commands)) <= ctrl.limits.max_frequency


@pytest.mark.slow
def test_the_default_solver_daqp_solves_where_osqp_stops_at_its_bound():
    """Why DAQP is the MPCs' default (``MoveSpec.mpc_solver``): the 1.25 Hz arm of the family
    20 % soft under the re-planning MPC at 5 ms. OSQP stops at its iteration bound on dozens of
    steps (measured: 63 of 1779; at the arm's default 8 ms, 4 of 1112), each then the shifted
    plan; DAQP solves every one, and the move settles at the same time."""
    from pathlib import Path

    import mdfms_ctrl as mc

    design = mc.load_design(Path(__file__).resolve().parents[1] / "designs" / "machines"
                            / "long-steel.toml")
    assert MoveSpec().mpc_solver == "daqp"
    runs = {}
    for solver in ("osqp", "daqp"):
        spec = MoveSpec.for_design(design, mpc_solver=solver, dt=0.005)
        setup = make_controller("mpc-replan", design, spec)
        runs[solver] = simulate_move(setup, scale_first_mode(design, -0.2), setup.spec)
    osqp_stats, daqp_stats = (runs[s].controller_stats for s in ("osqp", "daqp"))
    assert osqp_stats["solver_outcomes"].get("OSQP_MAX_ITER_REACHED", 0) > 10
    assert daqp_stats["fallbacks"] == 0
    assert set(daqp_stats["solver_outcomes"]) == {"DAQP_SOLVED"}
    assert runs["daqp"].metrics.settling_time is not None
    assert runs["daqp"].metrics.settling_time <= runs["osqp"].metrics.settling_time + 1e-9
