"""LQR/LQG: Bryson weights, the separation principle as a second formulation, the controller
object against its StateSpace, stability over +/-36 % frequency error on the 6-mode plant, and the
the settling requirements on the nonlinear plant."""

from __future__ import annotations

import control as ct
import numpy as np
import pytest

from mdfms_ctrl import (
    LQGController,
    Measurement,
    MoveSpec,
    ParameterError,
    bryson_weights,
    build_model,
    design_lqg,
    linear_model,
    make_controller,
    scale_first_mode,
    simulate_move,
)
from mdfms_ctrl.control.spec import default_sample_time

DT = default_sample_time("lqg")


@pytest.fixture(scope="module")
def lqg(seed):
    return design_lqg(build_model(seed, modes=1, coupling="two-way", torque_law="vf"), DT)


def test_bryson_rule():
    np.testing.assert_allclose(bryson_weights(np.array([0.1, 2.0])), np.diag([100.0, 0.25]))
    with pytest.raises(ParameterError):
        bryson_weights(np.array([0.0]))


def test_separation_principle(lqg):
    # closing the output-feedback controller around the design model gives the regulator's and
    # the estimator's poles, computed apart: a second formulation of the same loop
    closed = ct.feedback(lqg.plant[["slider_pos", "root_strain"], :], lqg.controller, sign=+1)
    expected = np.concatenate([lqg.regulator_poles, lqg.estimator_poles])
    got = np.sort_complex(closed.poles())
    np.testing.assert_allclose(np.sort_complex(expected), got, atol=1e-7)
    assert np.all(np.abs(expected) < 1)


def test_controller_object_equals_its_state_space(lqg):
    rng = np.random.default_rng(1)
    ctrl = LQGController(lqg, np.zeros(60))
    y = np.vstack([1e-4 * rng.standard_normal(60), 1e-6 * rng.standard_normal(60)])
    u_obj = [ctrl.step(k * DT, Measurement(slider_pos=y[0, k], root_strain=y[1, k]))
             for k in range(60)]
    resp = ct.forced_response(lqg.controller, T=np.arange(60) * DT, U=y)
    np.testing.assert_allclose(u_obj, np.ravel(resp.outputs), rtol=1e-9, atol=1e-12)


def test_stable_on_the_six_mode_plant_over_36_percent(seed, lqg):
    for error in np.arange(-0.36, 0.361, 0.02):
        plant = linear_model(build_model(scale_first_mode(seed, error), modes=6,
                                         coupling="two-way", torque_law="vf"),
                             supply_freq=0.0, dt=DT)[["slider_pos", "root_strain"], "supply_freq"]
        poles = ct.feedback(plant, lqg.controller, sign=+1).poles()
        assert np.max(np.abs(poles)) < 1, error


def test_margins_are_reported(lqg):
    assert lqg.phase_margin_deg > 30
    assert lqg.gain_margin > 2


@pytest.fixture(scope="module")
def lqg_setup(seed):
    return make_controller("lqg", seed, MoveSpec(dt=DT))


@pytest.mark.parametrize("error", [-0.3, -0.2, -0.1, 0.1, 0.2, 0.3])
def test_lqg_settles_within_3_s_over_30_percent(seed, lqg_setup, error):
    spec = MoveSpec(dt=DT)
    result = simulate_move(lqg_setup, scale_first_mode(seed, error), spec, duration=5.2)
    assert result.metrics.settling_time is not None
    assert result.metrics.settling_time <= 3.0


def test_lqg_nominal_no_later_than_zvd(seed, lqg_setup):
    lqg = simulate_move(lqg_setup, seed, MoveSpec(dt=DT)).metrics.settling_time
    # against the ZVD move at its default sample time (10 ms): no later
    spec = MoveSpec(dt=default_sample_time("zvd"))
    zvd = simulate_move(make_controller("zvd", seed, spec), seed, spec).metrics.settling_time
    assert lqg <= zvd + 1e-9
    # against the ZVD move at the LQG's 5 ms: within the metrics' 1 ms resolution (it is 1 ms later)
    spec = MoveSpec(dt=DT)
    zvd_5ms = simulate_move(make_controller("zvd", seed, spec), seed, spec).metrics.settling_time
    assert lqg <= zvd_5ms + 1e-3 + 1e-9


def test_load_torque_is_rejected_by_integral_action(seed):
    spec = MoveSpec(dt=DT)
    setup = make_controller("lqg", seed, spec)
    result = simulate_move(setup, seed, spec, duration=6.0, load_torque=0.2)
    assert abs(result.metrics.final_position_error) < 1e-4
    open_loop = simulate_move(make_controller("unshaped", seed, spec), seed, spec, duration=6.0,
                              load_torque=0.2)
    assert abs(open_loop.metrics.final_position_error) > 1e-3  # the V/f drive droops


def test_full_state_lqr_settles_on_nominal_plant(seed):
    # (30 % off it settles later than the LQG, whose filter also smooths: docs/controllers.md)
    spec = MoveSpec(dt=DT)
    result = simulate_move(make_controller("lqr", seed, spec), seed, spec)
    assert result.metrics.settling_time is not None
    assert result.metrics.settling_time < 3.0


def test_two_mode_full_state_lqr_settles(seed):
    # with modal coordinates cut by index, mode 1 of the 2-mode design model had the opposite sign
    # of the 6-mode plant's and the full-state feedback pushed the wrong way
    spec = MoveSpec(dt=DT, lqg_modes=2)
    result = simulate_move(make_controller("lqr", seed, spec), seed, spec)
    assert result.metrics.settling_time is not None and result.metrics.settling_time < 2.0


