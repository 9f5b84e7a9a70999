"""Frequency analysis of the coupled plant: every transfer path's Bode plot, peaks, zeros, modes.

The paths (python-control systems with named signals, so ``sys[out, in]`` picks them):

- ``supply_freq -> tip_deflection``, ``supply_freq -> slider_vel``, ``supply_freq -> root_strain``,
  ``load_torque -> tip_deflection``: from :func:`~mdfms_ctrl.model.plant.linear_model`;
- ``slider_accel -> tip_deflection``: the base excitation of the arm alone (its slider's motion
  prescribed, seed Eqs. 14-15 corrected): ``eta'' + 2 zeta w eta' + w^2 eta = -g a``.

:func:`find_peaks` locates resonances (local maxima of the magnitude) and anti-resonances (local
minima) on a logarithmic grid and refines each by golden-section search on the exact frequency
response, so a peak's frequency is accurate far below the grid's spacing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import control as ct
import numpy as np
from numpy.typing import NDArray
from scipy import optimize

from .plant import CoupledModel, linear_model

__all__ = [
    "PATHS",
    "Peak",
    "base_excitation_model",
    "bode_summary",
    "find_peaks",
    "frequency_values",
    "modal_table",
    "path_system",
]

PATHS = (
    ("supply_freq", "tip_deflection"),
    ("supply_freq", "slider_vel"),
    ("slider_accel", "tip_deflection"),
    ("load_torque", "tip_deflection"),
    ("supply_freq", "root_strain"),
)
"""The analysed transfer paths, (input, output)."""


@dataclass(frozen=True)
class Peak:
    """A resonance or anti-resonance: frequency in Hz and magnitude in dB."""

    freq_hz: float
    magnitude_db: float


def base_excitation_model(model: CoupledModel) -> ct.StateSpace:
    """The arm on a prescribed slider: input ``slider_accel`` (m/s^2), outputs ``tip_deflection``
    (m) and ``root_strain``; states the clamped arm's modal coordinates and rates."""
    n = model.modes
    w = model.arm_frequencies
    zeta = np.array(model.design.model.damping(n))
    a = np.block([[np.zeros((n, n)), np.eye(n)], [-np.diag(w**2), -np.diag(2 * zeta * w)]])
    b = np.concatenate([np.zeros(n), -model.modal_coupling])[:, None]
    c = np.vstack([np.concatenate([model.tip_gain, np.zeros(n)]),
                   np.concatenate([model.strain_gain, np.zeros(n)])])
    return ct.ss(a, b, c, np.zeros((2, 1)), inputs=["slider_accel"],
                 outputs=["tip_deflection", "root_strain"],
                 states=[*(f"mode{i + 1}" for i in range(n)),
                         *(f"mode{i + 1}_rate" for i in range(n))], name="arm_base_excitation")


def path_system(model: CoupledModel, source: str, sink: str, *,
                supply_freq: float | None = None) -> ct.StateSpace:
    """The SISO system of one path (see :data:`PATHS`)."""
    if source == "slider_accel":
        return base_excitation_model(model)[sink, source]
    return linear_model(model, supply_freq=supply_freq)[sink, source]


MODAL_CONDITION_LIMIT = 1e6
"""The eigenvector matrix's condition number up to which :func:`frequency_values` sums the modal
residues (its relative error about this times the rounding error); above it, python-control's own
evaluation."""


def frequency_values(sys: ct.StateSpace, w: NDArray | float) -> NDArray[np.complex128]:
    """``G(j w)`` of a SISO system at the angular frequencies ``w`` (rad/s).

    By the eigen-decomposition ``A = V L V^-1``: ``G(s) = sum_i r_i / (s - l_i) + D`` with the
    residues ``r_i = (C V)_i (V^-1 B)_i``, one sum of ``n`` terms a frequency instead of
    python-control's linear solve (150 times faster on the 14-state plant; the same values to
    1e-9 relative, 1e-7 at an undamped arm's poles: tests/test_analysis.py). Where ``V`` is
    ill-conditioned (above :data:`MODAL_CONDITION_LIMIT`; a defective ``A``), python-control's
    evaluation."""
    w = np.atleast_1d(np.asarray(w, dtype=float))
    a, b, c, d = (np.asarray(m, dtype=float) for m in (sys.A, sys.B, sys.C, sys.D))
    if a.shape[0] == 0:
        return np.full(w.shape, complex(d[0, 0]))
    poles, vectors = np.linalg.eig(a)
    if not np.linalg.cond(vectors) <= MODAL_CONDITION_LIMIT:
        return np.asarray(sys(1j * w), dtype=complex).ravel()
    residues = (c @ vectors)[0] * np.linalg.solve(vectors, b)[:, 0]
    return (residues[None, :] / (1j * w[:, None] - poles[None, :])).sum(axis=1) + d[0, 0]


