"""The robust plan's condensed form and its interior-point method (mdfms_ctrl.control.band_planner):
the cone algebra against its definitions, the method against cvxpy on random problems, and the
condensed plans against the sparse form solved by Clarabel (a second formulation of the same QP)."""

from __future__ import annotations

import control
import cvxpy as cp
import numpy as np
import pytest

import mdfms_ctrl.control.band_planner as band_planner
import mdfms_ctrl.control.planner as planner
from mdfms_ctrl.control.band_planner import BandProblem, solve_band_qp
from mdfms_ctrl.control.spec import scale_first_mode
from mdfms_ctrl.model.plant import build_model, linear_model

# the method silences NumPy's warnings of an iterate that overflows (it then stops): none leaks
pytestmark = pytest.mark.filterwarnings("error::RuntimeWarning")


def _interior(rng: np.random.Generator, n: int) -> np.ndarray:
    """``n`` points inside the 3-cone, some close to its boundary."""
    x = rng.normal(size=(n, 3))
    x[:, 0] = np.linalg.norm(x[:, 1:], axis=1) * (1 + np.logspace(-6, 0, n))
    return x


def test_nesterov_todd_scaling_maps_z_and_s_to_the_same_point():
    rng = np.random.default_rng(1)
    s, z = _interior(rng, 40), _interior(rng, 40)[::-1].copy()
    w, inverse_square, lam = band_planner._soc_scaling(s, z)
    for k in range(len(s)):
        assert np.allclose(w[k], w[k].T)
        assert w[k] @ z[k] == pytest.approx(lam[k], rel=1e-8, abs=1e-12)
        assert np.linalg.solve(w[k], s[k]) == pytest.approx(lam[k], rel=1e-7, abs=1e-12)
        assert inverse_square[k] @ w[k] @ w[k] == pytest.approx(np.eye(3), abs=1e-7)


def test_jordan_division_inverts_the_product_and_the_step_reaches_the_boundary():
    rng = np.random.default_rng(2)
    lam, x = _interior(rng, 30), rng.normal(size=(30, 3))
    assert band_planner._soc_divide(lam, band_planner._soc_product(lam, x)) == pytest.approx(x)
    for _ in range(50):
        point, direction = _interior(rng, 1), rng.normal(size=(1, 3)) * 5
        alpha = band_planner._soc_step(point, direction)
        if np.isinf(alpha):  # the whole ray stays inside
            far = point + 1e6 * direction
            assert far[0, 0] >= np.linalg.norm(far[0, 1:])
            continue
        edge = point + alpha * direction
        assert edge[0, 0] == pytest.approx(np.linalg.norm(edge[0, 1:]), abs=1e-9)
        inside = point + 0.999 * alpha * direction
        assert inside[0, 0] > np.linalg.norm(inside[0, 1:])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_interior_point_method_matches_cvxpy_on_random_band_problems(seed):
    """Random problems of solve_band_qp's form (30 accelerations, 4 arms of 2 cones): the same
    optimum as cvxpy's statement of it, tight or loose."""
    rng = np.random.default_rng(seed)
    m, arms, per_arm = 30, 4, 2
    basis = rng.normal(size=(5, m))
    p = basis.T @ basis * 0.1 + 0.05 * np.eye(m)  # curved enough to fix the optimum
    equalities = np.vstack([np.ones(m), rng.normal(size=m) / m])
    targets = np.array([0.0, 0.3])
    speed_gain = 0.2
    dense_rows, dense_bounds = rng.normal(size=(3, m)) * 0.2, np.ones(3)
    cone_rows = rng.normal(size=(arms * per_arm, 2, m)) * (0.1 + seed * 0.15)
    arm_of_cone = np.repeat(np.arange(arms), per_arm)
    solution = solve_band_qp(p, speed_gain, equalities, targets, dense_rows, dense_bounds,
                             cone_rows, arm_of_cone)
    assert solution is not None
    a, t, w = cp.Variable(m), cp.Variable(arms * per_arm), cp.Variable()
    lower = np.tril(np.ones((m, m)))
    constraints = [equalities @ a == targets, cp.abs(a) <= 1,
                   cp.abs(speed_gain * (lower @ a)) <= 1, cp.abs(dense_rows @ a) <= dense_bounds,
                   w >= 1]
    constraints += [cp.norm(cone_rows[c] @ a) <= t[c] for c in range(arms * per_arm)]
    constraints += [cp.sum(t[arm_of_cone == k]) <= w for k in range(arms)]
    problem = cp.Problem(cp.Minimize(0.5 * cp.quad_form(a, cp.psd_wrap(p)) + w), constraints)
    problem.solve(solver=cp.CLARABEL, tol_gap_abs=1e-10, tol_gap_rel=1e-10, tol_feas=1e-10)
    assert problem.status == "optimal"
    x, slack = solution.a, 1e-8  # ours meets every constraint...
    assert np.abs(equalities @ x - targets).max() <= slack and np.abs(x).max() <= 1 + slack
    assert np.abs(speed_gain * np.cumsum(x)).max() <= 1 + slack
    assert np.all(np.abs(dense_rows @ x) <= dense_bounds + slack) and solution.w >= 1 - slack
    assert np.all(np.linalg.norm(cone_rows @ x, axis=1) <= solution.t + slack)
    assert np.all(np.bincount(arm_of_cone, solution.t) <= solution.w + slack)
    ours = 0.5 * x @ p @ x + solution.w  # ...at the optimum's cost, to the method's gap
    assert ours == pytest.approx(problem.value, rel=2 * band_planner.GAP, abs=1e-9)
    # and so (P >= 0.05 I) within sqrt(2 (cost - optimum) / 0.05) of the optimum
    assert np.linalg.norm(x - a.value) <= np.sqrt(2 * abs(ours - problem.value) / 0.05) + 1e-6


