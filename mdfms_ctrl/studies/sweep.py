"""Robustness and design sweeps over any design key, on any ``concurrent.futures`` executor.

A sweep evaluates one controller's move metric at many plants: a grid (``section.key=START:STOP:COUNT``,
several keys make a full grid) or Monte Carlo samples (uniform within each key's START:STOP, seeded).
By default the controller is designed once on the nominal design and only the simulated plant changes
(a robustness sweep, like ``move --plant-set``); with ``redesign=True`` each point is a new design and
its controller is designed on it.

Points run on any :class:`concurrent.futures.Executor`: local processes by default, or a Dask cluster's
executor (``dask.distributed.Client(address).get_executor()``). A point is a pure function of its inputs
(the sensor noise is seeded), so every executor gives the same numbers. A point that fails (an error
of the toolbox's, an overflow, a singular matrix, memory, or a worker that died under it) is recorded
with its error and the sweep writes every other point; an error of any other kind is a bug and stops
the sweep with its traceback (:data:`POINT_FAILURES`).
"""

from __future__ import annotations

import csv
import itertools
import json
import math
import re
import threading
from collections.abc import Callable, Sequence
from concurrent.futures import BrokenExecutor, Executor, ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..control.controllers import controller_spec, make_controller, simulate_move
from ..control.spec import ControllerSetup, MoveSpec, check_controller_name, move_ignores
from ..errors import MdfmsError, ParameterError
from ..model.parameters import Design, apply_overrides, design_from_mapping, design_to_mapping
from ..model.simulate import load_compiled_loop
from ..threads import single_threaded_blas

__all__ = [
    "MAX_SWEEP_POINTS",
    "METRICS",
    "SweepAxis",
    "SweepResult",
    "check_sweep_axes",
    "dask_executor",
    "grid_points",
    "parse_axis",
    "parse_scheduler",
    "run_sweep",
    "sample_points",
    "text_progress",
]

METRICS = ("move_time", "residual_vibration", "settling_time", "peak_tip_deflection",
           "peak_torque", "peak_slip_speed", "final_position_error")


@dataclass(frozen=True)
class SweepAxis:
    """One swept key: ``section.key`` from ``start`` to ``stop`` in ``count`` values."""

    key: str
    start: float
    stop: float
    count: int

    def values(self) -> list[float]:
        """The grid values."""
        return [float(v) for v in np.linspace(self.start, self.stop, self.count)]


MAX_SWEEP_POINTS = 100_000
"""The most points one sweep may hold (a grid's product of counts, or Monte Carlo samples): at about
ten moves a second per core, already more than a day."""



def parse_axis(text: str, *, need_count: bool = True) -> SweepAxis:
    """Parse ``section.key=START:STOP:COUNT``.

    COUNT is required on a grid (``need_count``); for Monte Carlo ranges it is left out (and if
    given, unused).
    """
    key, sep, spec = text.partition("=")
    parts = spec.split(":")
    if not sep or "." not in key or len(parts) not in (2, 3):
        raise ParameterError(f"--param {text!r} is not of the form section.key=START:STOP:COUNT")
    if need_count and len(parts) == 2:
        raise ParameterError(f"--param {text!r} has no COUNT: a grid needs "
                             "section.key=START:STOP:COUNT (START:STOP alone is for --samples)")
    try:
        start, stop = float(parts[0]), float(parts[1])
        count = int(parts[2]) if len(parts) == 3 else 2
    except ValueError:
        raise ParameterError(f"--param {text!r}: START and STOP must be numbers, COUNT an integer"
                             ) from None
    if not (math.isfinite(start) and math.isfinite(stop)):
        raise ParameterError(f"--param {text!r}: START and STOP must be finite numbers")
    if not 1 <= count <= MAX_SWEEP_POINTS:
        raise ParameterError(f"--param {text!r}: COUNT = {count} is outside the allowed range "
                             f"[1, {MAX_SWEEP_POINTS}]")
    return SweepAxis(key=key.strip(), start=start, stop=stop, count=count)


def check_sweep_axes(design: Design, axes: Sequence[SweepAxis], *, monte_carlo: bool = False
                     ) -> None:
    """Refuse, before any work, what a sweep cannot mean: a key given twice, a key with no effect
    on the simulated move, a range whose ends are not valid values, or a grid too large to hold."""
    seen: set[str] = set()
    for axis in axes:
        if axis.key in seen:
            raise ParameterError(f"--param {axis.key} is given twice: give each key once")
        seen.add(axis.key)
        reason = move_ignores(axis.key)
        if reason is not None:
            raise ParameterError(f"--param {axis.key} has no effect on a sweep: {reason}")
        for end in (axis.start, axis.stop):
            apply_overrides(design, [(axis.key, end)])
    if not monte_carlo:
        total = math.prod(axis.count for axis in axes)
        if total > MAX_SWEEP_POINTS:
            raise ParameterError(f"the grid of --param counts has {total:.3g} points: at most "
                                 f"{MAX_SWEEP_POINTS} allowed")


