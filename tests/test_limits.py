"""The machine's own limits (mdfms_ctrl.control.limits) against independent references: the rigid
closed form on a nearly rigid arm, a ZV-shaped move and the planner's plans as feasible moves (upper
bounds), and the same linear program stated in cvxpy on python-control's ZOH model of the arm
(feasible at the limit's length, infeasible one step shorter)."""

from __future__ import annotations

import math

import control as ct
import cvxpy as cp
import numpy as np
import pytest

import mdfms_ctrl as mc
from mdfms_ctrl.control.limits import limit_grid, machine_limits, resting_modes
from mdfms_ctrl.control.planner import rigid_minimum_time

MOVE = {"distance": 0.2, "v_max": 0.15, "a_max": 2.0}


@pytest.fixture(scope="module")
def seed_model(seed):
    return mc.build_model(seed, modes=6, coupling="two-way", torque_law="vf")


@pytest.fixture(scope="module")
def seed_limits(seed_model):
    return machine_limits(seed_model, tip_bound=0.01, stroke=0.8, band=0.3, **MOVE)


def test_a_nearly_rigid_arm_is_limited_by_the_trapezoid(seed):
    stiff = seed.replace(**{"arm.youngs_modulus": 1e13, "arm.thickness": 0.02})
    model = mc.build_model(stiff, modes=3, coupling="two-way", torque_law="vf")
    limits = machine_limits(model, tip_bound=0.01, stroke=0.8, **MOVE)
    rigid = rigid_minimum_time(**MOVE)
    assert limits.rigid_s == rigid
    assert rigid <= limits.vibration_free_s <= rigid + 3 * limits.grid_s


@pytest.mark.slow  # the robust limit's band of arms, and two planned controllers: 30 s
def test_the_limits_are_ordered_and_below_the_moves_that_meet_them(seed, seed_limits):
    """rigid <= vibration-free <= robust, and a vibration-free move of the planner (through the
    drive) and the robust plan are no shorter than the limits they meet."""
    lim = seed_limits
    assert lim.rigid_s < lim.vibration_free_s < lim.robust_s
    spec = mc.MoveSpec(dt=0.005)
    plan = mc.make_controller("mpc-plan", seed, spec).planned_duration
    robust = mc.make_controller("robust-plan", seed, spec).planned_duration
    assert lim.vibration_free_s <= plan <= 1.03 * lim.vibration_free_s
    assert lim.robust_s <= robust <= 1.08 * lim.robust_s


def test_a_zv_shaped_move_is_no_shorter_than_the_one_mode_limit(seed):
    """On a one-mode undamped arm the ZV-shaped trapezoid leaves the mode at rest: the limit is at
    most its duration (and at least the rigid minimum)."""
    undamped = seed.replace(**{"model.damping_ratio": 0.0})
    model = mc.build_model(undamped, modes=1, coupling="two-way", torque_law="vf")
    limits = machine_limits(model, tip_bound=1.0, stroke=0.8, **MOVE)
    f1 = float(model.arm_frequencies[0]) / (2 * math.pi)
    zv = mc.shape_move(mc.trapezoidal_move(**MOVE), mc.single_mode_shaper("zv", f1, 0.0))
    assert rigid_minimum_time(**MOVE) < limits.vibration_free_s <= zv.duration + limits.grid_s


def _cvxpy_feasible(model, steps: int, dt: float, resting: int, tip_bound: float) -> bool:
    """The vibration-free program in cvxpy: the slider's acceleration held per step, each mode's
    state from python-control's ZOH model of ``eta'' + 2 zeta w eta' + w^2 eta = -g a``."""
    a = cp.Variable(steps)
    zeta = model.design.model.damping(model.modes)
    tip = 0
    constraints = [cp.abs(a) <= MOVE["a_max"]]
    for i, (w, z, g) in enumerate(zip(model.arm_frequencies, zeta, model.modal_coupling,
                                      strict=True)):
        sys = ct.c2d(ct.ss([[0, 1], [-w * w, -2 * z * w]], [[0], [-g]], np.eye(2), 0), dt, "zoh")
        powers = [np.linalg.matrix_power(sys.A, m) @ sys.B[:, 0] for m in range(steps)]
        response = np.array([[powers[k - j] if j <= k else np.zeros(2) for j in range(steps)]
                             for k in range(steps)])  # (k, j, 2)
        eta = response[:, :, 0] @ a
        tip = tip + model.tip_gain[i] * eta
        if i < resting:
            constraints += [response[-1, :, 0] @ a == 0, response[-1, :, 1] @ a == 0]
    speed = dt * cp.cumsum(a)
    position = cp.cumsum(speed - 0.5 * dt * a) * dt
    constraints += [cp.abs(speed) <= MOVE["v_max"], speed[-1] == 0,
                    position[-1] == MOVE["distance"], cp.abs(tip) <= tip_bound]
    problem = cp.Problem(cp.Minimize(0), constraints)
    problem.solve(solver=cp.CLARABEL)
    return problem.status == cp.OPTIMAL


def test_the_vibration_free_limit_is_the_programs_stated_in_cvxpy(seed):
    """A 3-mode arm: feasible in cvxpy at the limit's length, infeasible a step shorter."""
    model = mc.build_model(seed, modes=3, coupling="two-way", torque_law="vf")
    limits = machine_limits(model, tip_bound=0.01, stroke=0.8, **MOVE)
    dt = limit_grid(model, **MOVE)
    steps = round(limits.vibration_free_s / dt)
    resting = resting_modes(model, MOVE["a_max"])
    assert _cvxpy_feasible(model, steps, dt, resting, 0.01)
    assert not _cvxpy_feasible(model, steps - 1, dt, resting, 0.01)


def test_a_tight_tip_bound_lengthens_the_limit(seed_model):
    usual = machine_limits(seed_model, tip_bound=0.01, stroke=0.8, **MOVE)
    tight = machine_limits(seed_model, tip_bound=0.004, stroke=0.8, **MOVE)
    assert tight.vibration_free_s > usual.vibration_free_s
