"""What a record can tell (mdfms_ctrl.rig.information): records that carry no information about the
arm are refused with their reason, never returned as a calibration; a mode a record does not excite
has its damping held; every fit's convergence is checked; records of different rates are fitted
each at its own.

The good record is a simulated excitation test on the seed rig; the others are made from it as a
user's mistakes would make them (a gauge not connected, microstrain, an encoder that did not count,
pure noise) or recorded on other rigs (a stiffer arm, a short aluminium arm, a soft one).
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

import mdfms_ctrl as mc
import mdfms_ctrl.rig.drive_fit as drive_fit
import mdfms_ctrl.rig.identification as identification
from mdfms_ctrl.cli import main
from mdfms_ctrl.errors import ParameterError, SolverError
from mdfms_ctrl.rig.excitation import excitation_test, run_test
from mdfms_ctrl.rig.information import MIN_SNR
from mdfms_ctrl.rig.records import Record, record_from_result, write_record


@pytest.fixture(scope="module")
def test_command(seed):
    return excitation_test(seed, duration=20.0)


@pytest.fixture(scope="module")
def good(seed, test_command):
    return record_from_result(run_test(seed, test_command.command, test_command.dt))


def _with(record: Record, **channels) -> Record:
    return dataclasses.replace(record, **channels, source="changed")


def _other_rig(seed, test_command, **changes) -> Record:
    rig = seed.replace(**changes)
    return record_from_result(run_test(rig, test_command.command, test_command.dt))


def test_a_good_record_is_informative_and_its_parameters_determined(seed, good):
    result = identification.identify(good, seed)
    (info,) = result.information
    assert info.reason is None and info.strain_level == pytest.approx(1.0, abs=0.02)
    assert min(info.mode_snr) > MIN_SNR
    assert result.fisher_rank == len(result.estimates)
    assert abs(result.estimates["arm.youngs_modulus"] / seed.arm.youngs_modulus - 1) < 0.01
    assert result.warnings == []


def _refusals(good):
    strain = good.root_strain
    rng = np.random.default_rng(7)
    return {
        "strain all zero": (_with(good, root_strain=np.zeros_like(strain)), "constant"),
        "strain constant": (_with(good, root_strain=np.full_like(strain, 3e-5)), "constant"),
        "microstrain": (_with(good, root_strain=1e6 * strain), "microstrain"),
        "millistrain": (_with(good, root_strain=1e3 * strain), "millistrain"),
        "strain 1e-30": (_with(good, root_strain=1e-30 * strain), "1e-30 times"),
        "position all zero": (_with(good, slider_pos=np.zeros_like(strain)), "did not move"),
        "position constant": (_with(good, slider_pos=np.full_like(strain, 0.05)),
                              "did not move"),
        "pure noise": (_with(good, root_strain=rng.normal(0, np.std(strain), len(strain))),
                       "noise"),
        "noise on both": (_with(good, root_strain=rng.normal(0, 1e-5, len(strain)),
                                slider_pos=np.cumsum(rng.normal(0, 1e-6, len(strain)))),
                          "noise"),
    }


@pytest.mark.parametrize("case", ["strain all zero", "strain constant", "microstrain",
                                  "millistrain", "strain 1e-30", "position all zero",
                                  "position constant", "pure noise", "noise on both"])
def test_a_record_that_tells_nothing_is_refused_with_its_reason(seed, good, case):
    record, fragment = _refusals(good)[case]
    with pytest.raises(ParameterError, match=fragment):
        identification.identify(record, seed)


@pytest.mark.parametrize("rig", [{"arm.youngs_modulus": 900e9},
                                 {"arm.youngs_modulus": 70e9, "arm.density": 2700.0,
                                  "arm.length": 0.5},
                                 pytest.param({"arm.youngs_modulus": 40e9},
                                              marks=pytest.mark.slow)],  # its fit: 9 s
                         ids=["stiff", "short aluminium", "soft"])
def test_another_rigs_record_is_refused_not_calibrated(seed, test_command, rig):
    with pytest.raises(ParameterError, match="another rig"):
        identification.identify(_other_rig(seed, test_command, **rig), seed)


@pytest.mark.slow  # a heavier rig's record and its fit: 11 s
def test_a_heavier_end_effector_is_calibrated_not_refused(seed, test_command):
    """The checks are not a filter for anything off the design: a 0.6 kg end effector (12 times
    the design's) is a calibration."""
    result = identification.identify(_other_rig(seed, test_command, **{"arm.tip_mass": 0.6}),
                                     seed)
    assert result.estimates["arm.tip_mass"] == pytest.approx(0.6, rel=0.03)


def test_a_mode_the_record_does_not_excite_has_its_damping_held(seed):
    """An ordinary move excites the first mode, hardly the third: its damping is held with the
    reason, not fitted to the noise."""
    spec = mc.MoveSpec()
    result = mc.simulate_move(mc.make_controller("unshaped", seed, spec), seed, spec)
    found = identification.identify(record_from_result(result), seed)
    assert "model.mode_damping[2]" in found.held
    assert "model.mode_damping[2]" not in found.estimates


def test_a_fit_that_does_not_converge_is_a_solver_error(seed, good, monkeypatch):
    monkeypatch.setattr(identification, "MAX_EVALUATIONS", 2)
    with pytest.raises(SolverError, match="did not converge in"):
        identification.identify(good, seed, bootstrap=0)


def test_records_of_different_rates_are_each_fitted_at_their_own(seed, good):
    """A 1 kHz and a 250 Hz record of the same rig: the first search takes each to its own rate
    (the second at the first one's decimation would fall under its low-pass's Nyquist rate)."""
    slow = Record(t=good.t[::4], supply_freq=good.supply_freq[::4],
                  slider_pos=good.slider_pos[::4], root_strain=good.root_strain[::4],
                  source="250 Hz")
    result = identification.identify([good, slow], seed, bootstrap=0)
    assert abs(result.estimates["arm.youngs_modulus"] / seed.arm.youngs_modulus - 1) < 0.01
    assert result.estimates["arm.tip_mass"] == pytest.approx(seed.arm.tip_mass, rel=0.03)


def test_a_drive_simulation_that_fails_is_a_solver_error_not_a_held_key(seed, good,
                                                                        monkeypatch):
    """The drive's screening used to read a failed simulation as a flat residual: "the records do
    not tell it"."""
    def fails(self, theta):
        raise SolverError("injected: the integrator blew up")

    arm = identification.identify(good, seed, bootstrap=0)
    monkeypatch.setattr(drive_fit._DriveProblem, "positions", fails)
    with pytest.raises(SolverError, match="drive's simulation failed"):
        drive_fit.fit_drive(arm, [good], ["slider.friction"])


@pytest.mark.parametrize("case", ["microstrain", "position constant", "pure noise"])
def test_the_identify_command_refuses_an_uninformative_record_and_writes_nothing(
        seed, good, case, tmp_path, capsys):
    record, fragment = _refusals(good)[case]
    path = write_record(tmp_path / "record.csv", record)
    out = tmp_path / "calibrated.toml"
    assert main(["identify", "--data", str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and fragment in err[0] and not out.exists()


def test_the_identify_command_reports_the_information_it_used(good, tmp_path, capsys):
    path = write_record(tmp_path / "record.csv", good)
    assert main(["identify", "--data", str(path), "--json"]) == 0
    payload = json.loads(capsys.readouterr().out)
    assert payload["information"][0]["informative"] and payload["fisher_rank"] == 6
