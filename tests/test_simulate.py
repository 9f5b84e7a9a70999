"""The fixed-step simulator against an adaptive stiff integrator, the work-energy theorem with the
energy integrated over the beam's field, and the seed's closed forms (one-way model)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from mdfms_ctrl import ParameterError, SolverError, build_model, nonlinear_system, simulate
from mdfms_ctrl.model.beam import seed_mode_shape
from mdfms_ctrl.model.closed_form import (
    modal_response_constant_accel,
    modal_response_exponential_accel,
    modal_response_velocity_start,
    motor_start,
    tip_deflection,
)
from mdfms_ctrl.model.drive import electromagnetic_torque, torque_gradients


def _radau(model, t, f_of_t):
    sys = nonlinear_system(model)
    pieces = []
    x = np.zeros(model.n_states)
    edges = [0.0, 0.3, t[-1]]
    for a, b in itertools.pairwise(edges):
        mask = (t >= a) & (t < b) if b < t[-1] else (t >= a)
        u = np.array([f_of_t(a), 0.0])

        def jac(tt, xx, u=u):  # the Jacobian of the torque law, which Radau needs to be quick
            j = model.a_mech.copy()
            j[:, 1] += model.b_torque * torque_gradients(model.torque_law, model.drive, u[0],
                                                          xx[1])[1]
            return j

        sol = solve_ivp(lambda tt, xx, u=u: sys.updfcn(tt, xx, u, {}), (a, b), x, method="Radau",
                        rtol=1e-9, atol=1e-12, jac=jac, dense_output=True)
        pieces.append(sol.sol(t[mask]))
        x = sol.y[:, -1]
    return np.hstack(pieces)


@pytest.mark.parametrize(("coupling", "law"), [
    ("two-way", "kloss"),  # the closed loop's plant; the other laws and couplings with the slow
    *(pytest.param(coupling, law, marks=pytest.mark.slow) for coupling, law in (
        ("two-way", "seed"), ("two-way", "vf"), ("one-way", "kloss"), ("one-way", "vf"),
        ("one-way", "seed")))])
def test_fixed_step_matches_radau(seed, law, coupling):
    model = build_model(seed, modes=3, coupling=coupling, torque_law=law)

    def f_of_t(tt):
        return 8.0 if tt < 0.3 else 2.0

    t = np.arange(0, 0.45 + 1e-12, 1e-3)
    resp = simulate(model, t, f_of_t, max_step=2.5e-4)
    ref = _radau(model, t, f_of_t)
    tip_ref = model.tip_gain @ ref[2:2 + model.modes]
    tip = resp.outputs[resp.output_labels.index("tip_deflection")]
    assert np.max(np.abs(tip - tip_ref)) < 5e-5 * np.max(np.abs(tip_ref))
    assert np.max(np.abs(resp.states[0] - ref[0])) < 1e-5 * np.max(np.abs(ref[0]))


def _field_energy(model, states):
    """Kinetic plus strain energy integrated over the beam's field, not from the mass matrices."""
    design = model.design
    arm = design.arm
    nodes, weights = np.polynomial.legendre.leggauss(200)
    xi = (nodes + 1) / 2
    w = weights / 2 * arm.length
    shapes = seed_mode_shape(model.arm.beta_l, xi)
    curv = seed_mode_shape(model.arm.beta_l, xi, derivative=2) / arm.length**2
    tip = seed_mode_shape(model.arm.beta_l, [1.0])[:, 0]
    n = model.modes
    q = model.arm_modes @ states[2:2 + n]
    qdot = model.arm_modes @ states[2 + n:]
    base_vel = model.ratio * states[1]
    rho_a = arm.density * arm.area
    abs_vel = base_vel[None, :] + shapes.T @ qdot
    tip_vel = base_vel + tip @ qdot
    c = model.drive
    kinetic = (0.5 * (c.rotor_inertia + c.screw_inertia) * states[1] ** 2
               + 0.5 * design.slider.mass * base_vel**2
               + 0.5 * rho_a * w @ abs_vel**2 + 0.5 * arm.tip_mass * tip_vel**2)
    strain = 0.5 * arm.youngs_modulus * arm.second_moment * w @ (curv.T @ q) ** 2
    return kinetic + strain


