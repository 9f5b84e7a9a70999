"""The re-planning MPC (mdfms_ctrl.control.replanning): the planner's prefix, the filter's retarget, the
on-line estimate of the arm, and closed-loop moves on arms that are none of its design points.

The arms are drawn away from every point the controller is built on: the estimator's first grid
(2.5 % apart), the first re-plan's duration curve (-15 %, -30 %, 0) and the 1.25 % grid of the
other MPC tests; the plant is the 6-mode nonlinear Kloss model, not the V/f models it plans on.
"""

from __future__ import annotations

import math

import control as ct
import numpy as np
import pytest

import mdfms_ctrl as mc
from mdfms_ctrl.control.moves import FeedforwardController
from mdfms_ctrl.control.mpc import build_reference
from mdfms_ctrl.control.planned import PLAN_MARGIN, REPLAN_WEIGHTS, plan_for_move, single_mpc
from mdfms_ctrl.control.planner import drive_command, minimum_time_plan, plan_fixed_duration
from mdfms_ctrl.control.replanning import Arm, ReplanSettings
from mdfms_ctrl.control.spec import design_model, plant_for
from mdfms_ctrl.errors import ParameterError, SolverError
from mdfms_ctrl.model.closed_loop import Measurement, run_closed_loop
from mdfms_ctrl.model.plant import build_model, linear_model

DESIGN = mc.seed_design()
SPEC = mc.MoveSpec(dt=0.005).for_controller("mpc-replan", mc.seed_design())  # the seed's defaults
STUDY = ReplanSettings()  # re-plans on the model clock: results that do not depend on the machine


def replanning_mpc(design: mc.Design, spec: mc.MoveSpec, weights: mc.LQGWeights | None,
                    settings: ReplanSettings) -> mc.control.spec.ControllerSetup:
    """``mpc-replan`` as make_controller designs it (on one BLAS thread, as every controller:
    the comparisons with make_controller's other controllers are to the bit)."""
    return mc.make_controller("mpc-replan", design, spec, lqg_weights=weights,
                              replan_settings=settings)


@pytest.fixture(scope="module")
def nominal_plan():
    return plan_for_move(design_model(DESIGN, SPEC), SPEC)


@pytest.fixture(scope="module")
def replanning():
    return replanning_mpc(DESIGN, SPEC, None, STUDY)


def _simulate_plan(model, command):
    """The plan's end state on the model, by python-control (not the planner's own rows)."""
    sys = linear_model(model, supply_freq=0.0, dt=SPEC.dt)[:, "supply_freq"]
    u = np.concatenate([command, [0.0]])
    response = ct.forced_response(sys, T=SPEC.dt * np.arange(len(u)), U=u, return_x=True)
    return response.states[:, -1]


def test_a_replan_keeps_its_prefix_and_still_arrives_vibration_free(nominal_plan):
    arm = design_model(mc.scale_first_mode(DESIGN, -0.1337), SPEC)
    prefix = nominal_plan.command[:40]
    plan = plan_fixed_duration(arm, distance=SPEC.distance, samples=330, dt=SPEC.dt,
                               v_max=SPEC.v_max, a_max=SPEC.a_max,
                               tip_bound=PLAN_MARGIN * SPEC.tip_bound, prefix=prefix, tip_grace=20)
    assert plan.feasible
    np.testing.assert_allclose(plan.command[:40], prefix, atol=1e-7)
    x_end = _simulate_plan(arm, plan.command)
    assert x_end[0] == pytest.approx(SPEC.distance, abs=1e-6)
    m = arm.modes
    amplitude = np.hypot(x_end[2:2 + m], x_end[2 + m:2 + 2 * m] / arm.arm_frequencies)
    assert float(np.sum(np.abs(arm.tip_gain) * amplitude)) < 2e-5
    # the nominal plan itself, on that arm, leaves far more
    x_nominal = _simulate_plan(arm, nominal_plan.command)
    amplitude = np.hypot(x_nominal[2:2 + m], x_nominal[2 + m:2 + 2 * m] / arm.arm_frequencies)
    assert float(np.sum(np.abs(arm.tip_gain) * amplitude)) > 1e-4


