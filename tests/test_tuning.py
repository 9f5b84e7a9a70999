"""The defaults' rules (mdfms_ctrl.control.tuning) against independent references: the seed's
tuned values they replace, the cantilever's closed forms, the sampling theorem."""

from __future__ import annotations

import math
import re
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

import mdfms_ctrl as mc
from mdfms_ctrl.control import tuning
from mdfms_ctrl.control.replanning import ReplanSettings, replan_settings
from mdfms_ctrl.model.beam import exact_frequencies_hz
from mdfms_ctrl.model.parameters import design_from_mapping, design_to_mapping

ROOT = Path(__file__).resolve().parents[1]


def _without_bound(design: mc.Design) -> mc.Design:
    data = design_to_mapping(design)
    data["arm"].pop("max_tip_deflection", None)
    return design_from_mapping(data)


def test_the_seeds_defaults_are_the_values_it_was_tuned_with(seed):
    """Each rule's factor on the seed's own scales gives back the number the seed was tuned with:
    5 and 10 ms, a 0.5 s horizon, 5 and 6 Hz roll-offs, 3.5 s after the move, the re-planner's
    times; the tip bound is the one its design file states."""
    assert mc.default_sample_time("lqg", seed) == 0.005
    assert mc.default_sample_time("zvd", seed) == 0.01
    bank = mc.MoveSpec().for_controller("mpc-bank", seed)
    assert (bank.dt, bank.mpc_horizon, bank.strain_roll_off, bank.settle_time) == (
        0.005, 0.5, 5.0, 3.5)
    assert mc.MoveSpec(compute_delay=1).for_controller("lqg", seed).strain_roll_off == 6.0
    assert mc.MoveSpec().for_controller("lqg", seed).roll_off is None
    assert mc.MoveSpec().for_controller("robust-plan", seed).dt == 0.005
    assert replan_settings(seed) == ReplanSettings()
    assert bank.tip_bound == 0.010 == seed.arm.max_tip_deflection


def test_the_time_scales_are_the_arms_modes(seed):
    """ArmScales' first two modes are the coupled plant's: within a few per cent of the clamped
    arm's exact modes (the slider's and drive's coupling lowers them a little), T1 = 1/f1."""
    scales = tuning.arm_scales(seed)
    exact = exact_frequencies_hz(seed.arm, 2)
    assert scales.first_mode == pytest.approx(exact[0], rel=0.1)
    assert scales.second_mode == pytest.approx(exact[1], rel=0.1)
    assert scales.period == pytest.approx(1 / scales.first_mode)
    assert scales.mode_middle == pytest.approx(math.sqrt(exact[0] * exact[1]), rel=0.1)


@pytest.mark.parametrize(("value", "down", "up"), [
    (0.0046, 0.004, 0.005), (0.005, 0.005, 0.005), (0.00541, 0.005, 0.01),
    (0.0117, 0.01, 0.02), (0.0203, 0.02, 0.025), (3.7, 3.0, 5.0), (1.0, 1.0, 1.0),
    (0.00999, 0.008, 0.01), (0.00153, 0.0015, 0.002), (0.00137, 0.00125, 0.002),
    (0.0063, 0.006, 0.01), (7.99e-5, 6e-5, 1e-4)])
def test_sample_times_round_down_to_steps_at_most_a_third_apart_and_up_to_1_2_2_5_5(
        value, down, up):
    assert tuning.nice_floor(value) == pytest.approx(down)
    assert tuning.nice_ceil(value) == pytest.approx(up)
    assert value / tuning.nice_floor(value) < 4 / 3 + 1e-12


def test_sample_times_follow_the_first_mode(seed):
    """An arm twice as stiff (Young's modulus x4: every arm mode x2, the coupled ones within the
    drive's small share) is sampled twice as fast, to the nice number below T1/80; an arm's
    open-loop rate is half its feedback rate."""
    stiff = seed.replace(**{"arm.youngs_modulus": 4 * seed.arm.youngs_modulus})
    period = tuning.arm_scales(stiff).period
    assert period == pytest.approx(tuning.arm_scales(seed).period / 2, rel=1e-4)
    feedback = mc.default_sample_time("mpc-bank", stiff)
    assert feedback == tuning.nice_floor(period / 80) == 0.0025
    assert mc.default_sample_time("zv", stiff) == tuning.nice_floor(period / 40) == 0.005


