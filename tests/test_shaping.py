"""Input shapers against the closed-form residual vibration, a simulated oscillator, and the
published insensitivity widths."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import signal

import mdfms_ctrl as mc
from mdfms_ctrl import ParameterError
from mdfms_ctrl.control.moves import s_curve_move, trapezoidal_move
from mdfms_ctrl.control.planner import rigid_minimum_time
from mdfms_ctrl.control.shaping import (
    SHAPER_KINDS,
    design_shaper,
    insensitivity_width,
    residual_vibration,
    shape_move,
    single_mode_shaper,
    tolerance_for_settling,
)
from mdfms_ctrl.model.parameters import design_from_mapping, design_to_mapping

# Singer and Seering 1990; Singhose, Seering and Singer 1994; Singhose et al. 1997:
# width of the normalised-frequency band with residual vibration <= 5 %, undamped
PUBLISHED_WIDTHS = {"zv": 0.064, "zvd": 0.29, "ei": 0.40, "ei2": 0.72, "ei3": 0.96}


@pytest.mark.parametrize(("kind", "width"), PUBLISHED_WIDTHS.items())
def test_published_insensitivity_widths(kind, width):
    shaper = single_mode_shaper(kind, 1.0, 0.0, tolerance=0.05)
    assert insensitivity_width(shaper, 1.0, 0.0) == pytest.approx(width, abs=0.01)


@pytest.mark.parametrize("kind", SHAPER_KINDS)
@pytest.mark.parametrize("damping", [0.0, 0.01, 0.1])
def test_design_frequency_residual(kind, damping):
    shaper = single_mode_shaper(kind, 2.3, damping, tolerance=0.05)
    assert shaper.amplitudes.sum() == pytest.approx(1.0, abs=1e-12)
    assert np.all(np.diff(shaper.times) > 0) and shaper.times[0] == 0
    v = float(residual_vibration(shaper, 2.3, damping))
    if kind in ("ei", "ei3"):  # a hump of height V at the design frequency
        assert v == pytest.approx(0.05, abs=1e-9)
    else:  # ZV family, and the two-hump EI's zero between its humps
        assert v < 1e-12
    if kind.startswith("ei") and damping == 0:
        # inside the insensitive band around the design frequency the humps reach exactly V
        ratios = np.linspace(0.3, 1.7, 28001)
        humps = residual_vibration(shaper, 2.3 * ratios, damping)
        ok = humps <= 0.05 * (1 + 1e-6)
        centre = int(np.argmin(np.abs(ratios - 1)))
        lo, hi = centre, centre
        while ok[lo - 1]:
            lo -= 1
        while ok[hi + 1]:
            hi += 1
        assert humps[lo:hi + 1].max() == pytest.approx(0.05, abs=1e-4)


def _simulated_residual(shaper, freq_hz, damping, dt=1e-4):
    """Residual amplitude of a damped oscillator hit by the impulse sequence, by simulation."""
    w = 2 * np.pi * freq_hz
    sys = signal.StateSpace([[0, 1], [-w * w, -2 * damping * w]], [[0], [1]], [[1, 0]], [[0]])
    sysd = sys.to_discrete(dt)
    n = int((shaper.duration + 3 / freq_hz) / dt) + 1
    x = np.zeros(2)
    amp_at = {round(t / dt): a for t, a in zip(shaper.times, shaper.amplitudes, strict=True)}
    positions = []
    for k in range(n):
        x = x + np.array([0.0, amp_at.get(k, 0.0)])  # a velocity impulse
        positions.append(x[0])
        x = sysd.A @ x
    after = np.array(positions)[int(shaper.duration / dt) + 1:]
    # amplitude of the decaying free vibration, brought back to the time of the last impulse
    wd = w * np.sqrt(1 - damping**2)
    t = np.arange(len(after)) * dt
    envelope = np.abs(after) * np.exp(damping * w * t)
    return envelope.max() * wd


@pytest.mark.parametrize("kind", ["zv", "zvd", "ei", "ei2"])
@pytest.mark.parametrize("ratio", [0.8, 1.1, 1.3])
def test_residual_formula_matches_simulated_oscillator(kind, ratio):
    shaper = single_mode_shaper(kind, 2.0, 0.02)
    freq = 2.0 * ratio
    # simulation hits at the grid: keep the impulse times on it
    shaper = shaper.aligned(1e-4)
    assert _simulated_residual(shaper, freq, 0.02) == pytest.approx(
        float(residual_vibration(shaper, freq, 0.02)), rel=2e-3, abs=1e-5)


def test_zvd_is_flat_at_design_frequency():
    shaper = single_mode_shaper("zvd", 1.0, 0.05)
    h = 1e-4
    slope = (residual_vibration(shaper, 1 + h, 0.05) - residual_vibration(shaper, 1 - h, 0.05)) / 2 / h
    assert abs(slope) < 1e-3


def test_multi_mode_shaper_cancels_every_mode():
    modes = [(2.3, 0.01), (14.65, 0.01)]
    shaper = design_shaper("zv", modes)
    assert len(shaper.amplitudes) == 4
    assert shaper.duration == pytest.approx(0.5 / (2.3 * np.sqrt(1 - 1e-4))
                                            + 0.5 / (14.65 * np.sqrt(1 - 1e-4)))
    for f, z in modes:
        assert float(residual_vibration(shaper, f, z)) < 1e-12


def test_sample_aligned_shaper():
    shaper = design_shaper("zvd", [(2.3, 0.01), (14.65, 0.01)], dt=0.01)
    steps = shaper.times / 0.01
    np.testing.assert_allclose(steps, np.round(steps), atol=1e-9)
    assert shaper.amplitudes.sum() == pytest.approx(1.0)
    assert float(residual_vibration(shaper, 2.3, 0.01)) < 0.01
    assert float(residual_vibration(shaper, 14.65, 0.01)) < 0.05


def test_ei_tolerance_from_settling():
    assert tolerance_for_settling(1e-4, 6.7e-3) == pytest.approx(1e-4 / 6.7e-3)
    assert tolerance_for_settling(1e-4, 1e-5) == 0.25
    with pytest.raises(ParameterError):
        tolerance_for_settling(0.0, 1e-3)


def test_shaped_move_keeps_distance_and_limits():
    move = trapezoidal_move(0.2, 0.15, 2.0)
    shaped = shape_move(move, design_shaper("zv", [(2.3, 0.01)]))
    t = np.linspace(-0.1, shaped.duration + 0.1, 20001)
    assert shaped.position(t[-1]) == pytest.approx(0.2)
    assert np.max(np.abs(shaped.velocity(t))) <= 0.15 + 1e-12
    assert np.max(np.abs(shaped.acceleration(t))) <= 2.0 + 1e-12
    assert shaped.duration == pytest.approx(move.duration + 0.5 / (2.3 * np.sqrt(1 - 1e-4)))


def test_trapezoid_and_s_curve_profiles():
    move = trapezoidal_move(0.2, 0.15, 2.0)
    assert move.duration == pytest.approx(0.2 / 0.15 + 0.15 / 2.0)
    t = np.linspace(0, move.duration, 200001)
    np.testing.assert_allclose(np.gradient(move.position(t), t), move.velocity(t), atol=1e-3)
    short = trapezoidal_move(0.001, 0.15, 2.0)  # triangular
    assert short.duration == pytest.approx(2 * np.sqrt(0.001 / 2.0))
    s = s_curve_move(0.2, 0.15, 2.0, 40.0)
    ts = np.linspace(0, s.duration, 200001)
    jerk = np.gradient(s.acceleration(ts), ts)
    assert np.max(np.abs(jerk)) <= 40.0 * 1.01
    assert s.position(s.duration) == pytest.approx(0.2, abs=1e-9)
    np.testing.assert_allclose(np.gradient(s.position(ts), ts), s.velocity(ts), atol=1e-4)
    assert s.duration == pytest.approx(move.duration + 2.0 / 40.0)


def test_bad_shaper_inputs():
    with pytest.raises(ParameterError, match="shaper"):
        single_mode_shaper("zz", 1.0)
    with pytest.raises(ParameterError, match="frequency"):
        single_mode_shaper("zv", -1.0)
    with pytest.raises(ParameterError, match="tolerance"):
        single_mode_shaper("ei", 1.0, tolerance=1.5)


def _heavy_tipped_short_arm(seed):
    """A 0.34 m steel strip 1.3 mm thick under a 0.55 kg end effector (first mode 1.78 Hz), its
    move exciting it 198 tolerances quasi-statically (a draw of the machine family's ranges)."""
    data = design_to_mapping(seed)
    data["arm"].pop("max_tip_deflection")
    data["arm"].update(length=0.3393, width=0.02503, thickness=0.0013086, youngs_modulus=200e9,
                       tip_mass=0.5548)
    data["slider"]["mass"] = 1.798
    data["screw"].update(length=0.6196, transmission="lead", lead=0.01819)
    data["motor"].update(rated_power=3502.6, rated_speed_rpm=1395.1, overload_factor=1.859,
                         rotor_inertia=0.0085973)
    data["model"]["damping_ratio"] = 0.0199
    data["move"] = {"distance": 0.4196, "v_max": 0.331, "a_max": 2.419}
    return design_from_mapping(data)


def test_shapers_settle_on_a_strongly_excited_arm_as_their_duration_says(seed):
    """ZV and ZVD settle within their shaper's duration (and a sample) of the unshaped move on an
    arm excited 198 tolerances: ZV only with the arm's converged first mode (designed on the
    two-mode model's, 0.2 % stiff, it left 0.11 mm), ZVD only with the drive's slew in its
    command (stepped by sample means, the drive ramping each step, it left 0.11 mm)."""
    design = _heavy_tipped_short_arm(seed)
    spec = mc.MoveSpec.for_design(design)
    rigid = rigid_minimum_time(spec.distance, spec.v_max, spec.a_max)
    for name in ("zv", "zvd"):
        setup = mc.make_controller(name, design, spec)
        settling = mc.simulate_move(setup, design, spec).metrics.settling_time
        assert settling is not None, name
        assert settling <= rigid + setup.shaper.duration + setup.spec.dt + 1e-9, (name, settling)

