"""Pick-and-place cycles run segment by segment (mdfms_ctrl.control.cycles): against the single
moves they are made of, the plant's continuity across the hand-overs and the picks, a machine of
the family, the command line, and bad input."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import control as ct
import cvxpy as cp
import numpy as np
import pytest

import mdfms_ctrl as mc
from mdfms_ctrl.cli import main
from mdfms_ctrl.control.cycles import Cycle, run_cycle

ROOT = Path(__file__).resolve().parents[1]
PICK_AND_PLACE = Cycle(waypoints=(0.0, 0.2, 0.05, 0.2, 0.0), dwell=0.3,
                       payloads=(0.05, 0.15, 0.05, 0.05))
"""Out to a pick at 0.2 m, the part (0.1 kg) to 0.05 m, back to 0.2 m and home."""


@pytest.fixture(scope="module")
def zv_cycle(seed):
    return run_cycle(PICK_AND_PLACE, seed, "zv")


def test_a_cycles_first_segment_is_the_single_move(seed, zv_cycle):
    """From rest the first segment is the controller's own move: its settling into the window is
    the single move's settling (the metrics' 0.1 mm tip tolerance) to a sample."""
    spec = mc.MoveSpec()
    setup = mc.make_controller("zv", seed, spec)
    single = mc.simulate_move(setup, seed, spec).metrics.settling_time
    first = zv_cycle.segments[0]
    assert first.settling_time == pytest.approx(single, abs=setup.spec.dt + 1e-9)
    assert first.planned_duration == pytest.approx(setup.planned_duration)


def test_every_stop_is_inside_the_window_for_its_dwell_and_the_plant_is_continuous(zv_cycle):
    """Every stop holds the window for the dwell, the next move starts after it; the slider and
    the tip are continuous across the hand-overs and the pick (the state carried, projected onto
    the heavier arm's modes), and the slider ends each segment at its stop."""
    result = zv_cycle
    assert result.settled and len(result.segments) == 4
    s = result.series
    for seg in result.segments:
        assert seg.time_in_window >= 0.3 - 1e-9
        inside = (s["t"] >= seg.inside_window - 1e-9) & (s["t"] < seg.handed_over - 1e-9)
        assert np.all(np.abs(s["tip_deflection"][inside]) <= result.cycle.window)
        assert np.all(np.abs(s["slider_pos"][inside] - seg.stop) <= result.cycle.window)
    dt = np.diff(s["t"])
    assert np.all(dt > 0)  # one time axis over the whole cycle
    v_max = mc.MoveSpec().v_max
    assert np.max(np.abs(np.diff(s["slider_pos"])) / dt) <= 1.05 * v_max
    # the tip never jumps: at most what its fastest motion in the cycle moves in a sample
    rate = np.abs(np.diff(s["tip_deflection"]) / dt)
    starts = [np.searchsorted(s["t"], seg.start) for seg in result.segments[1:]]
    assert max(rate[k - 1] for k in starts) <= 0.05 * rate.max()
    assert result.cycle_time == pytest.approx(result.segments[-1].handed_over)
    assert result.cycles_per_minute == pytest.approx(60 / result.cycle_time)


def test_a_ringing_arm_is_carried_into_the_next_segment(seed):
    """An unshaped first move rings for seconds: with no dwell asked and a window as wide as the
    ringing, the next segment starts with the arm still swinging: its first sample is the single
    unshaped move's state at the hand-over (the tip millimetres out), not the rest."""
    cycle = Cycle(waypoints=(0.0, 0.2, 0.0), dwell=0.0, window=0.02)
    result = run_cycle(cycle, seed, "unshaped")
    s = result.series
    handover = result.segments[1].start
    k = int(np.searchsorted(s["t"], handover - 1e-9))
    spec = mc.MoveSpec()
    single = mc.simulate_move(mc.make_controller("unshaped", seed, spec), seed, spec).sampled
    j = int(np.searchsorted(single["t"], handover - 1e-9))
    assert abs(single["tip_deflection"][j]) > 1e-3  # swinging millimetres
    assert s["tip_deflection"][k] == pytest.approx(single["tip_deflection"][j], abs=1e-12)
    assert s["slider_pos"][k] == pytest.approx(single["slider_pos"][j], abs=1e-12)


def test_a_cycle_on_a_machine_of_the_family():
    """The heavy axis (0.5 kg gripper, 20 mm lead), a part of 0.3 kg picked: ZVD settles every
    stop, each segment within its shaper's duration of its rigid move and a few samples."""
    design = mc.load_design(ROOT / "designs" / "machines" / "heavy-gripper.toml")
    tip = design.arm.tip_mass
    cycle = Cycle(waypoints=(0.0, 0.3, 0.1, 0.0), dwell=0.2, payloads=(tip, tip + 0.3, tip))
    result = run_cycle(cycle, design, "zvd")
    assert result.settled
    for seg in result.segments:
        assert seg.settling_time <= seg.planned_duration + 0.02, seg


@pytest.mark.slow  # the MPC's designs per segment; the limit's linear programs
def test_a_part_heavier_than_told_is_found_by_the_estimating_mpc(seed):
    """The part is 0.2 kg, the controllers are told 0.1 kg: ZV, designed for the told arm, never
    gets the place stop into the window (the arm 2.5 times heavier at the tip rings past it), while
    the default MPC, which estimates the arm from the strain during the move, settles every stop,
    the place within 0.1 s of its time when told right."""
    told = (0.05, 0.15, 0.05, 0.05)
    wrong = Cycle(waypoints=PICK_AND_PLACE.waypoints, dwell=0.3, payloads=told,
                  actual_payloads=(0.05, 0.25, 0.05, 0.05))
    assert run_cycle(wrong, seed, "zv").segments[1].inside_window is None
    right = run_cycle(Cycle(waypoints=PICK_AND_PLACE.waypoints, dwell=0.3,
                            payloads=(0.05, 0.25, 0.05, 0.05)), seed, "mpc")
    found = run_cycle(wrong, seed, "mpc")
    assert found.settled
    assert found.segments[1].told_payload == 0.15 and found.segments[1].payload == 0.25
    assert found.segments[1].settling_time <= right.segments[1].settling_time + 0.1


def test_a_payload_range_is_told_as_its_centre_with_a_band_that_covers_it(seed):
    """A part of 0.08-0.2 kg on the seed's 0.05 kg end effector: the controller's arm has the
    first mode midway (geometric mean) between the range's ends', and its stated band (+/-30 %
    about each end) inside the widened one, touching it at one end; a range too wide for the
    key's 0.6 is refused in one line, and the command line reads LOW-HIGH."""
    from mdfms_ctrl.cli.move_commands import payload_list
    from mdfms_ctrl.control.cycles import payload_range_design

    def first_mode(mass):  # the closed form's first root, independent of the code under test
        return mc.exact_frequencies_hz(seed.replace(**{"arm.tip_mass": mass}).arm, 1)[0]

    told = payload_range_design(seed, 0.13, 0.25)
    light, heavy, centre = first_mode(0.13), first_mode(0.25), first_mode(told.arm.tip_mass)
    assert 0.13 < told.arm.tip_mass < 0.25
    assert centre == pytest.approx(np.sqrt(light * heavy), rel=1e-9)
    band = told.model.first_mode_uncertainty
    reach = (light * 1.3 / centre - 1, 1 - heavy * 0.7 / centre)
    assert max(reach) == pytest.approx(band, rel=1e-12) and min(reach) <= band
    cycle = Cycle(waypoints=(0.0, 0.2, 0.05), payloads=(0.05, (0.13, 0.25)))
    assert cycle.masses_on(seed)[0] == (0.05, told.arm.tip_mass)
    assert cycle.told_design(seed, 0).model.first_mode_uncertainty == 0.3
    with pytest.raises(mc.ParameterError, match=r"payload range 0-5 kg.*narrow the range"):
        payload_range_design(seed, 0.0, 5.0)
    assert payload_list("0.05,0.13-0.25, 1e-2 - 2e-2") == (0.05, (0.13, 0.25), (0.01, 0.02))
    with pytest.raises(mc.ParameterError, match=r"'0\.1-' is not a mass"):
        payload_list("0.05,0.1-")


@pytest.mark.slow  # three cycles of the estimating MPC
def test_a_part_known_only_as_a_range_or_dropped_is_found_within_six_per_cent(seed):
    """The part is 0.08-0.2 kg, not known better: the estimating MPC, told the range, settles
    every stop for its whole dwell within 6 % of the cycle's limit on the actual part, at either
    end of the range; a part dropped after the pick (the carry segment's end effector is the
    bare 0.05 kg) is found too, while ZV, made for the range's centre, never gets it still."""
    from mdfms_ctrl.control.cycles import cycle_limit
    told = (0.05, (0.13, 0.25), 0.05, 0.05)
    for part in (0.13, 0.25, 0.05):
        cycle = Cycle(waypoints=PICK_AND_PLACE.waypoints, dwell=0.3, payloads=told,
                      actual_payloads=(0.05, part, 0.05, 0.05))
        run = run_cycle(cycle, seed, "mpc")
        assert run.settled and all(s.time_in_window >= 0.3 - 1e-9 for s in run.segments)
        assert run.segments[1].payload_range == (0.13, 0.25)
        assert run.cycle_time <= 1.06 * cycle_limit(cycle, seed)
    assert run_cycle(cycle, seed, "zv").segments[1].inside_window is None


@pytest.mark.slow  # two cycles of the estimating MPC on a machine whose design states no band
def test_a_part_known_only_as_a_range_on_a_machine_of_the_family():
    """The short aluminium arm (6.5 Hz, no stated first-mode uncertainty: its `mpc` is the bank)
    picks a part of 0-0.1 kg: told the range, the segment's `mpc` estimates and re-plans, and
    the cycle is within 6 % of its limit at either end of the range."""
    from mdfms_ctrl.control.cycles import cycle_limit
    design = mc.load_design(ROOT / "designs" / "machines" / "short-aluminium.toml")
    tip = design.arm.tip_mass
    assert not design.model.first_mode_uncertainty
    for part in (0.0, 0.1):
        cycle = Cycle(waypoints=(0.0, 0.1, 0.03, 0.0), dwell=0.3,
                      payloads=(tip, (tip, tip + 0.1), tip),
                      actual_payloads=(tip, tip + part, tip))
        run = run_cycle(cycle, design, "mpc")
        assert run.settled
        assert "replans" in run.segments[1].controller_stats  # the estimating MPC
        assert run.cycle_time <= 1.06 * cycle_limit(cycle, design)


def test_the_command_line_runs_a_cycle(seed, capsys, tmp_path):
    plot = tmp_path / "cycle.png"
    assert main(["cycle", "--controller", "zv", "--waypoints", "0,0.2,0.05", "--payloads",
                 "0.05,0.15", "--json", "--plot", str(plot)]) == 0
    out = json.loads(capsys.readouterr().out)
    reference = run_cycle(Cycle(waypoints=(0.0, 0.2, 0.05), payloads=(0.05, 0.15)), seed, "zv")
    assert out["cycle_time_s"] == pytest.approx(reference.cycle_time, abs=1e-12)
    assert [s["payload_kg"] for s in out["segments"]] == [0.05, 0.15]
    assert out["limit_s"] < out["cycle_time_s"]
    assert plot.stat().st_size > 10_000


@pytest.mark.parametrize(("fields", "fragment"), [
    ({"waypoints": (0.0,)}, "at least two"),
    ({"waypoints": (0.0, 0.2, 0.2)}, "both 0.2 m"),
    ({"waypoints": (0.0, -0.1)}, "waypoints[1]"),
    ({"waypoints": (0.0, 0.2), "dwell": (0.1, 0.2)}, "one per stop"),
    ({"waypoints": (0.0, 0.2), "payloads": (0.1, 0.2)}, "one per segment"),
    ({"waypoints": (0.0, 0.2), "repeat": 2}, "end where it starts"),
    ({"waypoints": (0.0, 0.2), "window": 0.0}, "window"),
    ({"waypoints": (0.0, 0.2), "passing": (1,)}, "none between"),
    ({"waypoints": (0.0, 0.1, 0.2), "passing": (2,)}, "passing[0]"),
    ({"waypoints": (0.0, 0.1, 0.2, 0.0), "passing": (1, 1)}, "at most once"),
    ({"waypoints": (0.0, 0.1, 0.2), "passing": (1,), "dwell": (0.1, 0.2)}, "one per stop"),
    ({"waypoints": (0.0, 0.2), "payloads": ((0.2, 0.1),)}, "payloads[0] = 0.2-0.1 kg"),
    ({"waypoints": (0.0, 0.2), "payloads": ((0.1,),)}, "two masses"),
    ({"waypoints": (0.0, 0.2), "payloads": ((0.1, -0.2),)}, "payloads[0] = -0.2 kg"),
])
def test_bad_cycles_are_refused_with_the_key(fields, fragment):
    with pytest.raises(mc.ParameterError, match=None) as info:
        Cycle(**fields)
    assert fragment in str(info.value)


def test_a_waypoint_past_the_stroke_is_refused(seed):
    with pytest.raises(mc.ParameterError, match="stroke"):
        run_cycle(Cycle(waypoints=(0.0, 0.9)), seed, "zv")


def test_a_run_continues_from_a_given_state_or_refuses_a_wrong_one(seed):
    """The closed loop started from a plant state (the slider 1 mm out, at rest) under the
    unshaped move ends 1 mm past the move's target, and a state of the wrong size, a state on
    the dq law without its fluxes, or fluxes on another law, are refused in one line."""
    spec = mc.MoveSpec()
    setup = mc.make_controller("unshaped", seed, spec)
    rest = mc.simulate_move(setup, seed, spec)
    state = np.zeros(rest.sampled_states.shape[0])
    state[0] = 1e-3
    moved = mc.simulate_move(setup, seed, spec, initial_state=state)
    assert moved.sampled["slider_pos"][-1] - rest.sampled["slider_pos"][-1] == pytest.approx(
        1e-3, abs=1e-6)
    with pytest.raises(mc.ParameterError, match="initial_state has 3 entries"):
        mc.simulate_move(setup, seed, spec, initial_state=np.zeros(3))
    with pytest.raises(mc.ParameterError, match="initial_flux is for the dq law"):
        mc.simulate_move(setup, seed, spec, initial_flux=np.zeros(4))
    dq = seed.replace(**{"model.torque_law": "dq"})
    on_dq = mc.make_controller("unshaped", dq, spec)
    with pytest.raises(mc.ParameterError, match="needs initial_flux"):
        mc.simulate_move(on_dq, dq, spec, initial_state=state)
    with pytest.raises(mc.ParameterError, match="initial_flux has 2 entries"):
        mc.simulate_move(on_dq, dq, spec, initial_state=state, initial_flux=np.zeros(2))


@pytest.mark.parametrize("inverter", ["flux", "vf"])
def test_a_cycle_on_the_dq_machine_is_one_continuous_run(seed, inverter):
    """On the dynamic induction machine the hand-over carries the machine's flux linkages with
    the mechanical state: out and back unshaped (no dwell; under the plain V/f inverter a shaper's
    command would be corrected on the machine, seconds of CPU a segment) is, sample for sample, one
    run of the two segments' commands played one after the other, which never hands over (slider,
    tip and the drive's frequency to rounding)."""
    from mdfms_ctrl.control.moves import FeedforwardController
    from mdfms_ctrl.control.spec import plant_for
    dq = seed.replace(**{"model.torque_law": "dq", "drive.inverter": inverter})
    cycle = run_cycle(Cycle(waypoints=(0.0, 0.2, 0.0), dwell=0.0, window=0.02), dq, "unshaped")
    out, back = (mc.make_controller("unshaped", dq, mc.MoveSpec(distance=d)).controller
                 for d in (0.2, -0.2))
    handed = round(cycle.segments[0].handed_over / out.dt)
    first = np.zeros(handed)
    first[:min(handed, len(out.command))] = out.command[:handed]
    one = mc.run_closed_loop(plant_for(dq, mc.MoveSpec()),
                             FeedforwardController(np.concatenate([first, back.command]),
                                                   out.dt),
                             target=0.0, duration=cycle.segments[1].handed_over)
    n = len(cycle.series["t"])
    assert n > 1.5 * handed and one.sampled["t"][n - 1] == pytest.approx(cycle.series["t"][-1])
    for key, scale in (("slider_pos", 0.2), ("tip_deflection", 0.01), ("supply_freq", 50.0)):
        assert np.max(np.abs(one.sampled[key][:n] - cycle.series[key])) <= 1e-12 * scale, key


@pytest.mark.slow  # the MPC's designs per segment; the limit's linear programs
def test_no_cycle_beats_its_limit_and_the_limit_is_the_moves(seed, capsys):
    """The cycle's limit out and back is twice the move's vibration-free limit (as `limits`
    gives it) and the two dwells; the shaper's and the plan's cycles are no shorter."""
    from mdfms_ctrl.control.cycles import cycle_limit
    cycle = Cycle(waypoints=(0.0, 0.2, 0.0), dwell=0.25)
    assert main(["limits", "--json"]) == 0
    move = json.loads(capsys.readouterr().out)["vibration_free_minimum_s"]
    limit = cycle_limit(cycle, seed)
    assert limit == pytest.approx(2 * move + 0.5, rel=1e-9)
    for name in ("zv", "mpc-plan"):
        assert run_cycle(cycle, seed, name).cycle_time >= limit


def _whole_cycle_load(models, steps, dts, distances, spec) -> float:
    """A cycle of stops stated as one program in cvxpy, the smallest share of its bounds it can
    be run in: the slider's acceleration held per step on each segment's own grid, each
    segment's arm (its payload's modes) from python-control's ZOH model of
    ``eta'' + 2 zeta w eta' + w^2 eta = -g a``, every mode and the slider at rest at every stop;
    minimised: the largest of ``|a| / a_max``, ``|v| / v_max`` and ``|tip| / tip_bound`` over the
    cycle (at most 1: the cycle can be run on these grids within the bounds)."""
    load = cp.Variable()
    constraints = []
    for model, n, dt, distance in zip(models, steps, dts, distances, strict=True):
        a = cp.Variable(n)
        zeta = model.design.model.damping(model.modes)
        tip = 0
        for w, z, g, gain in zip(model.arm_frequencies, zeta, model.modal_coupling,
                                 model.tip_gain, strict=True):
            sys = ct.c2d(ct.ss([[0, 1], [-w * w, -2 * z * w]], [[0], [-g]], np.eye(2), 0), dt,
                         "zoh")
            powers = np.array([np.linalg.matrix_power(sys.A, m) @ sys.B[:, 0]
                               for m in range(n)])
            response = np.zeros((n, n, 2))
            for k in range(n):
                response[k, : k + 1] = powers[k::-1]
            tip = tip + gain * (response[:, :, 0] @ a)
            for row in response[-1].T:  # at rest at the stop (each row scaled to 1)
                constraints.append(row / np.linalg.norm(row) @ a == 0)
        speed = dt * cp.cumsum(a)
        position = cp.cumsum(speed - 0.5 * dt * a) * dt
        constraints += [cp.abs(a) <= spec.a_max * load, cp.abs(speed) <= spec.v_max * load,
                        speed[-1] == 0, position[-1] / distance == 1,
                        cp.abs(tip) <= spec.tip_bound * load]
    problem = cp.Problem(cp.Minimize(load), constraints)
    problem.solve(solver=cp.CLARABEL)
    assert problem.status == cp.OPTIMAL
    return float(load.value)


@pytest.mark.slow  # three programs of about 700 steps in cvxpy
def test_the_cycles_limit_is_its_whole_program_stated_in_cvxpy(seed):
    """A short cycle with a pick (0 -> 0.1 m with the 0.05 kg end effector, 0.2 s dwell, back
    with 0.15 kg) on a 3-mode arm: the whole cycle as one cvxpy program can be run within its
    bounds at the cycle limit's length and cannot with either move a step shorter, so the limit
    is the cycle's minimum (its dwell added), the payload's effect on the modes included."""
    from mdfms_ctrl.control.cycles import cycle_limit
    from mdfms_ctrl.control.limits import limit_grid, resting_modes
    from mdfms_ctrl.control.spec import MoveSpec

    cycle = Cycle(waypoints=(0.0, 0.1, 0.0), dwell=(0.2, 0.0), payloads=(0.05, 0.15))
    spec = MoveSpec.for_design(seed).for_controller("mpc-plan", seed)
    spec = replace(spec, plant_modes=3)
    models, dts = [], []
    for mass, distance in zip(cycle.payloads, (0.1, -0.1), strict=True):
        model = mc.build_model(seed.replace(**{"arm.tip_mass": mass}), modes=3,
                               coupling="two-way", torque_law="vf")
        assert resting_modes(model, spec.a_max) == 3  # the limit's program rests them all too
        models.append(model)
        dts.append(limit_grid(model, abs(distance), spec.v_max, spec.a_max))
    moves = [cycle_limit(Cycle(waypoints=(0.0, 0.1), dwell=0.0, payloads=(0.05,)), seed,
                         spec=spec),
             cycle_limit(Cycle(waypoints=(0.1, 0.0), dwell=0.0, payloads=(0.15,)), seed,
                         spec=spec)]
    assert cycle_limit(cycle, seed, spec=spec) == pytest.approx(sum(moves) + 0.2, rel=1e-12)
    steps = [round(t / dt) for t, dt in zip(moves, dts, strict=True)]
    assert steps == pytest.approx([t / dt for t, dt in zip(moves, dts, strict=True)], abs=1e-6)
    assert moves[1] != moves[0]  # the heavier arm's limit is its own
    distances = (0.1, -0.1)
    assert _whole_cycle_load(models, steps, dts, distances, spec) <= 1 + 1e-6
    for shorter in ([steps[0] - 1, steps[1]], [steps[0], steps[1] - 1]):
        assert _whole_cycle_load(models, shorter, dts, distances, spec) > 1 + 1e-6


@pytest.mark.parametrize(("design_file", "controller"), [("seed.toml", "mpc-plan"),
                                                         ("machines/heavy-gripper.toml", "zv")])
def test_a_point_passed_on_the_way_is_one_move_and_beats_stopping_there(design_file,
                                                                        controller):
    """0 -> a passed point -> a stop is the one move to the stop (the slider passes the point on
    its way, at the time reported), no shorter than its vibration-free limit, and at least 15 %
    shorter than the same cycle stopping at the point with the cycle's dwell."""
    from mdfms_ctrl.control.cycles import cycle_limit
    design = mc.load_design(ROOT / "designs" / design_file)
    distance = mc.MoveSpec.for_design(design).distance
    waypoints = (0.0, 0.4 * distance, distance)
    passing = run_cycle(Cycle(waypoints=waypoints, passing=(1,)), design, controller)
    stopping = run_cycle(Cycle(waypoints=waypoints), design, controller)
    assert len(passing.segments) == 1 and passing.settled and stopping.settled
    (point, when), = passing.segments[0].passed
    assert point == waypoints[1] and 0 < when < passing.segments[0].planned_duration
    s = passing.series
    assert s["slider_pos"][np.searchsorted(s["t"], when)] >= point - 1e-4  # there by then
    assert passing.cycle_time <= 0.85 * stopping.cycle_time
    grid = 0.01  # the limit's resolution: its step, a fraction of the move's samples
    assert passing.cycle_time >= cycle_limit(passing.cycle, design) - grid


def test_a_point_where_the_slider_turns_back_is_handed_over_at_the_planned_end(seed):
    """Out to 0.2 m, turning back there without stopping, to 0.05 m: two moves, the first handed
    over at its planned end (no window, no dwell), the plant's state carried into the second;
    the cycle is shorter than stopping at 0.2 m and no shorter than its lower bound (the
    rigid-body moves into and out of the turn)."""
    from mdfms_ctrl.control.cycles import cycle_limit
    turning = Cycle(waypoints=(0.0, 0.2, 0.05), passing=(1,))
    result = run_cycle(turning, seed, "zv")
    first, second = result.segments
    assert (first.stops, second.stops) == (False, True) and first.inside_window is None
    assert first.handed_over == pytest.approx(first.planned_duration, abs=0.011)
    s = result.series
    at = np.searchsorted(s["t"], second.start)
    assert abs(s["slider_pos"][at] - 0.2) < 1e-3  # at the turn, the plant carried on
    rate = np.abs(np.diff(s["tip_deflection"]) / np.diff(s["t"]))
    assert rate[at - 1] <= 0.05 * rate.max()  # the tip does not jump at the hand-over
    assert result.settled
    assert result.cycle_time < run_cycle(Cycle(waypoints=(0.0, 0.2, 0.05)), seed,
                                         "zv").cycle_time
    assert result.cycle_time >= cycle_limit(turning, seed)


def test_the_command_line_passes_a_point(capsys):
    assert main(["cycle", "--controller", "zv", "--waypoints", "0,0.1,0.25", "--passing", "1",
                 "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["passing"] == [1] and len(out["segments"]) == 1
    assert out["segments"][0]["passed"][0]["position_m"] == 0.1
    assert main(["cycle", "--controller", "zv", "--waypoints", "0,0.1,0.25", "--passing",
                 "2"]) == 2
    assert "--passing entry" in capsys.readouterr().err