def test_work_energy_balance_of_undamped_two_way_plant(seed):
    design = seed.replace(**{"model.damping_ratio": 0.0})
    model = build_model(design, modes=4, coupling="two-way", torque_law="kloss")
    t = np.arange(0, 0.4 + 1e-12, 5e-5)
    f = np.where(t < 0.2, 6.0, 0.0)
    resp = simulate(model, t, f)
    energy = _field_energy(model, resp.states)
    omega = resp.states[1]

    def power(held_freq, speed):
        torque = electromagnetic_torque("kloss", model.drive, held_freq, speed)
        return (torque - model.friction_torque(model.ratio * speed)) * speed

    # the input is held over each step: both ends of step k use f[k]
    steps = 0.5 * (power(f[:-1], omega[:-1]) + power(f[:-1], omega[1:])) * np.diff(t)
    work = np.concatenate([[0.0], np.cumsum(steps)])
    assert energy.max() > 1e-3  # the test moves something
    np.testing.assert_allclose(energy - energy[0], work, atol=2e-4 * energy.max())


@pytest.mark.parametrize("law", ["seed", "vf"])
def test_one_way_motor_start_matches_closed_form(seed, law):
    # Eqs. 41-44 (corrected): the motor starts from rest on 50 Hz
    model = build_model(seed, modes=4, coupling="one-way", torque_law=law)
    t = np.arange(0, 1.0, 1e-3)
    start = motor_start(model, 50.0)
    eta = modal_response_exponential_accel(model, t, model.ratio * start.initial_accel,
                                           start.alpha)
    resp = simulate(model, t, 50.0)
    tip = resp.outputs[resp.output_labels.index("tip_deflection")]
    np.testing.assert_allclose(resp.states[1], start.speed(t), atol=1e-6 * start.final_speed)
    np.testing.assert_allclose(tip, tip_deflection(model, eta), atol=1e-6 * np.abs(tip).max())


def test_one_way_frequency_ramp_is_constant_acceleration_plus_start(seed):
    # a V/f ramp f = f' t gives y'' = a (1 - e^{-alpha t}) - r gamma e^{-alpha t} with
    # a = r 2 pi f' / p: by superposition, Eq. 50 (corrected) plus the exponential start response
    model = build_model(seed, modes=4, coupling="one-way", torque_law="vf")
    rate = 40.0  # Hz/s
    t = np.arange(0, 1.0, 1e-4)
    resp = simulate(model, t, lambda tt: rate * (tt + 5e-5))  # mid-interval value of the ramp
    start = motor_start(model, 1.0)
    gamma = model.drive.load_torque / model.drive.shaft_inertia
    a = model.ratio * 2 * np.pi * rate / model.drive.pole_pairs
    eta = (modal_response_constant_accel(model, t, a)
           + modal_response_exponential_accel(model, t, -a - model.ratio * gamma, start.alpha))
    tip = resp.outputs[resp.output_labels.index("tip_deflection")]
    np.testing.assert_allclose(tip, tip_deflection(model, eta), atol=2e-4 * np.abs(tip).max())


def test_velocity_start_matches_an_impulsive_slider_start(seed):
    # Eq. 47 with an impulsive start: the same as the one-way model driven by y' = v step,
    # i.e. the modal initial rates -g v, integrated by the simulator with the motor idle
    model = build_model(seed, modes=4, coupling="one-way", torque_law="vf")
    v = 0.05
    t = np.arange(0, 1.0, 1e-3)
    x0 = np.zeros(model.n_states)
    x0[1] = v / model.ratio
    x0[2 + model.modes:] = -model.modal_coupling * v
    f_hold = x0[1] * model.drive.pole_pairs / (2 * np.pi)  # keeps the shaft turning at v / r
    resp = simulate(model, t, f_hold, x0=x0)
    tip = resp.outputs[resp.output_labels.index("tip_deflection")]
    eta = modal_response_velocity_start(model, t, v)
    np.testing.assert_allclose(tip, tip_deflection(model, eta), atol=1e-3 * np.abs(tip).max())


