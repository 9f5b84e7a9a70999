"""The drive train: motor constants by hand from the seed's data, and the torque laws' relations."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mdfms_ctrl import ParameterError
from mdfms_ctrl.model.drive import GRAVITY, drive_constants, electromagnetic_torque, torque_gradients


def test_constants_from_the_seed_data_by_hand(seed):
    c = drive_constants(seed, "one-way")
    # M_N = P_N / omega_N = 2200 W / (1430 * 2 pi / 60 rad/s)
    assert c.rated_torque == pytest.approx(2200 / (1430 * 2 * math.pi / 60), rel=1e-12)
    assert c.rated_torque == pytest.approx(9550 * 2.2 / 1430, rel=1e-4)  # the seed's formula
    assert c.rated_slip == pytest.approx(70 / 1500, rel=1e-12)
    assert c.critical_slip == pytest.approx(70 / 1500 * (1.8 + math.sqrt(1.8**2 - 1)), rel=1e-12)
    # Eq. 23: J_b = pi rho_b D^4 L_b / 32; Eq. 25: J_s = m_s D^2 / 4
    j_b = math.pi * 7850 * 0.01**4 * 0.8 / 32
    assert c.screw_inertia == pytest.approx(j_b, rel=1e-12)
    assert c.shaft_inertia == pytest.approx(0.0054 + j_b + 0.5 * 0.01**2 / 4, rel=1e-12)
    # Eq. 38: M_fz = (mu + mu0) m_s g D / (2 eta_t)
    assert c.load_torque == pytest.approx((0.004 + 0.001) * 0.5 * GRAVITY * 0.01 / 1.8, rel=1e-12)
    # MODEL_NOTES: the drive's mechanical time constant is a few milliseconds
    assert 1e-3 < c.drive_time_constant < 5e-3


def test_two_way_reflects_arm_and_end_effector(seed):
    one, two = drive_constants(seed, "one-way"), drive_constants(seed, "two-way")
    r = seed.screw.diameter / 2
    extra = seed.arm.mass + seed.arm.tip_mass
    assert two.shaft_inertia - one.shaft_inertia == pytest.approx(extra * r * r, rel=1e-12)
    assert two.load_torque / one.load_torque == pytest.approx((0.5 + extra) / 0.5, rel=1e-12)


def test_lead_transmission(seed):
    design = seed.replace(**{"screw.transmission": "lead", "screw.lead": 0.01})
    c = drive_constants(design, "one-way")
    assert c.transmission_ratio == pytest.approx(0.01 / (2 * math.pi), rel=1e-15)
    r = 0.01 / (2 * math.pi)
    expected = (0.004 * 0.5 * GRAVITY * r + 0.001 * 0.5 * GRAVITY * 0.005) / 0.9
    assert c.load_torque == pytest.approx(expected, rel=1e-12)


def test_kloss_curve_passes_rated_point_and_breakdown(seed):
    # Eq. 34 is what makes the Kloss curve pass (s_N, M_N): an independent consequence
    c = drive_constants(seed)
    f = seed.motor.rated_frequency
    rated_speed = seed.motor.rated_speed_rpm * 2 * math.pi / 60
    assert electromagnetic_torque("kloss", c, f, rated_speed) == pytest.approx(c.rated_torque,
                                                                               rel=1e-12)
    speeds = np.linspace(0, c.synchronous_speed, 200001)
    torque = electromagnetic_torque("kloss", c, f, speeds)
    k = np.argmax(torque)
    assert torque[k] == pytest.approx(c.breakdown_torque, rel=1e-9)
    assert 1 - speeds[k] / c.synchronous_speed == pytest.approx(c.critical_slip, abs=1e-5)


def test_laws_agree_at_small_slip_and_seed_equals_vf_at_rated_frequency(seed):
    c = drive_constants(seed)
    f = seed.motor.rated_frequency
    w = c.synchronous_speed * (1 - 1e-6)
    vf, seed_law, kloss = (electromagnetic_torque(law, c, f, w) for law in ("vf", "seed", "kloss"))
    assert seed_law == pytest.approx(vf, rel=1e-12)
    assert kloss == pytest.approx(vf, rel=1e-9)
    # at 25 Hz the seed law's speed gradient doubles (1/f1), the V/f law's does not
    _, g_seed = torque_gradients("seed", c, 25.0, 0.0)
    _, g_vf = torque_gradients("vf", c, 25.0, 0.0)
    assert g_seed / g_vf == pytest.approx(2.0, rel=1e-12)


def test_linear_laws_overstate_starting_torque_many_times(seed):
    c = drive_constants(seed)
    start_linear = electromagnetic_torque("seed", c, 50.0, 0.0)
    start_kloss = electromagnetic_torque("kloss", c, 50.0, 0.0)
    assert start_linear == pytest.approx(2 * c.breakdown_torque / c.critical_slip, rel=1e-12)
    assert start_linear / start_kloss > 10


@pytest.mark.parametrize("law", ["vf", "kloss", "seed"])
def test_gradients_match_finite_differences(seed, law):
    c = drive_constants(seed)
    f, w = 12.0, 30.0
    d_f, d_w = torque_gradients(law, c, f, w)
    h = 1e-6

    def torque(freq, speed):
        return electromagnetic_torque(law, c, freq, speed)

    fd_f = (torque(f + h, w) - torque(f - h, w)) / 2 / h
    fd_w = (torque(f, w + h) - torque(f, w - h)) / 2 / h
    assert d_f == pytest.approx(fd_f, rel=1e-6)
    assert d_w == pytest.approx(fd_w, rel=1e-6)


def test_seed_law_refuses_zero_frequency(seed):
    c = drive_constants(seed)
    with pytest.raises(ParameterError, match="supply_freq = 0 Hz"):
        electromagnetic_torque("seed", c, 0.0, 0.0)
    with pytest.raises(ParameterError, match="torque_law"):
        electromagnetic_torque("dc", c, 1.0, 0.0)