def test_alias_is_the_sampling_theorems_fold():
    assert tuning.alias(196.0, 0.005) == pytest.approx(4.0)  # 200 Hz sampling
    assert tuning.alias(131.0, 0.005) == pytest.approx(69.0)
    assert tuning.alias(40.0, 0.005) == pytest.approx(40.0)
    assert tuning.alias(300.0, 0.0025) == pytest.approx(100.0)
    fold = [tuning.alias(f, 0.01) for f in np.linspace(0, 300, 61)]
    assert max(fold) <= 50.0 + 1e-9 and min(fold) >= 0.0


def test_a_lightly_damped_arm_is_sampled_past_its_folded_modes(seed):
    """The undamped seed's sixth mode (near 196 Hz) folds onto 4 Hz at 5 ms: its feedback is
    sampled at the next step down, 4 ms, where none of the plant's modes folds below twice the
    5 Hz roll-off (the sixth to 54 Hz), and every feedback design sees the strain through the
    roll-off."""
    undamped = seed.replace(**{"model.damping_ratio": 0.0})
    assert tuning.lightly_damped(undamped) and not tuning.lightly_damped(seed)
    modes = tuning.plant_frequencies(undamped, 6)
    assert any(tuning.alias(f, 0.005) < 10.0 for f in modes[1:])
    dt = mc.default_sample_time("lqg", undamped)
    assert dt == 0.004
    assert all(tuning.alias(f, dt) >= 10.0 for f in modes[1:])
    assert mc.MoveSpec().for_controller("lqg", undamped).strain_roll_off == 5.0


def test_the_tip_bound_from_strength_is_the_cantilevers_root_strain(seed):
    """Without a stated bound: the tip deflection at which a uniformly loaded cantilever's root
    strain reaches the allowable one. Independently: load q, tip deflection q L^4 / (8 E I), root
    moment q L^2 / 2, root strain M (h/2) / (E I)."""
    design = _without_bound(seed).replace(**{"arm.thickness": 0.003})
    bound = tuning.tip_bound(design)
    arm = design.arm
    e_i = arm.youngs_modulus * arm.second_moment
    q = tuning.ALLOWABLE_ROOT_STRAIN * e_i / (arm.thickness / 2) / (arm.length**2 / 2)
    assert bound.value == pytest.approx(q * arm.length**4 / (8 * e_i), rel=1e-12)
    assert "strength" in bound.source and bound.value == pytest.approx(0.0533, rel=1e-3)
    stated = tuning.tip_bound(seed)
    assert stated.value == 0.010 and "stated" in stated.source
    long_thin = design.replace(**{"arm.length": 2.0, "arm.thickness": 0.001})
    assert tuning.tip_bound(long_thin).value == pytest.approx(0.2)  # L/10 caps it
    assert "tenth" in tuning.tip_bound(long_thin).source


def test_the_estimators_priors_are_the_seeds_and_scale_with_the_arm(seed):
    """On the seed the rule gives back the priors it was tuned with (1 microstrain, 0.04 kg,
    0.01). Independently of the rule's Rayleigh mass: the first mode of the design model (four
    assumed modes) moves by the stated share of the band per mass prior, linearised (a hundredth
    of it), within 10 % (Rayleigh's 33/140 is the static shape's: 0.94-1.00 of it here); the
    strain unit is a tolerance's root strain under the uniform load (the closed form of the tip
    bound's test); a heavily damped arm's damping prior is its own damping."""
    priors = tuning.estimator_priors(seed, 0.4, 1e-4)
    assert priors.strain == pytest.approx(1e-6, rel=1e-12)
    assert priors.mass == pytest.approx(0.04, rel=1e-3) and priors.zeta == 0.01
    for design in (seed, seed.replace(**{"arm.tip_mass": 0.0, "arm.length": 0.5}),
                   seed.replace(**{"arm.tip_mass": 1.0})):
        band = 0.3
        mass = tuning.estimator_priors(design, band, 1e-4).mass
        heavier = design.replace(**{"arm.tip_mass": design.arm.tip_mass + mass / 100})
        f0, f1 = (mc.build_model(d, modes=4, torque_law="vf").arm_frequencies[0]
                  for d in (design, heavier))
        shift = 100 * (1 - f1 / f0) / (tuning.PRIOR_MASS_SHIFT * band)
        assert shift == pytest.approx(1.0, rel=0.1)
    thick = seed.replace(**{"arm.thickness": 0.004, "model.damping_ratio": 0.03})
    arm = thick.arm
    e_i = arm.youngs_modulus * arm.second_moment
    q = 1.0  # any uniform load: the strain per metre of tip does not depend on it
    per_tip = (q * arm.length**2 / 2 * (arm.thickness / 2) / e_i) / (q * arm.length**4 / 8 / e_i)
    priors = tuning.estimator_priors(thick, 0.4, 2e-4)
    assert priors.strain == pytest.approx(tuning.PRIOR_TOLERANCES * 2e-4 * per_tip, rel=1e-12)
    assert priors.zeta == 0.03
    with pytest.raises(mc.ParameterError):
        tuning.estimator_priors(seed, 0.0, 1e-4)