_SCHEDULER = re.compile(r"^(?:(?P<scheme>tcp|tls|ws|wss|ucx)://)?"
                        r"(?P<host>\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9](?:[A-Za-z0-9.\-]*[A-Za-z0-9])?)"
                        r":(?P<port>[0-9]{1,5})$")


def parse_scheduler(address: str) -> str:
    """A Dask scheduler address ``[tcp://]host:port`` (port 1-65535), as Dask takes it."""
    match = _SCHEDULER.match(address.strip())
    if match is None or not 1 <= int(match["port"]) <= 65535:
        raise ParameterError(f"--scheduler {address!r} is not a scheduler address: give "
                             "host:port or tcp://host:port (port 1-65535), e.g. tcp://127.0.0.1:8786")
    scheme = match["scheme"] or "tcp"
    return f"{scheme}://{match['host']}:{match['port']}"


def grid_points(axes: Sequence[SweepAxis]) -> list[dict[str, float]]:
    """The full grid of the axes, one dict ``{key: value}`` per point."""
    keys = [a.key for a in axes]
    return [dict(zip(keys, combo, strict=True))
            for combo in itertools.product(*(a.values() for a in axes))]


def sample_points(axes: Sequence[SweepAxis], samples: int, seed: int) -> list[dict[str, float]]:
    """``samples`` Monte Carlo points, uniform within each axis's range (seeded)."""
    rng = np.random.default_rng(seed)
    return [{a.key: float(rng.uniform(a.start, a.stop)) for a in axes} for _ in range(samples)]


@dataclass
class SweepResult:
    """Rows of a sweep: the point's values, the metric (SI) or the error, in point order."""

    controller: str
    metric: str
    keys: list[str]
    rows: list[dict[str, Any]] = field(default_factory=list)

    def values(self) -> list[float | None]:
        """The metric of each point (``None`` for failed or undefined points)."""
        return [row.get("value") for row in self.rows]

    def write(self, path: str | Path) -> list[str]:
        """Write ``.csv`` and ``.json`` (and a ``.png`` heat map or scatter) beside ``path``."""
        base = Path(path).with_suffix("")
        base.parent.mkdir(parents=True, exist_ok=True)
        with open(f"{base}.csv", "w", newline="") as handle:
            writer = csv.writer(handle)
            writer.writerow([*(_column(k) for k in self.keys),
                             f"{self.metric}_{METRIC_UNITS[self.metric]}", "error_or_reason"])
            for row in self.rows:
                value = row.get("value")
                writer.writerow([*(row["point"][k] for k in self.keys),
                                 "never" if value is None and "reason" in row else (
                                     "" if value is None else value),
                                 row.get("error", row.get("reason", ""))])
        Path(f"{base}.json").write_text(json.dumps(
            {"controller": self.controller, "metric": self.metric, "keys": self.keys,
             "rows": self.rows}, indent=2))
        self.figure().savefig(f"{base}.png", dpi=100)
        return [f"{base}.csv", f"{base}.json", f"{base}.png"]

    def figure(self) -> Any:
        """A heat map (two keys on a grid) or a scatter of the metric against the first key."""
        from matplotlib.figure import Figure

        fig = Figure(figsize=(7, 5), layout="constrained")
        ax = fig.subplots()
        values = np.array([np.nan if v is None else v for v in self.values()], dtype=float)
        xs = np.array([row["point"][self.keys[0]] for row in self.rows])
        if len(self.keys) == 2:
            ys = np.array([row["point"][self.keys[1]] for row in self.rows])
            ux, uy = np.unique(xs), np.unique(ys)
            if len(ux) * len(uy) == len(values):
                grid = values.reshape(len(ux), len(uy)).T
                mesh = ax.pcolormesh(ux, uy, grid, shading="auto")
                fig.colorbar(mesh, ax=ax, label=self.metric)
                ax.set(xlabel=self.keys[0], ylabel=self.keys[1])
            else:
                sc = ax.scatter(xs, ys, c=values)
                fig.colorbar(sc, ax=ax, label=self.metric)
                ax.set(xlabel=self.keys[0], ylabel=self.keys[1])
        else:
            ax.scatter(xs, values, s=12)
            ax.set(xlabel=self.keys[0], ylabel=self.metric)
            ax.grid(True, alpha=0.3)
        ax.set_title(f"{self.controller}: {self.metric} over {len(self.rows)} plants")
        return fig