@pytest.mark.parametrize("end", [False, True])
def test_a_replan_solves_the_whole_moves_qp_with_its_prefix_held(nominal_plan, end):
    """plan_fixed_duration with a prefix plans only the rest of the move, from the state the
    prefix leaves (planner.py): against the whole move's QP stated in cvxpy, every command a
    variable, the prefix (the nominal plan's first 40 commands with a feedback-like ripple)
    as equalities and the states from python-control's ZOH model, solved by Clarabel through
    cvxpy. The same optimum: its cost (a smoothing weight of 1e-3 for the planner's 1e-6, so
    that the optimum is sharp), the limits after the prefix, the arrival and, with the six-mode
    model's end (``end_model``), the residual there."""
    import cvxpy as cp

    arm = mc.scale_first_mode(DESIGN, -0.1337).replace(**{"arm.tip_mass": 0.09})
    model, six = design_model(arm, SPEC), build_model(arm, modes=6, coupling="two-way",
                                                      torque_law="vf")
    k, n, grace, smoothing, dt = 40, 330, 20, 1e-3, SPEC.dt
    prefix = nominal_plan.command[:k] + 0.05 * np.sin(0.7 * np.arange(k))
    bound = PLAN_MARGIN * SPEC.tip_bound
    plan = plan_fixed_duration(model, distance=SPEC.distance, samples=n, dt=dt,
                               v_max=SPEC.v_max, a_max=SPEC.a_max, tip_bound=bound,
                               smoothing=smoothing, prefix=prefix, tip_grace=grace,
                               end_model=six if end else None)
    assert plan.feasible

    sys = linear_model(model, supply_freq=0.0, dt=dt)
    a, b = sys.A, sys.B[:, 0]
    tip = sys.C[sys.output_labels.index("tip_deflection")]
    nx, r, drive = a.shape[0], model.ratio, DESIGN.drive
    u, x = cp.Variable(n), cp.Variable((n + 1, nx))
    changes = cp.hstack([u[:1], u[1:] - u[:-1], -u[n - 1:]])
    speed = r * x[:, 1]
    slip = model.drive.rated_torque / model.drive.vf_gradient
    constraints = [x[0] == 0, x[1:] == x[:-1] @ a.T + cp.reshape(u, (n, 1), order="C") @ b[None, :],
                   u[:k] == prefix, x[n, 0] == SPEC.distance, x[n, 1] == 0,
                   cp.abs(u) <= drive.max_frequency,
                   cp.abs(changes) <= drive.max_frequency_rate * dt,
                   cp.abs(speed[k + 1:]) <= SPEC.v_max,
                   cp.abs(speed[k + 1:] - speed[k:-1]) <= SPEC.a_max * dt,
                   x[k + 1:, 0] >= 0, x[k + 1:, 0] <= DESIGN.screw.length,
                   cp.abs(2 * math.pi * u[k:] / model.drive.pole_pairs - x[k:n, 1]) <= slip,
                   cp.abs(x[k + 1 + grace:] @ tip) <= bound]
    cost = 0.5 * smoothing * cp.sum_squares(changes[:n])
    if end:  # the six-mode model's first three modes' tip amplitudes at the end
        six_sys = linear_model(six, supply_freq=0.0, dt=dt)
        a6, b6 = six_sys.A, six_sys.B[:, 0]
        impulse = np.empty((a6.shape[0], n))
        column = b6.copy()
        for j in range(n - 1, -1, -1):
            impulse[:, j] = column
            column = a6 @ column
        gains = np.abs(np.asarray(six.tip_gain))[:3, None]
        rows = np.vstack([gains * impulse[2:5], gains * impulse[8:11] / six.arm_frequencies[:3, None]])
        cost += 0.5 * 1e5 * cp.sum_squares(rows @ u)
    else:  # the design model's modal energy at the end, in the planner's scale
        w = np.concatenate([[0.0, 0.0], model.arm_frequencies**2, np.ones(model.modes)])
        cost += 0.5 * cp.sum_squares(cp.multiply(np.sqrt(w / (w.max() * 1e-6)), x[n]))
    reference = cp.Problem(cp.Minimize(cost), constraints)
    reference.solve(solver=cp.CLARABEL)
    assert reference.status == "optimal"
    u.value = plan.command  # the planner's commands in the reference's cost, through its states
    states = np.zeros((n + 1, nx))
    for j in range(n):
        states[j + 1] = a @ states[j] + b * plan.command[j]
    x.value = states
    assert cost.value == pytest.approx(reference.value, rel=1e-5)
    assert max(float(np.max(c.violation())) for c in constraints[2:]) < 1e-6
    np.testing.assert_allclose(plan.command[:k], prefix, atol=1e-12)


def _residual(model, x_end):
    m = model.modes
    amplitude = np.hypot(x_end[2:2 + m], x_end[2 + m:2 + 2 * m] / model.arm_frequencies)
    return float(np.sum(np.abs(model.tip_gain) * amplitude))


@pytest.mark.parametrize(("error", "mass", "samples"), [(-0.083, 0.14, 340), (0.11, 0.12, 330)])
def test_a_plan_on_the_reference_models_end_leaves_the_six_mode_arm_still(error, mass, samples):
    """With a heavy end effector the 2-mode design model's truncated coupling puts its second
    mode 0.7 % off the six-mode arm's: a plan that stops the design model exactly leaves 33-61 um
    on the six-mode arm (python-control's simulation of it) and 30-54 um on the nonlinear 6-mode
    Kloss plant; with its residual taken on the six-mode arm (``end_model``, as the re-plans
    do), 0.5-2 um there and 0.7-3.1 um on the plant (measured). The limits stay the design
    model's: it still arrives at rest."""
    arm = mc.scale_first_mode(DESIGN, error).replace(
        **{"arm.tip_mass": mass, "model.damping_ratio": 0.0066})
    design, six = design_model(arm, SPEC), build_model(arm, modes=6, coupling="two-way",
                                                       torque_law="vf")
    problem = dict(distance=SPEC.distance, samples=samples, dt=SPEC.dt, v_max=SPEC.v_max,
                   a_max=SPEC.a_max, tip_bound=PLAN_MARGIN * SPEC.tip_bound)
    plain = plan_fixed_duration(design, **problem)
    ended = plan_fixed_duration(design, end_model=six, **problem)
    assert plain.feasible and ended.feasible
    assert _residual(six, _simulate_plan(six, plain.command)) > 2e-5
    on_six = _residual(six, _simulate_plan(six, ended.command))
    assert on_six < 3e-6
    assert ended.residual == pytest.approx(on_six, rel=1e-6, abs=1e-10)
    x_design = _simulate_plan(design, ended.command)
    assert x_design[0] == pytest.approx(SPEC.distance, abs=1e-6) and abs(x_design[1]) < 1e-6
    on_plant = []
    for plan in (plain, ended):
        result = run_closed_loop(plant_for(arm, SPEC), FeedforwardController(
            drive_command(plan, design), SPEC.dt), target=SPEC.distance,
            duration=plan.duration + 1.0)
        after = result.series["t"] > plan.duration + 0.01
        on_plant.append(float(np.max(np.abs(result.series["tip_deflection"][after]))))
    assert on_plant[0] > 2e-5 and on_plant[1] < 5e-6


def test_a_plan_takes_a_band_or_an_end_model_not_both(nominal_plan):
    model = design_model(DESIGN, SPEC)
    with pytest.raises(ParameterError, match="end model"):
        plan_fixed_duration(model, distance=0.2, samples=330, dt=SPEC.dt, v_max=0.15,
                            a_max=2.0, band=[model], band_tolerance=1e-4, end_model=model)


def test_a_prefix_as_long_as_the_plan_is_refused(nominal_plan):
    with pytest.raises(ParameterError, match="prefix"):
        plan_fixed_duration(design_model(DESIGN, SPEC), distance=0.2, samples=40, dt=SPEC.dt,
                            v_max=0.15, a_max=2.0, prefix=nominal_plan.command[:40])