def test_bad_inputs_are_refused(seed):
    model = build_model(seed, modes=2)
    with pytest.raises(ParameterError, match="uniform"):
        simulate(model, [0.0, 0.1, 0.3], 1.0)
    with pytest.raises(ParameterError, match="finite"):
        simulate(model, [0.0, 0.1, 0.2], [1.0, np.nan, 1.0])
    with pytest.raises(ParameterError, match="x0"):
        simulate(model, [0.0, 0.1], 1.0, x0=np.zeros(3))
    seed_law = build_model(seed, modes=2, torque_law="seed")
    with pytest.raises(ParameterError, match="seed torque law"):
        simulate(seed_law, [0.0, 0.1], 0.0)
    assert issubclass(SolverError, RuntimeError)


@pytest.mark.parametrize("law", ["vf", "kloss"])
def test_compiled_loop_equals_the_python_step(seed, law):
    """The compiled inner loop (``advance``) against the readable Python step it replaces: a
    40 Hz step from standstill (the Kloss law's large-slip gradient levels), then a reversal with
    the drive's rate limit acting, and a load that changes every step."""
    from mdfms_ctrl.model.simulate import FixedStepIntegrator

    model = build_model(seed, modes=6, coupling="two-way", torque_law=law)
    n_steps, h, max_rate_step = 1500, 1e-3, 0.08
    loads = 0.05 * np.sin(np.arange(n_steps) * 0.01)
    commands = np.where(np.arange(n_steps) < 600, 40.0, -25.0)  # a start, then a reversal
    compiled = FixedStepIntegrator(model, h)
    states, applied = np.zeros((model.n_states, n_steps + 1)), np.zeros(n_steps + 1)
    x, f_applied, any_limited = np.zeros(model.n_states), 0.0, False
    rate_steps = np.where(np.arange(n_steps) < 600, np.inf, max_rate_step)
    for start in (0, 600):  # two held commands, one call each
        stop = 600 if start == 0 else n_steps
        x, f_applied, limited = compiled.advance(x, commands[start], f_applied,
                                                 loads[start:stop], states, applied, start,
                                                 max_rate_step=rate_steps[start])
        any_limited = any_limited or limited
    reference = FixedStepIntegrator(model, h)
    x_ref, f_ref = np.zeros(model.n_states), 0.0
    expected = np.zeros_like(states)
    for i in range(n_steps):
        delta = commands[i] - f_ref
        if abs(delta) > rate_steps[i]:  # the drive slews all step long: its mean is half-way
            f_mean = f_ref + np.sign(delta) * rate_steps[i] / 2
            f_ref = f_ref + np.sign(delta) * rate_steps[i]
        else:  # it reaches the command within the step, in |delta| / rate of it
            f_mean = commands[i] - 0.5 * delta * abs(delta) / rate_steps[i]
            f_ref = commands[i]
        x_ref = reference.step(x_ref, f_mean, loads[i])
        expected[:, i + 1] = x_ref
        assert applied[i + 1] == pytest.approx(f_ref, rel=1e-14, abs=1e-12)
    assert any_limited
    # the two sum the matrix-vector products in different orders: rounding, ~1e-12 of each state's
    # range after 1500 steps; the speed-up was asked to keep results to 1e-9 relative
    scale = np.abs(expected).max(axis=1, keepdims=True)
    np.testing.assert_allclose(states / scale, expected / scale, rtol=0, atol=1e-10)
    np.testing.assert_array_equal(x, states[:, -1])
    if law == "kloss":  # motoring, the breakdown region and braking: several gradient levels
        assert compiled._have.sum() >= 3


