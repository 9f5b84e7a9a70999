"""The dynamic induction machine (mdfms_ctrl.model.induction, the ``dq`` law) against independent
references: its steady state against the design's Kloss curve, and its transients against
motulator's Gamma-model machine (Aalto University's open-source drive simulator) fed the same
voltages."""

from __future__ import annotations

import math
from pathlib import Path

import control as ct
import numpy as np
import pytest
from motulator.drive.model import InductionMachine as MotulatorMachine
from motulator.drive.model import StiffMechanicalSystem
from motulator.drive.utils import InductionMachinePars
from numpy.typing import NDArray
from scipy import integrate, optimize

import mdfms_ctrl as mc
from mdfms_ctrl.model.compiled_step import advance_dq_steps
from mdfms_ctrl.model.drive import drive_constants, electromagnetic_torque
from mdfms_ctrl.model.induction import InductionMachine, machine_derivatives
from mdfms_ctrl.model.plant import build_model, linear_model
from mdfms_ctrl.model.simulate import simulate

ROOT = Path(__file__).resolve().parents[1]
FAMILY = ("seed", "heavy-gripper", "short-aluminium")


def _design(name: str) -> mc.Design:
    if name == "seed":
        return mc.seed_design()
    return mc.load_design(ROOT / "designs" / "machines" / f"{name}.toml")


def _steady_torque(machine, slip_speed, speed=10.0):
    """The torque of the rotor flux's fixed point of the dynamic equations at a held rated
    stator flux and a slip speed (mechanical rad/s)."""
    p = machine.circuit.pole_pairs
    omega_s = p * (speed + slip_speed)

    def rotor_rate(psi_r):
        rates, _ = machine_derivatives(np.array([machine.circuit.rated_flux, psi_r]), 0j, omega_s,
                                       speed, machine.circuit, held_flux=True)
        return complex(rates[1])

    # the rotor flux's rate is affine in the rotor flux: its zero from two evaluations
    offset = rotor_rate(0j)
    fixed = -offset / (rotor_rate(1 + 0j) - offset)
    assert abs(rotor_rate(fixed)) < 1e-9 * abs(offset)
    return machine_derivatives(np.array([machine.circuit.rated_flux, fixed]), 0j, omega_s, speed,
                               machine.circuit, held_flux=True)[1]


@pytest.mark.parametrize("name", FAMILY)
def test_steady_state_of_the_flux_equations_is_the_kloss_curve(name):
    """The rotor flux's fixed point of the dynamic equations (solved numerically, not the closed
    form) at a held rated stator flux gives the design's Kloss torque to 1e-9, from standstill
    slip to three times the critical slip, motoring and braking."""
    design = _design(name)
    machine = InductionMachine.of(design)
    c = drive_constants(design)
    p = c.pole_pairs
    speed = 20.0  # rad/s of the shaft; the slip sets the supply frequency
    for x in (-3.0, -1.0, -0.3, -0.02, 0.01, 0.2, 1.0, 2.5):
        slip_speed = x * c.critical_slip_speed
        omega_s = p * (speed + slip_speed)
        torque = _steady_torque(machine, slip_speed, speed)
        kloss = float(electromagnetic_torque("kloss", c, omega_s / (2 * math.pi), speed))
        assert torque == pytest.approx(kloss, rel=1e-9), (x, torque, kloss)