def test_retarget_gives_the_filter_that_tracked_the_new_plan_from_the_start(nominal_plan):
    """The MPC follows the nominal plan for 30 samples and is retargeted to another; the Kalman
    recursion written out here from the LQG design's matrices, run on the same measurements and
    commands against the other plan from the start, gives the same deviation and integral."""
    mpc, lqg, _, reference_model = single_mpc(DESIGN, SPEC, None)
    model = design_model(DESIGN, SPEC)
    other = 0.97 * np.array(nominal_plan.command)  # another plan from the first sample on
    reference = build_reference(lqg, reference_model, other, ratio=model.ratio,
                                pole_pairs=model.drive.pole_pairs, dt=SPEC.dt, padding=200)
    plant = lqg.plant
    a, b, gain = plant.A, plant.B[:, 0], lqg.kalman_gain
    c = np.vstack([plant.C[plant.output_labels.index(k)] for k in ("slider_pos", "root_strain")])
    x, z = np.zeros(plant.nstates), 0.0
    rng = np.random.default_rng(7)
    for k in range(30):
        y = np.array([1e-4 * k * k + 1e-6 * rng.normal(),
                      1e-5 * math.sin(0.3 * k) if k != 12 else math.nan])
        sent = float(nominal_plan.command[k]) + 0.05 * rng.normal()
        x_post = mpc.estimate(Measurement(slider_pos=y[0], root_strain=y[1]))
        mpc.advance(x_post, sent)
        if np.all(np.isfinite(y)):  # the sample with no strain is predicted through
            x = x + gain @ (y - reference.measured[:, k] - c @ x)
        z += SPEC.dt * x[0]
        x = a @ x + b * (sent - reference.feedforward[k])
    assert not np.allclose(mpc._x, x, rtol=1e-3, atol=0)  # tracking the nominal plan differs
    mpc.retarget(reference)
    np.testing.assert_allclose(mpc._x, x, rtol=1e-10, atol=1e-14)
    assert mpc._z == pytest.approx(z, rel=1e-10, abs=1e-15)
    assert mpc.reference is reference


def _slewed(commands: np.ndarray, rate: float, dt: float, sub: int):
    """The drive's frequency slewing at ``rate`` to each command, on a grid of ``sub`` points per
    sample (each point's mid-time), with each sample's (held level, step, slew time)."""
    f, wave, samples = 0.0, [], []
    t = (np.arange(sub) + 0.5) * dt / sub
    for command in commands:
        step = float(np.clip(command - f, -rate * dt, rate * dt))
        tau = abs(step) / rate
        wave.append(np.where(t < tau, f + np.sign(step) * rate * t, f + step))
        f += step
        samples.append((f, step, tau))
    return np.concatenate(wave), samples


def test_the_estimators_strain_model_has_the_drives_slew_exactly():
    """The estimator's strain prediction (held commands convolved with the ZOH response, less
    each sample's slew ramp through every continuous mode) against python-control simulating
    the 6-mode V/f model under the slewing frequency on a 10 us grid: ragged commands that step
    up to the drive's largest step (a 5 ms slew: the fast modes see it whole). Agrees to 1e-6 of
    the peak (measured 1.3e-7); the held commands alone are 6 % off, the slew's area alone as
    an impulse at each sample's start 2.6 %."""
    setup = replanning_mpc(DESIGN, SPEC, None, ReplanSettings(first=5.0, last=5.0))
    controller = setup.controller
    rate, sub, n = DESIGN.drive.max_frequency_rate, 500, 80
    rng = np.random.default_rng(1)
    commands = np.cumsum(rng.uniform(-2.4, 2.4, n)) * 0.5 + 20 * np.sin(np.arange(n) / 25)
    wave, samples = _slewed(commands, rate, SPEC.dt, sub)
    model = mc.build_model(DESIGN, modes=6, coupling="two-way", torque_law="vf")
    fine = linear_model(model, supply_freq=0.0, dt=SPEC.dt / sub)[:, "supply_freq"]
    strain = ct.forced_response(fine, U=wave).outputs[fine.output_labels.index("root_strain")]
    strain = strain[::sub][:n]
    controller.estimator.inputs, controller.estimator.strain = samples, list(strain)
    predicted = controller.estimator.strain_prediction(controller.planned)
    assert np.abs(predicted - strain).max() <= 1e-6 * np.abs(strain).max()


@pytest.mark.parametrize("arm", [(0.0, 0.01, 0.05), (-0.27, 0.005, 0.14), (0.3, 0.03, 0.02)])
def test_the_estimators_held_response_is_python_controls_zoh_model(arm):
    """The held-sample response the estimator builds from the continuous model's eigenvalues
    (for every arm its fit tries) against python-control's ZOH-discrete model of the same arm
    (``sample(dt, "zoh")``), stepped: soft and heavy, lightly damped; stiff and light, well
    damped. Agrees to 1e-9 of the peak (measured 2e-12)."""
    controller = replanning_mpc(DESIGN, SPEC, None, ReplanSettings(first=5.0, last=0.8)
                                 ).controller
    arm = Arm(*arm)
    held = controller.estimator.held_response(arm).held
    model = mc.build_model(controller.estimator.design_of(arm), modes=SPEC.reference_modes,
                           coupling="two-way", torque_law="vf")
    sys = linear_model(model, supply_freq=0.0, dt=SPEC.dt)[:, "supply_freq"]
    c, x = sys.C[sys.output_labels.index("root_strain")], sys.B[:, 0].copy()
    stepped = [0.0]
    for _ in range(len(held) - 1):
        stepped.append(float(c @ x))
        x = sys.A @ x
    assert np.abs(held - stepped).max() <= 1e-9 * np.abs(stepped).max()


