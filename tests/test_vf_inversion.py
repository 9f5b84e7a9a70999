"""The plain V/f inverter's command (mdfms_ctrl.control.vf_inversion): its trajectory against the
simulator's plant, its chained derivatives against differences of whole runs, its fallback, and
the seed's plan on that machine against the same plan on the Kloss plant."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

import mdfms_ctrl as mc
from mdfms_ctrl.control import vf_inversion
from mdfms_ctrl.control.moves import FeedforwardController
from mdfms_ctrl.control.spec import plant_for
from mdfms_ctrl.errors import FallbackWarning
from mdfms_ctrl.model.plant import build_model


@pytest.fixture(scope="module")
def plain():
    """The seed on the dq plant under the plain V/f inverter."""
    return mc.seed_design().replace(**{"model.torque_law": "dq", "drive.inverter": "vf"})


def _ramp(samples: int, dt: float, rate: float) -> np.ndarray:
    """A command up at half the slew and down again, Hz."""
    up = np.minimum(np.arange(1, samples + 1) * 0.5 * rate * dt, 5.0)
    return np.concatenate([up, up[::-1]])


def test_the_machine_s_samples_are_the_simulated_plant_s(plain):
    """Sample by sample the correction's machine is the closed loop's plant: the same commands
    give the same slider and tip (the six-mode arm, magnetised at rest, the drive slewing)."""
    spec = mc.MoveSpec.for_design(plain)
    dt = spec.for_controller("mpc-plan", plain).dt
    model = build_model(plain, modes=6, coupling="two-way", torque_law="vf")
    machine = vf_inversion._Machine(model, 6, dt)
    command = _ramp(40, dt, plain.drive.max_frequency_rate)
    states = machine.states(command)
    run = mc.run_closed_loop(plant_for(plain, mc.MoveSpec(plant_modes=6)),
                             FeedforwardController(command, dt), target=0.0,
                             duration=len(command) * dt)
    samples = len(command) + 1
    assert np.max(np.abs(states[:, 0] - run.sampled["slider_pos"][:samples])) <= 1e-12
    assert np.max(np.abs(states @ machine.tip - run.sampled["tip_deflection"][:samples])) <= 1e-12
    assert np.max(np.abs(states[:, 0])) > 1e-3  # it moved


def test_the_chained_sample_derivatives_are_the_whole_run_s(plain):
    """The command's derivatives chained sample by sample (each sample's Jacobian by forward
    differences) against central differences of whole runs, for a command early, in the middle
    and last: within 1e-4 of the largest."""
    dt = 0.005
    model = build_model(plain, modes=2, coupling="two-way", torque_law="vf")
    machine = vf_inversion._Machine(model, 2, dt)
    command = _ramp(30, dt, plain.drive.max_frequency_rate)
    states = machine.states(command)
    chained = machine.sensitivities(states, command)
    for j in (0, len(command) // 2, len(command) - 1):
        step = np.zeros(len(command))
        step[j] = 1e-5
        whole = (machine.states(command + step) - machine.states(command - step)) / 2e-5
        scale = np.max(np.abs(whole), axis=0)
        assert np.all(np.abs(chained[:, :, j] - whole) <= 1e-4 * scale + 1e-12), j


def test_a_command_that_does_not_converge_warns_and_the_kloss_command_is_played(plain,
                                                                               monkeypatch):
    """With no Gauss-Newton step allowed nothing converges: the correction says so and the
    plan's Kloss command (the quasi-static plant's) is played."""
    monkeypatch.setenv("MDFMS_NO_CACHE", "1")
    monkeypatch.setattr(vf_inversion, "MAX_STEPS", 0)
    spec = mc.MoveSpec.for_design(plain)
    with pytest.warns(FallbackWarning, match="did not converge"):
        setup = mc.make_controller("mpc-plan", plain, spec)
    kloss = mc.make_controller("mpc-plan", mc.seed_design(), spec)
    np.testing.assert_array_equal(setup.controller.command, kloss.controller.command)


def test_a_search_that_does_not_converge_is_cached_as_such(plain, monkeypatch):
    """A correction that converged at no length is stored as such: asked again, it warns and
    gives None without searching (the search is tens of seconds on the 1-2 ms machines)."""
    monkeypatch.setattr(vf_inversion, "MAX_STEPS", 0)
    dt = 0.005
    model = build_model(plain, modes=2, coupling="two-way", torque_law="vf")
    command = _ramp(30, dt, plain.drive.max_frequency_rate)
    limits = vf_inversion.MoveLimits(0.05, 0.2, 3.0, 0.05)
    with pytest.warns(FallbackWarning, match="did not converge"):
        assert vf_inversion.vf_command(model, command, dt, limits, modes=2) is None

    def searched(*args: object) -> None:
        raise AssertionError("searched again")

    monkeypatch.setattr(vf_inversion, "_solve", searched)
    with pytest.warns(FallbackWarning, match="did not converge"):
        assert vf_inversion.vf_command(model, command, dt, limits, modes=2) is None


@pytest.mark.slow  # the correction: about 20 s
def test_the_seed_s_plan_settles_on_the_plain_vf_inverter_within_its_limits(plain):
    """The seed's minimum-time plan, corrected on the plain V/f inverter's machine, settles on
    that plant within 3 % of the same plan on the Kloss plant (measured 1.577 s against 1.559 s),
    its slider within the speed limit at every sample and its tip within the bound; the Kloss
    command alone leaves the arm ringing (no settling)."""
    spec = mc.MoveSpec.for_design(plain)
    setup = mc.make_controller("mpc-plan", plain, spec)
    run = mc.simulate_move(setup, plain, spec)
    kloss = mc.simulate_move(mc.make_controller("mpc-plan", mc.seed_design(), spec),
                             mc.seed_design(), spec)
    assert kloss.metrics.settling_time is not None
    assert run.metrics.settling_time is not None
    assert run.metrics.settling_time <= 1.03 * kloss.metrics.settling_time
    limits = spec.for_controller("mpc-plan", plain)
    assert np.max(np.abs(run.sampled["slider_vel"])) <= limits.v_max * (1 + 2e-3)
    assert run.metrics.peak_tip_deflection <= limits.tip_bound * (1 + 2e-3)
    uncorrected = mc.simulate_move(
        replace(setup, controller=FeedforwardController(
            mc.make_controller("mpc-plan", mc.seed_design(), spec).controller.command,
            setup.controller.dt)), plain, spec)
    assert uncorrected.metrics.settling_time is None
    assert math.isfinite(run.metrics.residual_vibration)


def test_the_command_line_says_when_the_kloss_command_is_played(monkeypatch, capsys):
    """``move`` prints the fallback as one of its warnings (one line, no traceback) and lists it
    in its JSON."""
    import json

    from mdfms_ctrl.cli import main

    monkeypatch.setenv("MDFMS_NO_CACHE", "1")
    monkeypatch.setattr(vf_inversion, "MAX_STEPS", 0)
    assert main(["move", "--controller", "mpc-plan", "--set", "model.torque_law=dq",
                 "--set", "drive.inverter=vf", "--json"]) == 0
    captured = capsys.readouterr()
    lines = [line for line in captured.err.splitlines() if "did not converge" in line]
    assert lines == ["mdfms-ctrl: warning: the plain V/f inverter's command did not converge "
                     "within a first-mode period of the plan's end: the Kloss command is played"]
    assert "Traceback" not in captured.err
    assert lines[0].removeprefix("mdfms-ctrl: warning: ") in json.loads(captured.out)["warnings"]


@pytest.mark.slow  # three corrections, the bank's three members (about 40 s)
def test_the_feedback_controllers_settle_on_the_plain_vf_inverter(plain):
    """The seed on the plain V/f inverter's machine: the default MPC (the re-planner), a bank and
    the LQG track their plans' commands corrected on the machine, their filters expecting the
    machine's own path, and settle within 3 % (the LQG 5 %) of their times on the Kloss plant,
    the LQG's loop on the machine's linearisation at standstill stable, and the full-state LQR
    on the machine's states along its command (measured: 1.577, 1.577, 1.912 and 1.911 s against
    1.560, 1.559, 1.902 and 1.901 s; the seed's 14-member bank 1.577 s). Told to
    expect the reference model's path instead, the bank's nominal member never settled
    (docs/notes, note 30)."""
    seed = mc.seed_design()
    for name, share, spec in (
            ("mpc", 0.03, mc.MoveSpec.for_design(seed)),
            ("mpc-bank", 0.03, replace(mc.MoveSpec.for_design(seed), model_bank=(-0.1, 0.0, 0.1))),
            ("lqg", 0.05, mc.MoveSpec.for_design(seed)),
            ("lqr", 0.05, mc.MoveSpec.for_design(seed))):
        kloss = mc.simulate_move(mc.make_controller(name, seed, spec), seed, spec)
        run = mc.simulate_move(mc.make_controller(name, plain, spec), plain, spec)
        assert kloss.metrics.settling_time is not None, name
        assert run.metrics.settling_time is not None, name
        assert run.metrics.settling_time <= (1 + share) * kloss.metrics.settling_time, name
        assert not run.warnings() or name == "mpc", (name, run.warnings())
        if name == "lqg":
            assert run.controller_stats["dq_loop_spectral_radius"] < 1.0


@pytest.mark.slow  # two corrections of ZVD's command (about 20 s)
def test_a_shaped_move_keeps_its_robustness_on_the_plain_vf_inverter(plain, monkeypatch):
    """ZVD's command corrected on the machine with the arm's motion kept near the Kloss plant's
    through the move (``TRACK_WEIGHT``): the seed's nominal arm settles within 3 % of the Kloss
    plant's ZVD and the arms 10 % off keep within 25 % of the Kloss plant's residual (measured
    1.926 s against 1.902 s; 0.48 and 0.55 mm against 0.45 and 0.48 mm). Corrected at the end
    alone, the arms 10 % off are left more than five times the Kloss plant's (6.7 and 5.2 mm)."""
    seed = mc.seed_design()
    spec = mc.MoveSpec.for_design(seed)
    kloss_setup = mc.make_controller("zvd", seed, spec)
    kloss = {e: mc.simulate_move(kloss_setup, mc.scale_first_mode(seed, e), spec).metrics
             for e in (0.0, -0.1, 0.1)}
    setup = mc.make_controller("zvd", plain, spec)
    runs = {e: mc.simulate_move(setup, mc.scale_first_mode(plain, e), spec).metrics
            for e in (0.0, -0.1, 0.1)}
    assert runs[0.0].settling_time is not None
    assert runs[0.0].settling_time <= 1.03 * kloss[0.0].settling_time
    for e in (-0.1, 0.1):
        assert runs[e].residual_vibration <= 1.25 * kloss[e].residual_vibration, e
    monkeypatch.setattr(vf_inversion, "TRACK_WEIGHT", 0.0)
    untracked = mc.make_controller("zvd", plain, spec)
    for e in (-0.1, 0.1):
        end_only = mc.simulate_move(untracked, mc.scale_first_mode(plain, e), spec).metrics
        assert end_only.residual_vibration > 5 * kloss[e].residual_vibration, e