@pytest.fixture(scope="module")
def small_band(seed):
    errors = (-0.2, -0.1, 0.0, 0.1, 0.2)
    band = [build_model(scale_first_mode(seed, e), modes=2, coupling="two-way", torque_law="vf")
            for e in errors]
    return band[2], band


PROBLEM = dict(distance=0.1, v_max=0.15, a_max=2.0, tip_bound=6e-3)


def _sparse_cost(model, command: np.ndarray, dt: float, smoothing: float = 1e-6) -> float:
    """plan_fixed_duration's cost of ``command``, from a python-control simulation: the arm's
    end energy (its modal coordinates and rates, weighted as the planner does) and the
    smoothing on the command's changes."""
    sys = linear_model(model, supply_freq=0.0, dt=dt)
    n = len(command)
    inputs = np.zeros((sys.ninputs, n + 1))
    inputs[sys.input_labels.index("supply_freq"), :n] = command
    end = control.forced_response(sys, T=np.arange(n + 1) * dt, U=inputs,
                                  return_x=True).states[:, n]
    modes = model.modes
    weight = np.concatenate([[0.0, 0.0], model.arm_frequencies**2, np.ones(modes)])
    scale = 1.0 / (float(np.max(weight)) * 1e-6)
    changes = np.diff(command, prepend=0.0)
    return 0.5 * scale * float(weight @ end**2) + 0.5 * smoothing * float(changes @ changes)


def test_condensed_plans_are_the_sparse_forms_plans(small_band):
    """At the shortest duration the band allows and one sample past it, the condensed form and
    Clarabel's sparse form both find a plan, with the same cost (each optimal for the other's
    problem) and the worst arm at the tolerance; two samples short, neither has one, and the
    condensed form's smallest worst residual is past the tolerance."""
    model, band = small_band
    dt, tolerance = 0.01, 5e-5
    plan = planner.minimum_time_plan(model, tolerance=tolerance, band=band, dt=dt, **PROBLEM)
    n = len(plan.command)
    problem = BandProblem(model, band, longest=n + 5, dt=dt)
    for samples in (n, n + 1):
        fast = planner.plan_band_condensed(problem, samples=samples, band_tolerance=tolerance,
                                           **PROBLEM)
        sparse = planner.plan_fixed_duration(model, samples=samples, dt=dt, band=band,
                                             band_tolerance=tolerance, **PROBLEM)
        assert fast is not None and fast.feasible and sparse.feasible
        assert fast.band_residual <= tolerance * (1 + 1e-6)
        fast_cost, sparse_cost = _sparse_cost(model, fast.command, dt), _sparse_cost(
            model, sparse.command, dt)
        assert fast_cost == pytest.approx(sparse_cost, rel=1e-3, abs=1e-9)
    short = planner.plan_band_condensed(problem, samples=n - 2, band_tolerance=tolerance,
                                        **PROBLEM)
    assert short is not None and not short.feasible and short.band_residual > tolerance
    assert not planner.plan_fixed_duration(model, samples=n - 2, dt=dt, band=band,
                                           band_tolerance=tolerance, **PROBLEM).feasible


