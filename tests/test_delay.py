"""The computation delay and the strain roll-off: the controllers' code against the matrix form of
their law, the roll-off against SciPy's own filter, the linear loop's stability with and without
them, and moves on plants none of the design points with a one-sample delay in the loop."""

import control as ct
import numpy as np
import pytest
import scipy.signal as sg

import mdfms_ctrl as mc
from mdfms_ctrl.control.lqg import (
    ROLL_OFF_ORDER,
    LQGController,
    closed_loop_spectral_radius,
    roll_off_filter,
)
from mdfms_ctrl.control.mpc import MPCController, MPCLimits, MPCSettings, build_reference
from mdfms_ctrl.control.planned import deviation_design
from mdfms_ctrl.control.replanning import ReplanSettings
from mdfms_ctrl.control.spec import design_model
from mdfms_ctrl.model.closed_loop import Measurement

DESIGN = mc.seed_design()
DT = 0.005


def test_roll_off_is_scipys_butterworth():
    """The cascade of second-order sections has the frequency response of SciPy's Butterworth in
    transfer-function form: unity at DC, -3 dB at the cutoff, -80 dB/decade above it."""
    a, b, c, d = roll_off_filter(6.0, DT)
    assert a.shape == (ROLL_OFF_ORDER, ROLL_OFF_ORDER)
    num, den = sg.butter(ROLL_OFF_ORDER, 6.0, fs=1 / DT)
    freqs = np.array([0.0, 0.5, 2.3, 6.0, 14.6, 41.4])
    _, expected = sg.freqz(num, den, worN=freqs, fs=1 / DT)
    z = np.exp(2j * np.pi * freqs * DT)
    got = np.array([(c @ np.linalg.solve(zk * np.eye(len(a)) - a, b) + d)[0, 0] for zk in z])
    np.testing.assert_allclose(got, expected, atol=1e-10)
    assert abs(got[0]) == pytest.approx(1.0, abs=1e-12)
    assert abs(got[3]) == pytest.approx(2**-0.5, rel=1e-9)
    assert abs(got[4]) < 0.03  # the second mode is not fed back


@pytest.mark.parametrize("cutoff", [0.0, 100.0, -1.0])
def test_roll_off_outside_its_range_is_refused(cutoff):
    with pytest.raises(mc.ParameterError, match="strain_roll_off"):
        roll_off_filter(cutoff, DT)
    with pytest.raises(mc.ParameterError, match="strain_roll_off"):
        mc.MoveSpec(dt=DT, strain_roll_off=cutoff if cutoff else -2.0)


def _inputs(samples: int) -> np.ndarray:
    rng = np.random.default_rng(11)
    k = np.arange(samples)
    return np.vstack([1e-4 * np.sin(0.05 * k) + 1e-6 * rng.standard_normal(samples),
                      2e-5 * np.sin(0.07 * k) + 5e-6 * np.sin(2.0 * k)
                      + 1e-6 * rng.standard_normal(samples)])


@pytest.mark.parametrize(("delay", "roll_off"), [(0, None), (1, None), (2, 6.0), (1, 0.0)])
def test_controllers_run_the_law_of_their_state_space(delay, roll_off):
    """The LQG's and the unconstrained MPC's step code, fed encoder and strain deviations from a
    zero plan, give the commands of the design's controller as a python-control StateSpace (the
    law written as matrices: filter, roll-off, prediction across the delay, gains)."""
    spec = mc.MoveSpec(dt=DT, compute_delay=delay, strain_roll_off=roll_off)
    lqg, reference_model = deviation_design(DESIGN, spec, None, margins=False)
    assert lqg.delay == delay and lqg.strain_roll_off == spec.for_controller("lqg", DESIGN).roll_off
    samples = 120
    y = _inputs(samples)
    expected = ct.forced_response(lqg.controller, np.arange(samples) * DT, y).outputs[0]
    zero = np.zeros(samples + 50)
    lqg_ctrl = LQGController(lqg, zero, reference_model)
    model = design_model(DESIGN, spec)
    loose = MPCLimits(max_frequency=1e6, max_rate=1e9, stroke=1e6, tip_bound=1e6,
                      slip_limit=1e6)
    reference = build_reference(lqg, reference_model, zero, ratio=model.ratio,
                                pole_pairs=model.drive.pole_pairs, dt=DT, padding=50)
    # 1e-9, not 1e-10: at 1e-10 one sample of the (1, 0.0) case ran OSQP to its 200000
    # iterations after the QP's matrices changed by 1e-15 (relative), and took the fallback
    mpc = MPCController(lqg, reference, loose,
                        MPCSettings(horizon_samples=25, eps_abs=1e-9, eps_rel=1e-9, max_iter=200000,
                                    polish=True),
                        pole_pairs=model.drive.pole_pairs, ratio=model.ratio)
    got_lqg, got_mpc = [], []
    for k in range(samples):
        m = Measurement(slider_pos=float(y[0, k]), root_strain=float(y[1, k]))
        got_lqg.append(lqg_ctrl.step(k * DT, m))
        got_mpc.append(mpc.step(k * DT, m))
    scale = np.max(np.abs(expected))
    assert scale > 1e-3
    np.testing.assert_allclose(got_lqg, expected, atol=1e-9 * scale)
    assert mpc.fallbacks == 0  # every command the QP's, none the fallback's
    np.testing.assert_allclose(got_mpc, expected, atol=1e-5 * scale)


