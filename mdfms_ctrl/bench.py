"""Speed benchmarks of the plant model, shared by ``mdfms-ctrl bench`` and ``benchmarks/``.

Each benchmark returns its median and 90th-percentile wall time with its target, so the numbers
in the issues come from one place. Tests never assert on these times.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np

from .parameters import Design, seed_design
from .plant import build_model, linear_model
from .simulate import simulate

__all__ = ["run_benchmarks", "time_call"]


def time_call(fn: Callable[[], object], *, repeat: int, warmup: int = 1) -> dict[str, float]:
    """Median, 90th percentile and minimum wall time (s) of ``fn()`` over ``repeat`` calls."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    arr = np.array(times)
    return {"median_s": float(np.median(arr)), "p90_s": float(np.percentile(arr, 90)),
            "min_s": float(arr.min()), "repeat": repeat}


def run_benchmarks(design: Design | None = None, *, quick: bool = False) -> list[dict[str, Any]]:
    """Time the plant benchmarks of issue 2 on ``design`` (default: the seed plant).

    - ``build_model_10_modes``: :func:`build_model` and :func:`linear_model` with 10 modes
      (target 50 ms);
    - ``simulate_1s_1khz_6_modes``: one second of the nonlinear plant (Kloss law, two-way
      coupling) on a 1 kHz grid with 6 modes, from standstill on a 10 Hz supply (target 0.2 s);
    - ``closed_loop_zv_5s_6_modes``: 5 s of a ZV-shaped move in closed loop (target: 100 times
      faster than real time).
    """
    design = seed_design() if design is None else design
    repeat = 3 if quick else 20
    results = []

    def build() -> None:
        linear_model(build_model(design, modes=10))

    results.append({"name": "build_model_10_modes", "target_s": 0.05,
                    **time_call(build, repeat=repeat)})
    model = build_model(design, modes=6, coupling="two-way", torque_law="kloss")
    t = np.arange(1001) * 1e-3

    def run() -> None:
        simulate(model, t, 10.0)

    results.append({"name": "simulate_1s_1khz_6_modes", "target_s": 0.2,
                    **time_call(run, repeat=max(3, repeat // 4))})
    results.append(_closed_loop_benchmark(design, repeat=max(3, repeat // 4)))
    for row in results:
        row["meets_target"] = row["median_s"] <= row["target_s"]
    return results


def _closed_loop_benchmark(design: Design, *, repeat: int) -> dict[str, Any]:
    """A ZV-shaped 0.2 m move on the 6-mode nonlinear plant, simulated for 5 s (issue 4).

    Target: 100 times faster than real time, i.e. 50 ms for the 5 s run.
    """
    from .controllers import MoveSpec, make_controller, simulate_move

    spec = MoveSpec()
    setup = make_controller("zv", design, spec)

    def run() -> None:
        simulate_move(setup, design, spec, duration=5.0)

    row = {"name": "closed_loop_zv_5s_6_modes", "target_s": 5.0 / 100,
           **time_call(run, repeat=repeat)}
    row["real_time_factor"] = 5.0 / row["median_s"]
    return row
