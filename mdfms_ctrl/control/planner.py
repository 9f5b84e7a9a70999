"""The planner: one long-horizon QP for a whole vibration-free move, and a minimum-time search.

For a move of ``M`` samples of ``dt`` the QP chooses the supply-frequency samples ``u_0..u_{M-1}`` of
the design model (``vf`` law, two-way, at rest at ``t = 0``), in the sparse layout (states and inputs
as variables, the dynamics as equalities; docs/notes, note 7):

- arrive: slider position ``y_M = distance`` and shaft speed ``omega_M = 0`` (equalities);
- an optional tip bound ``|w(L)| <= tip_bound``;
- limits: ``|u| <= max_frequency``, ``|u_j - u_{j-1}| <= s max_rate dt`` (and ``u_{-1} = u_M = 0``;
  ``s`` the share of the drive's slew a step may take, 1 unless the caller asks for less),
  ``|y'| <= v_max``, ``|y''| <= a_max`` (from successive shaft speeds), optionally the jerk
  ``|y'''| <= j_max`` (from successive accelerations), ``|slip speed| <= slip_limit``,
  ``0 <= y <= stroke``;
- minimise the arm's energy at the end, ``x_M' W x_M`` over the modal coordinates and rates
  (``W = diag(omega_i^2, 1)``, the modal energy) plus a small weight on ``(u_j - u_{j-1})^2``.

:func:`minimum_time_plan` bisects on ``M`` for the shortest move whose predicted residual tip
vibration, ``sum_i |W_i(L) Phi_i| sqrt(eta_i^2 + (eta_i' / omega_i)^2)``, stays below a tolerance.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import Any, NamedTuple

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from ..errors import ParameterError, SolverError
from ..model.parameters import design_to_mapping
from ..model.plant import CoupledModel, linear_model, zoh_states
from .band_planner import BandProblem, impulse_response, solve_band_qp
from .interior_point import solve_qp
from .lazy_rows import LAZY_SLACK, CarriedRows, ConstraintRows, Coordinates, solve_lazily
from .plan_cache import cache_key, load_arrays, store_arrays

__all__ = [
    "PLAN_TOLERANCE",
    "MovePlan",
    "SlewedDrive",
    "drive_command",
    "end_state_response",
    "minimum_time_plan",
    "plan_band_condensed",
    "plan_fixed_duration",
    "residual_amplitude",
    "rigid_minimum_time",
    "slew_compensated",
    "zoh_states",
]

END_MODES = 3
"""The end model's modes whose residual a plan with ``end_model`` minimises (the rest, 73 Hz
and up on the seed arm, are left within 0.1 um by those plans; with all six each solve took
up to 30 % longer: measured, docs/notes, note 15)."""

END_WEIGHT = 1e5
"""Cost per m^2 of the end model's squared modal tip amplitudes (a 3 mm residual costs about
one): 1e6 took the interior-point solver 55 iterations for 40, for residuals within 0.04 um
either way (measured)."""

PROOF_MARGIN = 1e-2
"""The share of a relaxed plan's cost that :func:`_proven_short` leaves for the solver's
accuracy before it takes the cost as a proof (Clarabel's optimality gap is 1e-8 of it)."""

BAND_SLACK = 1e-4
"""Relative excess over the band's tolerance that an "almost solved" robust plan may leave on an
arm: Clarabel's reduced accuracy (a 0.075 mm bound becomes at most 0.0750075 mm)."""


@dataclass(frozen=True)
class MovePlan:
    """A planned move.

    Attributes
    ----------
    command
        Supply-frequency samples (Hz), one per ``dt``; zero afterwards.
    dt
        Sample time, s.
    duration
        ``len(command) * dt``, s.
    residual
        Predicted residual tip vibration amplitude on the design model at the end, m.
    feasible
        Whether the QP found a move that meets every constraint.
    band_residual
        A robust plan's: the largest predicted residual on the band's arms, m (0 otherwise, and
        for a plan read from a cache file written before it was kept).
    short
        Proven too short for the residual tolerance a search asked of it
        (:func:`plan_fixed_duration`'s ``fail_above``): not feasible, its ``command`` a relaxed
        solve's and its ``residual`` that solve's, at least the proven floor (the search's
        secant takes it as the failure's residual).
    """

    command: NDArray[np.float64]
    dt: float
    duration: float
    residual: float
    feasible: bool
    band_residual: float = 0.0
    short: bool = False


def rigid_minimum_time(distance: float, v_max: float, a_max: float) -> float:
    """Minimum time of a rigid rest-to-rest move under ``v_max`` and ``a_max`` (the trapezoid)."""
    d = abs(distance)
    if d >= v_max * v_max / a_max:
        return d / v_max + v_max / a_max
    return 2 * math.sqrt(d / a_max)


def plan_fixed_duration(model: CoupledModel, *, distance: float, samples: int, dt: float,
                        v_max: float, a_max: float, slip_limit: float | None = None,
                        tip_bound: float | None = None, smoothing: float = 1e-6,
                        j_max: float | None = None,
                        band: Sequence[CoupledModel] = (),
                        band_tolerance: float | None = None,
                        prefix: NDArray | None = None, tip_grace: int = 0,
                        end_model: CoupledModel | None = None,
                        slew_share: float = 1.0,
                        carried: CarriedRows | None = None,
                        fail_above: float | None = None) -> MovePlan:
    """Solve the planning QP (module docstring) for a move of ``samples`` samples of ``dt``;
    ``j_max`` (m/s^3) also bounds the jerk, from successive accelerations; ``slew_share`` (0..1]
    bounds each command's step to that share of what the drive slews in a sample.

    ``band``: other arms' models (the same drive; say, first-mode errors across a band, in order),
    each of whose predicted residual tip vibration at the end, ``sum_i |W_i(L) Phi_i|
    sqrt(eta_i^2 + (eta_i'/omega_i)^2)``, must stay within ``band_tolerance`` (m): the robust plan
    (docs/notes, note 11). Each arm's end state is linear in the commands, and each
    mode's amplitude is bounded by a second-order cone (the QP becomes an SOCP, which Clarabel
    solves as it solves the QP).

    ``prefix``: commands already sent (Hz, on the model), which the plan's first samples must
    equal: a re-plan of the rest of a move under way (:mod:`mdfms_ctrl.control.replanning`); the tip
    bound
    then holds only from ``tip_grace`` samples after it (an arm the prefix was not made for may
    already swing past it).

    ``end_model``: the same arm with more modes (say, the MPC's 6-mode reference model). The
    plan then minimises the residual tip vibration on its end state instead of ``model``'s, the
    squared tip amplitude of each of its first :data:`END_MODES` modes, and reports its residual
    over all of its modes; the dynamics, limits and tip bound stay ``model``'s. ``model``'s
    truncated coupling puts the modes a little off the converged arm's (0.7 % on the second
    mode with a 0.14 kg end effector), enough for a plan that stops them exactly on ``model``
    to leave 36 um on the six-mode arm (docs/notes, note 15).

    ``carried``: the left-out rows the plans of the same search took in before this one
    (:class:`~mdfms_ctrl.control.lazy_rows.CarriedRows`), taken in from the first solve and added
    to: the same plan in fewer solves (:func:`~mdfms_ctrl.control.lazy_rows.solve_lazily`).

    ``fail_above`` (with ``end_model``): the residual tolerance (m) the caller only tests the plan
    against, as a minimum-time search does. When a solve without some of the left-out rows
    already proves that no plan of this length is within it (:func:`_proven_short`), the plan
    stops there, marked ``short`` (:class:`MovePlan`): the verdict a solve with every row would
    give, in one solve instead of up to :data:`~mdfms_ctrl.control.lazy_rows.LAZY_ROUNDS`
    (docs/notes, note 28)."""
    if samples < 2:
        raise ParameterError(f"a plan needs at least 2 samples, not {samples}")
    _check_slew_share(slew_share)
    if end_model is not None and band:
        raise ParameterError("a plan takes a band of arms or an end model, not both")
    fixed = np.zeros(0) if prefix is None else np.asarray(prefix, dtype=float)
    if len(fixed) >= samples or not np.all(np.isfinite(fixed)):
        raise ParameterError(f"a prefix of {len(fixed)} commands for a plan of {samples} samples "
                             "must be finite and shorter than the plan")
    design = model.design
    sys = linear_model(model, supply_freq=0.0, dt=dt)
    a, b = sys.A, sys.B[:, 0]
    nx = a.shape[0]
    r = model.ratio
    c = model.drive
    slip_limit = c.rated_slip_speed if slip_limit is None else slip_limit
    # the prefix's commands are not variables: the QP is the rest of the move, ``m`` samples from
    # the state the prefix leaves on the model (exactly the QP with the prefix as equalities, the
    # past's limits lifted as they were: a re-plan 0.2 s into the move solves 12 % fewer rows)
    k = len(fixed)
    m = samples - k
    past = zoh_states(a, b, fixed)  # the prefix's motion; x_0 of the QP is where it ends
    start = past[-1]
    held = 1 if k else 0  # the prefix's last command, a variable held by an equality
    n_x = (m + 1) * nx
    n_var = n_x + m + held
    # objective: modal energy at the end, smoothing on the input's changes
    p = Coordinates()
    if end_model is None:  # (with an end model its residual is the cost instead)
        p.add(m * nx + np.arange(nx), m * nx + np.arange(nx), _end_energy_weights(model, nx))
    # smoothing * sum_j (u_j - u_{j-1})^2: tridiagonal; after a prefix the first change is from
    # its last command, a variable held by an equality (with it as a linear term instead, the
    # interior-point solver's scaling of that term, 1e-5 beside the constraints' 1..30, took
    # some re-plans 200 iterations for 20: measured)
    inputs = n_x + np.arange(m)
    p.add(inputs, inputs, smoothing * np.append(np.full(m - 1, 2.0), 1.0))
    p.add(inputs[1:], inputs[:-1], np.full(m - 1, -smoothing))
    p.add(inputs[:-1], inputs[1:], np.full(m - 1, -smoothing))
    if held:
        p.add([n_var - 1, n_x, n_var - 1], [n_var - 1, n_var - 1, n_x], smoothing * np.array(
            [1.0, -1.0, -1.0]))
    p = p.matrix((n_var, n_var))
    q = np.zeros(n_var)
    rows = ConstraintRows()
    steps = np.arange(m + 1)

    def states(coeff: NDArray, at: NDArray) -> tuple[NDArray, NDArray, NDArray]:
        """Coordinates of the rows ``coeff @ x_j`` for ``j`` in ``at`` (row ``i`` for ``at[i]``)."""
        nonzero = np.flatnonzero(coeff)
        return (np.repeat(np.arange(len(at)), len(nonzero)),
                (np.asarray(at)[:, None] * nx + nonzero[None, :]).ravel(),
                np.tile(coeff[nonzero], len(at)))

    # dynamics x_{j+1} = A x_j + B u_j from x_0 = the prefix's end (0 at rest): row j nx + i
    dynamics = Coordinates()
    dynamics.add(np.arange(n_x), np.arange(n_x), np.full(n_x, -1.0))
    ia, la = np.nonzero(a)
    dynamics.add((steps[1:, None] * nx + ia).ravel(), (steps[:-1, None] * nx + la).ravel(),
                 np.tile(a[ia, la], m))
    ib = np.flatnonzero(b)
    dynamics.add((steps[1:, None] * nx + ib).ravel(), np.repeat(inputs, len(ib)),
                 np.tile(b[ib], m))
    rows.add(dynamics, np.concatenate([-start, np.zeros(m * nx)]))

    e_y = np.zeros(nx)
    e_y[0] = 1.0
    e_w = np.zeros(nx)
    e_w[1] = 1.0
    # arrival
    rows.add(states(e_y, steps[m:]), [distance])
    rows.add(states(e_w, steps[m:]), [0.0])
    # the drive's own states (the dq model's fluxes) at rest at the end too: the torque they
    # still carry moved the arm again after a plan that left them (the seed's robust plan on
    # the dq model: 42 um at its end, 193 um 0.3 s later)
    for drive_state in range(model.n_states, nx):  # the linear model's past the mechanics'
        rows.add(states(np.eye(nx)[drive_state], steps[m:]), [0.0])
    # input range and rate (from the prefix's last command, or 0; u_M = 0 by the last row)
    limit = design.drive.max_frequency
    rows.add((np.arange(m), inputs, np.ones(m)), np.full(m, -limit), np.full(m, limit),
             checked=True)
    step = design.drive.max_frequency_rate * dt * slew_share
    rate = Coordinates()
    rate.add(np.arange(m), inputs, np.ones(m))  # row j: u_j - u_{j-1}
    rate.add(np.arange(1, m), inputs[:-1], np.full(m - 1, -1.0))
    rate.add([m], inputs[-1:], [1.0])  # the last: u_{M-1} - u_M with u_M = 0
    if held:
        rate.add([0], [n_var - 1], [-1.0])
    rows.add(rate, np.full(m + 1, -step), np.full(m + 1, step), checked=True)
    # speed, stroke
    rows.add(states(r * e_w, steps[1:]), np.full(m, -v_max), np.full(m, v_max))
    rows.add(states(e_y, steps[1:]), np.full(m, min(0.0, distance)),
             np.full(m, design.screw.length), checked=True)
    # acceleration from successive speeds, (r / dt) (omega_{j+1} - omega_j)
    gain = r / dt
    acceleration = Coordinates()
    acceleration.add(np.arange(m), steps[1:] * nx + 1, np.full(m, gain))
    acceleration.add(np.arange(m), steps[:-1] * nx + 1, np.full(m, -gain))
    rows.add(acceleration, np.full(m, -a_max), np.full(m, a_max))
    if j_max is not None:
        # jerk from successive accelerations, at rest after: (a_j - a_{j-1}) / dt for j = 0..M
        # with a_M = 0 and a_{-1} the prefix's last acceleration (0 at rest)
        jerk = Coordinates()
        for sign, shift in ((1.0, 0), (-1.0, 1)):  # +a_j (j < M), -a_{j-1} (j >= 1)
            jerk.add(np.arange(m) + shift, steps[1:] * nx + 1, np.full(m, sign / dt * gain))
            jerk.add(np.arange(m) + shift, steps[:-1] * nx + 1, np.full(m, -sign / dt * gain))
        before_jerk = np.zeros(m + 1)
        before_jerk[0] = (past[k, 1] - past[k - 1, 1]) * r / dt**2 if k else 0.0
        rows.add(jerk, before_jerk - j_max, before_jerk + j_max)
    # slip speed 2 pi u_j / p - omega_j
    slip = Coordinates()
    slip.add(np.arange(m), steps[:-1] * nx + 1, np.full(m, -1.0))
    slip.add(np.arange(m), inputs, np.full(m, 2 * math.pi / c.pole_pairs))
    rows.add(slip, np.full(m, -slip_limit), np.full(m, slip_limit), checked=True)
    if tip_bound is not None:
        tip = sys.C[sys.output_labels.index("tip_deflection")]
        free = min(m, tip_grace) if k else 0
        bounds = np.concatenate([np.full(free, np.inf), np.full(m - free, tip_bound)])
        rows.add(states(tip, steps[1:]), -bounds, bounds)
    if held:
        rows.add(([0], [n_var - 1], [1.0]), [float(fixed[-1])])
    a_all, lower_all, upper_all, checked = rows.matrix(n_var)
    qp = _RestOfMove(fixed, m, nx, dt)
    if end_model is not None:
        return _plan_on_end_model(model, end_model, p, a_all, lower_all, upper_all, checked, qp,
                                  carried, rows, fail_above=fail_above,
                                  smoothing_bound=smoothing * m * step**2)
    if not band:
        z, feasible = solve_lazily(
            lambda low, high: _interior_point(p, q, a_all, low, high),
            a_all, lower_all, upper_all, checked, carried, rows.row_labels())
        return qp.plan(z, feasible, model)
    if band_tolerance is None or not band_tolerance > 0:
        raise ParameterError("a band of arms needs band_tolerance > 0 m")
    responses = [_end_amplitudes(arm, samples, dt) for arm in band]
    extra, cones, offsets, sums = _band_cones(responses, qp, band_tolerance)
    p_band = sp.block_diag([p, sp.csc_matrix((extra, extra))], format="csc")
    q_band = np.concatenate([q, np.zeros(extra)])
    a_band = sp.vstack([sp.hstack([a_all, sp.csc_matrix((a_all.shape[0], extra))]), sums],
                       format="csc")
    z, feasible = solve_lazily(
        lambda low, high: _interior_point(p_band, q_band, a_band, low, high, cones,
                                                offsets),
        a_band, np.concatenate([lower_all, np.full(len(band), -np.inf)]),
        np.concatenate([upper_all, np.ones(len(band))]),
        np.concatenate([checked, np.zeros(len(band), dtype=bool)]), carried,
        rows.row_labels(len(band)))
    if z is None:
        return qp.plan(z, False, model)
    u = qp.command(z)
    worst = max(_band_residual(r, u) for r in responses)
    # near the shortest duration the feasible set is thin and Clarabel may stop "almost solved"
    # (measured: one sample of the seed's search in five); such a plan is taken when every arm's
    # residual, computed from its commands, is within the tolerance (the limits then hold to
    # Clarabel's reduced accuracy, 1e-4), else the bisection would skip shorter durations
    feasible = feasible or worst <= band_tolerance * (1 + BAND_SLACK)
    return replace(qp.plan(z, feasible, model), band_residual=worst)


def plan_band_condensed(problem: BandProblem, *, distance: float, samples: int, v_max: float,
                        a_max: float, band_tolerance: float, slip_limit: float | None = None,
                        tip_bound: float | None = None, smoothing: float = 1e-6,
                        j_max: float | None = None, slew_share: float = 1.0) -> MovePlan | None:
    """:func:`plan_fixed_duration`'s robust plan (a band, no prefix) in the condensed form of
    :mod:`mdfms_ctrl.control.band_planner`: the same QP, the accelerations the variables, with the band's
    worst residual an exact penalty (docs/notes, note 19). None when its solve fails
    or its solution breaks a limit left out of it (the command's range and rate, the slip, the
    stroke, the tip bound: the caller then solves the sparse form).

    The plan is feasible when every arm's residual, computed from its commands, is within
    ``band_tolerance`` (to :data:`BAND_SLACK`); a plan too short for the band is not, and still
    has commands, those of the smallest worst residual, and that residual (``band_residual``; a
    lower bound when those commands break a limit left out of the solve)."""
    model, dt, m = problem.model, problem.dt, samples
    if not 2 <= m <= problem.longest:
        raise ParameterError(f"a condensed plan needs 2..{problem.longest} samples, not {m}")
    design = model.design
    c = model.drive
    slip_limit = c.rated_slip_speed if slip_limit is None else slip_limit
    inverse = problem.inverse_drive(m) * a_max  # u = inverse @ (scaled accelerations)
    end = problem.end_response(m) @ inverse  # the nominal end state per scaled acceleration
    changes = np.diff(inverse, axis=0, prepend=0.0)  # u_j - u_{j-1} from u_{-1} = 0
    p = ((end.T * _end_energy_weights(model, end.shape[0])) @ end
         + smoothing * (changes.T @ changes))  # plan_fixed_duration's cost
    p = 0.5 * (p + p.T)
    equalities = np.vstack([end[0] / distance, np.ones(m)])  # y_M = distance, omega_M = 0
    targets = np.array([1.0, 0.0])
    if j_max is None:
        dense_rows, dense_bounds = np.zeros((0, m)), np.zeros(0)
    else:  # (a_j - a_{j-1}) / dt for j = 0..M, a_{-1} = a_M = 0
        dense_rows = (np.eye(m + 1, m) - np.eye(m + 1, m, -1)) * (a_max / dt / j_max)
        dense_bounds = np.ones(m + 1)
    step = design.drive.max_frequency_rate * dt * _check_slew_share(slew_share)
    if slew_share < 1:  # the steps in the solve (u_j - u_{j-1}, j = 0..M, u_M = 0), not only checked
        steps = np.vstack([changes, -inverse[-1:]]) / step
        dense_rows = np.vstack([dense_rows, steps])
        dense_bounds = np.concatenate([dense_bounds, np.ones(m + 1)])
    gains, rows = problem.arm_rows(m)
    responses = list(zip(gains, rows, strict=True))
    tip = np.asarray(gains)[:, :, None, None] / band_tolerance
    cone_rows = (rows * tip).reshape(-1, m) @ inverse
    cone_rows = cone_rows.reshape(-1, 2, m)
    arm_of_cone = np.repeat(np.arange(len(gains)), rows.shape[1])
    solution = solve_band_qp(p, dt * a_max / v_max, equalities, targets, dense_rows,
                             dense_bounds, cone_rows, arm_of_cone, stop_above=1 + BAND_SLACK)
    if solution is None:
        return None
    u = inverse @ solution.a
    states = zoh_states(problem.a_matrix, problem.b_vector, u)

    def within(values: NDArray, low: float, high: float) -> bool:
        slack = LAZY_SLACK * max(1.0, abs(low), abs(high))
        return bool(np.all(values >= low - slack) and np.all(values <= high + slack))

    limit = design.drive.max_frequency
    slip = 2 * math.pi * u / c.pole_pairs - states[:-1, 1]
    kept = (within(u, -limit, limit)
            and within(np.diff(u, prepend=0.0, append=0.0), -step, step)
            and within(slip, -slip_limit, slip_limit)
            and within(states[1:, 0], min(0.0, distance), design.screw.length)
            and (tip_bound is None or within(states[1:] @ problem.tip_row, -tip_bound, tip_bound)))
    worst = max(_band_residual(response, u) for response in responses)
    within_band = worst <= band_tolerance * (1 + BAND_SLACK)
    if not kept and within_band:
        return None
    # a plan that breaks a limit left out but not the band is no plan (the caller solves the
    # sparse form); one past the band fails either way: the limits left out can only raise the
    # smallest worst residual, of which its residual is then a lower bound
    return replace(MovePlan(command=u, dt=dt, duration=m * dt,
                            residual=residual_amplitude(model, states[-1]),
                            feasible=within_band and kept), band_residual=worst)


def _end_energy_weights(model: CoupledModel, nx: int) -> NDArray:
    """The planning QP's cost per squared end state (module docstring): the modal energy
    ``diag(omega_i^2, 1)`` over the modal coordinates and rates, scaled so that a residual of
    about 1e-3 m costs about one; zero on the slider, the shaft and the drive's own states (the
    dq model's fluxes, held at rest at the end by rows of their own)."""
    weights = np.zeros(nx)
    weights[model.coordinates] = model.arm_frequencies**2
    weights[model.rates] = 1.0
    return weights / max(1e-12, float(np.max(weights)) * 1e-6)


def _condensed_band(band: Sequence[CoupledModel], prefix: NDArray | None,
                    end_model: CoupledModel | None) -> bool:
    """Whether a search's plans come from the condensed form (:func:`plan_band_condensed`): a
    robust plan from rest, on arms whose torque follows the command at once (the form inverts
    the drive's command-to-acceleration map, which the dq model's flux lag makes near-singular)."""
    return (bool(band) and prefix is None and end_model is None
            and all(arm.torque_law != "dq" for arm in band))


class _RestOfMove(NamedTuple):
    """The planning QP's layout (:func:`plan_fixed_duration`): the ``prefix``'s commands fixed,
    then ``m`` samples' states ``x_0..x_m`` (``nx`` each, ``n_x`` in all, ``x_0`` where the
    prefix ends), inputs, and the prefix's last command (fixed) as the variables."""

    prefix: NDArray
    m: int
    nx: int
    dt: float

    @property
    def n_x(self) -> int:
        """The number of state variables."""
        return (self.m + 1) * self.nx

    @property
    def n_var(self) -> int:
        """The number of variables (the prefix's last command the last, if there is one)."""
        return self.n_x + self.m + self.held

    @property
    def held(self) -> int:
        """1 if the prefix's last command is a variable (there is a prefix), else 0."""
        return 1 if len(self.prefix) else 0

    def command(self, z: NDArray) -> NDArray:
        """The whole move's commands: the prefix's and the solution's."""
        return np.concatenate([self.prefix, z[self.n_x:self.n_x + self.m]])

    def split(self, rows: NDArray) -> tuple[NDArray, NDArray]:
        """Rows on the whole move's commands as rows on the variables' (the last ``m``) and the
        prefix's constant part."""
        k = len(self.prefix)
        return rows[..., k:], rows[..., :k] @ self.prefix

    def plan(self, z: NDArray | None, feasible: bool, model: CoupledModel) -> MovePlan:
        """The :class:`MovePlan` of the solution ``z`` (None: no solution)."""
        n = len(self.prefix) + self.m
        if z is None:
            return MovePlan(command=np.zeros(n), dt=self.dt, duration=n * self.dt,
                            residual=math.inf, feasible=False)
        x_end = z[self.m * self.nx:(self.m + 1) * self.nx]
        return MovePlan(command=self.command(z), dt=self.dt, duration=n * self.dt,
                        residual=residual_amplitude(model, x_end), feasible=feasible)


def _plan_on_end_model(model: CoupledModel, end_model: CoupledModel, p: sp.csc_matrix,
                       a: sp.csc_matrix, lower: NDArray, upper: NDArray, checked: NDArray,
                       qp: _RestOfMove, carried: CarriedRows | None,
                       rows: ConstraintRows, *, fail_above: float | None = None,
                       smoothing_bound: float = 0.0) -> MovePlan:
    """:func:`plan_fixed_duration` with ``end_model``: its constraints ``a`` on ``model``, its
    cost ``p`` (the smoothing alone) and ``end_model``'s end residual. Each of its first
    :data:`END_MODES` modes' end coordinates per unit command (:func:`_end_amplitudes`:
    ``eta_i`` and ``eta_i' / omega_i``, times the mode's tip gain) is a new variable ``s``
    (dense rows ``s = R u``, the prefix's part a constant), and :data:`END_WEIGHT` ``|s|^2`` is
    added to the cost. ``carried``: :func:`solve_lazily`'s; ``rows``: ``a``'s, as written.
    ``fail_above``: :func:`plan_fixed_duration`'s, with ``smoothing_bound`` the most the
    smoothing can cost a plan within the rate rows (:func:`_proven_short`)."""
    n_var = qp.n_var
    gains, responses = _end_amplitudes(end_model, len(qp.prefix) + qp.m, qp.dt)
    kept = min(END_MODES, len(gains))
    free, known = qp.split((responses[:kept] * gains[:kept, None, None]).reshape(2 * kept, -1))
    extra = free.shape[0]
    objective = sp.block_diag([p, END_WEIGHT * sp.eye(extra)], format="csc")
    constraints = sp.vstack([sp.hstack([a, sp.csc_matrix((a.shape[0], extra))]),
                             sp.hstack([sp.csc_matrix((extra, qp.n_x)), sp.csc_matrix(free),
                                        *[sp.csc_matrix((extra, 1))] * qp.held,
                                        -sp.eye(extra)])], format="csc")

    def floor_of(z: NDArray, accurate: bool) -> float:
        """The residual every plan of this length leaves at least, as this solve proves (0: no
        proof; the solve is of the QP or of a relaxation of it)."""
        if fail_above is None or not accurate:
            return 0.0
        return _proven_short(float(z @ (objective @ z)), smoothing_bound, fail_above)

    z, feasible = solve_lazily(
        lambda low, high: _interior_point(objective, np.zeros(n_var + extra), constraints,
                                                low, high),
        constraints, np.concatenate([lower, -known]), np.concatenate([upper, -known]),
        np.concatenate([checked, np.zeros(extra, dtype=bool)]), carried, rows.row_labels(extra),
        enough=lambda z, accurate: floor_of(z, accurate) > 0)
    plan = qp.plan(None if z is None else z[:n_var], feasible, model)
    if z is None:
        return plan
    residual = _band_residual((gains, responses), plan.command)
    floor = floor_of(z, feasible)
    if floor > 0:  # proven short: the verdict, whatever rows the solve left out
        return replace(plan, residual=max(residual, floor), feasible=False, short=True)
    return replace(plan, residual=residual)


def _proven_short(cost: float, smoothing_bound: float, tolerance: float) -> float:
    """The residual (m) that every plan of a length leaves at least, proven by ``cost``, the
    optimal ``z' P z`` of its end-model QP or of a relaxation of it (some rows left out): 0 when
    the cost proves no more than ``tolerance``.

    A plan within the tolerance and every row costs at most ``smoothing_bound`` (its command's
    changes, each within the rate rows) plus :data:`END_WEIGHT` ``tolerance^2`` (the squared norm
    of the kept modes' tip amplitudes is at most their sum, squared, which is at most the
    residual). The optimum of a relaxation costs no more than the QP's, which costs no more than
    any plan of it: a relaxed optimum costing more than that bound proves the length short, and
    ``END_WEIGHT |s|^2 >= cost - smoothing_bound`` bounds every plan's residual from below.
    :data:`PROOF_MARGIN` of the cost is left for the solver's accuracy."""
    cost /= 1 + PROOF_MARGIN
    if cost <= smoothing_bound + END_WEIGHT * tolerance**2:
        return 0.0
    return math.sqrt((cost - smoothing_bound) / END_WEIGHT)


def end_state_response(a: NDArray, b: NDArray, n: int) -> NDArray[np.float64]:
    """The state after ``n`` samples of ``x_{j+1} = a x_j + b u_j`` from rest per unit command at
    each sample: column ``j`` is ``a^(n-1-j) b``, shape ``(len(b), n)``."""
    return impulse_response(a, b, n)[::-1].T


def _end_amplitudes(model: CoupledModel, n: int, dt: float) -> tuple[NDArray, NDArray]:
    """The arm's tip gains ``|W_i(L) Phi_i|`` and, per mode, the two rows (``eta_i`` and
    ``eta_i' / omega_i`` at the end, per unit command at each of the ``n`` samples) whose
    norm is the mode's residual amplitude: shapes ``(m,)`` and ``(m, 2, n)``."""
    sys = linear_model(model, supply_freq=0.0, dt=dt)
    end = end_state_response(sys.A, sys.B[:, 0], n)
    rows = np.stack([end[model.coordinates], end[model.rates] / model.arm_frequencies[:, None]],
                    axis=1)
    return np.abs(np.asarray(model.tip_gain, dtype=float)), rows


def _band_residual(response: tuple[NDArray, NDArray], u: NDArray) -> float:
    """The residual tip vibration ``sum_i |W_i Phi_i| |(eta_i, eta_i'/omega_i)|`` the commands
    ``u`` leave on one arm of the band, m (:func:`residual_amplitude` from the end state)."""
    gains, rows = response
    return float(gains @ np.linalg.norm(rows @ u, axis=1))


def _band_cones(responses: Sequence[tuple[NDArray, NDArray]], qp: _RestOfMove,
                tolerance: float) -> tuple[int, list[sp.csc_matrix], list[NDArray], sp.csc_matrix]:
    """The robust plan's constraints on the band's arms: one new column ``s_i``
    per arm and mode, the second-order cone ``s_i >= |W_i Phi_i| |(eta_i, eta_i'/omega_i)| /
    tolerance`` (exact: the octagon of the first version was up to 8 % conservative) and one row
    per arm, ``sum_i s_i <= 1``. In units of the tolerance at the tip: rows and ``s_i`` of order
    one, which the interior-point solver needs (in metres it stopped with a numerical error, and
    with the tip gain in the sums instead of the cones it often did).

    Returns the number of new columns, the cones' ``3 x (variables + columns)`` matrices ``G``
    and offsets ``h`` (``G z + h`` in the cone: the prefix's part) and the rows of the sums."""
    extra = sum(len(gains) for gains, _ in responses)
    width = qp.n_var + extra
    cones, offsets, sums = [], [], sp.lil_matrix((len(responses), width))
    column = qp.n_var
    for row, (gains, amplitude) in enumerate(responses):
        for i in range(len(gains)):
            free, known = qp.split(amplitude[i] * (gains[i] / tolerance))
            g = sp.lil_matrix((3, width))
            g[0, column] = 1.0
            g[1:, qp.n_x:qp.n_x + qp.m] = free
            cones.append(g.tocsc())
            offsets.append(np.concatenate([[0.0], known]))
            sums[row, column] = 1.0
            column += 1
    return extra, cones, offsets, sums.tocsc()


def _interior_point(*problem: Any) -> tuple[NDArray | None, bool]:
    """:func:`~mdfms_ctrl.control.interior_point.solve_qp`'s solution and whether it is to full
    accuracy."""
    solution = solve_qp(*problem)
    return solution.x, solution.full_accuracy


def drive_command(plan: MovePlan, model: CoupledModel, *, machine: str = "kloss"
                  ) -> NDArray[np.float64]:
    """The plan's supply frequencies for the plant's drive: on the Kloss curve instead of the V/f
    line, and slewing at its rate limit instead of stepping.

    The plan is computed on the V/f model with a zero-order hold, where the torque is ``k_vf``
    times the slip speed. Along the planned motion the same torque needs, on the Kloss curve, the
    slip speed of its small root (:func:`~mdfms_ctrl.control.moves.slip_speed_for_torque`); the target is
    the planned shaft speed plus that slip (the two laws agree at small torques and differ by a few
    per cent near the rated torque). The drive then slews to each target at ``max_frequency_rate``
    and loses ``d |d| / (2 rate)`` of the sample's frequency-time area on a step ``d``;
    :func:`slew_compensated` steps a little further so that each sample's area is the target's,
    and its last two commands stop the motor where the plan stops (docs/notes, note 11: the robust
    plan's 63 checks all settle by its end, within 0.087 mm).

    A plan made on the ``dq`` model (the machine's flux dynamics linearised, the controllers'
    ``model_law``) needs no torque law's correction: its commands are only slew-compensated
    (frequency-time area kept, the motor's lag left out).

    ``machine="dq"``: the plant is the induction machine with its flux dynamics (the design's
    ``dq`` law): under the flux-holding inverter the commands are the machine's inversion along
    the plan (:func:`~mdfms_ctrl.control.drive_inversion.dq_command`), the drive's slew included,
    with samples at rest after the plan's end while the fluxes settle; under the plain V/f
    inverter, the Kloss commands (which :func:`~mdfms_ctrl.control.planned.machine_command`
    corrects on the machine over the whole move).
    """
    from ..model.plant import build_model
    from .moves import slip_speed_for_torque

    if model.torque_law == "dq":  # planned on the machine's flux dynamics: the slew alone
        return slew_compensated(plan.command, SlewedDrive(model.design.drive.max_frequency_rate,
                                                          plan.dt))
    sys = linear_model(model, supply_freq=0.0, dt=plan.dt)
    p = model.drive.pole_pairs
    # the machine's flux dynamics, inverted; not under the plain V/f inverter, where the
    # sample-by-sample inversion swings the command to the slew's limits at low frequency
    # (docs/controllers.md, "On the dq plant")
    every = zoh_states(sys.A, sys.B[:, 0], plan.command)[:, 1]  # each sample's start, the end
    if machine == "dq" and (model.design.drive.inverter or "flux") == "flux":
        from .drive_inversion import dq_command
        middle = 0.5 * (every[:-1] + every[1:])
        torque = model.drive.vf_gradient * (2 * np.pi * plan.command / p - middle)
        return dq_command(model, every, torque, plan.dt)
    speeds = every[:-1]
    slip_vf = 2 * np.pi * plan.command / p - speeds
    torque = model.drive.vf_gradient * slip_vf
    kloss = build_model(model.design, modes=model.modes, coupling=model.coupling,
                        torque_law="kloss")
    targets = (speeds + slip_speed_for_torque(kloss, torque)) * p / (2 * np.pi)
    return slew_compensated(targets, slewed_drive(model, plan.dt))


def slewed_drive(model: CoupledModel, dt: float) -> SlewedDrive:
    """The model's drive as :class:`SlewedDrive`: its slew-rate limit, and the motor's lag
    (the linear model's real eigenvalue farthest from 0: the slip's time constant, about 2.5 ms
    on the seed drive) through which every other state sees the supply frequency."""
    values = np.linalg.eigvals(linear_model(model, supply_freq=0.0).A)
    real = values[np.abs(values.imag) < 1e-9 * np.maximum(1.0, np.abs(values))].real
    return SlewedDrive(model.design.drive.max_frequency_rate, dt, float(real.min()))


class SlewedDrive(NamedTuple):
    """A drive that slews its frequency at ``rate`` (Hz/s) to each command and holds it, seen
    through the motor's first-order lag ``pole`` (1/s, < 0; 0 for the frequency's area alone),
    sampled every ``dt`` s.

    Over a sample that starts at ``f`` and commands ``f + d`` (``|d| <= rate dt``), the lag's
    input integral ``int_0^dt e^(pole (dt - s)) u(s) ds`` is ``(f + d) phi - d kappa(tau)``:
    the held level's ``phi = (e^(pole dt) - 1) / pole``, less the ramp ``d (1 - s / tau)`` the
    slew takes in its first ``tau = |d| / rate`` s, ``kappa(tau) = e^(pole dt) int_0^tau
    e^(-pole s) (1 - s / tau) ds = (e^(pole dt) (x - 1) + e^(pole (dt - tau))) / (pole^2 tau)``
    with ``x = pole tau`` (``tau / 2`` at ``pole = 0``: the area).
    """

    rate: float
    dt: float
    pole: float = 0.0

    @property
    def full(self) -> float:
        """The largest step the drive makes in one sample, Hz."""
        return self.rate * self.dt

    @property
    def phi(self) -> float:
        """The lag's input integral over a sample per Hz held, s (``dt`` at ``pole = 0``)."""
        x = self.pole * self.dt
        return self.dt * (1 + x / 2 + x * x / 6) if abs(x) < 1e-6 else math.expm1(x) / self.pole

    def kappa(self, tau: float) -> float:
        """What the slew's ramp over its first ``tau`` s takes from the sample's input integral,
        per Hz of step, s (the class docstring; a series for ``|pole tau| < 1e-4``)."""
        x = self.pole * tau
        if abs(x) < 1e-4:
            return math.exp(self.pole * self.dt) * tau * (0.5 - x / 6 + x * x / 24)
        return ((math.exp(self.pole * self.dt) * (x - 1) + math.exp(self.pole * (self.dt - tau)))
                / (self.pole * self.pole * tau))

    def gain(self, step: float) -> float:
        """What a step ``d`` adds to the sample's input integral: ``d (phi - kappa(|d| /
        rate))``, increasing in ``d`` up to the largest step."""
        return step * (self.phi - self.kappa(abs(step) / self.rate))

    def held_level(self, command: float, before: float) -> float:
        """The level that, held over the sample, gives the integral of the drive slewing from
        ``before`` to ``command`` (the inverse of :func:`slew_compensated`'s step)."""
        step = max(-self.full, min(self.full, command - before))
        return before + self.gain(step) / self.phi

    def slope(self, step: float) -> float:
        """The derivative of :meth:`gain` in ``d`` (``d >= 0``): the lag's input integral from the
        slew's end to the sample's, ``(e^(pole (dt - tau)) - 1) / pole`` (``dt - tau`` at
        ``pole = 0``), decreasing from ``phi`` to 0 at the largest step."""
        left = self.dt - abs(step) / self.rate
        x = self.pole * left
        return left * (1 + x / 2 + x * x / 6) if abs(x) < 1e-6 else math.expm1(x) / self.pole

    def step_for(self, wanted: float) -> float:
        """The step whose :meth:`gain` is ``wanted``, or the largest step with its sign when none
        is large enough: at ``pole = 0`` the small root of ``|d| dt - d^2 / (2 rate) = |wanted|``,
        otherwise by Newton's method from 0 (the gain is concave and increasing, so each step
        stays below the root and the iterates rise to it)."""
        full = self.full
        if abs(wanted) >= self.gain(full):
            return math.copysign(full, wanted)
        if self.pole == 0.0:
            return math.copysign(full - math.sqrt(full * full - 2 * self.rate * abs(wanted)),
                                 wanted)
        target, step = abs(wanted), 0.0
        for _ in range(60):
            change = (target - self.gain(step)) / self.slope(step)
            step = min(full, step + change)
            if change <= 1e-15 * full:
                break
        return math.copysign(step, wanted)


def slew_compensated(targets: NDArray, drive: SlewedDrive) -> NDArray[np.float64]:
    """Commands for a slewing drive (:class:`SlewedDrive`) whose frequency-time area over every
    sample is that of ``targets`` held (a zero-order hold), from rest, and after which the motor's
    lag is at rest as the held targets leave it.

    Each command steps from the frequency reached by the :meth:`~SlewedDrive.step_for` the
    sample's wanted area (the drive with its pole at 0); a wanted step beyond the drive's largest
    gets the largest, and the area it could not give is asked of the next sample. The area keeps
    the slider's position (its total is the frequency's, through the lag); the motor's speed at
    each sample's end is then off by the lag's share of each slew, which matters only where the
    plan stops: the last two commands are chosen so that the whole table's area, the drive's slew
    back to 0 after it included, is the held targets', and the lag (``drive.pole``) is at rest as
    they leave it (the slider at rest when the plan says so; docs/notes, note 11)."""
    area = drive._replace(pole=0.0)
    n = len(targets)
    commands = np.empty(n)
    reached, owed = 0.0, 0.0
    lag_error, phi, decay = 0.0, drive.phi, math.exp(drive.pole * drive.dt)
    dt = drive.dt
    for k in range(max(0, n - 2)):
        target = float(targets[k])
        step = area.step_for((target - reached) * dt + owed)
        owed += (target - reached) * dt - area.gain(step)
        lag_error = decay * lag_error + reached * phi + drive.gain(step) - target * phi
        reached = commands[k] = reached + step
    if n == 0:
        return commands

    def last_for(before: float, error: float, target: float) -> float:
        """The last command after which, and the slew back to 0, the lag is at rest."""
        last = before
        for _ in range(20):  # a contraction: the slew back is small beside the sample
            back = last * drive.kappa(abs(last) / drive.rate)
            previous, last = last, before + drive.step_for((target - before) * phi
                                                           - decay * error - back / decay)
            if abs(last - previous) <= 1e-15 * max(1.0, abs(last)):
                break
        return last

    if n == 1:
        commands[0] = last_for(0.0, 0.0, float(targets[0]))
        return commands
    first, second = float(targets[-2]), float(targets[-1])

    def tail(step: float) -> tuple[float, float]:
        """The last command, and the area still owed after the table, for the last-but-one
        ``step``."""
        before = reached + step
        error = decay * lag_error + reached * phi + drive.gain(step) - first * phi
        last = last_for(before, error, second)
        left = (owed + (first - reached) * dt - area.gain(step)
                + (second - before) * dt - area.gain(last - before)
                - last * abs(last) / (2 * drive.rate))
        return last, left

    # the last-but-one step that leaves no area owed (secant, from the area-matched step)
    x0 = area.step_for((first - reached) * dt + owed)
    x1 = x0 + 1e-3 * drive.full
    f0, f1 = tail(x0)[1], tail(x1)[1]
    for _ in range(30):
        if f1 == f0 or abs(f1) < 1e-15:
            break
        x0, x1, f0 = x1, min(drive.full, max(-drive.full, x1 - f1 * (x1 - x0) / (f1 - f0))), f1
        f1 = tail(x1)[1]
    commands[-2] = reached + x1
    commands[-1] = tail(x1)[0]
    return commands


def residual_amplitude(model: CoupledModel, x_end: NDArray) -> float:
    """The residual tip vibration of the state ``x_end`` of ``model``'s linear system, m:
    ``sum_i |W_i(L) Phi_i| sqrt(eta_i^2 + (eta_i' / omega_i)^2)`` (module docstring)."""
    eta, rate = x_end[model.coordinates], x_end[model.rates]
    amplitude = np.sqrt(eta**2 + (rate / model.arm_frequencies) ** 2)
    return float(np.sum(np.abs(model.tip_gain) * amplitude))


PLAN_TOLERANCE = 2e-5
"""The residual tip vibration a minimum-time plan may leave on its own model unless told
otherwise, m: a fifth of the default settling tolerance at the tip (0.1 mm), the rest left to the
modes and the drive the model leaves out."""


def minimum_time_plan(model: CoupledModel, *, distance: float, dt: float, v_max: float,
                      a_max: float, tolerance: float = PLAN_TOLERANCE,
                      tip_bound: float | None = None,
                      longest: float | None = None, guess: float | None = None,
                      j_max: float | None = None,
                      band: Sequence[CoupledModel] = (), prefix: NDArray | None = None,
                      tip_grace: int = 0, end_model: CoupledModel | None = None,
                      slew_share: float = 1.0,
                      floor: Callable[[], float | None] | None = None) -> MovePlan:
    """The shortest plan (to one sample) whose predicted residual stays below ``tolerance`` (m).

    ``prefix``, ``tip_grace``, ``end_model`` and ``slew_share`` are :func:`plan_fixed_duration`'s
    (the shortest re-plan of a move under way; the residual on a model with more modes; the share
    of the drive's slew a step may take).

    With ``band`` (other arms' models), the shortest plan that leaves every one of them, too,
    within ``tolerance`` (:func:`plan_fixed_duration`): the robust plan; the default ``longest``
    is then the rigid minimum plus two periods of the first mode.

    Plans are kept on disk between runs (:mod:`~mdfms_ctrl.control.plan_cache`): the same
    problem is solved once.
    Bisection on the number of samples between the rigid-body minimum time and ``longest``
    (default: the rigid minimum plus one period of the first mode). A ``guess`` of the duration
    (s; say, a similar arm's) starts the search there instead, widening in steps of 1, 2, 4...
    samples until the answer is bracketed: the same answer in fewer solves when the guess is close.
    A guess at or below the rigid minimum starts the search one sample above it (it started at
    ``longest``). ``floor`` returns a duration near the answer (s; None: none), asked for only
    when the first plan passes: the search goes there next instead of widening down sample by
    sample (:func:`_fewest_good_samples`).

    Raises
    ------
    SolverError
        If even the longest duration has no plan within the tolerance.
    """
    if not (tolerance > 0 and math.isfinite(tolerance)):
        raise ParameterError(f"tolerance = {tolerance} m must be finite and > 0 m")
    def stated(m: CoupledModel) -> list[Any]:
        return [design_to_mapping(m.design), m.modes, m.coupling, m.torque_law]

    # the search's first length too: where residuals do not fall monotonically with the length,
    # the shortest passing length found depends on the lengths tried
    key = cache_key(_plan_problem(
        model, distance=distance, dt=dt, v_max=v_max, a_max=a_max, tolerance=tolerance,
        tip_bound=tip_bound, longest=longest, j_max=j_max, band=[stated(m) for m in band],
        prefix=None if prefix is None else [float(v) for v in prefix], tip_grace=tip_grace,
        end_model=None if end_model is None else [*stated(end_model), END_MODES, END_WEIGHT],
        start=None if guess is None else round(guess / dt),
        **({} if slew_share == 1 else {"slew_share": slew_share}),
        **({} if floor is None else {"floor": True})))
    cached = _cached_plan(key)
    if cached is not None:
        return cached
    plan = _search_minimum_time(model, distance=distance, dt=dt, v_max=v_max, a_max=a_max,
                                tolerance=tolerance, tip_bound=tip_bound, longest=longest,
                                guess=guess, j_max=j_max, band=band, prefix=prefix,
                                tip_grace=tip_grace, end_model=end_model,
                                slew_share=_check_slew_share(slew_share), floor=floor)
    _store_plan(key, plan)
    return plan


def _plan_problem(model: CoupledModel, **problem: Any) -> dict[str, Any]:
    """The whole problem a minimum-time plan solves, as its cache key states it (the key adds the
    code, the solvers and the BLAS: :func:`~mdfms_ctrl.control.plan_cache.cache_key`)."""
    return {"design": design_to_mapping(model.design), "modes": model.modes,
            "coupling": model.coupling, "torque_law": model.torque_law, **problem}


_PLAN_ARRAYS = ("command", "dt", "residual", "feasible", "band_residual")


def _cached_plan(key: str | None) -> MovePlan | None:
    """The plan kept under ``key``, or None (not there, damaged, or not a plan of this shape)."""
    arrays = load_arrays(key, _PLAN_ARRAYS)
    if arrays is None:
        return None
    command, dt = arrays["command"].astype(float), float(arrays["dt"])
    if command.ndim != 1 or not dt > 0 or any(arrays[n].ndim for n in _PLAN_ARRAYS[1:]):
        return None
    return MovePlan(command=command, dt=dt, duration=len(command) * dt,
                    residual=float(arrays["residual"]), feasible=bool(arrays["feasible"]),
                    band_residual=float(arrays["band_residual"]))


def _store_plan(key: str | None, plan: MovePlan) -> None:
    store_arrays(key, {"command": plan.command, "dt": plan.dt, "residual": plan.residual,
                       "feasible": plan.feasible, "band_residual": plan.band_residual})


def _search_minimum_time(model: CoupledModel, *, distance: float, dt: float, v_max: float,
                         a_max: float, tolerance: float, tip_bound: float | None,
                         longest: float | None, guess: float | None,
                         j_max: float | None, band: Sequence[CoupledModel] = (),
                         prefix: NDArray | None = None, tip_grace: int = 0,
                         end_model: CoupledModel | None = None,
                         slew_share: float = 1.0,
                         floor: Callable[[], float | None] | None = None) -> MovePlan:
    """The search of :func:`minimum_time_plan` (no cache)."""
    rigid = rigid_minimum_time(distance, v_max, a_max)
    period = 2 * math.pi / float(model.arm_frequencies[0])
    longest = rigid + (2 if band else 1) * period if longest is None else longest
    cache: dict[int, MovePlan] = {}
    carried = CarriedRows()  # the left-out rows its plans broke, taken in by the next ones
    lo = max(2, math.floor(rigid / dt), 0 if prefix is None else len(prefix) + 1)
    hi = math.ceil(longest / dt)
    # a robust plan from rest is solved in the condensed form (docs/notes, note 19), the
    # sparse form the fallback when its solve fails or breaks a limit it leaves out
    condensed = (BandProblem(model, band, longest=hi, dt=dt)
                 if _condensed_band(band, prefix, end_model) and hi >= 2 else None)

    def solve(samples: int) -> MovePlan:
        if samples not in cache and condensed is not None:
            plan = plan_band_condensed(condensed, distance=distance, samples=samples,
                                       v_max=v_max, a_max=a_max, band_tolerance=tolerance,
                                       tip_bound=tip_bound, j_max=j_max, slew_share=slew_share)
            if plan is not None:
                cache[samples] = plan
        if samples not in cache:
            cache[samples] = plan_fixed_duration(model, distance=distance, samples=samples, dt=dt,
                                                 v_max=v_max, a_max=a_max, tip_bound=tip_bound,
                                                 j_max=j_max, band=band,
                                                 band_tolerance=tolerance if band else None,
                                                 prefix=prefix, tip_grace=tip_grace,
                                                 end_model=end_model, slew_share=slew_share,
                                                 carried=carried, fail_above=tolerance)
        return cache[samples]

    start = hi if guess is None else min(max(round(guess / dt), lo + 1), hi)

    def floor_samples() -> int | None:
        below = None if floor is None else floor()
        return None if below is None else max(math.ceil(below / dt - 1e-9), lo + 1)

    samples = _fewest_good_samples(solve, tolerance, lo, hi, start,
                                   _band_shortfall if band else _design_shortfall,
                                   None if floor is None else floor_samples)
    if samples is None:
        best = solve(hi)
        if best.band_residual > 0:
            found = f"the best leaves {best.band_residual:.3g} m on the band's worst arm"
        elif best.feasible and math.isfinite(best.residual):
            found = f"the best leaves {best.residual:.3g} m"
        elif best.short:
            found = "a relaxation of the planning QP proves that none of that length does"
        else:
            found = ("the planning QP has no solution there: the drive's limits or the tip "
                     "bound cannot be met")
        raise SolverError(
            f"no plan of {hi * dt:.3f} s keeps the residual below {tolerance:g} m ({found}; "
            "lower a_max or v_max, or raise the tip bound)"
        )
    return solve(samples)


def _check_slew_share(share: float) -> float:
    """``share`` if it is in (0, 1], the share of the drive's slew in a sample a step may take."""
    if not 0 < share <= 1:
        raise ParameterError(f"slew_share = {share} must be in (0, 1] (a share of the drive's "
                             "slew in one sample)")
    return float(share)


def _design_shortfall(plan: MovePlan) -> float | None:
    """A plan's residual on the design model, for the search's secant (None: no plan; a plan
    proven short has its relaxed solve's, :class:`MovePlan`)."""
    return plan.residual if (plan.feasible or plan.short) and math.isfinite(plan.residual) else None


def _band_shortfall(plan: MovePlan) -> float | None:
    """A robust plan's worst residual over its band, for the search's secant (None: no plan; a
    plan too short for the band has one only from the condensed form, :func:`plan_band_condensed`)."""
    return plan.band_residual if plan.band_residual > 0 else None


def _fewest_good_samples(solve: Callable[[int], MovePlan], tolerance: float, lo: int, hi: int,
                         start: int,
                         shortfall: Callable[[MovePlan], float | None] = _design_shortfall,
                         floor: Callable[[], int | None] | None = None) -> int | None:
    """The fewest samples in ``(lo, hi]`` whose plan (``solve``) is feasible and leaves a residual
    within ``tolerance``, taking every number below the answer to fail and every one above to
    pass (None when ``hi`` fails); the first plan tried has ``start`` samples.

    Too short a plan's residual falls almost linearly with its length, to the tolerance at the
    answer (the seed bank's arms: 300-1000 um per sample, 20 um at the answer; docs/notes, note 17), so
    the next length tried is where the secant through the two longest plans that
    failed with a finite residual reaches the tolerance: the regula falsi of a root from one side.
    Without two such plans the search widens from the last failure in steps of 1, 2, 4... samples
    (downward from a ``start`` below ``hi`` that passed), and bisects once both sides are known. A
    secant that sent it to a pass just below the shortest pass known is not trusted again until
    another plan fails (bisection instead): a bad model of the residual costs about the
    bisection's solves. (A plateau's secant past the answer, as on the short aluminium arm's soft
    bank member, used to send the search one below each pass the bisection found.)
    ``shortfall`` is the residual of a plan that failed (None: it has none), the design model's
    or, for a robust plan, its band's worst (section 19: 0.055-0.065 of the tolerance a sample).

    ``floor`` (called at most once, and only when the first plan passed) gives a length near the
    answer: the search tries it next instead of widening downward from the first plan, and if
    it fails widens upward from it (a guess 31 samples over the stiff arm's answer took 10
    plans, with the floor 5). None from it: the widening as without.
    """
    bad, top = lo, None  # the longest known (lo: taken) to fail, the shortest known to pass
    failures: list[tuple[int, float]] = []  # (samples, residual) of feasible plans that failed
    step, samples, from_floor = 1, start, False
    refuted = -1  # the failures behind the last secant that reached past the shortest pass
    while True:
        plan = solve(samples)
        if plan.feasible and plan.residual <= tolerance:
            top = samples
        else:
            bad = samples
            residual = shortfall(plan)
            if residual is not None:
                failures.append((samples, residual))
        if top is not None and top - bad <= 1:
            return top
        if top is None and bad >= hi:
            return None
        upper = hi if top is None else top - 1
        if floor is not None and top == samples == start:
            hint, floor = floor(), None
            if hint is not None and bad < hint < top:
                samples, from_floor = hint, True
                continue
        # a secant drawn on the same failures as one that was refuted is refuted still: it
        # waits for a new failure
        estimate = (_secant_estimate(failures, tolerance) if len(failures) != refuted
                    else None)
        if estimate is not None:
            # a secant at or past the shortest pass asks whether one sample less fails: if that
            # passes too, the secant was off, and the lengths are bisected until a plan fails
            if estimate > upper:
                refuted = len(failures)
            samples = min(max(estimate, bad + 1), upper)
        elif top is None or (from_floor and top == start):  # widen upward from the last failure
            samples = min(bad + step, upper)
            step *= 2
        elif bad == lo and start < hi:  # widen downward from a guess that passed
            samples = max(top - step, lo + 1)
            step *= 2
        else:
            samples = (bad + top) // 2


def _secant_estimate(failures: list[tuple[int, float]], tolerance: float) -> int | None:
    """The first length at which the secant through the two longest failed plans reaches
    ``tolerance`` (at least one more than the longer); None without two, or when the residual
    did not fall between them."""
    if len(failures) < 2:
        return None
    (n1, r1), (n2, r2) = sorted(failures)[-2:]
    slope = (r1 - r2) / (n2 - n1)
    if not slope > 0:
        return None
    return n2 + max(1, math.ceil((r2 - tolerance) / slope))
