"""The machine's own limits: how short a rest-to-rest move can be, whatever the controller.

Three minimum times of a move of ``distance`` under the speed limit ``v_max``, the acceleration limit
``a_max`` and the tip bound, none of them a controller's:

- **rigid**: the trapezoid (triangular when ``v_max`` is not reached): the closed form of
  :func:`~mdfms_ctrl.control.planner.rigid_minimum_time`;
- **vibration-free**: the shortest move of an *ideal* slider (its acceleration the decision, held
  over the steps of :func:`limit_grid`; no drive, no lag) that ends with the arm's lowest modes at
  rest (:func:`resting_modes`) and keeps the tip within the bound all along;
- **robust**: the same that leaves every arm of the band (first-mode errors ``-band .. +band``,
  :data:`BAND_SPACING` apart, Young's modulus scaled by ``(1 + e)^2``) within the settling
  tolerance at its end: each resting mode's amplitude ``sqrt(eta^2 + (eta' / w)^2)`` bounded
  through the polygon circumscribing its circle (:data:`POLYGON` sides), the tip's residual the
  sum of the modes' amplitudes times their tip gains. The polygon and the arms between the band's
  samples make it a relaxation: the time is a lower bound of the true robust minimum.

The arm is the design's coupled model on a prescribed slider (docs/model.md, section 4: ``eta_i'' +
2 zeta_i w_i eta_i' + w_i^2 eta_i = -g_i y''``, the tip ``sum t_i eta_i``), each mode's response to
the held acceleration exact (its zero-order-hold matrices). A duration is feasible when the linear
program of its constraints has a solution (SciPy's HiGHS); the fewest steps that are is found by
bisection from the rigid minimum (the answers are kept on disk with the plans). A controller
settles no sooner than the vibration-free limit of its move: ``move --json`` and the report say
how far from it each one is.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray
from scipy import linalg, optimize

from ..errors import SolverError
from ..model.metrics import Tolerances
from ..model.parameters import design_to_mapping
from ..model.plant import CoupledModel
from .plan_cache import cache_key, load_arrays, store_arrays
from .planner import rigid_minimum_time

__all__ = [
    "BAND_SPACING",
    "POLYGON",
    "MachineLimits",
    "limit_grid",
    "machine_limits",
    "minimum_steps",
    "resting_modes",
]

POLYGON = 8
"""Sides of the polygon that bounds each mode's residual amplitude from outside (its inscribed
circle is the amplitude's; its corners reach 1 / cos(pi/8) = 1.08 of it)."""

BAND_GRID_PERIODS = 30
"""The robust limit's step is this fraction of the first-mode period (or the vibration-free limit's
step, if coarser): its programs hold every arm of the band, and its resolution is still a few
thousandths of the move."""

BAND_SPACING = 0.01
"""First-mode error between the robust limit's arms (the arms between them are left out)."""

CUTS = 8
"""Arms the robust limit's cutting-plane method adds at a time (the worst the last solution left
over the tolerance)."""

REST_SHARE = 0.01
"""A mode is left at rest when its quasi-static tip deflection under ``a_max`` exceeds this share
of the settling tolerance (:func:`resting_modes`): a smaller one cannot be seen at the tolerance."""

BAND_REST_SHARE = 0.2
"""The robust limit bounds the residual of the modes whose quasi-static tip deflection exceeds this
share of the tolerance (the rest can leave a few per cent of it at most; leaving them out keeps the
program a relaxation, its time a lower bound)."""

IPM_TIME_LIMIT = 10.0
"""Seconds HiGHS' interior-point method may take on one program before its dual simplex does."""

RETRY_OPTIONS = {"presolve": False, "primal_feasibility_tolerance": 1e-9,
                 "dual_feasibility_tolerance": 1e-9}
"""HiGHS' options of the second attempt: no presolve, feasibility to 1e-9 (its defaults 1e-7)."""

LP_TIME_LIMIT = 120.0
"""Seconds its dual simplex may take (past it, a SolverError)."""

LONGEST_PERIODS = 6
"""The limits are searched up to the rigid minimum plus this many first-mode periods."""


