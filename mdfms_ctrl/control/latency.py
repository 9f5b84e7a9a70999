"""How long the re-planner's work takes, and what becomes of work that takes longer than it was given.

A re-plan started at sample ``k`` is given ``budget`` samples: its first command is sent at
``k + budget`` (plus the loop's computation delay). A rebase is given its lead before it takes effect.
:class:`ReplanLatency` keeps the budget and decides, from the time the work took, when it takes
effect:

- with the **model** clock (the default) the computer is the one the controller is designed for:
  every re-plan and rebase is done within the time it is given, so a move gives the same numbers on
  any machine, under any load and on any executor (sweeps, the report, the Monte Carlo study, the
  goldens);
- with the **wall** clock the time is measured on this computer (``time.perf_counter``): a re-plan
  that took longer is counted (``late_replans``) and, by the ``late`` policy, applied at the first
  sample after it was done (``"when-ready"``), dropped (``"drop"``: the next is given twice the
  time), or applied where it was planned to take effect all the same (``"on-time"``, not counted
  as late); after a late
  one the next is given the time it took with a quarter to spare, up to ``max_latency``. A rebase
  slower than its lead moves its take-over to the first sample after it is done
  (``late_rebases``).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import NamedTuple

from ..errors import ParameterError

__all__ = ["LATENCY_CLOCKS", "LATE_CHOICES", "ReplanLatency", "Schedule", "model_clock"]

LATENCY_CLOCKS = ("model", "wall")
"""What the re-planner's work is timed by (module docstring)."""

LATE_CHOICES = ("when-ready", "drop", "on-time")
"""What becomes of a re-plan that took longer than its time, on the wall clock."""


def model_clock() -> float:
    """The model clock: it does not move while the controller computes (its work takes no time of
    the loop's)."""
    return 0.0


class Schedule(NamedTuple):
    """When finished work takes effect: ``at`` (a sample; None: dropped) and whether it was late."""

    at: int | None
    late: bool


class ReplanLatency:
    """The re-planner's clock, budget and late policy (module docstring).

    Parameters
    ----------
    dt
        The loop's sample time, s.
    latency, max_latency
        The time a re-plan is given at first and at most, s.
    late
        One of :data:`LATE_CHOICES`.
    clock
        One of :data:`LATENCY_CLOCKS`.

    Attributes
    ----------
    clock, rebase_clock
        The clocks a re-plan's and a rebase's time are read from (a test may put clocks of its
        own here).
    """

    def __init__(self, dt: float, *, latency: float, max_latency: float, late: str,
                 clock: str = "model") -> None:
        if late not in LATE_CHOICES:
            raise ParameterError(f"re-plan setting late = {late!r} is not one of "
                                 + ", ".join(f'"{c}"' for c in LATE_CHOICES))
        if clock not in LATENCY_CLOCKS:
            raise ParameterError(f"latency clock = {clock!r} is not one of "
                                 + ", ".join(f'"{c}"' for c in LATENCY_CLOCKS))
        self.dt, self.late = dt, late
        self.initial = max(1, round(latency / dt))
        self.cap = max(self.initial, round(max_latency / dt))
        chosen = model_clock if clock == "model" else time.perf_counter
        self.clock: Callable[[], float] = chosen
        self.rebase_clock: Callable[[], float] = chosen
        self.reset()

    def reset(self) -> None:
        """The first budget back, the counters at zero."""
        self.budget = self.initial
        self.late_replans = 0
        self.late_rebases = 0

    def replan_done(self, now: int, wall: float, *, delay: int, end: int) -> Schedule:
        """The sample a re-plan started at ``now`` and done in ``wall`` s takes effect at (None:
        dropped, or after the plan's ``end``), and the next one's budget."""
        at = now + self.budget + delay
        if wall <= self.budget * self.dt or self.late == "on-time":
            return Schedule(at, False)
        self.late_replans += 1
        took = math.ceil(wall / self.dt)
        if self.late == "drop":
            self.budget = min(2 * self.budget, self.cap)
            return Schedule(None, True)
        self.budget = min(self.cap, max(self.budget, math.ceil(1.25 * took)))
        at = now + took + delay  # its first command is computed once it is done
        return Schedule(at if at < end else None, True)

    def rebase_done(self, at: int, now: int, wall: float, lead: int, *, delay: int,
                    end: int) -> Schedule:
        """The sample a rebase (or a re-solve) done in ``wall`` s, ``lead`` samples before its
        take-over at ``at``, takes effect at (None: after the plan's ``end``)."""
        if wall <= lead * self.dt or self.late == "on-time":
            return Schedule(at, False)
        self.late_rebases += 1
        moved = max(at, now + math.ceil(wall / self.dt) + delay)
        return Schedule(moved if moved < end else None, True)
