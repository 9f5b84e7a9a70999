"""The arm against independent references: tabulated eigenvalues, a finite-element beam,
high-precision evaluation of the seed's Eq. 3, numerical quadrature, static cantilever formulas."""

from __future__ import annotations

import math

import mpmath
import numpy as np
import pytest
from conftest import MODES_RTOL
from fe_beam import cantilever_frequencies_hz
from hypothesis import given, settings
from hypothesis import strategies as st

from mdfms_ctrl import ParameterError
from mdfms_ctrl.model.beam import (
    clamped_free_roots,
    exact_frequencies_hz,
    rayleigh_ritz,
    seed_mode_shape,
    tip_mass_roots,
)
from mdfms_ctrl.model.parameters import ArmParameters


def _arm(seed, **changes) -> ArmParameters:
    return seed.replace(**{f"arm.{k}": v for k, v in changes.items()}).arm


def test_tabulated_clamped_free_eigenvalues():
    # Blevins, Formulas for Natural Frequency and Mode Shape, Table 8-1: 1.87510407, 4.69409113,
    # 7.85475744, 10.99554073, 14.13716839
    table = [1.87510407, 4.69409113, 7.85475744, 10.99554073, 14.13716839]
    np.testing.assert_allclose(clamped_free_roots(5), table, atol=1e-8)
    np.testing.assert_allclose(tip_mass_roots(5, 0.0), table, atol=1e-8)


def test_high_modes_tend_to_odd_half_pi():
    roots = clamped_free_roots(30)
    np.testing.assert_allclose(roots[5:], (2 * np.arange(6, 31) - 1) * np.pi / 2, atol=1e-6)


@pytest.mark.parametrize("mass_ratio", [0.0, 0.05, 0.5, 5.0])
def test_tip_mass_roots_against_mpmath(mass_ratio):
    mpmath.mp.dps = 40

    def equation(x):  # the printed equation, divided by cosh at 40 digits
        return (1 + mpmath.cos(x) * mpmath.cosh(x) + mass_ratio * x * (
            mpmath.cos(x) * mpmath.sinh(x) - mpmath.sin(x) * mpmath.cosh(x))) / mpmath.cosh(x)

    roots = tip_mass_roots(30, mass_ratio)
    for r in roots:
        precise = mpmath.findroot(equation, mpmath.mpf(r), tol=1e-30)
        assert abs(float(precise) - r) < 1e-12 * r


@pytest.mark.parametrize("tip_mass", [0.0, 0.01, 0.05, 0.5])
def test_exact_frequencies_against_finite_elements(seed, tip_mass):
    arm = _arm(seed, tip_mass=tip_mass)
    fe = cantilever_frequencies_hz(arm.length, arm.youngs_modulus * arm.second_moment,
                                   arm.density * arm.area, tip_mass, count=6)
    np.testing.assert_allclose(exact_frequencies_hz(arm, 6), fe, rtol=MODES_RTOL)


def test_seed_shapes_match_eq3_in_high_precision_for_30_modes():
    roots = clamped_free_roots(30)
    xi = np.linspace(0, 1, 11)
    mpmath.mp.dps = 80

    def eq3(k, x):
        k = mpmath.mpf(k)
        zeta = -(mpmath.sin(k) + mpmath.sinh(k)) / (mpmath.cos(k) + mpmath.cosh(k))
        z = k * mpmath.mpf(x)
        return [mpmath.sin(z) - mpmath.sinh(z) + zeta * (mpmath.cos(z) - mpmath.cosh(z)),
                k * (mpmath.cos(z) - mpmath.cosh(z) + zeta * (-mpmath.sin(z) - mpmath.sinh(z))),
                k**2 * (-mpmath.sin(z) - mpmath.sinh(z) + zeta * (-mpmath.cos(z) - mpmath.cosh(z)))]

    shapes = [seed_mode_shape(roots, xi, derivative=d) for d in range(3)]
    for i, k in enumerate(roots):
        for j, x in enumerate(xi):
            ref = eq3(k, x)
            for d in range(3):
                scale = float(k) ** d
                assert abs(shapes[d][i, j] - float(ref[d])) < 1e-11 * scale


def test_naive_formula_would_fail_where_ours_does_not():
    # the reason for the stable form: the textbook expression loses every digit by mode 30
    k = clamped_free_roots(30)[-1]
    sigma = (math.sinh(k) - math.sin(k)) / (math.cosh(k) + math.cos(k))
    naive = math.cosh(k) - math.cos(k) - sigma * (math.sinh(k) - math.sin(k))
    ours = seed_mode_shape([k], [1.0])[0, 0] * sigma
    assert abs(abs(ours) - 2.0) < 1e-12
    assert abs(abs(naive) - 2.0) > 1e-3


