"""The coupled plant: names, linearisation against finite differences of the nonlinear system,
static gains against closed-form rigid-body and cantilever results, convergence, SPD mass."""

from __future__ import annotations

import itertools
import math

import control as ct
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mdfms_ctrl import (
    ParameterError,
    build_model,
    coupled_modes,
    exact_frequencies_hz,
    linear_model,
    nonlinear_system,
    operating_point,
)
from mdfms_ctrl.model.plant import LINEAR_OUTPUTS


def test_state_space_carries_named_signals(seed):
    sys = linear_model(build_model(seed, modes=3))
    assert isinstance(sys, ct.StateSpace)
    assert sys.input_labels == ["supply_freq", "load_torque"]
    assert sys.output_labels == list(LINEAR_OUTPUTS)
    assert sys.state_labels == ["slider_pos", "motor_speed", "mode1", "mode2", "mode3",
                                "mode1_rate", "mode2_rate", "mode3_rate"]
    sub = sys["tip_deflection", "supply_freq"]  # python-control indexing by name
    assert sub.ninputs == 1 and sub.noutputs == 1


def test_discrete_model_is_zoh_of_continuous(seed):
    model = build_model(seed, modes=2)
    cont = linear_model(model)
    disc = linear_model(model, dt=0.01)
    assert disc.dt == 0.01 and disc.state_labels == cont.state_labels
    from scipy.linalg import expm
    np.testing.assert_allclose(disc.A, expm(cont.A * 0.01), rtol=1e-9, atol=1e-12)
    with pytest.raises(ParameterError, match="dt"):
        linear_model(model, dt=-1.0)


@pytest.mark.parametrize("coupling", ["one-way", "two-way"])
@pytest.mark.parametrize("law", ["vf", "seed", "kloss"])
def test_linearisation_matches_finite_differences_of_nonlinear_plant(seed, coupling, law):
    model = build_model(seed, modes=3, coupling=coupling, torque_law=law)
    f0 = 20.0
    op = operating_point(model, f0)
    sys = linear_model(model, supply_freq=f0)
    nl = nonlinear_system(model)
    x0 = np.zeros(model.n_states)
    x0[1] = op.motor_speed
    u0 = np.array([f0, 0.0])
    assert np.allclose(nl.updfcn(0, x0, u0, {})[1:], 0, atol=1e-9)  # a steady motion
    eps = 1e-6
    jac_x = np.column_stack([
        (nl.updfcn(0, x0 + eps * e, u0, {}) - nl.updfcn(0, x0 - eps * e, u0, {})) / (2 * eps)
        for e in np.eye(model.n_states)])
    jac_u = np.column_stack([
        (nl.updfcn(0, x0, u0 + eps * e, {}) - nl.updfcn(0, x0, u0 - eps * e, {})) / (2 * eps)
        for e in np.eye(2)])
    scale = np.abs(sys.A).max()
    np.testing.assert_allclose(sys.A, jac_x, atol=1e-6 * scale)
    np.testing.assert_allclose(sys.B, jac_u, atol=1e-6 * np.abs(sys.B).max())
    jac_y = np.column_stack([
        (nl.outfcn(0, x0 + eps * e, u0, {}) - nl.outfcn(0, x0 - eps * e, u0, {}))[:6] / (2 * eps)
        for e in np.eye(model.n_states)])
    np.testing.assert_allclose(sys.C, jac_y, atol=1e-6 * np.abs(sys.C).max())


def test_vf_steady_speed_gain_is_synchronous(seed):
    # constant V/f, no load: the shaft turns at 2 pi f / p, the slider at r 2 pi f / p per Hz
    sys = linear_model(build_model(seed, modes=2, torque_law="vf"))
    # (the slider's position integrates, so the gains are read at a frequency near zero)
    gain = np.real(sys["slider_vel", "supply_freq"](1e-9j))
    assert gain == pytest.approx(seed.screw.diameter / 2 * 2 * math.pi / seed.motor.pole_pairs,
                                 rel=1e-9)
    # a load torque slows the shaft by M_L / k_vf: the motor's speed-torque droop
    droop = np.real(sys["motor_speed", "load_torque"](1e-9j))
    model = build_model(seed, modes=2)
    assert droop == pytest.approx(-1 / model.drive.vf_gradient, rel=1e-9)


def test_steady_acceleration_bends_arm_as_cantilever(seed):
    # one-way, slider accelerating at a: w(L) = -a (rho A L^4 / (8 EI) + m_t L^3 / (3 EI))
    arm = seed.arm
    model = build_model(seed, modes=10, coupling="one-way")
    a = 1.0
    eta = -model.modal_coupling * a / model.arm_frequencies**2
    ei = arm.youngs_modulus * arm.second_moment
    expected = -a * (arm.density * arm.area * arm.length**4 / (8 * ei)
                     + arm.tip_mass * arm.length**3 / (3 * ei))
    assert model.tip_gain @ eta == pytest.approx(expected, rel=1e-5)


def test_one_way_modes_converge_to_exact(seed):
    exact = exact_frequencies_hz(seed.arm, 6)
    for n in range(3, 8):
        first = coupled_modes(build_model(seed, modes=n, coupling="one-way"))[0][0]
        assert abs(first / exact[0] - 1) < 1e-4
    second = [coupled_modes(build_model(seed, modes=n, coupling="one-way"))[1][0]
              for n in (2, 4, 8, 16)]
    errors = [abs(f / exact[1] - 1) for f in second]
    assert all(b < a for a, b in itertools.pairwise(errors))