def test_a_drive_steps_gain_is_the_lags_integral_and_step_for_inverts_it():
    """planner.SlewedDrive against SciPy's quadrature of the lag's input integral ``int_0^dt
    e^(pole (dt - s)) u(s) ds`` over a sample that slews by ``d`` then holds (less the held
    start's): its ``gain`` and ``slope`` (the gain's derivative, by central differences), and
    ``step_for`` (Newton's method) returning the step whose gain is asked, to 1e-12 of the
    largest, the largest when more is asked."""
    from scipy import integrate

    from mdfms_ctrl.control.planner import slewed_drive

    drive = slewed_drive(design_model(DESIGN, SPEC), SPEC.dt)
    full, dt, pole = drive.full, drive.dt, drive.pole

    def integral(step: float) -> float:
        tau = abs(step) / drive.rate
        ramp = integrate.quad(lambda s: math.exp(pole * (dt - s)) * step * s / tau, 0, tau,
                              epsabs=1e-16, epsrel=1e-12)[0] if tau > 0 else 0.0
        held = integrate.quad(lambda s: math.exp(pole * (dt - s)) * step, tau, dt,
                              epsabs=1e-16, epsrel=1e-12)[0]
        return ramp + held

    for step in np.linspace(-full, full, 9):
        assert drive.gain(step) == pytest.approx(integral(step), rel=1e-9, abs=1e-15)
    for step in (0.1 * full, 0.5 * full, 0.9 * full):
        h = 1e-6 * full
        numeric = (drive.gain(step + h) - drive.gain(step - h)) / (2 * h)
        assert drive.slope(step) == pytest.approx(numeric, rel=1e-6)
    assert drive.slope(full) == pytest.approx(0.0, abs=1e-12)
    largest = drive.gain(full)
    for wanted in np.linspace(-0.999, 0.999, 21) * largest:
        step = drive.step_for(wanted)
        assert abs(step) <= full and drive.gain(step) == pytest.approx(wanted, abs=1e-12 * largest)
    assert drive.step_for(1.5 * largest) == full and drive.step_for(-1.5 * largest) == -full


def test_compensated_commands_give_the_held_targets_area_and_stop_the_motor():
    """planner.slew_compensated against the slewing drive on a fine grid: each sample's
    frequency-time area is the held target's (a plan's targets, steps up to 0.9 Hz; a ragged
    table with a step the drive cannot make in one sample: what it could not give, the next
    samples give, the drive overshooting and coming back within four samples) but the last two,
    which keep the table's total (the slew back to 0 after it included: the slider's final
    position) and leave the motor's lag at rest as the held targets do, to 1e-5 of the lag's
    peak (measured 2e-7). Matching the area in the last sample too left the slider moving at
    1.7 mm/s where the robust plan ends (its settling 3 ms late)."""
    from mdfms_ctrl.control.planner import slew_compensated, slewed_drive

    drive = slewed_drive(design_model(DESIGN, SPEC), SPEC.dt)
    assert -600 < drive.pole < -300  # the slip's time constant, about 2.5 ms
    plan = plan_for_move(design_model(DESIGN, SPEC), SPEC)
    rng = np.random.default_rng(3)
    ragged = np.concatenate([np.linspace(0.0, 6.0, 20), np.full(20, 9.5),  # 3.5 Hz at 20
                             np.linspace(8.0, 0.2, 20)]) + rng.uniform(-0.4, 0.4, 60)
    sub = 200
    h = SPEC.dt / sub
    decay, gain = math.exp(drive.pole * h), math.expm1(drive.pole * h) / drive.pole

    def lag(u: np.ndarray) -> np.ndarray:  # x' = pole x + u, exact for u held on the fine grid
        x, out = 0.0, np.empty(len(u))
        for i, value in enumerate(u):
            x = decay * x + gain * value
            out[i] = x
        return out

    for targets, catching_up in ((plan.command, []), (ragged, [20, 21, 22, 23])):
        n = len(targets)
        commands = slew_compensated(targets, drive)
        wave, _ = _slewed(np.concatenate([commands, np.zeros(3)]), drive.rate, SPEC.dt, sub)
        held = np.repeat(np.concatenate([targets, np.zeros(3)]), sub)
        areas = wave.reshape(-1, sub).sum(axis=1) * h
        owed = np.cumsum(held.reshape(-1, sub).sum(axis=1) * h - areas)
        scale = np.abs(targets).max() * SPEC.dt
        # (to the fine grid's resolution of the slew's end: 1e-5 of a sample's largest area)
        assert np.abs(np.delete(owed[: n - 2], catching_up)).max() <= 1e-4 * scale
        assert abs(owed[-1]) <= 1e-4 * scale  # the table's total, the slew back included
        got, want = lag(wave), lag(held)
        ends = np.arange(sub - 1, len(wave), sub)[n:]  # after the table and the slew back
        assert np.abs(got[ends] - want[ends]).max() <= 1e-5 * np.abs(want).max()
    assert owed[20] > 0.1 * scale  # the capped step could not give it all


@pytest.mark.parametrize(("error", "damping"), [(-0.1337, 0.021), (0.1712, 0.006)])
def test_the_estimate_finds_the_arm_of_the_plant(error, damping):
    """The strain of a move on the 6-mode Kloss plant of a known arm (no re-plan: ``first`` past
    the move) is fitted by the V/f reference model: first mode within 0.3 % and damping within
    15 % after 0.3 s."""
    setup = replanning_mpc(DESIGN, SPEC, None, ReplanSettings(first=5.0, last=5.0))
    plant = mc.scale_first_mode(DESIGN, error).replace(**{"model.damping_ratio": damping})
    mc.simulate_move(setup, plant, SPEC)
    controller = setup.controller
    samples = round(0.3 / SPEC.dt)
    controller.estimator.keep_first(samples)
    found, sigma = controller.estimator.estimate()
    assert found.error == pytest.approx(error, abs=0.003)
    assert found.zeta == pytest.approx(damping, rel=0.15)
    assert found.mass == pytest.approx(DESIGN.arm.tip_mass, rel=0.05)
    assert 0 < sigma.error < 0.003


def test_the_nominal_arm_keeps_the_nominal_plan(replanning):
    result = mc.simulate_move(replanning, DESIGN, SPEC)
    stats = result.controller_stats
    assert result.metrics.settling_time <= 1.56
    assert stats["replans"] == [] and stats["estimates"]


