"""The flexible arm: exact natural frequencies, the seed's assumed modes, Rayleigh-Ritz matrices.

The arm is an Euler-Bernoulli strip of length L, clamped on the slider at x = 0, with the end
effector as a point mass m_t at x = L (seed Eqs. 1-9; docs/model.md, section 2).

- :func:`clamped_free_roots` and :func:`tip_mass_roots` solve the frequency equations
  ``1 + cos(bL) cosh(bL) = 0`` and, with the tip mass ratio ``mu = m_t / (rho A L)``,
  ``1 + cos cosh + mu bL (cos sinh - sin cosh) = 0`` (docs/model.md, Eq. M6), both divided by
  ``cosh(bL)`` so they stay finite at any mode number.
- :func:`seed_mode_shape` evaluates the seed's shapes (Eq. 3) and their derivatives with the
  growing and decaying exponentials written apart, so that 30 modes (bL near 93, where
  ``cosh(bL)`` is 1e40) lose no digits to the ``cosh - sinh`` cancellation.
- :func:`rayleigh_ritz` builds the mass, stiffness and slider-coupling matrices of the seed's
  shapes *with* the tip mass: the corrected seed Eqs. 8, 9 and 17 (MODEL_NOTES.md; docs/model.md,
  Eqs. M3-M5). With a tip mass the mass matrix is full, not diagonal.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import linalg, optimize

from ..errors import ParameterError, SolverError
from .parameters import ArmParameters

__all__ = [
    "ArmMatrices",
    "clamped_free_roots",
    "exact_frequencies_hz",
    "rayleigh_ritz",
    "seed_mode_shape",
    "tip_mass_roots",
]

MAX_MODES = 30


def _check_count(n: int) -> None:
    if not 1 <= n <= MAX_MODES:
        raise ParameterError(f"modes = {n} is outside the allowed range [1, {MAX_MODES}]")


def _clamped_free_equation(x: float) -> float:
    """(1 + cos x cosh x) / cosh x, finite for every x."""
    return math.cos(x) + 1.0 / math.cosh(x)


def clamped_free_roots(n: int) -> NDArray[np.float64]:
    """The first ``n`` roots ``k_i L`` of ``1 + cos(kL) cosh(kL) = 0`` (clamped-free, no tip mass).

    These are the seed's ``k_i L`` in Eq. 3: 1.8751, 4.6941, 7.8548, ... and tend to (2i-1) pi/2.
    Solved once for each ``n`` (every model the planners and the estimator build asks again).
    """
    _check_count(n)
    return _clamped_free_roots(n).copy()


@functools.lru_cache(maxsize=32)
def _clamped_free_roots(n: int) -> NDArray[np.float64]:
    roots = np.empty(n)
    for i in range(n):
        centre = (2 * i + 1) * math.pi / 2
        roots[i] = optimize.brentq(_clamped_free_equation, centre - 0.4, centre + 0.4, xtol=1e-15,
                                   rtol=4 * np.finfo(float).eps)
    return roots


def tip_mass_roots(n: int, mass_ratio: float) -> NDArray[np.float64]:
    """The first ``n`` roots ``bL`` of the clamped-free frequency equation with a tip point mass.

    Parameters
    ----------
    n
        Number of roots, 1..30.
    mass_ratio
        ``mu = m_t / (rho A L)``, the tip mass over the arm's mass, >= 0.

    Notes
    -----
    The equation (docs/model.md, Eq. M6) follows from the boundary conditions
    ``w(0) = w'(0) = 0``, ``EI w''(L) = 0`` and ``EI w'''(L) = -m_t omega^2 w(L)``. Divided by
    ``cosh(bL)`` it reads ``sech + cos + mu bL (cos tanh - sin) = 0``. Between two roots of the
    free equation it changes sign once, so a fine scan brackets each root for Brent's method.
    """
    _check_count(n)
    if not (mass_ratio >= 0 and math.isfinite(mass_ratio)):
        raise ParameterError(f"mass_ratio = {mass_ratio} must be finite and >= 0")

    def equation(x: float) -> float:
        return (1.0 / math.cosh(x) + math.cos(x)
                + mass_ratio * x * (math.cos(x) * math.tanh(x) - math.sin(x)))

    grid = np.arange(1e-3, (n + 1) * math.pi, 0.01)
    values = np.array([equation(x) for x in grid])
    changes = np.nonzero(np.sign(values[:-1]) * np.sign(values[1:]) < 0)[0]
    if len(changes) < n:
        raise SolverError(f"found {len(changes)} of {n} roots of the tip-mass frequency equation")
    return np.array([
        optimize.brentq(equation, grid[k], grid[k + 1], xtol=1e-15, rtol=4 * np.finfo(float).eps)
        for k in changes[:n]
    ])


def exact_frequencies_hz(arm: ArmParameters, n: int) -> NDArray[np.float64]:
    """Exact natural frequencies (Hz) of the clamped arm with its tip mass, first ``n`` modes.

    ``omega_i = (b_i L)^2 sqrt(E I / (rho A L^4))`` with ``b_i L`` from :func:`tip_mass_roots`
    (the seed's ``k_i^4 = rho A omega_i^2 / (E I)``, after Eq. 3).
    """
    roots = tip_mass_roots(n, arm.tip_mass / arm.mass)
    scale = math.sqrt(arm.youngs_modulus * arm.second_moment / (arm.density * arm.area))
    return roots**2 * scale / arm.length**2 / (2 * math.pi)


def _sigma(beta_l: NDArray[np.float64]) -> NDArray[np.float64]:
    """sigma = (sinh bL - sin bL) / (cosh bL + cos bL), written without overflow."""
    e = np.exp(-beta_l)
    # multiply numerator and denominator by 2 e^{-bL}
    return (1 - e * e - 2 * e * np.sin(beta_l)) / (1 + e * e + 2 * e * np.cos(beta_l))


def seed_mode_shape(beta_l: ArrayLike, xi: ArrayLike, derivative: int = 0) -> NDArray[np.float64]:
    """The seed's assumed mode shapes W_i (Eq. 3) and their x-derivatives, evaluated stably.

    Parameters
    ----------
    beta_l
        The roots ``k_i L`` (shape ``(n,)``), from :func:`clamped_free_roots`.
    xi
        Positions along the arm as fractions ``x / L`` in [0, 1] (shape ``(m,)``).
    derivative
        0 for W, 1..3 for the derivatives with respect to ``xi`` (divide by ``L**d`` for x).

    Returns
    -------
    ndarray, shape (n, m)
        ``W_i(xi_j)``. The seed's form ``sin - sinh + zeta (cos - cosh)`` with
        ``zeta = -(sin kL + sinh kL)/(cos kL + cosh kL)`` equals ``phi_i / sigma_i`` where
        ``phi = cosh - cos - sigma (sinh - sin)`` is the textbook shape, ``|phi(L)| = 2``.

    Notes
    -----
    ``cosh z - sigma sinh z = ((1 - sigma) e^z + (1 + sigma) e^-z) / 2`` and ``1 - sigma`` is
    of order ``e^-bL``, so ``(1 - sigma) e^z`` is computed as one factor ``e^{z - bL}`` times a
    bounded number (docs/model.md, Eq. M2). Nothing grows beyond 2 and no digits cancel.
    """
    b = np.atleast_1d(np.asarray(beta_l, dtype=float))[:, None]
    x = np.atleast_1d(np.asarray(xi, dtype=float))[None, :]
    if derivative not in (0, 1, 2, 3):
        raise ParameterError(f"derivative = {derivative} is outside the allowed range [0, 3]")
    sigma = _sigma(b)
    e_l = np.exp(-b)
    # (1 - sigma) e^z with z = bL xi: (1 - sigma) e^{bL} is bounded, times e^{bL (xi - 1)} <= 1
    one_minus_sigma_scaled = (2 * (e_l + np.cos(b) + np.sin(b))
                              / (1 + e_l * e_l + 2 * e_l * np.cos(b)))
    grow = one_minus_sigma_scaled * np.exp(b * (x - 1.0))
    decay = (1 + sigma) * np.exp(-b * x)
    z = b * x
    s, c = np.sin(z), np.cos(z)
    # hyperbolic parts: cosh z - sigma sinh z = (grow + decay) / 2,
    #                   sinh z - sigma cosh z = (grow - decay) / 2
    hyper_even = 0.5 * (grow + decay)
    hyper_odd = 0.5 * (grow - decay)
    if derivative == 0:
        phi = hyper_even - c + sigma * s
    elif derivative == 1:
        phi = b * (hyper_odd + s + sigma * c)
    elif derivative == 2:
        phi = b**2 * (hyper_even + c - sigma * s)
    else:
        phi = b**3 * (hyper_odd - s - sigma * c)
    return phi / sigma


@dataclass(frozen=True)
class ArmMatrices:
    """Rayleigh-Ritz matrices of the arm in the seed's assumed modes (corrected Eqs. 8, 9, 17)."""

    beta_l: NDArray[np.float64]
    """``k_i L`` of the assumed modes (seed Eq. 3), shape ``(n,)``."""
    mass: NDArray[np.float64]
    """``M_ij = rho A int W_i W_j dx + m_t W_i(L) W_j(L)`` in kg (corrected Eq. 8)."""
    stiffness: NDArray[np.float64]
    """``K_ij = E I int W_i'' W_j'' dx`` in N/m (Eq. 9; diagonal by orthogonality)."""
    coupling: NDArray[np.float64]
    """``c_i = rho A int W_i dx + m_t W_i(L)`` in kg: the arm is driven by ``-c y''`` (corrected
    Eqs. 14 and 17)."""
    tip_shape: NDArray[np.float64]
    """``W_i(L)``, dimensionless."""
    root_curvature: NDArray[np.float64]
    """``W_i''(0)`` in 1/m^2."""
    length: float
    """Arm length L in m, to evaluate shapes at physical positions."""

    @property
    def modes(self) -> int:
        """Number of assumed modes."""
        return len(self.beta_l)

    def frequencies_hz(self) -> NDArray[np.float64]:
        """Natural frequencies (Hz) of the clamped arm in this basis (Rayleigh-Ritz, from above)."""
        eigenvalues = linalg.eigh(self.stiffness, self.mass, eigvals_only=True)
        return np.sqrt(eigenvalues) / (2 * math.pi)


def rayleigh_ritz(arm: ArmParameters, n: int) -> ArmMatrices:
    """Mass, stiffness and coupling matrices of the arm in ``n`` of the seed's assumed modes.

    The clamped-free shapes are orthogonal: ``int_0^L phi_i phi_j dx = L delta_ij`` and
    ``int_0^L phi_i'' phi_j'' dx = (b_i^4 / L^3) delta_ij``, and ``int_0^L phi_i dx =
    2 sigma_i L / b_i`` (docs/model.md, Eqs. M3-M5). With ``W_i = phi_i / sigma_i`` these give
    the matrices in closed form; the tip mass adds the rank-one ``m_t W(L) W(L)^T``.
    """
    _check_count(n)
    beta_l = clamped_free_roots(n)
    sigma = _sigma(beta_l)
    rho_a = arm.density * arm.area
    ei = arm.youngs_modulus * arm.second_moment
    length = arm.length
    tip = seed_mode_shape(beta_l, [1.0])[:, 0]
    root_curv = seed_mode_shape(beta_l, [0.0], derivative=2)[:, 0] / length**2
    mass = np.diag(rho_a * length / sigma**2) + arm.tip_mass * np.outer(tip, tip)
    stiffness = np.diag(ei * beta_l**4 / length**3 / sigma**2)
    coupling = rho_a * 2.0 * length / beta_l + arm.tip_mass * tip
    return ArmMatrices(beta_l=beta_l, mass=mass, stiffness=stiffness, coupling=coupling,
                       tip_shape=tip, root_curvature=root_curv, length=length)