def test_lqg_filter_advances_with_the_applied_command_and_holds_its_integral(seed):
    # a drive that can slew 1 Hz/s: every command is clipped. The filter's prediction must use the
    # applied command, and the integral of the slider error must not wind up while clipped
    setup = make_controller("lqg", seed, MoveSpec(dt=DT))
    base = setup.controller
    slow = LQGController(base.design, base.feedforward, reference_model=None, max_rate=1.0,
                         max_frequency=100.0)
    u_prev = 0.0
    for k in range(40):
        x_before = slow._x.copy()
        y_ref, u_ff = slow._ref(k)
        measured = Measurement(slider_pos=float(y_ref[0]) + 1e-3, root_strain=float(y_ref[1]))
        u = slow.step(k * DT, measured)
        assert abs(u - u_prev) <= 1.0 * DT + 1e-12  # what the drive applies
        deviation = np.array([1e-3, 0.0])
        x_post = x_before + slow._m @ (deviation - slow._c @ x_before)
        np.testing.assert_allclose(slow._x, slow._a @ x_post + slow._b * (u - u_ff),
                                   rtol=1e-12, atol=1e-15)
        u_prev = u
    assert slow.clipped_commands == 40
    assert slow._z == 0.0  # held throughout


def _linear_strain(design, command, dt):
    """python-control's response of the six-mode linear V/f model (a zero-order hold) to the
    command: the root strain at each sample's start."""
    sys = linear_model(build_model(design, modes=6, coupling="two-way", torque_law="vf"),
                       supply_freq=0.0, dt=dt)["root_strain", "supply_freq"]
    return ct.forced_response(sys, T=np.arange(len(command)) * dt, U=command).outputs


def test_simulated_strain_is_the_linear_models_on_a_gentle_move(seed):
    """A 10 mm move at 0.2 m/s^2: the drive slews each step in a fiftieth of a sample and the
    torque stays far below the Kloss curve's knee, so the nonlinear plant's strain under the
    command is the linear model's (an independent implementation: python-control's
    forced_response), within 1 % of its peak (0.22 % measured, the friction's share among it)."""
    from mdfms_ctrl.control.moves import frequency_command, simulated_strain, trapezoidal_move

    move = trapezoidal_move(0.01, 0.02, 0.2)
    model = build_model(seed, modes=2, coupling="two-way", torque_law="vf")
    command = frequency_command(model, move, DT, round(move.duration / DT) + 100)
    plant = build_model(seed, modes=6, coupling="two-way", torque_law="kloss")
    strain = simulated_strain(plant, command, DT)
    linear = _linear_strain(seed, command, DT)
    peak = np.max(np.abs(linear))
    assert peak > 1e-6
    assert np.max(np.abs(strain - linear)) <= 0.01 * peak


@pytest.mark.parametrize("dt", [DT, 2.5e-3])
def test_simulated_strain_is_the_closed_loops_under_the_same_command(seed, dt):
    """The reference strain is the plant the closed loop runs, stepped as it steps it: the same
    command played by run_closed_loop (a noiseless gauge) gives the same root strain at every
    sample, also at a sample time that is no whole number of plant steps (2.5 ms: three steps of
    0.83 ms, not two of 1.25 ms). A plant stepped otherwise differs in the drive's slew within
    each sample, the difference the reference strain is there to carry."""
    from mdfms_ctrl.control.moves import (
        FeedforwardController,
        frequency_command,
        simulated_strain,
        trapezoidal_move,
    )
    from mdfms_ctrl.model.closed_loop import Sensors, run_closed_loop

    move = trapezoidal_move(0.2, 0.15, 2.0)
    plant = build_model(seed, modes=6, coupling="two-way", torque_law="kloss")
    samples = round(move.duration / dt) + 20
    command = frequency_command(plant, move, dt, samples)
    strain = simulated_strain(plant, command, dt)
    run = run_closed_loop(plant, FeedforwardController(command, dt), target=0.2,
                          duration=samples * dt, sensors=Sensors(strain_noise=0.0))
    closed = run.sampled["root_strain"][:samples]
    peak = np.max(np.abs(closed))
    assert peak > 1e-5
    np.testing.assert_allclose(strain, closed, rtol=0, atol=1e-9 * peak)


@pytest.mark.slow  # the draw's LQG design plans its move and its limit
def test_the_feedbacks_filter_expects_the_strain_of_the_drive_it_commands():
    """On the strongly excited random draw 1 (a 1.29 m steel arm whose tip swings 36 mm) the
    linear model's strain under the LQG's command is more than 1 % of the peak off the nonlinear
    plant's (2.5 % measured: the drive's slew within each sample and the torque curve), and the
    LQG's filter expects the nonlinear one over the move (its position, the linear model's: where
    the slider is to be)."""
    from machines import random_machine

    from mdfms_ctrl.control.moves import simulated_strain
    from mdfms_ctrl.control.spec import plant_for

    rng = np.random.default_rng(2026)
    design = [random_machine(rng) for _ in range(2)][1]
    spec = MoveSpec.for_design(design)
    setup = make_controller("lqg", design, spec)
    controller, dt = setup.controller, setup.spec.dt
    moving = round(setup.planned_duration / dt)
    command = controller.feedforward[:moving]
    strain = simulated_strain(plant_for(design, setup.spec), command, dt)
    np.testing.assert_array_equal(controller.reference[1, :moving], strain)
    linear = _linear_strain(design, controller.feedforward[:moving], dt)
    assert np.max(np.abs(strain - linear)) > 0.01 * np.max(np.abs(strain))
