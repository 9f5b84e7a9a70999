"""Robustness and design sweeps over any design key, on any ``concurrent.futures`` executor.

A sweep evaluates one controller's move metric at many plants: a grid (``section.key=START:STOP:COUNT``,
several keys make a full grid) or Monte Carlo samples (uniform within each key's START:STOP, seeded).
By default the controller is designed once on the nominal design and only the simulated plant changes
(a robustness sweep, like ``move --plant-set``); with ``redesign=True`` each point is a new design and
its controller is designed on it.

Points run on any :class:`concurrent.futures.Executor`: local processes by default, or a Dask cluster's
executor (``dask.distributed.Client(address).get_executor()``). A point is a pure function of its inputs
(the sensor noise is seeded), so every executor gives the same numbers. A point that fails is recorded
with its error and the sweep goes on.
"""

from __future__ import annotations

import csv
import itertools
import json
import math
import sys
import threading
from collections.abc import Callable, Sequence
from concurrent.futures import Executor, ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from threadpoolctl import threadpool_limits

from .controllers import (
    CONTROLLERS,
    ControllerSetup,
    MoveSpec,
    default_sample_time,
    make_controller,
    simulate_move,
)
from .errors import MdfmsError, ParameterError
from .parameters import Design, apply_overrides, design_from_mapping, design_to_mapping

__all__ = [
    "METRICS",
    "SweepAxis",
    "SweepResult",
    "dask_executor",
    "grid_points",
    "parse_axis",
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


def parse_axis(text: str) -> SweepAxis:
    """Parse ``section.key=START:STOP:COUNT`` (COUNT may be omitted for Monte Carlo ranges)."""
    key, sep, spec = text.partition("=")
    parts = spec.split(":")
    if not sep or "." not in key or len(parts) not in (2, 3):
        raise ParameterError(f"--param {text!r} is not of the form section.key=START:STOP:COUNT")
    try:
        start, stop = float(parts[0]), float(parts[1])
        count = int(parts[2]) if len(parts) == 3 else 2
    except ValueError:
        raise ParameterError(f"--param {text!r}: START and STOP must be numbers, COUNT an integer"
                             ) from None
    if not (math.isfinite(start) and math.isfinite(stop)) or count < 1:
        raise ParameterError(f"--param {text!r}: finite START, STOP and COUNT >= 1 needed")
    return SweepAxis(key=key.strip(), start=start, stop=stop, count=count)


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
            writer.writerow([*self.keys, self.metric, "error"])
            for row in self.rows:
                writer.writerow([*(row["point"][k] for k in self.keys), row.get("value"),
                                 row.get("error", "")])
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


def evaluate_point(task: tuple[dict, dict, str, str, dict, bool]) -> dict[str, Any]:
    """One sweep point (a pure, picklable function: the unit of work on any executor)."""
    nominal_map, point, controller, metric, spec_fields, redesign = task
    # one BLAS thread, whatever the worker's environment: Dask workers run single-threaded BLAS,
    # local processes would not, and threaded reductions round differently
    with threadpool_limits(limits=1):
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
        return {"point": point, "value": None if value is None else float(value)}
    except (MdfmsError, ValueError, ArithmeticError, np.linalg.LinAlgError) as exc:
        return {"point": point, "value": None, "error": f"{type(exc).__name__}: {exc}"}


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
    if controller not in CONTROLLERS:
        raise ParameterError(f"controller = {controller!r} is not one of " + ", ".join(CONTROLLERS))
    if metric not in METRICS:
        raise ParameterError(f"metric = {metric!r} is not one of " + ", ".join(METRICS))
    if not points:
        raise ParameterError("a sweep needs at least one point")
    for key in points[0]:  # validate the keys (and the first point's values) before any work
        apply_overrides(design, [(key, points[0][key])])
    spec = spec or MoveSpec(dt=default_sample_time(controller))  # as `move` runs it
    fields = {f.name: getattr(spec, f.name) for f in spec.__dataclass_fields__.values()}
    nominal_map = design_to_mapping(design)
    tasks = [(nominal_map, dict(p), controller, metric, fields, redesign) for p in points]
    result = SweepResult(controller=controller, metric=metric, keys=list(points[0]))
    own = executor is None
    pool = ProcessPoolExecutor(max_workers=workers) if own else executor
    try:
        for done, row in enumerate(pool.map(evaluate_point, tasks), start=1):
            result.rows.append(row)
            if progress:
                progress(done, len(tasks))
    finally:
        if own:
            pool.shutdown()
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


def text_progress(label: str) -> Callable[[int, int], None]:
    """A progress bar on standard error: ``label [#####.....] 12/40``."""
    def show(done: int, total: int) -> None:
        width = 30
        filled = round(width * done / total)
        sys.stderr.write(f"\r{label} [{'#' * filled}{'.' * (width - filled)}] {done}/{total}")
        if done == total:
            sys.stderr.write("\n")
        sys.stderr.flush()
    return show
