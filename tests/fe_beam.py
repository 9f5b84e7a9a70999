"""An independent reference: a finite-element cantilever with a tip mass (Hermite cubic elements).

Written from the textbook element matrices (e.g. Petyt, Introduction to Finite Element Vibration
Analysis, 2nd ed., Sec. 3.3), not from the package. Nodes carry (w, w'); node 0 is clamped.
"""

from __future__ import annotations

import numpy as np
from scipy import linalg


def cantilever_matrices(length: float, ei: float, rho_a: float, tip_mass: float, elements: int):
    """Global stiffness and consistent mass matrices with the clamped node's two DOFs removed."""
    le = length / elements
    k = ei / le**3 * np.array([
        [12, 6 * le, -12, 6 * le],
        [6 * le, 4 * le**2, -6 * le, 2 * le**2],
        [-12, -6 * le, 12, -6 * le],
        [6 * le, 2 * le**2, -6 * le, 4 * le**2],
    ])
    m = rho_a * le / 420 * np.array([
        [156, 22 * le, 54, -13 * le],
        [22 * le, 4 * le**2, 13 * le, -3 * le**2],
        [54, 13 * le, 156, -22 * le],
        [-13 * le, -3 * le**2, -22 * le, 4 * le**2],
    ])
    n = 2 * (elements + 1)
    kg = np.zeros((n, n))
    mg = np.zeros((n, n))
    for e in range(elements):
        s = slice(2 * e, 2 * e + 4)
        kg[s, s] += k
        mg[s, s] += m
    mg[-2, -2] += tip_mass
    # rotations in units of the element length keep both matrices' entries of one magnitude
    scale = np.tile([1.0, le], elements + 1)
    kg *= np.outer(scale, scale)
    mg *= np.outer(scale, scale)
    return kg[2:, 2:], mg[2:, 2:]


def cantilever_frequencies_hz(length, ei, rho_a, tip_mass, elements=40, count=6):
    """The lowest ``count`` natural frequencies in Hz, Richardson-extrapolated.

    Cubic Hermite elements converge as h^4 in frequency; finer meshes run into round-off
    (the stiffness matrix's condition number grows as elements^4), so the frequencies of
    ``elements`` and ``2 * elements`` are extrapolated: f = f_2n + (f_2n - f_n) / 15.
    """

    def solve(ne):
        kg, mg = cantilever_matrices(length, ei, rho_a, tip_mass, ne)
        w2 = linalg.eigh(kg, mg, eigvals_only=True)[:count]
        return np.sqrt(w2) / (2 * np.pi)

    coarse, fine = solve(elements), solve(2 * elements)
    return fine + (fine - coarse) / 15
