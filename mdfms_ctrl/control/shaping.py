"""Input shapers: ZV, ZVD, ZVDD, EI, two- and three-hump EI, for damped modes, and their use.

A shaper is a sequence of impulses (amplitudes ``A_i`` summing to 1 at times ``t_i``); convolving a
command with it cancels the residual vibration of the mode it was designed for. For a mode of natural
frequency ``omega`` and damping ``zeta`` the residual vibration left by a shaper, relative to a single
unit impulse, is (Singer and Seering 1990, J. Dyn. Syst. Meas. Control 112, 76; docs/controllers.md)::

    V(omega, zeta) = e^{-zeta omega t_n} sqrt( (sum A_i e^{zeta omega t_i} cos(omega_d t_i))^2
                                             + (sum A_i e^{zeta omega t_i} sin(omega_d t_i))^2 )

Designs (``T_d = 2 pi / omega_d`` is the damped period, ``K = exp(-zeta pi / sqrt(1 - zeta^2))``):

- ZV: ``[1, K] / (1 + K)`` at ``[0, T_d/2]``; ZVD: ``[1, 2K, K^2] / (1 + K)^2`` at ``[0, T_d/2, T_d]``;
  ZVDD: ``[1, 3K, 3K^2, K^3] / (1 + K)^3`` (Singer and Seering 1990);
- EI with tolerance ``V``: ``[(1 + V)/4, (1 - V)/2, (1 + V)/4]``; two-hump EI:
  ``A_1 = (3 X^2 + 2 X + 3 V^2) / (16 X)``, ``X = (V^2 (sqrt(1 - V^2) + 1))^(1/3)``,
  ``[A_1, 1/2 - A_1, 1/2 - A_1, A_1]``; three-hump EI: ``A_1 = (1 + 3V + 2 sqrt(2 V (V + 1))) / 16``,
  ``A_2 = (1 - V)/4``, ``[A_1, A_2, 1 - 2 (A_1 + A_2), A_2, A_1]``; all at multiples of ``T_d / 2``
  (Singhose, Seering and Singer 1994; Singhose et al. 1997). For a damped mode the undamped EI
  amplitudes are multiplied by ``K^i`` and renormalised, which keeps ``V`` at the design frequency
  exactly (the factor ``e^{zeta omega t_i} = K^-i`` cancels), as the ZV family's ``K`` powers do.

Multi-mode shapers are convolutions of single-mode ones (:meth:`Shaper.convolve`);
:meth:`Shaper.aligned` moves each impulse onto the sample grid by splitting it between its two
neighbouring samples in proportion to its distance (which preserves the impulse's area and first
moment); :func:`shape_move` convolves a :class:`~mdfms_ctrl.control.moves.Move` with a shaper.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..checks import check_number
from ..errors import ParameterError
from .moves import MAX_MOVE_DURATION, Move

__all__ = [
    "SHAPER_KINDS",
    "Shaper",
    "design_shaper",
    "insensitivity_width",
    "residual_vibration",
    "shape_move",
    "single_mode_shaper",
    "tolerance_for_settling",
]

SHAPER_KINDS = ("zv", "zvd", "zvdd", "ei", "ei2", "ei3")

SHAPER_IMPULSES = {"zv": 1, "zvd": 2, "zvdd": 3, "ei": 2, "ei2": 3, "ei3": 4}
"""Each shaper's duration in half periods of its mode."""


@dataclass(frozen=True)
class Shaper:
    """An impulse sequence: amplitudes summing to 1 at increasing times (s)."""

    amplitudes: NDArray[np.float64]
    times: NDArray[np.float64]
    name: str = "shaper"

    @property
    def duration(self) -> float:
        """Time of the last impulse, s: how much longer a shaped move lasts."""
        return float(self.times[-1])

    def convolve(self, other: Shaper) -> Shaper:
        """The shaper that applies ``self`` and then ``other`` (impulses at equal times merged)."""
        times = (self.times[:, None] + other.times[None, :]).ravel()
        amps = (self.amplitudes[:, None] * other.amplitudes[None, :]).ravel()
        return _merge(times, amps, f"{self.name}*{other.name}")

    def aligned(self, dt: float) -> Shaper:
        """The shaper on the sample grid ``k dt``: each impulse split between its neighbours."""
        dt = check_number("dt", dt, "s", low=0, low_open=True)
        pos = self.times / dt
        low = np.floor(pos + 1e-9)
        frac = np.clip(pos - low, 0.0, 1.0)
        times = np.concatenate([low, low + 1]) * dt
        amps = np.concatenate([self.amplitudes * (1 - frac), self.amplitudes * frac])
        keep = amps != 0
        return _merge(times[keep], amps[keep], f"{self.name}@{dt:g}s", tol=dt * 1e-6)