def test_the_banks_members_scale_with_the_stated_band(seed):
    """The seed (+/-30 %) keeps the bank it was tuned with; a design stating +/-15 % has the same
    members at half the errors, a spec's own bank is kept, a band of 0 is the nominal model."""
    from mdfms_ctrl.control.spec import MODEL_BANK
    assert mc.MoveSpec().for_controller("mpc-bank", seed).model_bank == MODEL_BANK
    narrow = seed.replace(**{"model.first_mode_uncertainty": 0.15})
    bank = mc.MoveSpec().for_controller("mpc-bank", narrow).model_bank
    assert bank == pytest.approx([e / 2 for e in MODEL_BANK], abs=1e-12)
    assert 0.0 in bank and min(bank) == pytest.approx(-0.15)
    own = mc.MoveSpec(model_bank=(-0.1, 0.0, 0.1)).for_controller("mpc-bank", narrow)
    assert own.model_bank == (-0.1, 0.0, 0.1)
    assert mc.MoveSpec(robust_band=0.0).for_controller("mpc-bank", seed).model_bank == (0.0,)


def test_eis_v_leaves_half_the_tolerance_at_most():
    assert tuning.ei_tolerance(1e-4, 1e-3) == 0.05  # the standard V already leaves 50 um
    assert tuning.ei_tolerance(1e-4, 6.665e-3) == pytest.approx(0.5e-4 / 6.665e-3)
    assert tuning.ei_tolerance(1e-4, 0.122) == pytest.approx(0.5e-4 / 0.122)  # the 1.25 Hz arm
    assert tuning.ei_tolerance(1e-4, 10.0) == tuning.EI_SMALLEST
    with pytest.raises(mc.ParameterError):
        tuning.ei_tolerance(0.0, 1e-3)


def test_eis_settle_on_the_seed_with_the_rule(seed):
    """With V = 0.05, 5 % of the seed's 6.7 mm unshaped residual (0.33 mm) is past the 0.1 mm
    tolerance, and EI never settled; with the rule it does."""
    spec = mc.MoveSpec()
    setup = mc.make_controller("ei", seed, spec)
    assert setup.ei_tolerance < 0.01
    assert mc.simulate_move(setup, seed, spec).metrics.settling_time is not None
    standard = mc.make_controller("ei", seed, replace(spec, tip_tolerance=2e-3))
    assert standard.ei_tolerance == 0.05


def test_the_replanners_times_scale_with_the_first_mode(seed):
    stiff = seed.replace(**{"arm.youngs_modulus": 4 * seed.arm.youngs_modulus})
    settings = replan_settings(stiff)
    base = ReplanSettings()
    for name in tuning.REPLAN_PERIODS:
        assert getattr(settings, name) == pytest.approx(getattr(base, name) / 2, rel=2e-3), name


def test_a_designs_move_section_is_the_moves_default(seed):
    design = seed.replace(**{"move.distance": 0.3, "move.v_max": 0.2})
    spec = mc.MoveSpec.for_design(design, a_max=1.5)
    assert (spec.distance, spec.v_max, spec.a_max) == (0.3, 0.2, 1.5)
    assert mc.MoveSpec.for_design(seed) == mc.MoveSpec()
    with pytest.raises(mc.ParameterError, match=r"move\.distance = 0\.9 m"):
        seed.replace(**{"move.distance": 0.9})