ARMS = [  # first-mode error, damping ratio, friction factor, settling time allowed (s)
    (-0.2137, 0.01, 1.0, 1.9),
    (-0.0863, 0.01, 1.0, 1.75),
    (0.1712, 0.01, 1.0, 1.75),
    (-0.1121, 0.024, 1.6, 1.75),
]


@pytest.mark.parametrize(("error", "damping", "friction", "allowed"), ARMS)
def test_off_nominal_arms_settle_near_their_own_limit(replanning, error, damping, friction,
                                                      allowed):
    """Each arm settles near its own minimum time (its re-plan: 1.57-1.69 s; the bank took up to
    2.4 s, robust-plan 2.065 s), on a plan made for it during the move. Below -20 % the plan's
    residual on the plant is marginal (70 um of the 100 um band; docs/notes, note 13): up to
    1.86 s measured, hence 1.9 s there (the target is 1.75 s: not met on the soft side)."""
    plant = mc.scale_first_mode(DESIGN, error).replace(**{
        "model.damping_ratio": damping, "slider.friction": DESIGN.slider.friction * friction})
    result = mc.simulate_move(replanning, plant, SPEC)
    stats = result.controller_stats
    assert result.metrics.settling_time is not None
    assert result.metrics.settling_time <= allowed, stats["replans"]
    assert stats["identified_frequency_error"] == pytest.approx(error, abs=0.01)
    # the soft arms' QPs right after a re-plan, with the tip near the MPC's soft bound, can reach
    # OSQP's iteration limit a few times (each step then falls back to the shifted plan): on the
    # -21.37 % arm 2 with one BLAS thread, 4 with two (samples 40-46, the first re-plan's
    # take-over at 40), the settling time the same (1.704 s)
    assert stats["fallbacks"] <= 6


def test_a_soft_arm_ends_its_replan_at_the_target(replanning):
    """A -29.31 % arm (between the curve's -30 and -25 %, 0.56 % from the nearest 1.25 % grid
    node): the feedback corrects the nominal plan hard while the first re-plan is computed, and
    the re-plan, which did not know of those corrections, would leave the slider 0.1 mm past the
    target at its end (measured: 108 um, the move settled 0.18 s after its plan). The prefix of
    every re-plan is the commands the drive applied, and once re-planned the controller re-plans
    again when the commands sent would leave the slider more than ``offset`` off: it ends its
    plan within 20 um of the target and settles there."""
    plant = mc.scale_first_mode(DESIGN, -0.2931)
    result = mc.simulate_move(replanning, plant, SPEC)
    stats = result.controller_stats
    end = stats["planned_duration_s"]
    t, position = result.series["t"], result.series["slider_pos"]
    past = position[np.searchsorted(t, end + 0.01)] - SPEC.distance
    assert abs(past) <= 2e-5
    assert len(stats["replans"]) >= 2
    assert result.metrics.settling_time <= end + 0.01


def test_retuned_filter_and_qp_take_over_the_move():
    """With ``retune=0`` each re-plan also brings the estimated arm's filter and QP, primed for the
    sample they take over: the move settles as with the nominal ones. The QP of the sample the
    third re-plan takes over needs OSQP's whole 1000 iterations (measured: it stopped "inaccurate"
    at the limit, or reaches it and the step falls back to the shifted plan, with estimates a
    fifth digit apart): at most that one fallback."""
    setup = replanning_mpc(DESIGN, SPEC, None, ReplanSettings(late="on-time", retune=0.0))
    result = mc.simulate_move(setup, mc.scale_first_mode(DESIGN, -0.0863), SPEC)
    stats = result.controller_stats
    assert setup.controller.replans_applied >= 1
    assert setup.controller.mpc is not setup.controller._nominal_mpc
    assert result.metrics.settling_time <= 1.75 and stats["fallbacks"] <= 1


class SlowComputer:
    """A clock on which every re-plan takes ``seconds`` (each is timed by two readings): the
    latency tests do not depend on the machine's load."""

    def __init__(self, seconds: float) -> None:
        self.seconds, self.now, self.readings = seconds, 0.0, 0

    def __call__(self) -> float:
        self.readings += 1
        if self.readings % 2 == 0:
            self.now += self.seconds
        return self.now


@pytest.mark.slow  # two MPC runs on the wall clock (7-18 s)
def test_a_replan_that_comes_too_late_is_dropped_and_counted():
    """On the wall clock, with a latency of one sample, no re-plan can be ready (one takes tens of
    milliseconds on any computer): each is dropped, and the loop is the nominal MPC's, sample for
    sample."""
    slow = replanning_mpc(DESIGN, mc.MoveSpec(dt=SPEC.dt, latency="wall"), None, ReplanSettings(
        latency=SPEC.dt, max_latency=SPEC.dt, late="drop"))
    plant = mc.scale_first_mode(DESIGN, -0.1121)
    result = mc.simulate_move(slow, plant, SPEC)
    stats = result.controller_stats
    assert stats["late_replans"] >= 1 and slow.controller.replans_applied == 0
    plain = mc.make_controller("mpc-bank", DESIGN, mc.MoveSpec(dt=SPEC.dt, model_bank=(0.0,),
                                                          strain_roll_off=0.0),
                               lqg_weights=REPLAN_WEIGHTS)  # the re-planner's MPC: no roll-off
    alone = mc.simulate_move(plain, plant, SPEC)
    np.testing.assert_allclose(result.sampled["supply_freq"], alone.sampled["supply_freq"],
                               rtol=0, atol=1e-9)


@pytest.mark.slow  # a re-planning run on a slow computer's clock: 8 s
def test_after_a_late_replan_the_next_gets_twice_the_time():
    """A budget of 20 ms (too short for a planning solve of about 0.1 s) doubles after each late
    re-plan, to 40, 80, 160 ms (``late="drop"``): one of them is then applied (each takes 0.1 s
    here)."""
    slow = replanning_mpc(DESIGN, SPEC, None, ReplanSettings(latency=0.02, late="drop"))
    slow.controller.latency.clock = SlowComputer(0.1)
    slow.controller.latency.rebase_clock = lambda: 0.0
    result = mc.simulate_move(slow, mc.scale_first_mode(DESIGN, -0.1121), SPEC)
    stats = result.controller_stats
    assert stats["late_replans"] >= 1 and slow.controller.replans_applied >= 1
    applied = [r for r in stats["replans"] if not r.get("late")]
    assert applied[0]["applied_at_s"] - applied[0]["t_s"] > 0.02


