"""Identification from records: the record format and its refusals, the excitation test, and the
grey-box fit checked on rigs hidden from it (records simulated on the 6-mode nonlinear Kloss plant
with the default sensor noise, the rig's parameters known only to the test).

The rigs are none of the fit's grid points: first-mode errors, tip masses, damping ratios and gauge
gains drawn off any round value, with a different noise seed each.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

import mdfms_ctrl as mc
from mdfms_ctrl.cli import main
from mdfms_ctrl.rig.excitation import excitation_test, run_test
from mdfms_ctrl.rig.identification import identify
from mdfms_ctrl.rig.records import Record, read_record, record_from_result, write_record

#: (first-mode frequency error, tip mass kg, damping ratio, gauge gain), hidden from the fit
RIGS = [(-0.27, 0.031, 0.0062, 0.92), (-0.12, 0.118, 0.021, -1.07), (0.043, 0.022, 0.012, 1.05),
        (0.17, 0.147, 0.028, 0.95), (0.29, 0.067, 0.0089, -0.9), (-0.053, 0.093, 0.015, 1.1)]


def _rig(seed: mc.Design, error: float, tip: float, zeta: float) -> mc.Design:
    return mc.scale_first_mode(seed, error).replace(**{"arm.tip_mass": tip,
                                                       "model.damping_ratio": zeta})


def _true_modes(rig: mc.Design) -> list[tuple[float, float]]:
    return mc.coupled_modes(mc.build_model(rig, modes=6, torque_law="vf"), 0.0)


@pytest.fixture(scope="module")
def test_command(seed):
    return excitation_test(seed)


FAST_RIGS = (0, 4)
"""The band's two ends (-27 % and +29 %), checked in the main suite; the four rigs between them with
the slow checks (9 s each)."""


@pytest.fixture(scope="module", ids=[f"rig{i + 1}" for i in range(len(RIGS))],
                params=[i if i in FAST_RIGS else pytest.param(i, marks=pytest.mark.slow)
                        for i in range(len(RIGS))])
def identified(request, seed, test_command):
    error, tip, zeta, gain = RIGS[request.param]
    rig = _rig(seed, error, tip, zeta)
    result = run_test(rig, test_command.command, test_command.dt,
                      sensors=mc.Sensors(strain_gain=gain, seed=10 + request.param))
    return rig, RIGS[request.param], identify(record_from_result(result), seed)


def test_excitation_test_is_safe_and_covers_three_modes(seed, test_command):
    summary = test_command.as_json()
    assert summary["duration_s"] <= 60
    low, high = summary["predicted_stroke_m"]
    assert low > -1e-3 and high < seed.screw.length - 0.1  # inside the stroke with a margin
    assert abs(summary["predicted_final_position_m"]) < 1e-4  # back where it began
    assert summary["predicted_peak_tip_m"] < 10e-3
    assert summary["peak_command_hz"] <= seed.drive.max_frequency
    assert summary["peak_command_rate_hz_s"] <= seed.drive.max_frequency_rate
    modes = _true_modes(seed)
    for (f, _z), (lo, hi) in zip(modes[:3], test_command.bands_hz, strict=True):
        assert lo <= 0.6 * f * 1.0001 and hi >= 1.4 * f * 0.9999
    assert test_command.command[-1] == 0.0


@pytest.mark.parametrize("error", [-0.38, 0.38])
def test_excitation_keeps_the_tip_bound_on_rigs_far_off_the_design(seed, test_command, error):
    rig = _rig(seed, error, 0.02, 0.005)  # a soft or stiff rig, damped less than the design
    result = run_test(rig, test_command.command, test_command.dt)
    assert np.max(np.abs(result.series["tip_deflection"])) < 10e-3
    assert abs(result.series["slider_pos"][-1]) < 1e-3


def test_hidden_rig_is_identified_within_the_issue_tolerances(identified):
    rig, (_error, tip, zeta, gain), result = identified
    est = result.estimates
    assert abs(est["arm.youngs_modulus"] / rig.arm.youngs_modulus - 1) < 0.02
    assert abs(est["arm.tip_mass"] / tip - 1) < 0.04
    assert abs(est["model.mode_damping[0]"] / zeta - 1) < 0.15
    assert abs(est["model.mode_damping[1]"] / zeta - 1) < 0.15
    for row, (f, _z) in zip(result.modes[:2], _true_modes(rig), strict=False):
        assert abs(row["identified_freq_hz"] / f - 1) < 0.002
    assert abs(est["gauge.strain_gain"] / gain - 1) < 0.05


def test_every_true_value_is_inside_its_95_percent_interval(identified):
    rig, (_error, tip, zeta, gain), result = identified
    truth = {"arm.youngs_modulus": rig.arm.youngs_modulus, "arm.tip_mass": tip,
             "model.mode_damping[0]": zeta, "model.mode_damping[1]": zeta,
             "model.mode_damping[2]": zeta, "gauge.strain_gain": gain}
    for key, (low, high) in result.intervals.items():
        assert low <= truth[key] <= high, (key, low, truth[key], high)
    for row, (f, _z) in zip(result.modes[:2], _true_modes(rig), strict=False):
        low, high = row["freq_interval_hz"]
        assert low <= f <= high
    assert not result.not_separable and not result.held


def test_an_ordinary_move_tells_the_first_mode_and_says_e_and_tip_mass_trade_off(seed):
    rig = _rig(seed, 0.11, 0.083, 0.013)
    forward = mc.make_controller("zv", seed, mc.MoveSpec(distance=0.2)).controller.command
    back = mc.make_controller("zv", seed, mc.MoveSpec(distance=-0.2)).controller.command
    dt = 0.01
    command = np.concatenate([forward, np.zeros(300), back, np.zeros(300)])
    record = record_from_result(run_test(rig, command, dt, sensors=mc.Sensors(seed=4)))
    result = identify(record, seed)
    f1, z1 = _true_modes(rig)[0]
    assert abs(result.modes[0]["identified_freq_hz"] / f1 - 1) < 0.003
    assert abs(result.estimates["model.mode_damping[0]"] / z1 - 1) < 0.25
    assert any("arm.youngs_modulus and arm.tip_mass are not separable" in s
               for s in result.not_separable)
    assert "arm.tip_mass" in result.held and "arm.tip_mass" not in result.estimates


@pytest.mark.parametrize("case", [pytest.param("strain noise x10", marks=pytest.mark.slow),
                                  "no strain gauge"])
def test_poorer_records_degrade_gracefully_and_the_intervals_grow(seed, test_command, case):
    error, tip, zeta, gain = RIGS[1]
    rig = _rig(seed, error, tip, zeta)
    if case == "strain noise x10":
        sensors = mc.Sensors(strain_gain=gain, strain_noise=1e-6, seed=21)
    else:
        sensors = mc.Sensors(strain_gain=gain, accelerometer=True, seed=22)
    record = record_from_result(run_test(rig, test_command.command, test_command.dt,
                                         sensors=sensors))
    if case == "no strain gauge":
        record = record.without("root_strain")
    result = identify(record, seed)
    truth = {"arm.youngs_modulus": rig.arm.youngs_modulus, "arm.tip_mass": tip,
             "model.mode_damping[0]": zeta, "model.mode_damping[1]": zeta,
             "model.mode_damping[2]": zeta, "gauge.strain_gain": gain}
    for key, (low, high) in result.intervals.items():
        assert low <= truth[key] <= high, (case, key, low, truth[key], high)
    assert abs(result.estimates["arm.youngs_modulus"] / rig.arm.youngs_modulus - 1) < 0.05
    assert abs(result.modes[0]["identified_freq_hz"] / _true_modes(rig)[0][0] - 1) < 0.005
    if case == "no strain gauge":
        assert "gauge.strain_gain" in result.held


@pytest.mark.slow  # a record, its fit and the controller on the fitted design: 10-23 s
@pytest.mark.parametrize("controller", ["zv", "mpc-bank"])
def test_calibrated_design_settles_as_the_true_design_does(seed, test_command, controller):
    error, tip, zeta, gain = RIGS[3]
    rig = _rig(seed, error, tip, zeta)
    record = record_from_result(run_test(rig, test_command.command, test_command.dt,
                                         sensors=mc.Sensors(strain_gain=gain, seed=31)))
    calibrated = identify(record, seed).design
    spec = mc.MoveSpec(dt=mc.default_sample_time(controller))
    times = [mc.simulate_move(mc.make_controller(controller, design, spec), rig, spec)
             .metrics.settling_time for design in (calibrated, rig)]
    assert times[0] is not None and times[1] is not None
    assert abs(times[0] - times[1]) <= 0.02 * times[1]


def test_record_round_trip_and_simulated_records(tmp_path, seed):
    spec = mc.MoveSpec()
    result = mc.simulate_move(mc.make_controller("zv", seed, spec), seed, spec,
                              sensors=mc.Sensors(accelerometer=True))
    record = record_from_result(result, comments=("a note",))
    assert 1 / record.dt == pytest.approx(1000.0)
    path = write_record(tmp_path / "run.csv", record)
    again = read_record(path)
    np.testing.assert_allclose(again.slider_pos, record.slider_pos, rtol=1e-11, atol=1e-15)
    np.testing.assert_allclose(again.root_strain, record.root_strain, rtol=1e-11, atol=1e-18)
    np.testing.assert_allclose(again.tip_accel, record.tip_accel, rtol=1e-11, atol=1e-12)
    assert "a note" in again.comments
    # the encoder is quantised: every position is a whole number of counts
    counts = again.slider_pos / mc.Sensors().encoder_resolution(0.005)
    np.testing.assert_allclose(counts, np.round(counts), atol=1e-6)


def _write(path, header: str, rows: list[list[float]]) -> str:
    path.write_text(header + "\n" + "\n".join(",".join(str(v) for v in r) for r in rows) + "\n")
    return str(path)


def _good_rows(n: int = 2000, dt: float = 0.001) -> list[list[float]]:
    t = np.arange(n) * dt
    return [[ti, 10 * math.sin(ti), 1e-3 * math.sin(ti), 1e-6 * math.sin(3 * ti)] for ti in t]


HEADER = "t_s,supply_freq_hz,slider_pos_m,root_strain"


def _bad_records(tmp_path) -> list[tuple[str, str]]:
    rows = _good_rows()
    nan_row = [list(r) for r in rows]
    nan_row[700][3] = float("nan")
    back = [list(r) for r in rows]
    back[500][0] = back[499][0]
    uneven = [list(r) for r in rows]
    for r in uneven[1000:]:
        r[0] += 0.0004
    slow = [[r[0] * 10, *r[1:]] for r in rows]  # 100 Hz
    text = [list(map(str, r)) for r in rows]
    text[10][2] = "abc"
    return [
        (_write(tmp_path / "missing.csv", "t_s,slider_pos_m,root_strain",
                [[r[0], r[2], r[3]] for r in rows]), "supply_freq_hz"),
        (_write(tmp_path / "no_output.csv", "t_s,supply_freq_hz,slider_pos_m",
                [r[:3] for r in rows]), "root_strain"),
        (_write(tmp_path / "nan.csv", HEADER, nan_row), "not finite"),
        (_write(tmp_path / "back.csv", HEADER, back), "not increasing"),
        (_write(tmp_path / "uneven.csv", HEADER, uneven), "not uniform"),
        (_write(tmp_path / "slow.csv", HEADER, slow), "200"),
        (_write(tmp_path / "short.csv", HEADER, rows[:300]), "first-mode period"),
        ((tmp_path / "text.csv").write_text(HEADER + "\n" + "\n".join(
            ",".join(r) for r in text)) and str(tmp_path / "text.csv"), "not a number"),
        (_write(tmp_path / "empty.csv", HEADER, []), "no data rows"),
        (str(tmp_path / "absent.csv"), "cannot read"),
    ]


def test_bad_records_are_refused_with_one_line(tmp_path, capsys):
    for path, fragment in _bad_records(tmp_path):
        status = main(["identify", "--data", path])
        err = capsys.readouterr().err.strip().splitlines()
        assert status == 2 and len(err) == 1 and fragment in err[0], (path, err)
        assert "Traceback" not in err[0]


def test_identify_refuses_unknown_free_keys(tmp_path, capsys):
    path = _write(tmp_path / "ok.csv", HEADER, _good_rows(4000))
    assert main(["identify", "--data", path, "--free", "motor.colour"]) == 2
    assert "--free motor.colour" in capsys.readouterr().err


@pytest.mark.slow  # a record's fit from the command line and every command on its design: 9 s
def test_excite_and_identify_commands_make_a_design_every_command_loads(tmp_path, capsys):
    test, rec, cal = tmp_path / "test.csv", tmp_path / "rec.csv", tmp_path / "cal.toml"
    assert main(["excite", "--out", str(test), "--record", str(rec), "--plant-set",
                 "arm.tip_mass=0.081", "--plant-set", "arm.youngs_modulus=171e9",
                 "--gauge-gain", "-0.97", "--json"]) == 0
    excite = json.loads(capsys.readouterr().out)
    assert excite["duration_s"] <= 60 and len(excite["modes_covered_hz"]) == 3
    lines = [line for line in test.read_text().splitlines() if not line.startswith("#")]
    assert lines[0] == "t_s,supply_freq_hz"
    table = np.array([[float(v) for v in line.split(",")] for line in lines[1:]])
    assert table.shape[1] == 2 and table.shape[0] == excite["samples"]
    assert main(["identify", "--data", str(rec), "--out", str(cal), "--report",
                 str(tmp_path / "report"), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["estimates"]["arm.tip_mass"] == pytest.approx(0.081, rel=0.04)
    assert out["estimates"]["arm.youngs_modulus"] == pytest.approx(171e9, rel=0.02)
    assert "calibrated by mdfms-ctrl identify" in cal.read_text()
    design = mc.load_design(cal)
    assert design.arm.tip_mass == pytest.approx(out["estimates"]["arm.tip_mass"])
    assert main(["move", "--design", str(cal), "--controller", "zv"]) == 0
    assert main(["modes", "--design", str(cal), "--json"]) == 0
    capsys.readouterr()
    import matplotlib.image as mpimg

    for name in ("fit_1.png", "residuals_1.png", "frequency_response_1.png"):
        assert mpimg.imread(tmp_path / "report" / name).std() > 0.01
    assert "Calibration from records" in (tmp_path / "report" / "index.html").read_text()


def test_a_record_needs_an_output_channel():
    t = np.arange(1000) * 1e-3
    with pytest.raises(mc.ParameterError, match="root_strain"):
        Record(t=t, supply_freq=t, slider_pos=t)


def test_the_report_takes_records_its_calibration_section_shows_the_fit(tmp_path, seed, capsys,
                                                                         test_command):
    from mdfms_ctrl.studies.report import calibration_section

    bad = _write(tmp_path / "bad.csv", "t_s,slider_pos_m", [[0.0, 0.0]])
    assert main(["report", "--data", bad, "--out", str(tmp_path / "r")]) == 2
    assert "supply_freq_hz" in capsys.readouterr().err
    rig = _rig(seed, -0.08, 0.07, 0.011)
    record = record_from_result(run_test(rig, test_command.command, test_command.dt))
    result = identify(record, seed, bootstrap=0)
    section = calibration_section(result, tmp_path / "calibration")
    assert "Calibration from records" in section and "arm.youngs_modulus" in section
    for name in ("fit_1.png", "residuals_1.png", "frequency_response_1.png"):
        assert f"src='{name}'" in section and (tmp_path / "calibration" / name).exists()


@pytest.mark.parametrize("kind", ["multisine", "moves"])
def test_every_kind_of_test_is_safe_on_rigs_far_off_the_design(seed, kind):
    test = excitation_test(seed, kind=kind)
    assert test.duration <= 60 and abs(test.predicted_final_position_m) < 1e-4
    for error in (-0.38, 0.38):
        result = run_test(_rig(seed, error, 0.02, 0.005), test.command, test.dt)
        assert np.max(np.abs(result.series["tip_deflection"])) < 10e-3
        assert abs(result.series["slider_pos"][-1]) < 1e-3
        assert np.max(np.abs(result.series["command"])) <= seed.drive.max_frequency


def test_the_drive_stage_tells_the_shafts_inertia_and_says_what_it_cannot(seed):
    # a rig whose rotor is 30 % heavier than the catalogue's: the moves test shows it in the
    # slider's lag; the overload factor acts through the same ratio and is reported so
    rig = seed.replace(**{"motor.rotor_inertia": 0.0070})
    test = excitation_test(seed, kind="moves")
    record = record_from_result(run_test(rig, test.command, test.dt, sensors=mc.Sensors(seed=2)))
    result = identify(record, seed, free=["arm.youngs_modulus", "model.mode_damping[0]",
                                          "gauge.strain_gain", "motor.rotor_inertia",
                                          "motor.overload_factor"], bootstrap=0)
    low, high = result.intervals["motor.rotor_inertia"]
    assert low <= 0.0070 <= high and abs(result.estimates["motor.rotor_inertia"] / 0.007 - 1) < 0.01
    assert "motor.overload_factor" in result.held
    assert any("motor.rotor_inertia and motor.overload_factor" in s for s in result.not_separable)
    assert result.design.motor.rotor_inertia == result.estimates["motor.rotor_inertia"]
    assert any(f["channel"] == "slider_pos" for f in result.fit)