@dataclass(frozen=True)
class MachineLimits:
    """The limits of one move on one machine (module docstring), s; ``None`` where there is none
    within the rigid minimum plus :data:`LONGEST_PERIODS` first-mode periods. ``grid_s`` is the
    limits' step (their resolution), ``resting_modes`` how many modes they leave at rest,
    ``tip_bound_m`` the bound they hold and ``band`` the robust limit's (0: none)."""

    rigid_s: float
    vibration_free_s: float | None
    robust_s: float | None
    grid_s: float
    resting_modes: int
    tip_bound_m: float
    band: float

    def as_json(self) -> dict[str, Any]:
        """Plain JSON values (the ``limits`` command, ``move --json``'s ``limits``)."""
        return {"rigid_minimum_s": self.rigid_s, "vibration_free_minimum_s": self.vibration_free_s,
                "robust_minimum_s": self.robust_s, "grid_s": self.grid_s,
                "resting_modes": self.resting_modes, "tip_bound_m": self.tip_bound_m,
                "band": self.band}


def limit_grid(model: CoupledModel, distance: float, v_max: float, a_max: float) -> float:
    """The limits' step, s: a sixtieth of the first-mode period or a two-hundred-and-fiftieth of
    the rigid minimum, the finer, but no finer than a six-hundredth of the rigid minimum (on a
    stiff arm whose first mode is far faster than the move; each mode's response to a held
    acceleration is exact however long the step)."""
    period = 2 * math.pi / float(model.arm_frequencies[0])
    rigid = rigid_minimum_time(distance, v_max, a_max)
    return max(min(period / 60, rigid / 250), rigid / 600)


def resting_modes(model: CoupledModel, a_max: float, tolerance: float = Tolerances().tip, *,
                  share: float = REST_SHARE) -> int:
    """How many of the lowest modes a vibration-free move leaves at rest: up to the highest whose
    quasi-static tip deflection under ``a_max``, ``|t_i g_i| a_max / w_i^2``, exceeds ``share``
    of the ``tolerance`` (at least the first)."""
    static = (np.abs(np.asarray(model.tip_gain) * np.asarray(model.modal_coupling)) * a_max
              / np.asarray(model.arm_frequencies) ** 2)
    above = np.flatnonzero(static > share * tolerance)
    return int(above.max()) + 1 if above.size else 1


def _mode_matrices(w: float, zeta: float, g: float, dt: float) -> tuple[NDArray, NDArray]:
    """The zero-order-hold matrices of ``(eta, eta')`` under a held slider acceleration."""
    a = np.array([[0.0, 1.0], [-w * w, -2 * zeta * w]])
    b = np.array([[0.0], [-g]])
    big = linalg.expm(np.block([[a, b], [np.zeros((1, 3))]]) * dt)
    return big[:2, :2], big[:2, 2]


def _impulses(phi: NDArray, gamma: NDArray, n: int) -> NDArray:
    """``phi^m gamma`` for ``m = 0 .. n-1``: shape ``(n, 2)``."""
    out = np.empty((n, 2))
    x = gamma
    for m in range(n):
        out[m] = x
        x = phi @ x
    return out


class _Arm:
    """One arm's modes on a prescribed slider, at the limits' step."""

    def __init__(self, model: CoupledModel, dt: float, scale: float = 1.0) -> None:
        self.w = np.asarray(model.arm_frequencies, dtype=float) * scale
        self.tip = np.asarray(model.tip_gain, dtype=float)
        self.g = np.asarray(model.modal_coupling, dtype=float)
        zeta = model.design.model.damping(model.modes)
        self.modes = [_mode_matrices(float(w), z, float(g), dt)
                      for w, z, g in zip(self.w, zeta, model.modal_coupling, strict=True)]

    def end_rows(self, i: int, n: int) -> NDArray:
        """Mode ``i``'s ``(eta, eta')`` after ``n`` steps per unit acceleration of each step:
        shape ``(2, n)``."""
        return _impulses(*self.modes[i], n)[::-1].T

    def tip_rows(self, n: int) -> NDArray:
        """The tip's deflection after each step per unit acceleration of each: ``(n, n)``."""
        h = sum(t * _impulses(phi, gamma, n)[:, 0] for t, (phi, gamma) in
                zip(self.tip, self.modes, strict=True))
        return linalg.toeplitz(h, np.zeros(n))