def _column(key: str) -> str:
    """A design key as a CSV column with its unit: ``arm.youngs_modulus_Pa``."""
    from ..model.parameters import describe_keys

    units = {k: spec.unit for k, spec in describe_keys()}
    unit = units.get(key, "-")
    suffix = {"-": "", "m^3": "m3", "kg/m^3": "kg_m3", "kg m^2": "kg_m2", "Hz/s": "Hz_s"}.get(
        unit, unit.replace(" ", "_").replace("/", "_"))
    return f"{key}_{suffix}" if suffix else key


def evaluate_point(task: tuple[dict, dict, str, str, dict, bool]) -> dict[str, Any]:
    """One sweep point (a pure, picklable function: the unit of work on any executor)."""
    nominal_map, point, controller, metric, spec_fields, redesign = task
    load_compiled_loop()  # a worker runs many short moves: the compiled loop pays for its load
    # one BLAS thread, whatever the worker's environment: Dask workers run single-threaded BLAS,
    # local processes would not, and threaded reductions round differently
    with single_threaded_blas():
        return _evaluate(nominal_map, point, controller, metric, spec_fields, redesign)


_NOMINAL_SETUPS = threading.local()
"""The nominal controller of the sweep a worker thread is running, designed once per thread (the
adaptive MPC's bank takes about 10 s to build; every run starts with ``reset()``). Per thread, not
per process: a controller holds its run's state, and thread-pool or Dask workers run points
concurrently in one process."""


def _nominal_setup(nominal: Design, nominal_map: dict, controller: str, spec: MoveSpec,
                   spec_fields: dict) -> ControllerSetup:
    key = json.dumps([nominal_map, controller, spec_fields], sort_keys=True, default=str)
    if getattr(_NOMINAL_SETUPS, "key", None) != key:  # one sweep at a time per thread
        _NOMINAL_SETUPS.setup = make_controller(controller, nominal, spec)
        _NOMINAL_SETUPS.key = key
    return _NOMINAL_SETUPS.setup


def _evaluate(nominal_map: dict, point: dict, controller: str, metric: str, spec_fields: dict,
              redesign: bool) -> dict[str, Any]:
    try:
        nominal = design_from_mapping(nominal_map)
        plant = apply_overrides(nominal, list(point.items()))
        spec = MoveSpec(**spec_fields)
        setup = (make_controller(controller, plant, spec) if redesign
                 else _nominal_setup(nominal, nominal_map, controller, spec, spec_fields))
        result = simulate_move(setup, plant, spec)
        value = getattr(result.metrics, metric)
    except POINT_FAILURES as exc:
        return _failed(point, exc)
    if value is not None and not math.isfinite(value):
        return {"point": point, "value": None, "error": f"the metric {metric} is {value}"}
    if value is None:
        return {"point": point, "value": None, "reason": NO_VALUE.get(
            metric, "undefined for this run")}
    return {"point": point, "value": float(value)}


NO_VALUE = {
    "settling_time": "never settled: slider and tip not within 0.1 mm by the end of the run",
    "move_time": "never arrived: the slider not within 0.1 mm of the target by the end of the run",
    "residual_vibration": "the run ended before the residual window (docs/controllers.md, its metrics)",
}
"""Why a metric has no value at a point (recorded beside it, and ``never`` in the CSV)."""

METRIC_UNITS = {"move_time": "s", "residual_vibration": "m", "settling_time": "s",
                "peak_tip_deflection": "m", "peak_torque": "N_m", "peak_slip_speed": "rad_s",
                "final_position_error": "m"}
"""The unit suffix of each metric's CSV column."""


POINT_FAILURES = (MdfmsError, ArithmeticError, np.linalg.LinAlgError, MemoryError)
"""What makes one sweep point fail, to be recorded with its error while the sweep goes on: the
toolbox's own errors (a plant outside the valid ranges, a solver that failed), overflow, a singular
matrix, memory. Anything else raised inside a point is a bug and stops the sweep with its
traceback."""

LOST_WORKER = ("KilledWorker", "CommClosedError")
"""Dask's exceptions for a worker that died under a point (out of memory, killed): the point fails."""


def _failed(point: dict, exc: BaseException) -> dict[str, Any]:
    return {"point": point, "value": None, "error": f"{type(exc).__name__}: {exc}"}