def test_a_slew_share_bounds_the_steps_in_both_forms(small_band):
    """With each step held to a fifth of the drive's slew in a sample (the plan of the whole slew
    steps by 0.26 of it), both forms' plans step within it, start and end included, at the same
    cost; the shortest such plan is longer than the one of the whole slew, never shorter."""
    model, band = small_band
    dt, tolerance, share = 0.01, 5e-5, 0.2
    step = model.design.drive.max_frequency_rate * dt * share
    whole = planner.minimum_time_plan(model, tolerance=tolerance, band=band, dt=dt, **PROBLEM)
    held = planner.minimum_time_plan(model, tolerance=tolerance, band=band, dt=dt,
                                     slew_share=share, **PROBLEM)
    assert len(held.command) > len(whole.command)
    n = len(held.command)
    fast = planner.plan_band_condensed(BandProblem(model, band, longest=n + 5, dt=dt),
                                       samples=n, band_tolerance=tolerance, slew_share=share,
                                       **PROBLEM)
    sparse = planner.plan_fixed_duration(model, samples=n, dt=dt, band=band,
                                         band_tolerance=tolerance, slew_share=share, **PROBLEM)
    assert fast is not None and fast.feasible and sparse.feasible
    for plan in (held, fast, sparse):
        steps = np.diff(plan.command, prepend=0.0, append=0.0)
        assert np.abs(steps).max() <= step * (1 + 1e-5)
    assert _sparse_cost(model, fast.command, dt) == pytest.approx(
        _sparse_cost(model, sparse.command, dt), rel=1e-3, abs=1e-9)
    with pytest.raises(planner.ParameterError, match="slew_share"):
        planner.plan_fixed_duration(model, samples=n, dt=dt, slew_share=0.0, **PROBLEM)


def test_the_search_finds_the_sparse_forms_duration_and_falls_back_to_it(small_band, monkeypatch,
                                                                         tmp_path):
    """The minimum-time search with the condensed form ends where the search on the sparse form
    alone ends; when the interior-point method fails (here: 2 iterations allowed) every plan
    comes from the sparse form, the same duration."""
    model, band = small_band
    monkeypatch.setenv("MDFMS_CACHE_DIR", str(tmp_path / "one"))
    fast = planner.minimum_time_plan(model, tolerance=5e-5, band=band, dt=0.01, **PROBLEM)
    monkeypatch.setattr(band_planner, "MAX_ITERATIONS", 2)
    monkeypatch.setenv("MDFMS_CACHE_DIR", str(tmp_path / "two"))
    calls = []
    sparse_solve = planner.plan_fixed_duration

    def counted(*args, **kwargs):
        calls.append(kwargs["samples"])
        return sparse_solve(*args, **kwargs)

    monkeypatch.setattr(planner, "plan_fixed_duration", counted)
    fallback = planner.minimum_time_plan(model, tolerance=5e-5, band=band, dt=0.01, **PROBLEM)
    assert calls  # every plan from the sparse form
    assert fallback.feasible and len(fallback.command) == len(fast.command)


def test_a_cached_band_plan_keeps_its_band_residual(small_band, monkeypatch, tmp_path):
    """A robust plan read back from the plan cache is the plan solved: its commands, and the
    worst residual over its band (a cache without it once read back 0)."""
    model, band = small_band
    monkeypatch.setenv("MDFMS_CACHE_DIR", str(tmp_path))
    solved = planner.minimum_time_plan(model, tolerance=5e-5, band=band, dt=0.01, **PROBLEM)
    assert list((tmp_path / "plans").glob("*.npz"))
    monkeypatch.setattr(planner, "_search_minimum_time", None)  # no search: from the cache
    cached = planner.minimum_time_plan(model, tolerance=5e-5, band=band, dt=0.01, **PROBLEM)
    assert np.array_equal(cached.command, solved.command)
    assert cached.band_residual == solved.band_residual > 0