def _solve(arms: list[_Arm], n: int, dt: float, *, distance: float, v_max: float, a_max: float,
           tip_bound: float, stroke: float, resting: int, tolerance: float | None
           ) -> NDArray | None:
    """The accelerations of a move of ``n`` steps that meets every constraint of the module
    docstring (``arms[0]`` the nominal arm; ``tolerance`` None: its resting modes at rest), or
    None when there is none. With a ``tolerance``, the move that leaves the largest residual over
    ``arms[1:]`` least, which must be within the tolerance.

    The program is sparse: each step's acceleration ``a_k``, the slider's speed and position and
    the nominal arm's modal states after it are variables tied by their recurrences (the
    zero-order-hold matrices); the band's arms enter through their resting modes' end states, a
    dense row each, and the polygon's faces on them."""
    nominal = arms[0]
    modes = len(nominal.modes)
    per = 3 + 2 * modes  # a, v, y, then (eta, eta') per mode, for each step
    band = arms[1:] if tolerance is not None else []
    ends = 2 * resting * len(band)  # (eta, eta'/w) at the end, per arm and resting mode
    amps = resting * len(band)  # each one's amplitude bound
    width = n * per + ends + amps + (1 if band else 0)
    rows, cols, vals, lower, upper = [], [], [], [], []

    def row(entries: list[tuple[int, float]], low: float, high: float) -> None:
        r = len(lower)
        for c, v in entries:
            rows.append(r)
            cols.append(c)
            vals.append(v)
        lower.append(low)
        upper.append(high)

    def var(k: int, q: int) -> int:  # q: 0 a, 1 v, 2 y, 3 + 2i eta_i, 4 + 2i eta_i'
        return k * per + q

    # each mode's states in units of its quasi-static deflection under a_max (and that times w):
    # of order one, whatever the mode (the program is badly scaled in eta's own units); the band's
    # end states likewise, their amplitudes' budget and the worst residual in tolerances (in
    # metres, the worst's 1e-6 are below HiGHS' feasibility tolerance, and its methods stalled)
    size = np.array([max(abs(float(g)) * a_max / float(w) ** 2, 1e-300)
                     for g, w in zip(nominal.g, nominal.w, strict=True)])
    scaled = []
    for (phi, gamma), s, w in zip(nominal.modes, size, nominal.w, strict=True):
        d = np.array([s, s * w])
        scaled.append((phi * d[None, :] / d[:, None], gamma / d))

    for k in range(n):
        previous = [] if k == 0 else [(var(k - 1, 1), -1.0)]
        row([(var(k, 1), 1.0), *previous, (var(k, 0), -dt)], 0.0, 0.0)
        step_y = [] if k == 0 else [(var(k - 1, 2), -1.0), (var(k - 1, 1), -dt)]
        row([(var(k, 2), 1.0), *step_y, (var(k, 0), -0.5 * dt * dt)], 0.0, 0.0)
        for i, (phi, gamma) in enumerate(scaled):
            for m in range(2):
                entries = [(var(k, 3 + 2 * i + m), 1.0), (var(k, 0), -gamma[m])]
                if k:
                    entries += [(var(k - 1, 3 + 2 * i), -phi[m, 0]),
                                (var(k - 1, 4 + 2 * i), -phi[m, 1])]
                row(entries, 0.0, 0.0)
        row([(var(k, 3 + 2 * i), nominal.tip[i] * size[i]) for i in range(modes)], -tip_bound,
            tip_bound)
    if band:
        start_end, start_amp, worst = n * per, n * per + ends, width - 1
        angles = np.arange(POLYGON) * math.pi / POLYGON
        for b, arm in enumerate(band):
            budget = [(worst, -1.0)]
            for i in range(resting):
                e = start_end + 2 * (b * resting + i)
                end = arm.end_rows(i, n)
                for m, scale in ((0, 1.0 / size[i]), (1, 1.0 / (arm.w[i] * size[i]))):
                    row([(e + m, -1.0), *((var(k, 0), scale * end[m, k]) for k in range(n))],
                        0.0, 0.0)
                s = start_amp + b * resting + i
                for theta in angles:  # |cos eta + sin eta'/w| <= s
                    face = [(e, math.cos(theta)), (e + 1, math.sin(theta))]
                    row([*face, (s, -1.0)], -np.inf, 0.0)
                    row([(c, -v) for c, v in face] + [(s, -1.0)], -np.inf, 0.0)
                budget.append((s, abs(arm.tip[i]) * size[i] / tolerance))
            row(budget, -np.inf, 0.0)  # the arm's residual within the worst
    bounds_low = np.full(width, -np.inf)
    bounds_high = np.full(width, np.inf)
    sign = 1.0 if distance > 0 else -1.0
    for k in range(n):
        bounds_low[var(k, 0)], bounds_high[var(k, 0)] = -a_max, a_max
        bounds_low[var(k, 1)], bounds_high[var(k, 1)] = -v_max, v_max
        bounds_low[var(k, 2)], bounds_high[var(k, 2)] = sorted((0.0, sign * stroke))
    last = n - 1
    bounds_low[var(last, 2)] = bounds_high[var(last, 2)] = distance
    bounds_low[var(last, 1)] = bounds_high[var(last, 1)] = 0.0
    if not band:
        for i in range(resting):
            for m in range(2):
                bounds_low[var(last, 3 + 2 * i + m)] = bounds_high[var(last, 3 + 2 * i + m)] = 0.0
    cost = np.zeros(width)
    if band:
        bounds_low[n * per + ends:] = 0.0  # the amplitudes and the worst
        cost[-1] = 1.0
    matrix = sp.csr_matrix((vals, (rows, cols)), shape=(len(lower), width))
    matrix.eliminate_zeros()  # a resting mode's impulse rows hold exact zeros
    low, high = np.asarray(lower), np.asarray(upper)
    equal = low == high
    above, below = ~equal & np.isfinite(high), ~equal & np.isfinite(low)
    problem = {"c": cost, "A_ub": sp.vstack([matrix[above], -matrix[below]], format="csr"),
               "b_ub": np.concatenate([high[above], -low[below]]), "A_eq": matrix[equal],
               "b_eq": low[equal], "bounds": list(zip(bounds_low, bounds_high, strict=True))}
    # HiGHS' interior-point method first (its simplex ends "unknown" on some of these near the
    # limit, where the interior point proves them infeasible); when it cannot finish in
    # IPM_TIME_LIMIT, again without presolve and to tighter feasibility tolerances (it stalled at
    # the defaults on a few: their presolved form is the badly scaled one), then its dual simplex
    for method, limit, options in (("highs-ipm", IPM_TIME_LIMIT, {}),
                                   ("highs-ipm", 2 * IPM_TIME_LIMIT, RETRY_OPTIONS),
                                   ("highs-ds", LP_TIME_LIMIT, {"presolve": False})):
        result = optimize.linprog(method=method, options={"time_limit": limit, **options},
                                  **problem)
        if result.status in (0, 2):
            break
    if result.status == 2:  # infeasible
        return None
    if result.status != 0 or result.x is None:
        raise SolverError(f"the limits' linear program failed at {n * dt:.4g} s: "
                          f"{result.message}")
    result_x = result.x
    if band and result_x[-1] > 1.0:
        return None
    return np.asarray(result_x[0:n * per:per])


