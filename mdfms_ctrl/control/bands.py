"""Robustness bands: the first-mode frequency errors over which a controller still does its job.

:func:`error_band` searches each side of the nominal arm for the last plant a test accepts (a grid,
then bisection); :func:`settling_band` is the band over which the move settles to 0.1 mm.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from ..checks import check_number
from ..errors import ParameterError
from ..model.closed_loop import (
    ClosedLoopResult,
)
from ..model.parameters import Design
from .controllers import simulate_move
from .spec import ControllerSetup, MoveSpec, scale_first_mode

__all__ = [
    "band_edge",
    "error_band",
    "run_at",
    "settling_band",
]

def error_band(setup: ControllerSetup, design: Design, spec: MoveSpec,
               accept: Callable[[ClosedLoopResult], bool], *, limit: float = 0.5,
               resolution: float = 0.005, step: float = 0.05,
               progress: Callable[[int, int], None] | None = None
               ) -> tuple[float, float] | None:
    """The band of first-mode frequency error around 0 over which ``accept(result)`` holds.

    On each side of 0 the plants ``step, 2 step, ...`` (to ``limit``) are tried until one is
    rejected; the edge is then found by bisection between the last accepted plant and that one, to
    ``resolution``. So every plant of the ``step`` grid inside the band is accepted, and a band at
    ``+/-limit`` is at least that wide; an accepted set with holes between grid points can still
    hide them. ``None`` if the nominal plant is not accepted.
    """
    limit, resolution, step = _band_search_steps(limit, resolution, step)
    total = 1 + 2 * (math.ceil(limit / step) + math.ceil(math.log2(step / resolution)) + 1)
    runs = [0]

    def ok(error: float) -> bool:
        runs[0] += 1
        if progress:
            progress(min(runs[0], total - 1), total)
        return accept(simulate_move(setup, scale_first_mode(design, error), spec))

    if not ok(0.0):
        return None
    edges = [_search_edge(ok, direction, limit, resolution, step) for direction in (-1.0, 1.0)]
    if progress:
        progress(total, total)
    return edges[0], edges[1]

def band_edge(setup: ControllerSetup, design: Design, spec: MoveSpec,
              accept: Callable[[ClosedLoopResult], bool], direction: float, *,
              limit: float = 0.5, resolution: float = 0.005, step: float = 0.05,
              runs: dict[float, ClosedLoopResult] | None = None) -> float:
    """One edge of :func:`error_band` (``direction`` -1: the low one, +1: the high one), the
    nominal plant taken as accepted: the two sides of a band can be searched in parallel.

    ``runs``: the caller's runs of this setup and spec by first-mode error (:func:`run_at`), read
    and added to, so that an arm the caller has run (a point of its band) is not run again."""
    limit, resolution, step = _band_search_steps(limit, resolution, step)
    if direction not in (-1.0, 1.0):
        raise ParameterError(f"direction = {direction!r} must be -1 or +1")
    memo: dict[float, ClosedLoopResult] = {} if runs is None else runs

    def ok(error: float) -> bool:
        return accept(run_at(setup, design, spec, error, memo))

    return _search_edge(ok, float(direction), limit, resolution, step)


RUN_KEY_DIGITS = 9
"""The first-mode errors of :func:`run_at`'s memo are equal to this many decimals (a band search's
sums of its steps, 0.05 + 0.05 + 0.05, are the arm 0.15 of a band's points)."""


def run_at(setup: ControllerSetup, design: Design, spec: MoveSpec, error: float,
           runs: dict[float, ClosedLoopResult]) -> ClosedLoopResult:
    """The run of ``setup`` on ``design``'s arm at first-mode ``error`` (a fraction), from
    ``runs`` (keyed by the error to :data:`RUN_KEY_DIGITS` decimals) or simulated and added."""
    key = round(float(error), RUN_KEY_DIGITS) + 0.0  # -0.0 is 0.0
    if key not in runs:
        runs[key] = simulate_move(setup, scale_first_mode(design, key), spec)
    return runs[key]

def _band_search_steps(limit: float, resolution: float, step: float
                       ) -> tuple[float, float, float]:
    limit = check_number("limit", limit, "(fraction)", low=0, high=0.9, low_open=True)
    resolution = check_number("resolution", resolution, "(fraction)", low=1e-4, high=limit)
    step = check_number("step", step, "(fraction)", low=resolution, high=limit)
    return limit, resolution, step

def _search_edge(ok: Callable[[float], bool], direction: float, limit: float, resolution: float,
                 step: float) -> float:
    """The last accepted error on one side of 0 (:func:`error_band`'s search)."""
    good, bad = 0.0, None
    while bad is None and abs(good) < limit:
        trial = direction * min(abs(good) + step, limit)
        if ok(trial):
            good = trial
        else:
            bad = trial
    while bad is not None and abs(bad - good) > resolution:
        mid = 0.5 * (good + bad)
        if ok(mid):
            good = mid
        else:
            bad = mid
    return good

def settling_band(setup: ControllerSetup, design: Design, spec: MoveSpec, *,
                  limit: float = 0.5, resolution: float = 0.005,
                  progress: Callable[[int, int], None] | None = None
                  ) -> tuple[float, float] | None:
    """The band ``(low, high)`` of first-mode frequency error over which the move settles to 0.1 mm.

    Found by bisection on each side of 0 (the connected band around the nominal plant), to
    ``resolution``; ``None`` if the nominal plant itself does not settle. The run lasts the planned
    move plus ``spec.settle_time``.
    """
    return error_band(setup, design, spec, lambda r: r.metrics.settling_time is not None,
                      limit=limit, resolution=resolution, progress=progress)