def _motulator_run(design, machine, times, freqs, inertia):
    """motulator's machine and a rigid shaft fed ``u e^{j theta}`` step by step (the frequency
    held over each step, the angle continuous), from zero flux: the stator-frame stator current,
    the torque and the speed at the ends of the steps."""
    c = machine.circuit
    par = InductionMachinePars(n_p=c.pole_pairs, R_s=c.stator_resistance, R_r=c.rotor_resistance,
                               L_ell=c.leakage_inductance, L_s=c.magnetizing_inductance)
    motor, shaft = MotulatorMachine(par), StiffMechanicalSystem(J=inertia)

    def rates(t, y, f, theta0, t0):
        motor.state.psi_ss, motor.state.psi_rs = y[0] + 1j * y[1], y[2] + 1j * y[3]
        shaft.state.w_M = y[4]
        theta = theta0 + 2 * math.pi * f * (t - t0)
        motor.inp.u_ss = machine.voltage(f) * np.exp(1j * theta)
        motor.inp.w_M = y[4]
        motor.set_outputs(t)
        shaft.set_outputs(t)
        shaft.inp.tau_M = motor.out.tau_M
        d_psi_s, d_psi_r = motor.rhs()
        d_w, _ = shaft.rhs()
        return [d_psi_s.real, d_psi_s.imag, d_psi_r.real, d_psi_r.imag, d_w]

    y, theta, out = np.zeros(5), 0.0, []
    for k in range(len(freqs)):
        t0, t1 = times[k], times[k + 1]
        sol = integrate.solve_ivp(rates, (t0, t1), y, args=(freqs[k], theta, t0), method="DOP853",
                                  rtol=1e-12, atol=1e-14)
        y, theta = sol.y[:, -1], theta + 2 * math.pi * freqs[k] * (t1 - t0)
        motor.state.psi_ss, motor.state.psi_rs = y[0] + 1j * y[1], y[2] + 1j * y[3]
        motor.inp.w_M = y[4]
        motor.set_outputs(t1)
        out.append((motor.out.i_ss, motor.out.tau_M, y[4]))
    return np.array(out)


def test_transients_equal_motulators_over_a_magnetisation_a_start_and_a_reversal():
    """The plain V/f inverter's voltage on the seed's motor and a rigid shaft (the motor's and
    the screw's inertia): 0.15 s of DC magnetisation from zero flux, a ramp to 25 Hz, a reversal
    to -25 Hz. The toolbox's compiled plant step and motulator's machine agree in the stator
    current (stator frame), the torque and the speed to 1e-6 of each one's peak."""
    design = mc.seed_design().replace(**{"model.torque_law": "dq", "drive.inverter": "vf"})
    machine = InductionMachine.of(design)
    inertia = drive_constants(design).shaft_inertia
    h = 2e-3
    times = np.arange(0.0, 0.9 + h / 2, h)
    t = times[:-1]
    freqs = np.where(t < 0.15, 0.0, np.clip((t - 0.15) * 100.0, 0.0, 25.0))
    freqs = np.where(t > 0.5, np.clip(25.0 - (t - 0.5) * 200.0, -25.0, 25.0), freqs)
    reference = _motulator_run(design, machine, times, freqs, inertia)

    steps = len(freqs)
    x, psi = np.zeros(2), np.zeros(4)
    states, applied, torques = np.zeros((2, steps + 1)), np.zeros(steps + 1), np.zeros(steps + 1)
    a = np.array([[0.0, 1.0], [0.0, 0.0]])
    b = np.array([0.0, 1.0 / inertia])
    c = machine.circuit
    fluxes = []
    for k in range(steps):  # one step a call, to read the fluxes after each
        advance_dq_steps(x, psi, freqs[k:k + 1], math.inf, freqs[k], np.zeros(1), states,
                         applied, torques, k, a, b, np.array([1.0, 0.0, 1.0]), machine.constants(),
                         h, 40)
        fluxes.append(psi.copy())
    fluxes = np.array(fluxes)
    theta = np.cumsum(2 * math.pi * freqs * h)
    psi_s, psi_r = fluxes[:, 0] + 1j * fluxes[:, 1], fluxes[:, 2] + 1j * fluxes[:, 3]
    i_r = (psi_r - psi_s) / c.leakage_inductance
    current = (psi_s / c.magnetizing_inductance - i_r) * np.exp(1j * theta)

    def close(ours, theirs):
        return np.max(np.abs(ours - theirs)) / np.max(np.abs(theirs))

    assert close(current, reference[:, 0]) < 1e-6
    assert close(torques[1:], reference[:, 1].real) < 1e-6
    assert close(states[1, 1:], reference[:, 2].real) < 1e-6
    assert np.max(np.abs(reference[:, 2])) > 50  # it did start and reverse (rad/s)