def test_two_way_coupling_barely_moves_the_modes_of_a_stiff_drive(seed):
    # MODEL_NOTES: the drive is a stiff velocity source; the base is nearly clamped
    one = coupled_modes(build_model(seed, coupling="one-way"))
    two = coupled_modes(build_model(seed, coupling="two-way"))
    for (f1, _), (f2, _) in zip(one, two, strict=True):
        assert abs(f2 / f1 - 1) < 1e-3


def test_two_way_with_a_free_base_raises_frequency(seed):
    # a soft drive (tiny gradient via a tiny rotor and a huge slip) leaves the base free:
    # a free-base arm on a light slider is stiffer in its first mode than a clamped one
    soft = seed.replace(**{"motor.rotor_inertia": 1e-9, "screw.density": 100.0,
                           "slider.mass": 0.01})
    model = build_model(soft, coupling="two-way", modes=6)
    a = model.a_mech  # without the torque law: a free (unpowered) base
    poles = np.linalg.eigvals(a)
    wn = np.sort(np.abs(poles[poles.imag > 1e-6])) / (2 * np.pi)
    assert wn[0] > exact_frequencies_hz(soft.arm, 1)[0] * 1.1


@settings(max_examples=30, deadline=None)
@given(tip=st.floats(0, 1.0), slider=st.floats(0.05, 20), inertia=st.floats(1e-6, 0.1),
       n=st.integers(1, 12))
def test_generalized_mass_matrix_is_spd(seed, tip, slider, inertia, n):
    design = seed.replace(**{"arm.tip_mass": tip, "slider.mass": slider,
                             "motor.rotor_inertia": inertia})
    m = build_model(design, modes=n, coupling="two-way").mass_matrix
    np.testing.assert_allclose(m, m.T, rtol=0, atol=0)
    assert np.linalg.eigvalsh(m).min() > 0


def test_operating_point_slip_is_seed_eq48(seed):
    model = build_model(seed, coupling="one-way", torque_law="seed")
    op = operating_point(model, 50.0)
    c = model.drive
    s_v = ((0.004 + 0.001) * 0.5 * 9.80665 * 0.01 * c.critical_slip
           / (4 * 1.8 * c.rated_torque * 0.9))  # Eq. 48
    assert op.slip == pytest.approx(s_v, rel=1e-9)


@pytest.mark.parametrize("n", [1, 2, 3, 6, 8])
def test_every_mode_is_signed_with_a_positive_tip_gain(seed, n):
    # LAPACK's eigenvector signs changed with the model size (mode 1's tip gain was +1.822 with
    # one mode, -1.829 with two); every size now means the same coordinate by each mode
    model = build_model(seed, modes=n)
    assert np.all(model.tip_gain > 0)
    assert model.tip_gain[0] == pytest.approx(1.83, abs=0.01)


def test_state_projection_is_the_mass_orthogonal_projection(seed):
    # checked by quadrature of the assumed modes, not through the mass matrix the code uses: the
    # deflection left over after projecting a 6-mode state onto 2 modes is mass-orthogonal to
    # the target's modes (int rho A r w_t dx + m_t r(L) w_t(L) = 0)
    from mdfms_ctrl.model.beam import seed_mode_shape
    from mdfms_ctrl.model.plant import state_projection

    source, target = build_model(seed, modes=6), build_model(seed, modes=2)
    assert np.allclose(state_projection(source, source), np.eye(source.n_states), atol=1e-12)
    projection = state_projection(source, target)
    rng = np.random.default_rng(5)
    eta = rng.standard_normal(6)
    state = np.concatenate([[0.1, 2.0], eta, 0.5 * eta])
    projected = projection @ state
    assert projected[:2] == pytest.approx([0.1, 2.0])
    arm = seed.arm
    nodes, weights = np.polynomial.legendre.leggauss(300)
    xi = 0.5 * (nodes + 1)
    shapes = seed_mode_shape(source.arm.beta_l, np.append(xi, 1.0))  # (6, nodes + tip)
    deflection = (source.arm_modes @ eta) @ shapes
    approx = (target.arm_modes @ projected[2:4]) @ shapes[:2]
    residual = deflection - approx
    for i in range(2):
        mode = target.arm_modes[:, i] @ shapes[:2]
        inner = (arm.density * arm.area * arm.length * 0.5 * np.sum(weights * residual[:-1]
                                                                    * mode[:-1])
                 + arm.tip_mass * residual[-1] * mode[-1])
        scale = arm.mass * np.max(np.abs(deflection)) * np.max(np.abs(mode))
        assert abs(inner) < 1e-9 * scale
    # a first-mode state of the 6-mode model is the first mode of the 2-mode one, same sign
    first = np.zeros(source.n_states)
    first[2] = 1.0
    assert (projection @ first)[2] == pytest.approx(1.0, abs=0.01)


@pytest.mark.parametrize("samples", [0, 1, 31, 32, 33, 700])
def test_zoh_states_are_python_controls_forced_response(seed, samples):
    # the lifted recursion against python-control's simulation of the same discrete system
    from mdfms_ctrl.model.plant import zoh_states

    model = build_model(seed, modes=6, coupling="two-way", torque_law="vf")
    sys = linear_model(model, supply_freq=0.0, dt=0.005)[:, "supply_freq"]
    commands = np.random.default_rng(samples).normal(scale=5.0, size=samples)
    states = zoh_states(sys.A, sys.B[:, 0], commands)
    assert states.shape == (samples + 1, sys.nstates)
    if samples == 0:
        assert not states.any()
        return
    response = ct.forced_response(sys, U=np.append(commands, 0.0), return_x=True)
    scale = np.abs(response.states).max(axis=1)
    np.testing.assert_allclose(states.T / scale[:, None], response.states / scale[:, None],
                               rtol=0, atol=1e-12)
