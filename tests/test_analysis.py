"""Frequency analysis and the seed reproduction: numbers of what the figures show, against
independent references (modal frequencies, static cantilever formulas) and stored values."""

from __future__ import annotations

import json
from pathlib import Path

import control as ct
import numpy as np
import pytest

import mdfms_ctrl as mc
from mdfms_ctrl import build_model, coupled_modes, exact_frequencies_hz
from mdfms_ctrl.cli import main
from mdfms_ctrl.model.analysis import (
    PATHS,
    base_excitation_model,
    bode_summary,
    find_peaks,
    frequency_values,
    path_system,
)
from mdfms_ctrl.studies.paper import check_claims, ideal_velocity, run_study, spectrum

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def model(seed):
    return build_model(seed)


def test_first_resonance_is_the_first_coupled_mode(model):
    peaks, _ = find_peaks(path_system(model, "supply_freq", "tip_deflection"))
    first_mode = coupled_modes(model)[0][0]
    assert peaks[0].freq_hz == pytest.approx(first_mode, rel=1e-4)  # damped peak: w (1 - zeta^2)


def test_every_resonance_is_a_coupled_mode(model):
    modes = [f for f, _ in coupled_modes(model)]
    peaks, zeros = find_peaks(path_system(model, "supply_freq", "tip_deflection"))
    assert len(peaks) == len(modes)
    for p, f in zip(peaks, modes, strict=True):
        assert p.freq_hz == pytest.approx(f, rel=3e-3)  # a nearby zero shifts a peak a little
    # anti-resonances interlace the resonances above the first
    assert all(z.freq_hz > peaks[0].freq_hz for z in zeros)


def test_base_excitation_static_gain_is_the_cantilever(seed):
    arm = seed.arm
    sys = base_excitation_model(build_model(seed, modes=12, coupling="one-way"))
    ei = arm.youngs_modulus * arm.second_moment
    expected = -(arm.density * arm.area * arm.length**4 / (8 * ei)
                 + arm.tip_mass * arm.length**3 / (3 * ei))
    assert np.real(sys["tip_deflection", "slider_accel"](0)) == pytest.approx(expected, rel=1e-5)


def test_one_way_and_two_way_differ_only_slightly_for_a_stiff_drive(seed):
    two = bode_summary(build_model(seed, coupling="two-way"))
    one = bode_summary(build_model(seed, coupling="one-way"))
    assert set(two) == {f"{s}->{t}" for s, t in PATHS}
    f2 = two["supply_freq->tip_deflection"]["resonances"][0]["freq_hz"]
    f1 = one["supply_freq->tip_deflection"]["resonances"][0]["freq_hz"]
    assert f2 == pytest.approx(f1, rel=1e-4) and f2 != f1


def test_bode_json_first_resonance_within_0_1_percent_of_modes(capsys):
    assert main(["bode", "--json"]) == 0
    bode = json.loads(capsys.readouterr().out)
    assert main(["modes", "--json"]) == 0
    modes = json.loads(capsys.readouterr().out)
    first = bode["paths"]["supply_freq->tip_deflection"]["resonances"][0]["freq_hz"]
    assert abs(first / modes["plant_modes"][0]["freq_hz"] - 1) < 1e-3


def test_fft_peak_is_the_modal_frequency_within_one_bin(seed):
    t = np.arange(0, 2.0 + 1e-9, 1e-3)
    s = ideal_velocity(seed, 0.05, t)
    f, amp, width = spectrum(t, s.tip)
    peak = f[np.argmax(amp * (f > 0.5))]
    assert abs(peak - exact_frequencies_hz(seed.arm, 1)[0]) <= width


@pytest.fixture(scope="module")
def claims(seed):
    return {row["figure"]: row for row in check_claims(run_study(seed))}


def test_trends_against_young_modulus_and_tip_mass(seed, claims):
    e = claims["fig8"]["numbers"]["corrected"]
    assert np.all(np.diff(e["coupled_peak_mm"]) < 0) and np.all(np.diff(e["frequency_hz"]) > 0)
    # the frequency goes with sqrt(E): compare with the exact frequency equation within a bin
    for modulus, freq in zip(e["values"], e["frequency_hz"], strict=True):
        exact = exact_frequencies_hz(seed.replace(**{"arm.youngs_modulus": modulus}).arm, 1)[0]
        assert abs(freq - exact) < 0.07
    m = claims["fig9"]["numbers"]["seed"]
    assert np.all(np.diff(m["coupled_peak_mm"]) > 0) and np.all(np.diff(m["frequency_hz"]) < 0)


def test_ideal_against_coupled_as_computed(claims):
    # stored numbers (mm): the motor's start is fast against the arm's period, so coupled ~ ideal
    stored = {"seed": (5.4723, 5.4723), "corrected": (5.2703, 5.2574)}
    for config, (ideal, coupled) in stored.items():
        n = claims["fig2a"]["numbers"][config]
        assert n["ideal_peak_mm"] == pytest.approx(ideal, abs=2e-3)
        assert n["coupled_peak_mm"] == pytest.approx(coupled, abs=2e-3)
    assert claims["fig2a"]["verdict"] == "does not hold"
    assert claims["fig3"]["verdict"] == "holds"


def test_supply_frequency_start(claims):
    seed_rise = claims["fig6"]["numbers"]["seed"]["rise_time_90_s"]
    kloss_rise = claims["fig6"]["numbers"]["corrected"]["rise_time_90_s"]
    assert np.all(np.diff(seed_rise) > 0) and max(seed_rise) < 0.01  # Eq. 41: alpha ~ 1/f1
    assert min(kloss_rise) > 3 * max(seed_rise)  # the full torque curve starts far slower


def test_paper_command_writes_figures_csvs_and_claims(tmp_path, capsys):
    assert main(["paper", "--out", str(tmp_path), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    import matplotlib.image as mpimg

    for k in range(2, 10):
        assert mpimg.imread(tmp_path / f"fig{k}.png").std() > 0.01
        data = np.loadtxt(tmp_path / f"fig{k}.csv", delimiter=",", skiprows=1)
        assert data.shape[0] >= 3
    claims = json.loads((tmp_path / "claims.json").read_text())
    assert len(claims) == 9 == len(out["claims"])
    for row in claims:
        assert row["verdict"] in ("holds", "does not hold", "depends")
        assert row["numbers"]["seed"] and row["numbers"]["corrected"]
        assert row["assumption"]
    assert "| claim |" in (tmp_path / "claims.md").read_text()


@pytest.mark.parametrize("design_file", ["seed.toml", "machines/undamped-seed-drive.toml",
                                         "machines/short-aluminium.toml"])
def test_the_modal_frequency_response_is_python_controls(design_file):
    """frequency_values (the modal residues) against python-control's own evaluation, every path
    of both couplings, 0.1 to 300 Hz: 1e-6 relative (an undamped arm's poles included)."""
    design = mc.load_design(ROOT / "designs" / design_file)
    w = 2 * np.pi * np.logspace(-1, np.log10(300), 600)
    for coupling in ("one-way", "two-way"):
        model = mc.build_model(design, coupling=coupling)
        for source, sink in PATHS:
            sys = path_system(model, source, sink)
            reference = np.asarray(ct.frequency_response(sys, w).complex).ravel()
            np.testing.assert_allclose(frequency_values(sys, w), reference, rtol=1e-6, atol=0)