@pytest.mark.parametrize("name", FAMILY)
def test_the_nameplate_comes_back_from_the_estimated_circuit(name):
    """Round trip: the circuit estimated from the nameplate, stated as design keys, is taken as
    stated; its steady state (the fixed point of the flux equations) gives back the nameplate:
    the rated torque at the rated speed, the breakdown torque (the overload factor) and the
    critical slip of seed Eq. 34, found by a search over the slip."""
    design = _design(name)
    estimated = InductionMachine.of(design).circuit
    assert len(estimated.estimated) == 4
    stated = design.replace(**{
        "motor.stator_resistance": estimated.stator_resistance,
        "motor.rotor_resistance": estimated.rotor_resistance,
        "motor.leakage_inductance": estimated.leakage_inductance,
        "motor.magnetizing_inductance": estimated.magnetizing_inductance})
    machine = InductionMachine.of(stated)
    assert machine.circuit.estimated == ()
    c = drive_constants(design)
    motor = design.motor
    sync = 2 * math.pi * motor.rated_frequency / c.pole_pairs
    rated_slip_speed = sync - motor.rated_speed_rpm * 2 * math.pi / 60
    assert _steady_torque(machine, rated_slip_speed) == pytest.approx(
        motor.rated_power / (motor.rated_speed_rpm * 2 * math.pi / 60), rel=1e-9)
    best = optimize.minimize_scalar(lambda s: -_steady_torque(machine, s),
                                    bounds=(0.0, sync), method="bounded",
                                    options={"xatol": 1e-10})
    assert -best.fun == pytest.approx(motor.overload_factor * c.rated_torque, rel=1e-9)
    assert best.x / sync == pytest.approx(c.critical_slip, rel=1e-5)


@pytest.mark.slow  # two robust plans, one on the dq model's band (about 60 s)
def test_the_drive_aware_robust_plan_holds_on_the_flux_inverter():
    """The seed's robust plan on the dq plant under the flux-holding inverter: planned on the
    machine's flux dynamics (the design says dq), the fluxes at rest at its end, it settles
    within 3 % of its time on the Kloss plant, and so do the arms at the band's edges and
    half-way (+/-30 %, +/-15 %: each within 0.1 mm by then). The Kloss command, made for a
    design that does not say dq, is later on the same plant (the rotor flux's 21 ms lag and the
    22 Hz electromechanical mode). Planned on the V/f line and inverted through the machine,
    the -15 % arm was left 0.12 mm and settled at 3.07 s."""
    seed = mc.seed_design()
    dq = seed.replace(**{"model.torque_law": "dq", "drive.inverter": "flux"})
    spec = mc.MoveSpec.for_design(seed)
    kloss_time = mc.simulate_move(mc.make_controller("robust-plan", seed, spec), seed,
                                  spec).metrics.settling_time
    setup = mc.make_controller("robust-plan", dq, spec)
    aware = mc.simulate_move(setup, dq, spec).metrics.settling_time
    unaware = mc.simulate_move(mc.make_controller("robust-plan", seed, spec), dq,
                               spec).metrics.settling_time
    assert aware <= 1.03 * kloss_time, (aware, kloss_time)
    assert unaware > aware, (unaware, aware)
    for error in (-0.3, -0.15, 0.15, 0.3):
        arm = mc.simulate_move(setup, mc.scale_first_mode(dq, error), spec).metrics
        assert arm.settling_time is not None and arm.settling_time <= 1.03 * kloss_time, error


