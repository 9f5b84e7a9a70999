"""The command line: JSON outputs against independent references, and the documented keys."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from fe_beam import cantilever_frequencies_hz

import mdfms_ctrl as mc
from mdfms_ctrl.cli import main

ROOT = Path(__file__).resolve().parents[1]


def _json(capsys, *argv):
    assert main(list(argv)) == 0
    return json.loads(capsys.readouterr().out)


def test_modes_json_matches_finite_elements_to_1e6(capsys, seed):
    out = _json(capsys, "modes", "--modes", "6", "--json")
    arm = seed.arm
    fe = cantilever_frequencies_hz(arm.length, arm.youngs_modulus * arm.second_moment,
                                   arm.density * arm.area, arm.tip_mass, count=6)
    freqs = np.array([row["freq_hz"] for row in out["arm_modes"]])
    np.testing.assert_allclose(freqs, fe, rtol=1e-6)
    assert [row["index"] for row in out["arm_modes"]] == [1, 2, 3, 4, 5, 6]
    assert len(out["plant_modes"]) == 6
    assert all(0 < row["damping_ratio"] < 0.02 for row in out["plant_modes"])


@pytest.mark.parametrize("n", [3, 4, 8])
def test_one_way_first_mode_within_0_01_percent(capsys, n):
    out = _json(capsys, "modes", "--modes", str(n), "--json", "--set", "model.coupling=one-way")
    exact = out["arm_modes"][0]["freq_hz"]
    assert abs(out["plant_modes"][0]["freq_hz"] / exact - 1) < 1e-4


def test_modes_text_output(capsys):
    assert main(["modes", "--modes", "2"]) == 0
    text = capsys.readouterr().out
    assert "lambda*L" in text and "2.3084801" in text


def test_plant_json_has_documented_keys(capsys, seed):
    out = _json(capsys, "plant", "--json", "--set", "model.modes=2")
    c = out["constants"]
    for key in ("shaft_inertia_kg_m2", "rated_torque_n_m", "rated_slip", "critical_slip",
                "drive_time_constant_s", "load_torque_n_m", "carried_mass_kg",
                "reflected_mass_kg"):
        assert key in c
    assert c["reflected_mass_kg"] == pytest.approx(c["shaft_inertia_kg_m2"] / 0.005**2)
    ss = out["state_space"]
    assert ss["inputs"] == ["supply_freq", "load_torque"]
    assert np.array(ss["A"]).shape == (6, 6)
    assert np.array(ss["D"]).shape == (6, 2)
    assert out["design"]["model"]["modes"] == 2


def test_plant_text_output(capsys):
    assert main(["plant", "--set", "model.modes=1"]) == 0
    text = capsys.readouterr().out
    assert "drive_time_constant_s" in text and "slider_pos" in text


@pytest.mark.slow  # the benchmarks themselves (about 30 s): with the heavier checks
def test_bench_json(capsys):
    out = _json(capsys, "bench", "--quick", "--json")
    names = {row["name"] for row in out["benchmarks"]}
    assert names == {"build_model_10_modes", "simulate_1s_1khz_6_modes",
                     "simulate_1s_1khz_6_modes_dq_flux", "simulate_1s_1khz_6_modes_dq_vf",
                     "closed_loop_zv_5s_6_modes", "closed_loop_zv_5s_6_modes_dq",
                     "design_mpc_bank", "design_mpc_replan", "design_robust_plan",
                     "design_mpc_plan_dq_vf", "mpc_step_median"}
    design = next(row for row in out["benchmarks"] if row["name"] == "design_mpc_bank")
    assert design["cold_s"] > 0 and design["warm_s"] > 0 and design["members"] == 3
    assert isinstance(design["meets_target_cold"], bool)
    for name in ("design_mpc_replan", "design_robust_plan",
                 "design_mpc_plan_dq_vf"):  # (times: no order asserted)
        row = next(row for row in out["benchmarks"] if row["name"] == name)
        assert row["warm_s"] > 0 and row["cold_s"] > 0
    mpc = next(row for row in out["benchmarks"] if row["name"] == "mpc_step_median")["details"]
    for key in ("mpc_median_s", "mpc_p99_s", "textbook_sparse_median_s", "cvxpy_median_s",
                "ratio_to_textbook_sparse", "ratio_to_cvxpy", "closed_loop_real_time_factor"):
        assert mpc[key] > 0
    for row in out["benchmarks"]:
        assert row["median_s"] > 0 and row["target_s"] > 0
    row = next(row for row in out["benchmarks"] if row["name"] == "mpc_step_median")
    # the MPC row's spread is its 99th percentile, under its own name (it was labelled p90_s)
    assert row["p99_s"] > 0 and "p90_s" not in row and "min_s" not in row


def test_move_json_metrics_series_and_band(capsys, tmp_path):
    csv, png = tmp_path / "run.csv", tmp_path / "run.png"
    out = _json(capsys, "move", "--controller", "zv", "--json", "--settling-band", "--csv", str(csv),
                "--plot", str(png))
    assert out["controller"] == "zv"
    m = out["metrics"]
    for key in ("move_time_s", "residual_vibration_m", "settling_time_s",
                "peak_tip_deflection_m", "peak_torque_n_m", "peak_slip_speed_rad_s",
                "frequency_limit_hits", "rate_limit_hits"):
        assert key in m
    assert m["residual_vibration_m"] <= 1e-4
    series = out["series"]
    t = np.array(series["t"])
    np.testing.assert_allclose(np.diff(t), 0.01, rtol=1e-9)  # the controller's sample time
    assert len(series["supply_freq_hz"]) == len(t) == len(series["tip_deflection_m"])
    band = out["settling_band"]
    assert band["first_mode_error_low"] < 0 < band["first_mode_error_high"]
    assert out["shaper"]["duration_s"] > 0
    data = np.loadtxt(csv, delimiter=",", skiprows=1)
    assert data.shape[1] == 13 and data.shape[0] > 100
    header = csv.read_text().splitlines()[0].split(",")
    assert header[-2:] == ["meas_slider_pos_m", "meas_root_strain_1"]  # what the controller saw
    import matplotlib.image as mpimg

    assert mpimg.imread(png).std() > 0.01


def test_move_plant_set_changes_only_the_plant(capsys):
    nominal = _json(capsys, "move", "--controller", "zv", "--json")
    assert "settling_band" not in nominal  # the band is a search of its own: --settling-band
    off = _json(capsys, "move", "--controller", "zv", "--json", "--plant-set",
                "arm.youngs_modulus=150e9")
    assert off["shaper"] == nominal["shaper"]  # the controller kept the design model
    assert off["metrics"]["residual_vibration_m"] > 10 * nominal["metrics"]["residual_vibration_m"]


def test_move_lqg_reports_poles_and_margins(capsys):
    out = _json(capsys, "move", "--controller", "lqg", "--json")
    assert out["sample_time_s"] == 0.005
    assert out["lqg"]["phase_margin_deg"] > 30
    assert all(np.hypot(*p) < 1 for p in out["lqg"]["regulator_poles"])


def test_move_with_a_delay_designs_the_lqg_for_it(capsys):
    """With ``--delay 1`` the LQG predicts across the delay (and sees the strain through the
    roll-off) and settles; told nothing (``--delay-untold``) the same loop does not."""
    told = _json(capsys, "move", "--controller", "lqg", "--delay", "1", "--json")
    assert told["metrics"]["settling_time_s"] is not None
    untold = _json(capsys, "move", "--controller", "lqg", "--delay", "1", "--delay-untold",
                   "--duration", "4", "--json")
    assert untold["metrics"]["settling_time_s"] is None


def test_move_mpc_with_a_small_bank_reports_what_it_identified(capsys):
    # plant arm 10 % low in frequency (E times 0.81): the supervisor passes to the -10 % member
    out = _json(capsys, "move", "--controller", "mpc-bank", "--model-bank=-0.1,0,0.1", "--json",
                "--plant-set", f"arm.youngs_modulus={197e9 * 0.81}")
    stats = out["controller_stats"]
    assert stats["model_bank"] == [-0.1, 0.0, 0.1]
    assert stats["identified_frequency_error"] == -0.1
    assert out["metrics"]["settling_time_s"] is not None
    assert out["plan"]["gap_to_rigid_s"] > 0


@pytest.mark.parametrize("argv", [
    ["move", "--controller", "mpc-bank", "--model-bank", "0.1,x"],
    ["move", "--controller", "mpc-bank", "--model-bank", "0.1,0.2"],
    ["move", "--controller", "mpc-bank", "--model-bank", "0,inf"],
    ["move", "--controller", "zv", "--ts", "-1"],
    ["move", "--controller", "zv", "--vmax", "nan"],
    ["move", "--controller", "zv", "--plant-set", "arm.youngs_modulus=197"],
    ["move", "--controller", "zz"],
    ["move", "--controller", "lqg", "--roll-off", "150"],
    ["move", "--controller", "lqg", "--roll-off", "-1"],
])
def test_move_bad_input_exits_2(capsys, argv):
    with pytest.raises(SystemExit) as exc:
        status = main(argv)
        raise SystemExit(status)
    assert exc.value.code == 2
    assert "Traceback" not in capsys.readouterr().err


COMMANDS = ["modes", "plant", "move", "cycle", "report", "paper", "bode", "sweep", "excite", "identify",
            "bench"]


@pytest.mark.parametrize("command", COMMANDS)
def test_every_command_help_has_a_description_and_its_defaults(command, capsys):
    from mdfms_ctrl.cli.parser import DESCRIPTIONS

    assert main([command, "--help"]) == 0
    text = " ".join(capsys.readouterr().out.split())
    assert " ".join(DESCRIPTIONS[command].split())[:60] in text
    if command in ("report", "sweep"):
        assert "(default: 2)" in text or "(default 2)" in text  # --workers
    if command == "sweep":
        assert "{move_time,residual_vibration" in text  # the metric's choices


def test_engineering_notation():
    from mdfms_ctrl.console import eng, unit_of_key

    assert eng(8.463953584225438e-06, "m") == "8.46 um"
    assert eng(197e9, "Pa") == "197 GPa"
    assert eng(1.5594, "s") == "1.559 s" and eng(0.0004, "s") == "400 us"
    assert eng(999.7e-6, "m") == "1 mm" and eng(None, "s") == "never"
    assert unit_of_key("peak_torque_n_m") == "N m" and unit_of_key("settling_time_s") == "s"


def test_move_text_is_rounded_with_units_and_json_keeps_precision(capsys):
    assert main(["move", "--controller", "zv"]) == 0
    text = capsys.readouterr().out
    assert "residual_vibration_m         8.67 um" in text
    out = _json(capsys, "move", "--controller", "zv", "--json")
    assert out["metrics"]["residual_vibration_m"] == pytest.approx(8.672178497e-06, rel=1e-9)


@pytest.mark.slow  # a three-mode plan of a 2.7 s move, twice
def test_move_designs_a_planned_controller_as_the_api_does(capsys):
    """On the 0.9 m aluminium arm, whose plan needs three modes (two leave 0.12 mm on the plant),
    ``move`` plans with the modes the API's controller takes: the same plan and settling (the
    command line once filled the spec itself, with the rule's two, and settled 0.37 s later)."""
    design = mc.load_design(ROOT / "designs" / "machines" / "aluminium-fine-lead.toml")
    spec = mc.MoveSpec.for_design(design)
    setup = mc.make_controller("mpc-plan", design, spec)
    api = mc.simulate_move(setup, design, spec).metrics.settling_time
    assert setup.spec.design_modes == 3
    out = _json(capsys, "move", "--design", str(ROOT / "designs" / "machines" /
                                                 "aluminium-fine-lead.toml"),
                "--controller", "mpc-plan", "--json")
    assert out["planned_duration_s"] == pytest.approx(setup.planned_duration, abs=1e-12)
    assert out["metrics"]["settling_time_s"] == pytest.approx(api, abs=1e-12)