def _residual(arm: _Arm, accelerations: NDArray, resting: int) -> float:
    """The arm's residual tip amplitude at the end of the move, through the polygon's faces (the
    measure the program bounds)."""
    n = len(accelerations)
    angles = np.arange(POLYGON) * math.pi / POLYGON
    total = 0.0
    for i in range(resting):
        eta, rate = arm.end_rows(i, n) @ accelerations
        faces = np.abs(np.cos(angles) * eta + np.sin(angles) * rate / arm.w[i])
        total += abs(arm.tip[i]) * float(faces.max())
    return total


def _robustly_feasible(band: list[_Arm], nominal: _Arm, n: int, dt: float, *, tolerance: float,
                       active: set[int], **common: Any) -> bool:
    """Whether a move of ``n`` steps leaves every arm of ``band`` within ``tolerance``: solved on
    the ``active`` arms (the band's edges and middle at first), then again with the arms the
    solution leaves over the tolerance added, the worst :data:`CUTS` at a time (a cutting-plane
    method: each added arm is one of the problem's constraints, so the answer is the whole
    band's). ``active`` keeps the arms added, for the next duration tried."""
    active |= {0, len(band) // 2, len(band) - 1}
    while True:
        x = _solve([nominal] + [band[i] for i in sorted(active)], n, dt, tolerance=tolerance,
                   **common)
        if x is None:
            return False
        over = sorted(((r, i) for i, arm in enumerate(band) if i not in active
                       and (r := _residual(arm, x, common["resting"])) > tolerance * (1 + 1e-6)),
                      reverse=True)
        if not over:
            return True
        active |= {i for _r, i in over[:CUTS]}


def minimum_steps(feasible: Any, low: int, high: int, step: int) -> int | None:
    """The fewest steps in ``(low, high]`` that ``feasible(steps)`` accepts, taking every count
    below it to fail and every one above to pass (None when none to ``high`` does): up from
    ``low`` by ``step``, doubling, until one passes, then bisection (the limits lie within a
    fraction of a period of the rigid minimum, where the programs are small)."""
    trial = low
    while True:
        trial = min(trial + step, high)
        if feasible(trial):
            break
        if trial == high:
            return None
        low, step = trial, 2 * step
    high = trial
    while high - low > 1:
        middle = (low + high) // 2
        if feasible(middle):
            high = middle
        else:
            low = middle
    return high


_LIMIT_ARRAYS = ("rigid", "vibration_free", "robust", "grid", "resting")
"""The numbers of a :class:`MachineLimits` kept in the plan cache (-1: none)."""


def machine_limits(model: CoupledModel, *, distance: float, v_max: float, a_max: float,
                   tip_bound: float, stroke: float, band: float = 0.0,
                   tolerance: float = Tolerances().tip) -> MachineLimits:
    """The rigid, vibration-free and (with ``band`` > 0) robust minimum times of a move on the arm
    of ``model`` (module docstring).

    Kept on disk with the plans (:mod:`~mdfms_ctrl.control.plan_cache`; this module's source is in
    every key): the same machine and move are solved once."""
    problem = {"limits": {"design": design_to_mapping(model.design), "modes": model.modes,
                          "coupling": model.coupling, "torque_law": model.torque_law},
               "distance": distance, "v_max": v_max, "a_max": a_max, "tip_bound": tip_bound,
               "stroke": stroke, "band": band, "tolerance": tolerance}
    key = cache_key(problem)
    kept = load_arrays(key, _LIMIT_ARRAYS)
    if kept is not None and all(kept[n].ndim == 0 for n in _LIMIT_ARRAYS):
        free, robust = float(kept["vibration_free"]), float(kept["robust"])
        return MachineLimits(rigid_s=float(kept["rigid"]),
                             vibration_free_s=None if free < 0 else free,
                             robust_s=None if robust < 0 else robust,
                             grid_s=float(kept["grid"]), resting_modes=int(kept["resting"]),
                             tip_bound_m=tip_bound, band=band)
    limits = _solve_limits(model, distance=distance, v_max=v_max, a_max=a_max,
                           tip_bound=tip_bound, stroke=stroke, band=band, tolerance=tolerance)
    store_arrays(key, {"rigid": limits.rigid_s, "grid": limits.grid_s,
                       "vibration_free": -1.0 if limits.vibration_free_s is None
                       else limits.vibration_free_s,
                       "robust": -1.0 if limits.robust_s is None else limits.robust_s,
                       "resting": limits.resting_modes})
    return limits


def _solve_limits(model: CoupledModel, *, distance: float, v_max: float, a_max: float,
                  tip_bound: float, stroke: float, band: float, tolerance: float
                  ) -> MachineLimits:
    """:func:`machine_limits` solved (its linear programs)."""
    rigid = rigid_minimum_time(distance, v_max, a_max)
    dt = limit_grid(model, distance, v_max, a_max)
    resting = resting_modes(model, a_max, tolerance)
    period = 2 * math.pi / float(model.arm_frequencies[0])
    low = max(1, math.floor(rigid / dt) - 1)
    high = math.ceil((rigid + LONGEST_PERIODS * period) / dt)
    nominal = _Arm(model, dt)
    common = {"distance": distance, "v_max": v_max, "a_max": a_max, "tip_bound": tip_bound,
              "stroke": stroke, "resting": resting}
    quarter = max(1, round(period / (4 * dt)))
    free = minimum_steps(
        lambda n: _solve([nominal], n, dt, tolerance=None, **common) is not None, low, high,
        quarter)
    robust = None
    if band > 0:  # on a grid of its own, coarser (the band's programs are the large ones)
        coarse = max(dt, period / BAND_GRID_PERIODS)
        count = 2 * math.ceil(band / BAND_SPACING) + 1
        arms = [_Arm(model, coarse, 1 + e) for e in np.linspace(-band, band, count)]
        start = math.floor(free * dt / coarse) - 1 if free is not None else low
        active: set[int] = set()
        bounded = {**common, "resting": resting_modes(model, a_max, tolerance,
                                                      share=BAND_REST_SHARE)}
        steps = minimum_steps(
            lambda n: _robustly_feasible(arms, _Arm(model, coarse), n, coarse,
                                         tolerance=tolerance, active=active, **bounded),
            start, math.ceil(high * dt / coarse), max(1, round(period / (4 * coarse))))
        robust = None if steps is None else steps * coarse
    return MachineLimits(rigid_s=rigid, vibration_free_s=None if free is None else free * dt,
                         robust_s=robust, grid_s=dt,
                         resting_modes=resting, tip_bound_m=tip_bound, band=band)