@pytest.mark.parametrize("steps", [None, 10])
def test_the_loop_refuses_a_state_that_is_not_finite(seed, steps):
    """Compiled (a long run) and in Python (a short one, where the compiled loop is not loaded)."""
    from mdfms_ctrl.model.simulate import FixedStepIntegrator

    model = build_model(seed, modes=2, torque_law="kloss")
    x = np.zeros(model.n_states)
    x[1] = np.nan
    with pytest.raises(SolverError, match="non-finite"):
        FixedStepIntegrator(model, 1e-3, steps=steps).advance(
            x, 10.0, 0.0, np.zeros(5), np.zeros((model.n_states, 6)), np.zeros(6), 0)


def test_a_short_run_steps_in_python_without_importing_numba(seed, tmp_path):
    """A run shorter than COMPILED_FROM_STEPS in a fresh process steps in Python and never imports
    numba (its import and the compiled loop's load, 0.7 s, are most of a short move's plant
    cost); the same 2 s Kloss run from standstill, compiled, agrees to rounding."""
    import subprocess
    import sys

    from mdfms_ctrl.model.simulate import COMPILED_FROM_STEPS, load_compiled_loop

    t = np.arange(2001) * 1e-3
    assert len(t) < COMPILED_FROM_STEPS
    code = ("import sys, numpy as np, mdfms_ctrl as mc\n"
            "m = mc.build_model(mc.seed_design(), modes=6, torque_law='kloss')\n"
            "r = mc.simulate(m, np.arange(2001) * 1e-3, 10.0)\n"
            "assert 'numba' not in sys.modules, 'numba imported'\n"
            "np.save(sys.argv[1], r.states)\n")
    out = tmp_path / "states.npy"
    proc = subprocess.run([sys.executable, "-c", code, str(out)], capture_output=True,
                          text=True, timeout=120, check=False)
    assert proc.returncode == 0, proc.stderr
    load_compiled_loop()
    compiled = simulate(build_model(seed, modes=6, torque_law="kloss"), t, 10.0).states
    scale = np.abs(compiled).max(axis=1, keepdims=True)
    np.testing.assert_allclose(np.load(out) / scale, compiled / scale, rtol=0, atol=1e-10)


def test_the_drive_slew_converges_in_the_step(seed):
    """The drive's slew-rate limit within the integrator's step: a move whose 5 ms commands step
    by 0.3-1.5 Hz (the drive slewing 0.6-3 ms of each), on the 6-mode Kloss plant at the loop's
    1 ms step and at 0.05 ms (the converged reference): the tip's motion agrees to 0.02 % of its
    peak (measured 0.003 %). Holding the slewed frequency's end value over the step instead of its
    mean (the drive leading its slew by up to half a step) was 0.44 % off."""
    from mdfms_ctrl.model.simulate import FixedStepIntegrator

    model = build_model(seed, modes=6, coupling="two-way", torque_law="kloss")
    dt, rate = 0.005, seed.drive.max_frequency_rate
    k = np.arange(200)
    commands = 30 * np.sin(np.pi * k / 200) ** 2 + 1.5 * np.sin(0.9 * k)  # ragged 5 ms steps
    tip_row = model.output_matrices()[0][3]
    tips = []
    for h in (1e-3, 5e-5):
        substeps = round(dt / h)
        integrator = FixedStepIntegrator(model, h)
        states = np.zeros((model.n_states, len(k) * substeps + 1))
        applied = np.zeros(states.shape[1])
        x, f = np.zeros(model.n_states), 0.0
        for j, u in enumerate(commands):
            x, f, _ = integrator.advance(x, u, f, np.zeros(substeps), states, applied,
                                         j * substeps, max_rate_step=rate * h)
        tips.append((tip_row @ states)[::substeps])
    peak = np.abs(tips[1]).max()
    assert np.abs(tips[0] - tips[1]).max() <= 2e-4 * peak