def test_sweep_csv_has_units_and_says_why_a_point_has_no_value(tmp_path, capsys):
    out = tmp_path / "never"
    assert main(["sweep", "--controller", "unshaped", "--metric", "settling_time", "--param",
                 "arm.tip_mass=0.02:0.1:2", "--out", str(out)]) == 0
    assert "2 without a value" in capsys.readouterr().out
    lines = (tmp_path / "never.csv").read_text().splitlines()
    assert lines[0] == "arm.tip_mass_kg,settling_time_s,error_or_reason"
    assert lines[1].split(",")[1] == "never" and "never settled" in lines[1]


def test_progress_bars_only_on_a_terminal(monkeypatch, capsys):
    import sys

    from mdfms_ctrl.console import progress_bar

    assert progress_bar("x") is None  # pytest's stderr is not a terminal
    monkeypatch.setattr(sys.stderr, "isatty", lambda: True, raising=False)
    assert progress_bar("x", enabled=False) is None
    bar = progress_bar("bank")
    for done in range(1, 4):
        bar(done, 3)
    assert "bank" in capsys.readouterr().err


@pytest.mark.slow  # a subprocess's import and a move: 7 s
def test_a_closed_pipe_ends_quietly():
    import subprocess
    import sys

    proc = subprocess.run(f"{sys.executable} -m mdfms_ctrl plant | head -c 10", shell=True,
                          capture_output=True, text=True, timeout=120, check=False)
    assert proc.returncode == 0 and "Traceback" not in proc.stderr and "Error" not in proc.stderr