@pytest.mark.parametrize("inverter", ["flux", "vf"])
def test_the_linearised_dq_plant_is_the_nonlinear_plant_for_a_small_step(inverter):
    """The dq plant's named StateSpace (the fluxes as states) against the nonlinear dq plant's
    simulation from the magnetised standstill, for small supply-frequency steps (no friction,
    which would hold the slider): the slider position and the motor speed agree to 1e-3 of their
    peaks over 0.4 s for a 0.002 Hz step, through the 22 Hz electromechanical transient, and the
    difference falls in proportion to the step (it is the equations' second-order part: a 0.01 Hz
    step leaves more than three times as much). The quasi-static Kloss model misses by ten times
    more: the flux's lag is what the states add."""
    design = mc.seed_design().replace(**{"model.torque_law": "dq", "drive.inverter": inverter,
                                         "slider.friction": 0.0, "screw.friction": 0.0})
    model = build_model(design, modes=2, coupling="two-way")
    t = np.arange(401) * 1e-3
    sys = linear_model(model, supply_freq=0.0)
    assert "psi_r_d" in sys.state_labels
    assert sys.nstates == model.n_states + (2 if inverter == "flux" else 4)
    kloss = linear_model(build_model(design, modes=2, coupling="two-way", torque_law="kloss"),
                         supply_freq=0.0)
    labels = ["slider_pos", "motor_speed"]

    def misses(step: float) -> tuple[NDArray, NDArray]:
        nonlinear = simulate(model, t, step)
        ours = np.array([nonlinear.outputs[list(nonlinear.output_labels).index(name)]
                         for name in labels])
        peaks = np.max(np.abs(ours), axis=1)
        u = np.full(len(t), step)
        linear = ct.forced_response(sys[labels, "supply_freq"], T=t, U=u).outputs
        quasi = ct.forced_response(kloss[labels, "supply_freq"], T=t, U=u).outputs
        return (np.max(np.abs(linear - ours), axis=1) / peaks,
                np.max(np.abs(quasi - ours), axis=1) / peaks)

    small, quasi_static = misses(0.002)
    larger, _ = misses(0.01)
    assert np.all(small < 1e-3), small
    assert np.all(larger > 3 * small), (larger, small)
    assert np.all(quasi_static > 10 * small), (quasi_static, small)


def test_the_lqgs_loop_on_the_linearised_dq_plant_is_stable_under_both_inverters():
    """The seed's LQG closed around the dq plant's linearisation at standstill (6 modes, the
    fluxes as states, the delay it was designed for): every pole inside the unit circle, as on
    the quasi-static plant it was designed on."""
    from mdfms_ctrl.control.lqg import closed_loop_spectral_radius

    seed = mc.seed_design()
    lqg = mc.make_controller("lqg", seed, mc.MoveSpec.for_design(seed)).lqg
    for inverter in ("flux", "vf"):
        dq = seed.replace(**{"model.torque_law": "dq", "drive.inverter": inverter})
        assert closed_loop_spectral_radius(lqg, dq) < 1.0, inverter


def test_an_lqg_designed_on_the_flux_dynamics_puts_the_arms_noise_and_weight_on_its_modes():
    """On the dq model the rotor flux's two states follow the arm's: the filter's modal noise
    enters the modal rates and the regulator's tip-rate weight is on them, with any number of
    modes (with two the design raised a broadcasting error; with one it also put the noise and
    the weight on the fluxes, and the seed's LQG on the dq plant settled at 1.986 s for the Kloss
    plant's 1.901). The model's rates are checked against its own state names."""
    import dataclasses

    from mdfms_ctrl.control.lqg import closed_loop_spectral_radius, design_lqg

    flux = mc.seed_design().replace(**{"model.torque_law": "dq", "drive.inverter": "flux"})
    for modes in (1, 2):
        model = build_model(flux, modes=modes, coupling="two-way", torque_law="dq")
        names = linear_model(model, supply_freq=0.0).state_labels
        rates = [i for i, name in enumerate(names) if name.endswith("_rate")]
        assert rates == list(range(2 + modes, 2 + 2 * modes)), names
        lqg = design_lqg(model, 0.005, mc.LQGWeights())
        assert np.all(np.isfinite(lqg.gain))
        spec = dataclasses.replace(mc.MoveSpec.for_design(flux), lqg_modes=modes)
        setup = mc.make_controller("lqg", flux, spec)
        assert math.isfinite(closed_loop_spectral_radius(setup.lqg, flux))