def _magnitude(sys: ct.StateSpace, freq_hz: NDArray | float) -> NDArray:
    w = 2 * math.pi * np.atleast_1d(np.asarray(freq_hz, dtype=float))
    return np.abs(frequency_values(sys, w))


def _near(freq: float, candidates: NDArray, tolerance: float = 0.02) -> bool:
    return bool(len(candidates)) and bool(np.min(np.abs(candidates / freq - 1)) < tolerance)


def find_peaks(sys: ct.StateSpace, *, f_min: float = 0.1, f_max: float = 500.0,
               points: int = 4000) -> tuple[list[Peak], list[Peak]]:
    """Resonances and anti-resonances of a SISO system between ``f_min`` and ``f_max`` (Hz).

    Local extrema of ``|H|`` on a log grid, each refined by a bounded scalar search on ``log f``
    between its grid neighbours (relative accuracy about 1e-9). A maximum counts as a resonance
    only within 2 % of a lightly damped pole's natural frequency (a maximum between two
    anti-resonances is not one); a minimum as an anti-resonance only near a lightly damped zero.
    """
    poles = _light(np.asarray(sys.poles()))
    zeros_ = _light(np.asarray(sys.zeros()))
    grid = np.logspace(math.log10(f_min), math.log10(f_max), points)
    mag = _magnitude(sys, grid)
    log_mag = np.log(np.maximum(mag, 1e-300))
    peaks, zeros = [], []
    for i in range(1, points - 1):
        is_max = log_mag[i] > log_mag[i - 1] and log_mag[i] >= log_mag[i + 1]
        is_min = log_mag[i] < log_mag[i - 1] and log_mag[i] <= log_mag[i + 1]
        if not (is_max or is_min):
            continue
        sign = -1.0 if is_max else 1.0

        def objective(log_f: float, sign: float = sign) -> float:
            return sign * float(np.log(_magnitude(sys, 10.0**log_f)[0] + 1e-300))

        res = optimize.minimize_scalar(objective, bounds=(math.log10(grid[i - 1]),
                                                          math.log10(grid[i + 1])),
                                       method="bounded", options={"xatol": 1e-12})
        f = 10.0 ** float(res.x)
        peak = Peak(freq_hz=f, magnitude_db=20 * math.log10(float(_magnitude(sys, f)[0])))
        if is_max and _near(f, poles):
            peaks.append(peak)
        elif is_min and _near(f, zeros_):
            zeros.append(peak)
    return peaks, zeros


def _light(roots: NDArray) -> NDArray:
    """Natural frequencies (Hz) of the oscillatory roots with damping below 0.3."""
    osc = roots[np.abs(roots.imag) > 1e-9]
    wn = np.abs(osc)
    return wn[(-osc.real / np.maximum(wn, 1e-300)) < 0.3] / (2 * math.pi)


def modal_table(model: CoupledModel) -> list[dict[str, float]]:
    """The clamped arm's modes (Rayleigh-Ritz, with the tip mass) beside the coupled plant's."""
    from .beam import exact_frequencies_hz
    from .plant import coupled_modes

    exact = exact_frequencies_hz(model.design.arm, model.modes)
    plant = coupled_modes(model)
    rows = []
    for i in range(model.modes):
        freq, damping = plant[i] if i < len(plant) else (math.nan, math.nan)
        rows.append({"mode": i + 1, "exact_arm_hz": float(exact[i]),
                     "rayleigh_ritz_arm_hz": float(model.arm_frequencies[i] / (2 * math.pi)),
                     "coupled_plant_hz": freq, "coupled_damping": damping,
                     "modal_coupling_kg05": float(model.modal_coupling[i]),
                     "tip_participation": float(model.modal_coupling[i] * model.tip_gain[i])})
    return rows


def bode_summary(model: CoupledModel) -> dict[str, dict[str, list[dict[str, float]]]]:
    """Peaks and anti-resonances of every path of :data:`PATHS`, as JSON-ready dicts."""
    out = {}
    for source, sink in PATHS:
        peaks, zeros = find_peaks(path_system(model, source, sink))
        out[f"{source}->{sink}"] = {
            "resonances": [{"freq_hz": p.freq_hz, "magnitude_db": p.magnitude_db} for p in peaks],
            "antiresonances": [{"freq_hz": z.freq_hz, "magnitude_db": z.magnitude_db}
                               for z in zeros],
        }
    return out
