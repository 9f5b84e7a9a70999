"""The planning QP's constraint rows, and its solves with the far-off limits left out.

The planner (:mod:`~mdfms_ctrl.control.planner`) writes its sparse QP block by block
(:class:`Coordinates`, :class:`ConstraintRows`). The blocks marked ``checked`` are the limits the
planned moves stay far from; :func:`solve_lazily` solves without them, checks the solution on
them and solves again with the rows it broke. :class:`CarriedRows` remembers those rows from one
plan of a minimum-time search to the next, so that the next plan takes them in from its first
solve: the plans of one search are the same move a few samples longer or shorter, and break the
same rows at the same places (the stiff arms of ``designs/machines``: the command's first steps
and its last step to rest, on every plan of the search).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

__all__ = [
    "LAZY_ROUNDS",
    "LAZY_SLACK",
    "CarriedRows",
    "ConstraintRows",
    "Coordinates",
    "solve_lazily",
]

LAZY_SLACK = 1e-9
"""How far (relative to the bound, at least 1 unit) a row left out of a plan's first solve may
be broken by its solution before the QP is solved again with it (:func:`solve_lazily`)."""

LAZY_ROUNDS = 3
"""The most solves of one plan (:func:`solve_lazily`): each but the last with the left-out rows
that the solutions before it broke taken in, the last with every row."""


class Coordinates:
    """A sparse matrix's entries gathered as coordinates (duplicates add up)."""

    def __init__(self) -> None:
        self.rows: list[NDArray] = []
        self.columns: list[NDArray] = []
        self.values: list[NDArray] = []

    def add(self, rows: Any, columns: Any, values: Any) -> None:
        self.rows.append(np.asarray(rows, dtype=np.int64))
        self.columns.append(np.asarray(columns, dtype=np.int64))
        self.values.append(np.asarray(values, dtype=float))

    def arrays(self) -> tuple[NDArray, NDArray, NDArray]:
        return (np.concatenate(self.rows), np.concatenate(self.columns),
                np.concatenate(self.values))

    def matrix(self, shape: tuple[int, int]) -> sp.csc_matrix:
        rows, columns, values = self.arrays()
        return sp.csc_matrix((values, (rows, columns)), shape=shape)


class ConstraintRows:
    """The planning QP's constraint rows ``lower <= A z <= upper``, block by block, each
    block's rows numbered from 0; ``checked`` marks the blocks left out of the first solve
    (:func:`solve_lazily`). Each checked row is labelled by its block and its place in it,
    counted from the block's nearer end (``0, 1, ...`` from the first row, ``-1, -2, ...`` from
    the last): the same label is the same limit at the same time from the start or the end of a
    move, whatever its length (:class:`CarriedRows`)."""

    def __init__(self) -> None:
        self.entries = Coordinates()
        self.lower: list[NDArray] = []
        self.upper: list[NDArray] = []
        self.checked: list[NDArray] = []
        self.labels: list[NDArray] = []
        self.count = 0

    def add(self, block: Coordinates | tuple[Any, Any, Any], lower: Any, upper: Any = None, *,
            checked: bool = False) -> None:
        """A block of rows (an equality without ``upper``)."""
        rows, columns, values = block.arrays() if isinstance(block, Coordinates) else block
        lower = np.asarray(lower, dtype=float)
        n = len(lower)
        self.entries.add(np.asarray(rows) + self.count, columns, values)
        self.lower.append(lower)
        self.upper.append(lower if upper is None else np.asarray(upper, dtype=float))
        self.checked.append(np.full(n, checked))
        place = np.arange(n)
        place = np.where(place <= (n - 1) / 2, place, place - n)
        block_number = len(self.labels) if checked else -1
        self.labels.append(np.column_stack([np.full(n, block_number), place]))
        self.count += n

    def matrix(self, width: int) -> tuple[sp.csc_matrix, NDArray, NDArray, NDArray]:
        """``A`` (CSC), ``lower``, ``upper`` and ``checked``."""
        return (self.entries.matrix((self.count, width)), np.concatenate(self.lower),
                np.concatenate(self.upper), np.concatenate(self.checked))

    def row_labels(self, extra: int = 0) -> NDArray[np.int64]:
        """Every row's ``(block, place)`` (block -1: not checked), ``extra`` unchecked rows after
        them (rows a caller appends to the matrix)."""
        return np.concatenate([*self.labels, np.full((extra, 2), -1)]).astype(np.int64)


