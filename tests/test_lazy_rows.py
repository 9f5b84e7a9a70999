"""The planning QP's rows and its lazy solves (mdfms_ctrl.control.lazy_rows), on small problems
whose answers are known by hand; the planner's own searches are in tests/test_mpc.py."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from mdfms_ctrl.control.lazy_rows import CarriedRows, ConstraintRows, solve_lazily


def _rows(samples: int, equality: bool = True) -> ConstraintRows:
    """An equality block of one row (with ``equality``), then a checked block of ``samples``
    rows ``x_j <= 1``."""
    rows = ConstraintRows()
    if equality:
        rows.add(([0], [0], [1.0]), [0.0])
    rows.add((np.arange(samples), np.arange(samples), np.ones(samples)), np.full(samples, -np.inf),
             np.ones(samples), checked=True)
    return rows


def test_a_checked_row_is_labelled_by_its_block_and_its_place_from_the_nearer_end():
    labels = _rows(5).row_labels(extra=1)
    assert labels.tolist() == [[-1, 0], [1, 0], [1, 1], [1, 2], [1, -2], [1, -1], [-1, -1]]
    assert _rows(4).row_labels()[1:].tolist() == [[1, 0], [1, 1], [1, -2], [1, -1]]


def test_carried_rows_are_the_same_places_of_a_longer_move():
    carried = CarriedRows()
    short = _rows(5).row_labels()
    carried.add(short, np.array([False, True, False, False, False, True]))  # the first, the last
    longer = _rows(8).row_labels()
    assert np.flatnonzero(carried.rows(longer)).tolist() == [1, 8]


def _problem(samples: int) -> tuple[sp.csc_matrix, np.ndarray, np.ndarray, np.ndarray,
                                    np.ndarray]:
    """``min |x - 2|^2`` with ``x_j <= 1`` checked: every row breaks without its bound."""
    rows = _rows(samples, equality=False)
    a, lower, upper, checked = rows.matrix(samples)
    return a, lower, upper, checked, rows.row_labels()


def _clipped_solver(log: list[int], fail_with_rows: bool = False):
    """The exact solution of :func:`_problem` under the bounds given (2, or the bound below it),
    counting solves; with ``fail_with_rows`` no solution while any bound is finite."""
    def solve(low, high):
        log.append(int(np.isfinite(high).sum()))
        if fail_with_rows and np.isfinite(high).any() and len(log) == 1:
            return None, False
        return np.minimum(2.0, high), True
    return solve


def test_a_plan_with_the_rows_carried_is_solved_at_once_and_the_same():
    a, lower, upper, checked, labels = _problem(6)
    carried, first = CarriedRows(), []
    x, _ = solve_lazily(_clipped_solver(first), a, lower, upper, checked, carried, labels)
    assert first == [0, 6] and np.allclose(x, 1.0)  # without the rows, then with those broken
    a, lower, upper, checked, labels = _problem(6)
    second: list[int] = []
    y, _ = solve_lazily(_clipped_solver(second), a, lower, upper, checked, carried, labels)
    assert second == [6] and np.allclose(y, x)


def test_a_failed_solve_with_carried_rows_is_solved_again_without_them():
    a, lower, upper, checked, labels = _problem(4)
    carried = CarriedRows()
    carried.add(labels, checked)
    log: list[int] = []
    x, feasible = solve_lazily(_clipped_solver(log, fail_with_rows=True), a, lower, upper,
                               checked, carried, labels)
    assert feasible and np.allclose(x, 1.0)
    assert log == [4, 0, 4]  # carried (failed), none, the rows broken


def test_a_solve_the_caller_calls_enough_ends_the_solves_with_its_solution():
    """``enough`` sees every solution: the first, without the rows, ends the solves when it says
    so; otherwise the rows broken are taken in as before."""
    a, lower, upper, checked, labels = _problem(5)
    carried, log = CarriedRows(), []
    seen: list[float] = []

    def enough(z, accurate):
        seen.append(float(z.max()))
        return accurate and z.max() > 1.5  # the relaxed optimum, 2, is "enough"

    x, feasible = solve_lazily(_clipped_solver(log), a, lower, upper, checked, carried, labels,
                               enough=enough)
    assert log == [0] and seen == [2.0] and feasible and np.allclose(x, 2.0)
    log = []
    y, _ = solve_lazily(_clipped_solver(log), a, lower, upper, checked, CarriedRows(), labels,
                        enough=lambda z, accurate: False)
    assert log == [0, 5] and np.allclose(y, 1.0)