@pytest.mark.slow  # two re-planning runs on a slow computer's clock: 9 s
def test_a_late_replan_is_applied_when_it_is_ready():
    """With 20 ms for a re-plan (a planning solve alone takes about 0.1 s) every first re-plan is
    late; by default it takes effect at the first sample after its measured wall time (the
    commands sent meanwhile are a deviation the filter sees), the next is given its time with a
    quarter to spare, and the arm still settles. Each re-plan takes 0.1 s here (a computer of
    about this machine's speed, whatever its load): 1.634 s; dropping the late ones instead, the
    first re-plan applied is at 0.36 s for 0.15 s, and settles in 1.635 s. Without the rebase
    (``rebase=inf``), whose re-solves would move the take-over further (the test of the rebase
    is below)."""
    slow = replanning_mpc(DESIGN, SPEC, None, ReplanSettings(latency=0.02, rebase=math.inf))
    slow.controller.latency.clock = SlowComputer(0.1)
    slow.controller.latency.rebase_clock = lambda: 0.0  # every rebase within its lead
    result = mc.simulate_move(slow, mc.scale_first_mode(DESIGN, -0.1121), SPEC)
    stats = result.controller_stats
    late = [r for r in stats["replans"] if r.get("late")]
    assert late and not any(r.get("dropped") for r in stats["replans"])
    for r in late:
        waited = r["applied_at_s"] - r["t_s"]
        assert r["wall_time_s"] <= waited + 1e-9 <= r["wall_time_s"] + SPEC.dt + 1e-9
    assert slow.controller.replans_applied == len(stats["replans"])
    assert slow.controller.latency.budget >= math.ceil(1.25 * late[0]["wall_time_s"] / SPEC.dt)
    assert result.metrics.settling_time <= 1.9
    # the same computer, the late ones dropped: the first re-plan that fits comes later
    dropping = replanning_mpc(DESIGN, SPEC, None, ReplanSettings(latency=0.02, late="drop",
                                                                  rebase=math.inf))
    dropping.controller.latency.clock = SlowComputer(0.1)
    dropping.controller.latency.rebase_clock = lambda: 0.0
    dropped = mc.simulate_move(dropping, mc.scale_first_mode(DESIGN, -0.1121), SPEC)
    first_applied = min(r["applied_at_s"] for r in dropped.controller_stats["replans"]
                        if not r.get("dropped"))
    assert late[0]["applied_at_s"] < first_applied


class FirstLate:
    """A clock on which the first re-plan takes ``first`` seconds and every later one ``later``
    (each is timed by two readings)."""

    def __init__(self, first: float, later: float) -> None:
        self.first, self.later, self.now, self.readings = first, later, 0.0, 0

    def __call__(self) -> float:
        self.readings += 1
        if self.readings % 2 == 0:
            self.now += self.first if self.readings == 2 else self.later
        return self.now


@pytest.mark.parametrize("late_by", [0.035, pytest.param(0.1, marks=pytest.mark.slow)])
def test_a_late_replan_is_rebased_on_the_commands_sent_meanwhile(late_by):
    """A soft arm (-29.23 %, between the bank's -30 and -27.5 % and the curve's nodes) whose
    first re-plan comes ``late_by`` past its 0.15 s: the old plan's commands went out in the
    meantime. Rebased (``ReplanSettings.rebase``, the default) its commands would take the
    slider 20-24 % past v_max on the planning model: it is solved again from the commands
    committed 80 ms ahead (``resolve``; at 100 ms late no such plan is found and it is kept as it
    is, the later re-plans rebased). The arm settles in 1.764 / 1.724 s (measured; on time 1.724
    s) and the plant's slider peaks at 0.151 / 0.160 m/s (the rebase without the limits' check:
    0.195 m/s). Without (``rebase=inf``) the MPC corrects the difference as a deviation and the
    arm rings in its second mode at the plan's end: not settled within 4 s either way (2.43 s in
    5 s at 35 ms; docs/notes, notes 15 and 16)."""
    plant = mc.scale_first_mode(DESIGN, -0.2923)
    settled = {}
    for rebase in (ReplanSettings().rebase, math.inf):
        setup = replanning_mpc(DESIGN, SPEC, None, ReplanSettings(rebase=rebase))
        setup.controller.latency.clock = FirstLate(0.15 + late_by, 0.1)
        setup.controller.latency.rebase_clock = lambda: 0.0  # every rebase within its lead
        result = mc.simulate_move(setup, plant, SPEC, duration=4.0)
        stats = result.controller_stats
        first = stats["replans"][0]
        assert first.get("late") and stats["late_replans"] == 1
        assert stats["late_rebases"] == 0
        if rebase != math.inf:
            assert first.get("rebase_broke_limits")
            assert np.max(np.abs(result.series["slider_vel"])) <= 1.1 * SPEC.v_max
        settled[rebase] = result.metrics.settling_time
    rebased, plain = settled[ReplanSettings().rebase], settled[math.inf]
    assert rebased is not None and rebased <= 1.8
    assert plain is None or plain > 2.0