def _merge(times: NDArray, amps: NDArray, name: str, tol: float = 1e-12) -> Shaper:
    order = np.argsort(times, kind="stable")
    times, amps = times[order], amps[order]
    merged_t: list[float] = []
    merged_a: list[float] = []
    for t, a in zip(times, amps, strict=True):
        if merged_t and abs(t - merged_t[-1]) <= tol:
            merged_a[-1] += a
        else:
            merged_t.append(float(t))
            merged_a.append(float(a))
    return Shaper(amplitudes=np.array(merged_a), times=np.array(merged_t), name=name)


def _check_mode(freq_hz: float, damping: float) -> tuple[float, float]:
    freq_hz = check_number("mode frequency", freq_hz, "Hz", low=0, low_open=True)
    damping = check_number("mode damping ratio", damping, low=0, high=1, high_open=True)
    return freq_hz, damping


def single_mode_shaper(kind: str, freq_hz: float, damping: float = 0.0, *,
                       tolerance: float = 0.05) -> Shaper:
    """A shaper of ``kind`` (``zv``, ``zvd``, ``zvdd``, ``ei``, ``ei2``, ``ei3``) for one mode.

    Parameters
    ----------
    kind
        The shaper family.
    freq_hz, damping
        The mode's natural frequency (Hz) and damping ratio.
    tolerance
        ``V``, the residual vibration the EI family allows at the design frequency (0 < V < 1).
    """
    freq_hz, damping = _check_mode(freq_hz, damping)
    if kind not in SHAPER_KINDS:
        raise ParameterError(f"shaper = {kind!r} is not one of " + ", ".join(SHAPER_KINDS))
    if kind.startswith("ei"):
        tolerance = check_number("tolerance V", tolerance, low=0, high=1, low_open=True,
                                 high_open=True)
    root = math.sqrt(1 - damping * damping)
    half_period = 0.5 / (freq_hz * root)
    if half_period * SHAPER_IMPULSES[kind] > MAX_MOVE_DURATION:
        raise ParameterError(
            f"mode frequency = {freq_hz:g} Hz makes a {kind} shaper "
            f"{half_period * SHAPER_IMPULSES[kind]:.3g} s long: at most {MAX_MOVE_DURATION:g} s "
            "allowed (is the arm's first mode far below what a drive can shape?)")
    k = math.exp(-damping * math.pi / root)
    amps = _damped(_undamped_amplitudes(kind, tolerance), k)
    if kind in ("ei", "ei3") and damping > 0:
        # the K^i scaling divides V at the design frequency by sum(A_i K^i) / K^n: solve for the
        # undamped tolerance that gives exactly V there (a contraction; a few iterations)
        v_in = tolerance
        for _ in range(50):
            amps = _damped(_undamped_amplitudes(kind, v_in), k)
            v_out = abs(float(np.sum(amps * (-1.0) ** np.arange(len(amps))
                                     * k ** -np.arange(len(amps)))) * k ** (len(amps) - 1))
            if abs(v_out - tolerance) < 1e-14:
                break
            v_in = min(v_in * tolerance / v_out, 0.999)
    return Shaper(amplitudes=amps, times=half_period * np.arange(len(amps)),
                  name=f"{kind}({freq_hz:.4g} Hz)")


def _undamped_amplitudes(kind: str, v: float) -> NDArray[np.float64]:
    """The undamped shaper's amplitudes at multiples of half the period (module docstring)."""
    if kind == "zv":
        return np.array([1.0, 1.0]) / 2
    if kind == "zvd":
        return np.array([1.0, 2.0, 1.0]) / 4
    if kind == "zvdd":
        return np.array([1.0, 3.0, 3.0, 1.0]) / 8
    if kind == "ei":
        return np.array([(1 + v) / 4, (1 - v) / 2, (1 + v) / 4])
    if kind == "ei2":
        x = (v * v * (math.sqrt(1 - v * v) + 1)) ** (1 / 3)
        a1 = (3 * x * x + 2 * x + 3 * v * v) / (16 * x)
        return np.array([a1, 0.5 - a1, 0.5 - a1, a1])
    a1 = (1 + 3 * v + 2 * math.sqrt(2 * v * (v + 1))) / 16
    a2 = (1 - v) / 4
    return np.array([a1, a2, 1 - 2 * (a1 + a2), a2, a1])