class CarriedRows:
    """The checked rows the plans of one search had to take in, by label
    (:class:`ConstraintRows`): each plan's first solve takes them in from the start."""

    def __init__(self) -> None:
        self.labels: set[tuple[int, int]] = set()

    def rows(self, labels: NDArray[np.int64]) -> NDArray[np.bool_]:
        """Which of the rows labelled ``labels`` are carried."""
        return np.fromiter(((int(b), int(p)) in self.labels for b, p in labels), dtype=bool,
                           count=len(labels))

    def add(self, labels: NDArray[np.int64], taken: NDArray[np.bool_]) -> None:
        """Carry the rows ``taken`` (of those labelled ``labels``) into the next plans."""
        self.labels.update((int(b), int(p)) for b, p in labels[taken])


def solve_lazily(solve: Callable[[NDArray, NDArray], tuple[NDArray | None, bool]],
                 a: sp.csc_matrix, lower: NDArray, upper: NDArray, checked: NDArray,
                 carried: CarriedRows | None = None, labels: NDArray[np.int64] | None = None,
                 enough: Callable[[NDArray, bool], bool] | None = None
                 ) -> tuple[NDArray | None, bool]:
    """``solve(lower, upper)`` first without the rows ``checked`` (their bounds lifted), then,
    while its solution breaks some of them by more than :data:`LAZY_SLACK` of its bound, again
    with the rows broken so far: at most :data:`LAZY_ROUNDS` solves, the last with every row.

    The rows checked are the limits the planned moves stay far from (the command's range and
    rate, the slip, the stroke: on the seed's moves at most 10, 30, 35 and 25 % of theirs): the
    optimum without them that meets them is the optimum with them, and the interior-point
    solver, which carries every inequality through every iteration, solves the QP without them
    in 25 % less time (measured, docs/notes, note 15). A plan that reaches one of them takes
    only the rows it broke, not all: the slip's rows are nearly the acceleration's (on the V/f
    model the acceleration is the slip speed times a gain, less the load), and where both are
    near their bounds the solver stops with a numerical error with them in (the stiff, fast arm
    of designs/machines: every length its search tried, where the rows its plans broke, the
    command's last step to rest, solve at once; docs/notes, note 24).

    ``carried`` (with the rows' ``labels``, :meth:`ConstraintRows.row_labels`): the rows the
    search's plans before this one took in, taken in from the first solve, and the rows this
    plan takes in are added to it. The answer is the same: a solution of the QP with some of its
    rows that meets all of them is the QP's (the objective is strictly convex in the commands);
    only the solves it takes change (the stiff, fast arm's search: one solve a plan for three).
    Should the first solve with carried rows fail, the plan is solved again as without them.

    ``enough(z, accurate)``: asked of every solution; True ends the solves with it, as it is (the
    caller has learnt what it needed, say that no plan of this length can pass: the minimum-time
    search's failed lengths, :func:`~mdfms_ctrl.control.planner.plan_fixed_duration`'s
    ``fail_above``)."""
    rows = np.zeros_like(checked) if carried is None else carried.rows(labels) & checked
    rounds = 0
    while rounds < LAZY_ROUNDS - 1:
        left_out = checked & ~rows
        z, feasible = solve(np.where(left_out, -np.inf, lower), np.where(left_out, np.inf, upper))
        if z is None and rounds == 0 and rows.any():  # carried rows a solve failed with
            rows = np.zeros_like(checked)
            carried = None
            continue
        if z is None:  # no solution without the rows still left out: none with them
            return z, feasible
        if enough is not None and enough(z, feasible):
            break
        rounds += 1
        values = a @ z  # every row's (slicing the left-out rows first costs more)
        below = values < lower - LAZY_SLACK * np.maximum(1.0, np.abs(lower))
        above = values > upper + LAZY_SLACK * np.maximum(1.0, np.abs(upper))
        broken = left_out & (below | above)
        if not broken.any():
            break
        rows |= broken
    else:  # no round left (or none at all): every row
        z, feasible = solve(lower, upper)
    if carried is not None:
        carried.add(labels, rows)
    return z, feasible
