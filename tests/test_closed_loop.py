"""The closed-loop simulation API: metrics definitions, sensors, drive limits, reproducibility,
and the input-shaping results asked for on the seed plant (6-mode nonlinear plant)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mdfms_ctrl import (
    FeedforwardController,
    MoveSpec,
    ParameterError,
    Sensors,
    SolverError,
    build_model,
    make_controller,
    run_closed_loop,
    scale_first_mode,
    simulate_move,
)
from mdfms_ctrl.model.metrics import first_time_staying, move_metrics


def test_first_time_staying_definition():
    t = np.arange(10.0)
    ok = np.array([0, 1, 1, 0, 1, 1, 1, 1, 1, 1], dtype=bool)
    assert first_time_staying(t, ok) == 4.0
    assert first_time_staying(t, np.ones(10, bool)) == 0.0
    ok[-1] = False
    assert first_time_staying(t, ok) is None


def test_move_metrics_on_synthetic_series():
    t = np.arange(0, 6, 1e-3)
    pos = np.where(t < 1, 0.2 * t, 0.2)
    vel = np.where(t < 1, 0.2, 0.0)
    tip = np.where(t < 1, 0.0, 1e-3 * np.exp(-(t - 1)) * np.cos(20 * t))
    m = move_metrics(t, pos, vel, tip, np.ones_like(t), 2 * np.ones_like(t), target=0.2,
                     critical_slip_speed=4.0)
    assert m.move_time == pytest.approx(1.0, abs=1e-3)
    assert m.residual_vibration == pytest.approx(np.abs(tip[t >= 1]).max())
    # |tip| < 0.1 mm once 1e-3 e^-(t-1) < 1e-4: t > 1 + ln 10 (at the latest)
    assert 1.0 < m.settling_time <= 1 + math.log(10) + 1e-3
    assert m.peak_slip_ratio == pytest.approx(0.5)
    short = move_metrics(t[t < 3], pos[t < 3], vel[t < 3], tip[t < 3], np.ones(3000),
                         np.ones(3000), target=0.2, critical_slip_speed=1.0)
    assert short.settling_time is None  # the run must last 2 s beyond it
    assert not short.residual_window_complete


@pytest.fixture(scope="module")
def spec():
    return MoveSpec()  # 0.2 m, 0.15 m/s, 2 m/s^2, 10 ms, 2 design modes, 6 plant modes


@pytest.fixture(scope="module")
def runs(seed, spec):
    out = {}
    for name in ("unshaped", "zv", "zvd"):
        setup = make_controller(name, seed, spec)
        out[name] = (setup, simulate_move(setup, seed, spec))
    return out


def test_unshaped_move_follows_reference(runs):
    setup, result = runs["unshaped"]
    m = result.metrics
    assert abs(m.final_position_error) < 1e-5  # slip compensation: the slider arrives
    assert m.move_time == pytest.approx(setup.planned_duration, abs=0.02)
    assert m.residual_vibration > 1e-3  # and the arm rings: the problem to solve
    assert m.settling_time is None


def test_zv_meets_the_issue(runs):
    _, unshaped = runs["unshaped"]
    setup, zv = runs["zv"]
    assert zv.metrics.residual_vibration <= 1e-4
    # the shaper's duration: half a damped period of each shaped mode
    assert zv.metrics.settling_time <= (unshaped.metrics.move_time + setup.shaper.duration + 0.02)


def test_zv_and_zvd_do_not_settle_30_percent_off(seed, spec, runs):
    for name in ("zv", "zvd"):
        setup = runs[name][0]
        for error in (-0.3, 0.3):
            result = simulate_move(setup, scale_first_mode(seed, error), spec)
            assert result.metrics.settling_time is None, (name, error)


def test_runs_are_reproducible_and_noise_is_seeded(seed, spec):
    setup = make_controller("lqg", seed, MoveSpec(dt=0.005))
    a = simulate_move(setup, seed, spec, sensors=Sensors(seed=3), duration=2.5)
    b = simulate_move(setup, seed, spec, sensors=Sensors(seed=3), duration=2.5)
    c = simulate_move(setup, seed, spec, sensors=Sensors(seed=4), duration=2.5)
    np.testing.assert_array_equal(a.series["supply_freq"], b.series["supply_freq"])
    assert not np.array_equal(a.series["supply_freq"], c.series["supply_freq"])


def test_drive_limits_are_enforced_and_counted(seed, spec):
    plant = build_model(seed.replace(**{"drive.max_frequency": 6.0,
                                        "drive.max_frequency_rate": 100.0}),
                        modes=4, coupling="two-way", torque_law="kloss")
    setup = make_controller("unshaped", seed, spec)
    result = run_closed_loop(plant, setup.controller, target=0.2, duration=2.5)
    f = result.series["supply_freq"]
    assert np.max(np.abs(f)) <= 6.0 + 1e-12
    assert np.max(np.abs(np.diff(f))) <= 100.0 * 1e-3 * (1 + 1e-9)
    assert result.frequency_limit_hits > 0 and result.rate_limit_hits > 0


class _Probe(FeedforwardController):
    """A constant command that records what it measures."""

    def __init__(self, command, samples):
        super().__init__(np.full(samples, command), 0.01)
        self.seen = []

    def step(self, t, measurement):
        self.seen.append(measurement)
        return super().step(t, measurement)


def test_encoder_quantises_the_position(seed):
    plant = build_model(seed, modes=2, coupling="two-way", torque_law="kloss")
    probe = _Probe(3.0, 30)
    run_closed_loop(plant, probe, target=0.0, duration=0.3, sensors=Sensors(encoder_counts=1000))
    seen = [m.slider_pos for m in probe.seen]
    step = 2 * math.pi * plant.ratio / 1000
    counts = np.array(seen) / step
    np.testing.assert_allclose(counts, np.round(counts), atol=1e-9)
    assert len(set(seen)) > 3


def test_non_finite_command_is_refused(seed):
    plant = build_model(seed, modes=2, coupling="two-way", torque_law="kloss")
    with pytest.raises(SolverError, match="non-finite"):
        run_closed_loop(plant, _NaN(), target=0,
                        duration=0.1)


class _NaN:
    dt = 0.01

    def reset(self):
        pass

    def step(self, t, measurement):
        return float("nan")

    def stats(self):
        return {}


def test_accelerometer_reads_the_tip(seed):
    plant = build_model(seed, modes=2, coupling="two-way", torque_law="kloss")
    probe = _Probe(4.0, 50)
    run_closed_loop(plant, probe, target=0.0, duration=0.5,
                    sensors=Sensors(accelerometer=True, accel_noise=0.0))
    seen = [m.tip_accel for m in probe.seen]
    assert all(a is not None and math.isfinite(a) for a in seen)
    assert max(abs(a) for a in seen) > 0.1


def test_a_payload_picked_at_the_start_is_the_plant_with_that_tip_mass(seed):
    # two formulations of one plant: the change at t = 0 against the design with that tip mass
    spec = MoveSpec()
    setup = make_controller("zv", seed, spec)
    changed = simulate_move(setup, seed, spec, payload_change=(0.0, 0.15))
    direct = simulate_move(setup, seed.replace(**{"arm.tip_mass": 0.15}), spec)
    np.testing.assert_allclose(changed.series["tip_deflection"], direct.series["tip_deflection"],
                               rtol=0, atol=1e-15)


def test_a_payload_picked_during_the_move_keeps_the_arm_where_it_was(seed):
    spec = MoveSpec()
    setup = make_controller("unshaped", seed, spec)
    plain = simulate_move(setup, seed, spec)
    picked = simulate_move(setup, seed, spec, payload_change=(0.5, 0.15))
    t, tip = picked.series["t"], picked.series["tip_deflection"]
    j = int(np.searchsorted(t, 0.5))
    np.testing.assert_allclose(tip[:j], plain.series["tip_deflection"][:j], rtol=0, atol=1e-15)
    # the deflection carries over the switch (projection, not a jump): its step at the switch is
    # no larger than one step of the motion either side of it
    steps = np.abs(np.diff(tip[j - 3:j + 3]))
    assert steps[2] <= 3 * max(steps[0], steps[-1]) + 1e-9
    assert np.max(np.abs(tip[j + 10:] - plain.series["tip_deflection"][j + 10:])) > 1e-4


def test_a_computation_delay_shifts_the_command_by_whole_samples(seed):
    spec = MoveSpec()
    setup = make_controller("zv", seed, spec)
    prompt = simulate_move(setup, seed, spec)
    late = simulate_move(setup, seed, spec, delay_samples=2)
    np.testing.assert_allclose(late.sampled["command"][3:], prompt.sampled["command"][1:-2])
    with pytest.raises(ParameterError, match="delay_samples"):
        simulate_move(setup, seed, spec, delay_samples=-1)