@pytest.mark.parametrize(("changes", "fragment"), [
    ({"v_max": 5.0, "distance": 0.7}, "allowed v_max <= 1.57 m/s"),
    ({"a_max": 50.0}, "allowed a_max <= 7.85 m/s^2"),
])
def test_a_move_the_drive_cannot_make_is_refused_with_the_number(seed, changes, fragment):
    """The seed's screw turns 5 mm per radian: 100 Hz on two pole pairs is 157 rad/s, 0.785 m/s
    per 50 Hz; the 500 Hz/s ramp is 7.85 m/s^2."""
    with pytest.raises(mc.ParameterError, match=re.escape(fragment)):
        mc.MoveSpec(**changes).for_controller("zv", seed)


def test_an_acceleration_past_the_breakdown_torque_is_refused(seed):
    """A heavy slider on a coarse lead: the shaft torque J a / r + friction past lambda M_N."""
    heavy = seed.replace(**{"slider.mass": 100.0, "screw.transmission": "lead",
                            "screw.lead": 0.1, "drive.max_frequency_rate": 1e4})
    with pytest.raises(mc.ParameterError, match="breakdown torque"):
        mc.MoveSpec(a_max=20.0).for_controller("zv", heavy)


@pytest.mark.slow
def test_the_design_model_has_the_modes_its_plan_needs(seed):
    """The 0.9 m aluminium arm of the family: its two-mode model's first mode is 0.13 % stiff,
    and over its 2.7 s move the two-mode plan leaves more than half the tolerance; the residual
    predicted on the linear 6-mode plant is the one the nonlinear plant (Kloss drive) shows, and
    with the third mode the plan leaves less than half the tolerance on both. The seed keeps
    two."""
    from mdfms_ctrl.control.planned import (
        plan_for_move,
        plan_residual_on_plant,
        validated_design_modes,
    )
    from mdfms_ctrl.control.spec import design_model

    machine = mc.load_design(ROOT / "designs" / "machines" / "aluminium-fine-lead.toml")
    assert validated_design_modes(seed, mc.MoveSpec()) == 2
    assert validated_design_modes(machine, mc.MoveSpec.for_design(machine)) == 3
    for modes, settled in ((2, False), (3, True)):
        spec = mc.MoveSpec.for_design(machine, design_modes=modes).for_controller(
            "mpc-plan", machine)
        plan = plan_for_move(design_model(machine, spec), spec)
        predicted = plan_residual_on_plant(plan, machine, 6)
        setup = mc.make_controller("mpc-plan", machine, spec)
        residual = mc.simulate_move(setup, machine, spec).metrics.residual_vibration
        assert predicted == pytest.approx(residual, rel=0.25)
        assert (predicted <= 0.5e-4) == settled


@pytest.mark.slow  # LQG designs on three machines (9-15 s)
def test_the_lqg_tracks_zvd_where_it_fits_the_budget_else_the_plan(seed):
    """The rule's boundary is 25 % past the limit; the seed's ZVD-shaped move (1.902 s against its
    1.532 s limit) fits it, the 1.25 Hz arm's (a first-mode period, 0.8 s, on a 2.3 s move) does
    not, and its LQG is then designed on the plan's validated modes."""
    from mdfms_ctrl.control.controllers import controller_spec, move_limits, zvd_reference
    from mdfms_ctrl.control.spec import plan_move

    assert tuning.lqg_reference(1.25, 1.0) == "zvd"
    assert tuning.lqg_reference(1.2501, 1.0) == "plan"
    long_arm = mc.load_design(ROOT / "designs" / "machines" / "long-steel.toml")
    for design, expected in ((seed, "zvd"), (long_arm, "plan")):
        spec = controller_spec("lqg", design, mc.MoveSpec.for_design(design))
        zvd_end = plan_move(spec).duration + zvd_reference(design, spec).duration
        limit = move_limits(design, spec, robust=False).vibration_free_s
        assert spec.lqg_reference == expected
        assert (zvd_end <= 1.25 * limit) == (expected == "zvd"), (zvd_end, limit)
    assert controller_spec("lqg", seed, mc.MoveSpec(lqg_reference="plan")).lqg_reference == "plan"
    with pytest.raises(mc.ParameterError, match="lqg_reference"):
        mc.MoveSpec(lqg_reference="zv")