def test_a_rebase_slower_than_its_lead_moves_the_take_over():
    """A computer on which every rebase takes 40 ms (its lead is 25 ms): each is counted late
    and its plan takes over at the first sample after it was done, not before."""
    setup = replanning_mpc(DESIGN, SPEC, None, ReplanSettings())
    setup.controller.latency.clock = SlowComputer(0.1)
    setup.controller.latency.rebase_clock = SlowComputer(0.04)  # two readings per rebase
    result = mc.simulate_move(setup, mc.scale_first_mode(DESIGN, -0.1121), SPEC)
    stats = result.controller_stats
    rebased = [r for r in stats["replans"] if "rebase_wall_time_s" in r]
    assert rebased and stats["late_rebases"] == len(rebased)
    for r in rebased:
        assert r["rebase_wall_time_s"] == pytest.approx(0.04)
        # planned to take over 0.15 s after its data; now 0.04 s after the rebase began
        assert r["applied_at_s"] - r["t_s"] >= 0.15 - 0.025 + 0.04 - 1e-9
    assert setup.controller.replans_applied >= 1
    assert result.metrics.settling_time is not None and result.metrics.settling_time <= 1.75


@pytest.mark.slow  # a re-planning run: 8 s
def test_a_replan_the_drive_cannot_follow_is_a_failed_replan(monkeypatch):
    """A re-plan whose commands the drive cannot make (``drive_command`` refuses them: more than
    the breakdown torque on the Kloss curve) is counted as failed and the move goes on on the
    plan it has, instead of ending in the exception in the middle of the move (a rebased plan's
    later re-plan did, before the rebase checked the slip: docs/notes, note 16)."""
    import mdfms_ctrl.control.replanning as replanning

    setup = replanning_mpc(DESIGN, SPEC, None, STUDY)

    def refused(plan, model):
        raise ParameterError("the move needs 31.8 N m, beyond the breakdown torque 26.4 N m")

    monkeypatch.setattr(replanning, "drive_command", refused)
    result = mc.simulate_move(setup, mc.scale_first_mode(DESIGN, -0.1121), SPEC)
    stats = result.controller_stats
    assert stats["failed_replans"] >= 1 and setup.controller.replans_applied == 0
    assert np.all(np.isfinite(result.sampled["supply_freq"]))


SOFT_HEAVY = {"error": -0.2613, "arm.tip_mass": 0.137, "model.damping_ratio": 0.011}
"""Stiffness 26.13 % low in first-mode terms and a 0.137 kg end effector (the first mode 34.9 %
low: past the design's curve, no design point)."""


def _soft_heavy_plant() -> mc.Design:
    return mc.scale_first_mode(DESIGN, SOFT_HEAVY["error"]).replace(
        **{k: v for k, v in SOFT_HEAVY.items() if k != "error"})


def test_a_soft_arm_with_a_heavy_end_effector_is_retuned_and_replanned():
    """The first estimate misjudges the mass (0.078 kg for 0.137 kg at 0.05 s); beyond 30 % the
    re-plans bring a filter and QP on the estimated arm (``retune``), and the integral restarts
    with each plan. Measured 1.724 s since every re-plan starts from the commands the drive
    applied (1.81-1.91 s before, the slider left 0.1 mm past the target; the settling time moved
    by a first-mode period with the estimate's fourth digit). With the integral kept across
    re-plans it had been 2.90 s: the slider held 0.11-0.13 mm past the target by what it wound
    up while lagging the first plans by 1.8 mm."""
    result = mc.simulate_move(replanning_mpc(DESIGN, SPEC, None, STUDY), _soft_heavy_plant(),
                              SPEC, duration=6.0)
    replans = result.controller_stats["replans"]
    assert any(r["retuned"] for r in replans)
    assert result.controller_stats["identified_arm"]["error"] == pytest.approx(SOFT_HEAVY["error"],
                                                                               abs=0.003)
    assert result.metrics.settling_time is not None and result.metrics.settling_time <= 2.0


def test_a_replan_past_the_planners_tip_bound_uses_the_mpcs(replanning):
    """A soft, heavy, lightly damped arm (-18 %, 0.15 kg, 0.6 %; 0.5 % from the nearest bank
    member and grid node): its tip has swung past the planner's 6 mm before the second re-plan
    takes over, no plan of any length keeps it within 6 mm, and that re-plan is made with the
    MPC's own 10 mm at the same length instead; the move settles at its plan's end (measured
    1.709 s; 1.951 s, ringing 0.1 mm in the second mode, before the re-plans' residual was taken
    on the six-mode arm)."""
    plant = mc.scale_first_mode(DESIGN, -0.18).replace(
        **{"arm.tip_mass": 0.15, "model.damping_ratio": 0.006})
    result = mc.simulate_move(replanning, plant, SPEC, duration=6.0)
    bounds = [r["tip_bound_m"] for r in result.controller_stats["replans"]]
    assert SPEC.tip_bound in bounds and PLAN_MARGIN * SPEC.tip_bound in bounds
    assert result.metrics.settling_time is not None and result.metrics.settling_time <= 1.8


def test_late_and_latency_must_be_one_of_their_choices():
    with pytest.raises(ParameterError, match=r'late = .* "when-ready", "drop", "on-time"'):
        ReplanSettings(late="later")
    with pytest.raises(ParameterError, match=r'latency = .*sundial.* "model", "wall"'):
        mc.MoveSpec(latency="sundial")


@pytest.mark.parametrize("field", ["latency", "refine", "every", "tolerance"])
def test_bad_settings_are_refused(field):
    """A negative time, fraction or tolerance names the setting."""
    with pytest.raises(ParameterError, match=field):
        ReplanSettings(**{field: -1.0})


@pytest.mark.parametrize("mass", [0.15, 0.12])
def test_a_part_picked_at_the_start_is_found_and_planned_for(replanning, mass):
    """The end effector picks a part at the start of the move (0.05 kg -> ``mass``) and the
    controller is not told: the estimate finds the mass from the strain's level and the move is
    re-planned for it (0.15 kg: 1.66 s measured; the bank took 2.44 s, 1.63 s with a member at
    exactly 0.15 kg; 0.12 kg is no member of anything)."""
    result = mc.simulate_move(replanning, DESIGN, SPEC, payload_change=(0.0, mass))
    stats = result.controller_stats
    assert result.metrics.settling_time is not None and result.metrics.settling_time <= 1.75
    assert stats["identified_arm"]["mass"] == pytest.approx(mass, abs=0.01)