def _lost_worker(exc: BaseException) -> bool:
    return isinstance(exc, BrokenExecutor | MemoryError) or type(exc).__name__ in LOST_WORKER


def _run_tasks(tasks: list[tuple], executor: Executor | None, workers: int,
               progress: Callable[[int, int], None] | None) -> list[dict[str, Any]]:
    """Every task's row, in task order. A worker that dies (a point that ran out of memory or
    crashed the process) loses the points in flight: they run again, each in a process of its
    own, and a point that kills its process again is recorded as failed."""
    rows: list[dict[str, Any] | None] = [None] * len(tasks)
    done = 0

    def record(i: int, row: dict[str, Any]) -> None:
        nonlocal done
        rows[i] = row
        done += 1
        if progress:
            progress(done, len(tasks))

    def run(pool: Executor, indices: list[int]) -> list[int]:
        """Run ``indices`` on ``pool``; returns those lost with a broken process pool."""
        lost = []
        futures = {pool.submit(evaluate_point, tasks[i]): i for i in indices}
        for future in as_completed(futures):
            i = futures[future]
            try:
                record(i, future.result())
            except BrokenExecutor:
                lost.append(i)
            except Exception as exc:
                if not _lost_worker(exc):
                    raise  # a bug inside the point: stop the sweep with its traceback
                record(i, _failed(tasks[i][1], exc))
        return sorted(lost)

    if executor is not None:
        lost = run(executor, list(range(len(tasks))))
    else:
        with ProcessPoolExecutor(max_workers=workers) as pool:
            lost = run(pool, list(range(len(tasks))))
    for i in lost:  # isolate the point that broke the pool
        with ProcessPoolExecutor(max_workers=1) as alone:
            if run(alone, [i]):
                record(i, {"point": tasks[i][1], "value": None,
                           "error": "the worker process died running this point (out of "
                                    "memory, or killed)"})
    return [row for row in rows if row is not None]


def run_sweep(design: Design, points: Sequence[dict[str, float]], *, controller: str,
              metric: str, spec: MoveSpec | None = None, executor: Executor | None = None,
              workers: int = 2, redesign: bool = False,
              progress: Callable[[int, int], None] | None = None) -> SweepResult:
    """Evaluate ``metric`` of ``controller`` at every point, on ``executor`` (default: processes).

    ``spec`` defaults to the default move at the controller's default sample time (as ``move``
    runs it: 5 ms for the LQR, LQG and MPC). Without ``redesign`` the nominal controller is designed
    once per worker process.

    Raises
    ------
    ParameterError
        On an unknown controller or metric, or a point whose keys are not design keys.
    """
    check_controller_name(controller)
    if metric not in METRICS:
        raise ParameterError(f"metric = {metric!r} is not one of " + ", ".join(METRICS))
    if not points:
        raise ParameterError("a sweep needs at least one point")
    for key in points[0]:  # validate the keys (and the first point's values) before any work
        apply_overrides(design, [(key, points[0][key])])
    # every default from the nominal design, as `move` takes them: the points share one spec
    spec = controller_spec(controller, design, spec or MoveSpec())
    fields = {f.name: getattr(spec, f.name) for f in spec.__dataclass_fields__.values()}
    nominal_map = design_to_mapping(design)
    tasks = [(nominal_map, dict(p), controller, metric, fields, redesign) for p in points]
    result = SweepResult(controller=controller, metric=metric, keys=list(points[0]))
    # one BLAS thread in this process for the whole sweep: OpenBLAS's thread count is the
    # process's, and a limit set only in a worker thread does not hold for the others (a threaded
    # sweep's products then summed in another order, 2e-13 apart); worker processes set their own
    with single_threaded_blas():
        result.rows = _run_tasks(tasks, executor, workers, progress)
    return result


def dask_executor(address: str) -> tuple[Executor, Any]:
    """A ``concurrent.futures`` executor on the Dask scheduler at ``address``, and its client
    (close it when done). Needs ``dask[distributed]`` (the ``cluster`` extra)."""
    try:
        from dask.distributed import Client
    except ImportError:
        raise ParameterError("--scheduler needs dask.distributed: pip install "
                             "'mdfms-ctrl[cluster]'") from None
    try:
        client = Client(address, timeout=10)
    except (OSError, TimeoutError) as exc:
        raise ParameterError(f"--scheduler {address}: cannot reach the Dask scheduler ({exc})"
                             ) from None
    return client.get_executor(), client


def text_progress(label: str) -> Callable[[int, int], None] | None:
    """A progress bar on standard error (tqdm), or ``None`` when it is not a terminal."""
    from ..console import progress_bar

    return progress_bar(label)