def _damped(amplitudes: NDArray[np.float64], k: float) -> NDArray[np.float64]:
    """Amplitudes times K^i, renormalised to sum 1."""
    out = amplitudes * k ** np.arange(len(amplitudes))
    return out / out.sum()


def design_shaper(kind: str, modes: Sequence[tuple[float, float]], *, tolerance: float = 0.05,
                  dt: float | None = None) -> Shaper:
    """A multi-mode shaper: one ``kind`` shaper per ``(freq_hz, damping)`` mode, convolved.

    With ``dt`` the result is aligned to the sample grid (:meth:`Shaper.aligned`).
    """
    if not modes:
        raise ParameterError("design_shaper needs at least one mode")
    shaper = single_mode_shaper(kind, *modes[0], tolerance=tolerance)
    for mode in modes[1:]:
        shaper = shaper.convolve(single_mode_shaper(kind, *mode, tolerance=tolerance))
    shaper = Shaper(shaper.amplitudes, shaper.times, name=f"{kind} x{len(modes)} modes")
    return shaper if dt is None else shaper.aligned(dt)


def residual_vibration(shaper: Shaper, freq_hz: ArrayLike, damping: float = 0.0
                       ) -> NDArray[np.float64]:
    """Residual vibration of a mode after the shaper, relative to one unit impulse (module doc)."""
    freq = np.asarray(freq_hz, dtype=float)
    if not np.all(np.isfinite(freq)):
        raise ParameterError("freq_hz must be finite (Hz)")
    damping = check_number("damping", damping, low=0, high=1, high_open=True)
    w = 2 * math.pi * freq[..., None]
    wd = w * math.sqrt(1 - damping * damping)
    t = shaper.times
    weight = shaper.amplitudes * np.exp(damping * w * (t - t[-1]))
    c = np.sum(weight * np.cos(wd * t), axis=-1)
    s = np.sum(weight * np.sin(wd * t), axis=-1)
    return np.sqrt(c * c + s * s)


def insensitivity_width(shaper: Shaper, freq_hz: float, damping: float = 0.0, *,
                        level: float = 0.05) -> float:
    """Width, in frequency over ``freq_hz``, of the band around ``freq_hz`` where V <= ``level``.

    The band is the connected interval of frequency ratios containing the ratio closest to 1 at
    which V <= level, found on a grid of 1e-4 in ratio.
    """
    ratios = np.arange(0.2, 2.5, 1e-4)
    # (1 + 1e-9): the EI family's humps touch the level exactly at the design frequency
    ok = residual_vibration(shaper, ratios * freq_hz, damping) <= level * (1 + 1e-9)
    if not ok.any():
        return 0.0
    centre = int(np.argmin(np.where(ok, np.abs(ratios - 1), np.inf)))
    lo = centre
    while lo > 0 and ok[lo - 1]:
        lo -= 1
    hi = centre
    while hi < len(ok) - 1 and ok[hi + 1]:
        hi += 1
    return float(ratios[hi] - ratios[lo])


def tolerance_for_settling(tip_tolerance: float, unshaped_residual: float) -> float:
    """The EI family's ``V`` for a settling tolerance: the tolerated fraction of the unshaped
    residual vibration, ``tip_tolerance / unshaped_residual``, kept within [0.005, 0.25]."""
    if not (tip_tolerance > 0 and unshaped_residual > 0):
        raise ParameterError(
            f"tip tolerance {tip_tolerance} m and unshaped residual {unshaped_residual} m must be > 0"
        )
    return float(np.clip(tip_tolerance / unshaped_residual, 0.005, 0.25))


def shape_move(move: Move, shaper: Shaper) -> Move:
    """The move convolved with the shaper: ``y_s(t) = sum_i A_i y(t - t_i)``, likewise y' and y''."""
    amps, times = shaper.amplitudes, shaper.times
    if move.duration + shaper.duration > MAX_MOVE_DURATION:
        raise ParameterError(
            f"the shaped move would last {move.duration + shaper.duration:.3g} s: at most "
            f"{MAX_MOVE_DURATION:g} s allowed")

    def combine(fn):
        def shaped(t: ArrayLike) -> NDArray[np.float64]:
            t = np.asarray(t, dtype=float)
            return np.sum(amps * fn(t[..., None] - times), axis=-1)
        return shaped

    return Move(distance=move.distance, duration=move.duration + shaper.duration,
                position=combine(move.position), velocity=combine(move.velocity),
                acceleration=combine(move.acceleration), name=f"{move.name} {shaper.name}")