def test_its_filter_is_stable_on_lightly_damped_arms_across_the_band(replanning):
    """The loop's linear closed loop (the MPC's unconstrained law: its filter and gain) with the
    6-mode plant stays stable down to 0.5 % damping on arms -30..+30 % (sampled 3.7 % apart, off
    every design point); with the other designs' strain weighting it is not (the third mode)."""
    from mdfms_ctrl.control.lqg import LQGWeights, closed_loop_spectral_radius

    lqg = replanning.lqg
    errors = np.arange(-0.3, 0.31, 0.037)
    for error in errors:
        for damping in (0.005, 0.02):
            arm = mc.scale_first_mode(DESIGN, float(error)).replace(
                **{"model.damping_ratio": damping})
            assert closed_loop_spectral_radius(lqg, arm) < 1.0, (error, damping)
    _, default, _, _ = single_mpc(DESIGN, SPEC, LQGWeights())
    soft = mc.scale_first_mode(DESIGN, -0.189).replace(**{"model.damping_ratio": 0.005})
    assert closed_loop_spectral_radius(default, soft) > 1.0


@pytest.mark.slow  # six MPC runs (11 s): it holds the machine-family tests' single mpc run
def test_an_uncertain_design_makes_mpc_re_plan(tmp_path):
    """``model.first_mode_uncertainty`` above 0 (the seed design states 0.3) turns the default
    ``mpc`` into the re-planning MPC: the nominal move as fast as the bank's, the part picked at
    the start (0.05 -> 0.15 kg, not told) within the target's 1.9 s; export refuses it before any
    work. At 0 ``mpc`` is the bank, as ``mpc-bank`` is on any design."""
    from mdfms_ctrl.control.adaptive import AdaptiveMPC
    from mdfms_ctrl.control.replanning import ReplanningMPC
    from mdfms_ctrl.deploy.export import export_controller

    uncertain = DESIGN
    assert uncertain.model.first_mode_uncertainty == 0.3
    bank_spec = mc.MoveSpec(dt=SPEC.dt, model_bank=(-0.1, 0.0, 0.1))
    certain = DESIGN.replace(**{"model.first_mode_uncertainty": 0.0})
    for name, design in (("mpc", certain), ("mpc-bank", uncertain)):
        bank = mc.make_controller(name, design, bank_spec)
        assert bank.name == name and isinstance(bank.controller, AdaptiveMPC)
    # the same run as the controller it is (the machine family's tests run that one only)
    assert [mc.controller_for(name, certain) for name in ("mpc", "mpc-bank", "lqg")] == [
        "mpc-bank", "mpc-bank", "lqg"]
    for design, spec in ((certain, bank_spec), (uncertain, SPEC)):
        twin = mc.controller_for("mpc", design)
        runs = [mc.simulate_move(mc.make_controller(name, design, spec, replan_settings=(
            ReplanSettings(late="on-time"))), DESIGN, spec) for name in ("mpc", twin)]
        assert np.array_equal(runs[0].sampled["supply_freq"], runs[1].sampled["supply_freq"])
    assert twin == "mpc-replan"
    with pytest.raises(mc.ParameterError, match="not one of"):
        mc.controller_for("mpc2", uncertain)
    setup = mc.make_controller("mpc", uncertain, SPEC,
                               replan_settings=ReplanSettings(late="on-time"))
    assert setup.name == "mpc" and isinstance(setup.controller, ReplanningMPC)
    assert runs[0].metrics.settling_time <= 1.56
    picked = mc.simulate_move(setup, DESIGN, SPEC, payload_change=(0.0, 0.15))
    assert picked.metrics.settling_time <= 1.9
    with pytest.raises(mc.ParameterError, match="first_mode_uncertainty"):
        export_controller(setup, uncertain, SPEC, fmt="json", out_dir=tmp_path)
    with pytest.raises(mc.ParameterError, match="first_mode_uncertainty"):
        mc.load_design(None, ["model.first_mode_uncertainty=0.7"])


def test_a_length_proven_short_without_the_left_out_rows_gets_the_verdict_of_every_row(
        monkeypatch):
    """``fail_above``: on the short aluminium arm of designs/machines (1 ms samples, 0.73 s
    moves), the first solve of a too-short end-model plan, without the limits left out, already
    costs more than any plan within the tolerance can (:func:`_proven_short`), and the plan stops
    there: the same verdict as the solve with every row, at every length (pass or fail), in fewer
    solves (a short plan of this arm breaks left-out rows and took three)."""
    import mdfms_ctrl.control.planner as planner
    from mdfms_ctrl.model.parameters import load_design

    design = load_design("designs/machines/short-aluminium.toml")
    spec = mc.MoveSpec.for_design(design).for_controller("mpc-replan", design)
    arm = mc.scale_first_mode(design, -0.2)
    solves = [0]
    solve_qp = planner.solve_qp

    def counted(*problem):
        solves[0] += 1
        return solve_qp(*problem)

    monkeypatch.setattr(planner, "solve_qp", counted)
    problem = dict(distance=spec.distance, dt=spec.dt, v_max=spec.v_max, a_max=spec.a_max,
                   tip_bound=PLAN_MARGIN * spec.tip_bound,
                   end_model=build_model(arm, modes=6, coupling="two-way", torque_law="vf"))
    tolerance = 2e-5
    counts, outcomes = {True: 0, False: 0}, []
    for samples in (722, 728, 734):  # the arm's shortest plan has 734 samples (measured)
        verdicts = []
        for proving in (True, False):
            solves[0] = 0
            plan = plan_fixed_duration(design_model(arm, spec), samples=samples,
                                       fail_above=tolerance if proving else None, **problem)
            counts[proving] += solves[0]
            verdicts.append(plan.feasible and plan.residual <= tolerance)
        assert verdicts[0] == verdicts[1], samples
        outcomes.append(verdicts[0])
    assert outcomes == [False, False, True]  # verdicts of both kinds
    assert counts[True] < counts[False], counts
    # a search whose longest plan is proven short says so
    with pytest.raises(SolverError, match="a relaxation of the planning QP proves that none"):
        minimum_time_plan(design_model(arm, spec), longest=0.728, tolerance=tolerance,
                          **problem)