def test_the_roll_off_makes_the_delayed_loop_stable_at_low_damping():
    """With a one-sample delay in the loop, the filter and regulator that predict across it are
    linearly stable on arms damped 0.5 % over -30..+30 % only with the roll-off (the arm's second
    mode, 10-19 Hz over the band, is in the strain and not in the one-mode filter)."""
    plants = [mc.scale_first_mode(DESIGN, e).replace(**{"model.damping_ratio": 0.005})
              for e in (-0.3, -0.2, -0.1, 0.0, 0.1, 0.2, 0.3)]
    rolled, _ = deviation_design(DESIGN, mc.MoveSpec(dt=DT, compute_delay=1), None,
                                  margins=False)
    bare, _ = deviation_design(DESIGN, mc.MoveSpec(dt=DT, compute_delay=1, strain_roll_off=0),
                                None, margins=False)
    assert rolled.strain_roll_off == 6.0 and bare.roll_off is None  # the seed's corner, by its rule
    assert max(closed_loop_spectral_radius(rolled, p) for p in plants) < 1.0
    assert max(closed_loop_spectral_radius(bare, p) for p in plants) > 1.0
    # a controller that does not know of the delay is unstable there, too
    untold, _ = deviation_design(DESIGN, mc.MoveSpec(dt=DT), None, margins=False)
    assert closed_loop_spectral_radius(untold, plants[3], delay_samples=1) > 1.0


@pytest.fixture(scope="module")
def delayed_replanning():
    spec = mc.MoveSpec(dt=DT, compute_delay=1)
    return spec, mc.make_controller("mpc-replan", DESIGN, spec, replan_settings=ReplanSettings(
        late="on-time"))


DELAYED_ARMS = [  # first-mode error, damping ratio, tip mass (kg), settling time allowed (s)
    (0.0, 0.01, 0.05, 1.585),  # the plan's end (1.58 s, one sample late); 1.584 s measured
    (-0.1871, 0.007, 0.05, 1.8),
    (0.1337, 0.005, 0.05, 1.7),
    (-0.0613, 0.024, 0.11, 1.8),
]


@pytest.mark.parametrize(("error", "damping", "mass", "allowed"), DELAYED_ARMS)
def test_moves_with_a_one_sample_delay_settle(delayed_replanning, error, damping, mass, allowed):
    """mpc-replan designed for the one-sample delay, on arms none of its design points (the
    first-mode errors are 0.3 % or more from every bank member and grid node), settles; told
    nothing of the delay, the same controller on the nominal arm never does."""
    spec, setup = delayed_replanning
    plant = mc.scale_first_mode(DESIGN, error).replace(
        **{"model.damping_ratio": damping, "arm.tip_mass": mass})
    result = mc.simulate_move(setup, plant, spec, duration=6.0, delay_samples=1)
    assert result.metrics.settling_time is not None
    assert result.metrics.settling_time <= allowed


@pytest.mark.slow
def test_a_controller_not_told_of_the_delay_does_not_settle():
    spec = mc.MoveSpec(dt=DT)
    setup = mc.make_controller("mpc-replan", DESIGN, spec,
                               replan_settings=ReplanSettings(late="on-time"))
    result = mc.simulate_move(setup, DESIGN, spec, duration=6.0, delay_samples=1)
    assert result.metrics.settling_time is None


def test_export_writes_an_mpc_designed_for_a_delay_and_refuses_the_lqr(tmp_path):
    """The MPC's export carries the delay it was designed for (its C predicts across it:
    tests/test_export.py); the full-state LQR's does not write the prediction, and is refused
    before any file is written."""
    import json

    from mdfms_ctrl.deploy.export import export_controller

    spec = mc.MoveSpec(dt=DT, compute_delay=1, model_bank=(0.0,))
    setup = mc.make_controller("mpc-bank", DESIGN, spec)
    path, = export_controller(setup, DESIGN, spec, fmt="json", out_dir=tmp_path / "mpc")
    member, = json.loads(path.read_text())["members"]
    assert member["delay"] == 1 and "roll_off_a" in member["estimator"]
    lqr = mc.make_controller("lqr", DESIGN, spec)
    with pytest.raises(mc.ParameterError, match="computation delay"):
        export_controller(lqr, DESIGN, spec, fmt="json", out_dir=tmp_path / "lqr")
    assert not (tmp_path / "lqr").exists()