def test_band_defaults_to_the_designs_stated_uncertainty(seed):
    """The move's band (robust-plan's and the re-planner's; ``--band``, ``MoveSpec.robust_band``):
    as given, else the design's ``model.first_mode_uncertainty`` when above 0, else +/-30 %, the
    same from the command line and the API."""
    from mdfms_ctrl.control.spec import move_band

    assert seed.model.first_mode_uncertainty == 0.3
    narrow = seed.replace(**{"model.first_mode_uncertainty": 0.12})
    unstated = seed.replace(**{"model.first_mode_uncertainty": 0.0})
    spec = mc.MoveSpec()
    assert move_band(narrow, spec) == 0.12 and move_band(narrow, mc.MoveSpec(robust_band=0.2)) == 0.2
    assert move_band(unstated, spec) == 0.3 and move_band(seed, spec) == 0.3


def test_limits_gives_the_trapezoid_and_the_designs_move(capsys):
    """`limits` on a family member: its own move (its [move] section), the rigid minimum the
    trapezoid's closed form d/v + v/a, a vibration-free minimum no shorter, the tip bound from the
    arm's strength (the design states none); a move past the drive's speed is refused (status 2)."""
    design = "designs/machines/heavy-gripper.toml"
    out = _json(capsys, "limits", "--design", design, "--band", "0", "--json")
    assert (out["distance_m"], out["v_max_m_s"], out["a_max_m_s2"]) == (0.4, 0.3, 2.0)
    assert out["rigid_minimum_s"] == pytest.approx(0.4 / 0.3 + 0.3 / 2.0)
    assert out["rigid_minimum_s"] < out["vibration_free_minimum_s"] < out["rigid_minimum_s"] + 0.2
    assert out["robust_minimum_s"] is None and "strength" in out["tip_bound_source"]
    assert main(["limits", "--design", design, "--vmax", "5"]) == 2
    assert "allowed v_max <=" in capsys.readouterr().err