@pytest.mark.slow  # two LQG runs on the dq plant (8-16 s)
def test_a_feedback_unstable_on_the_dq_plant_is_said_so():
    """The long steel arm's LQG (designed on the quasi-static law) on the dq plant under the
    flux-holding inverter: its linear loop there has a pole outside the unit circle, and the run
    shows it (the tip grows at the loop's 8 Hz, the move never settles) with a warning that names
    the radius. The seed's LQG on the same kind of plant: stable, no warning."""
    design = mc.load_design(ROOT / "designs" / "machines" / "long-steel.toml")
    spec = mc.MoveSpec.for_design(design)
    dq = design.replace(**{"model.torque_law": "dq", "drive.inverter": "flux"})
    result = mc.simulate_move(mc.make_controller("lqg", design, spec), dq, spec)
    radius = result.controller_stats["dq_loop_spectral_radius"]
    assert radius > 1.0
    assert result.metrics.settling_time is None
    assert any("unstable" in w and f"{radius:.4f}" in w for w in result.warnings())
    seed = mc.seed_design()
    seed_dq = seed.replace(**{"model.torque_law": "dq", "drive.inverter": "flux"})
    seed_spec = mc.MoveSpec.for_design(seed)
    calm = mc.simulate_move(mc.make_controller("lqg", seed, seed_spec), seed_dq, seed_spec)
    assert calm.controller_stats["dq_loop_spectral_radius"] < 1.0
    assert not [w for w in calm.warnings() if "unstable" in w]


def test_the_feedback_designs_take_the_flux_dynamics_under_the_flux_inverter():
    """The rule of the controllers' linear models (``MoveSpec.model_law``): the machine's flux
    dynamics for the LQG, the bank and the plans where the plant is the dq machine under the
    flux-holding inverter (the design model then has the rotor flux's two states more); the V/f
    line for the rest, for every controller under the plain V/f inverter, and on a quasi-static
    plant; a law that is neither is refused."""
    from mdfms_ctrl.control.spec import design_model

    seed = mc.seed_design()
    flux = seed.replace(**{"model.torque_law": "dq", "drive.inverter": "flux"})
    plain = seed.replace(**{"model.torque_law": "dq", "drive.inverter": "vf"})
    certain = flux.replace(**{"model.first_mode_uncertainty": 0.0})
    spec = mc.MoveSpec.for_design(seed)
    laws = {(name, d): spec.for_controller(name, design).model_law
            for d, design in (("seed", seed), ("flux", flux), ("vf", plain), ("certain", certain))
            for name in ("zv", "lqg", "mpc-bank", "mpc-plan", "mpc", "robust-plan")}
    assert {k for k, law in laws.items() if law == "dq"} == {
        ("lqg", "flux"), ("mpc-bank", "flux"), ("mpc-plan", "flux"), ("lqg", "certain"),
        ("mpc-bank", "certain"), ("mpc-plan", "certain"), ("mpc", "certain"), ("mpc", "flux"),
        ("robust-plan", "flux"), ("robust-plan", "certain")}
    assert set(laws.values()) == {"vf", "dq"}
    quasi = design_model(seed, spec.for_controller("lqg", seed))
    dynamic = design_model(flux, spec.for_controller("lqg", flux))
    assert dynamic.torque_law == "dq"
    assert (linear_model(dynamic, supply_freq=0.0).nstates
            == linear_model(quasi, supply_freq=0.0).nstates + 2)
    with pytest.raises(mc.ParameterError, match="model_law"):
        mc.MoveSpec(model_law="kloss")


@pytest.mark.slow
def test_the_feedback_designs_hold_on_the_flux_inverter_s_machine():
    """The seed on the dq plant under the flux-holding inverter: the default MPC (the
    re-planner), the bank and the plan settle within 3 % of their times on the Kloss plant, the
    LQG within 5 % with its loop on the machine's linearisation stable (measured: 1.575, 1.575,
    1.577 and 1.902 s against 1.560, 1.559, 1.559 and 1.901 s)."""
    seed = mc.seed_design()
    flux = seed.replace(**{"model.torque_law": "dq", "drive.inverter": "flux"})
    spec = mc.MoveSpec.for_design(seed)
    for name, share in (("mpc", 0.03), ("mpc-bank", 0.03), ("mpc-plan", 0.03), ("lqg", 0.05)):
        kloss = mc.simulate_move(mc.make_controller(name, seed, spec), seed, spec)
        dq = mc.simulate_move(mc.make_controller(name, flux, spec), flux, spec)
        assert dq.metrics.settling_time is not None, name
        assert dq.metrics.settling_time <= (1 + share) * kloss.metrics.settling_time, name
        if name == "lqg":
            assert dq.controller_stats["dq_loop_spectral_radius"] < 1.0
            assert not [w for w in dq.warnings() if "unstable" in w]