def test_rayleigh_ritz_matrices_against_quadrature(seed):
    arm = seed.arm
    rr = rayleigh_ritz(arm, 12)
    nodes, weights = np.polynomial.legendre.leggauss(400)
    xi = (nodes + 1) / 2
    w = weights / 2 * arm.length
    shapes = seed_mode_shape(rr.beta_l, xi)
    curv = seed_mode_shape(rr.beta_l, xi, derivative=2) / arm.length**2
    rho_a = arm.density * arm.area
    tip = seed_mode_shape(rr.beta_l, [1.0])[:, 0]
    mass = rho_a * (shapes * w) @ shapes.T + arm.tip_mass * np.outer(tip, tip)
    stiff = arm.youngs_modulus * arm.second_moment * (curv * w) @ curv.T
    coupling = rho_a * shapes @ w + arm.tip_mass * tip
    np.testing.assert_allclose(rr.mass, mass, atol=1e-10 * np.abs(mass).max())
    np.testing.assert_allclose(rr.stiffness, stiff, atol=1e-9 * np.abs(stiff).max())
    np.testing.assert_allclose(rr.coupling, coupling, rtol=1e-10)
    assert np.abs(rr.mass - np.diag(np.diag(rr.mass))).max() > 0  # the tip mass couples them


def test_rayleigh_ritz_converges_from_above_to_exact(seed):
    exact = exact_frequencies_hz(seed.arm, 3)
    previous = np.inf
    for n in range(1, 16):
        first = rayleigh_ritz(seed.arm, n).frequencies_hz()[0]
        assert first >= exact[0] * (1 - 1e-12)
        assert first <= previous * (1 + 1e-12)
        previous = first
        if n >= 3:
            assert abs(first / exact[0] - 1) < 1e-4
    assert abs(rayleigh_ritz(seed.arm, 30).frequencies_hz()[0] / exact[0] - 1) < 1e-7


def test_static_tip_deflection_matches_cantilever_formula(seed):
    # under a uniform base acceleration a the arm is a cantilever loaded by -rho A a per length
    # and -m_t a at its tip: w(L) = -a (rho A L^4 / (8 EI) + m_t L^3 / (3 EI))
    arm = seed.arm
    rr = rayleigh_ritz(arm, 30)
    q = np.linalg.solve(rr.stiffness, -rr.coupling * 1.0)
    ei = arm.youngs_modulus * arm.second_moment
    expected = -(arm.density * arm.area * arm.length**4 / (8 * ei)
                 + arm.tip_mass * arm.length**3 / (3 * ei))
    assert abs(rr.tip_shape @ q / expected - 1) < 1e-6
    # root bending moment rho A L^2 / 2 + m_t L (per unit acceleration): curvature converges slowly
    moment = arm.density * arm.area * arm.length**2 / 2 + arm.tip_mass * arm.length
    assert abs(rr.root_curvature @ q / (-moment / ei) - 1) < 2e-2


@settings(max_examples=40, deadline=None)
@given(
    length=st.floats(0.1, 3.0), thickness=st.floats(5e-4, 0.02), width=st.floats(0.005, 0.3),
    modulus=st.floats(1e9, 4e11), density=st.floats(1000, 20000), tip_ratio=st.floats(0, 10),
    n=st.integers(1, 30),
)
def test_mass_matrix_symmetric_positive_definite(seed, length, thickness, width, modulus, density,
                                                 tip_ratio, n):
    arm = ArmParameters(length=length, width=width, thickness=thickness, youngs_modulus=modulus,
                        density=density, tip_mass=0.0)
    arm = ArmParameters(length=length, width=width, thickness=thickness, youngs_modulus=modulus,
                        density=density, tip_mass=tip_ratio * arm.mass)
    rr = rayleigh_ritz(arm, n)
    np.testing.assert_array_equal(rr.mass, rr.mass.T)
    assert np.linalg.eigvalsh(rr.mass).min() > 0
    assert np.all(np.isfinite(rr.stiffness)) and np.all(np.diag(rr.stiffness) > 0)


def test_mode_counts_outside_range_are_refused():
    with pytest.raises(ParameterError, match=r"modes = 31"):
        clamped_free_roots(31)
    with pytest.raises(ParameterError, match=r"modes = 0"):
        tip_mass_roots(0, 0.1)
