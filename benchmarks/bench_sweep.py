"""Benchmark of a sweep: shaped (EI) moves on the 6-mode nonlinear Kloss plant on 2 local workers.

Targets: 100 plants within 60 s on 2 workers, and at least 60 moves per second per core
(the compiled simulator of mdfms_ctrl.model.simulate). The per-core rate is the 2-worker total
divided by the workers, start-up of the process pool included; it also prints one worker's rate
with the pool already running (a long sweep's steady state).

Run: python benchmarks/bench_sweep.py
"""

from __future__ import annotations

import json
import sys
import time

import mdfms_ctrl as mc
from mdfms_ctrl.control.spec import MoveSpec
from mdfms_ctrl.model.parameters import design_to_mapping
from mdfms_ctrl.studies.sweep import evaluate_point, grid_points, parse_axis, run_sweep


def main() -> int:
    design = mc.load_design()
    workers = 2
    points = grid_points([parse_axis("arm.youngs_modulus=97e9:333e9:100")])  # -30 % .. +30 %
    start = time.perf_counter()
    result = run_sweep(design, points, controller="ei", metric="residual_vibration",
                       workers=workers)
    elapsed = time.perf_counter() - start
    failed = sum(1 for row in result.rows if "error" in row)
    per_core = len(result.rows) / elapsed / workers
    one = grid_points([parse_axis("arm.youngs_modulus=100e9:330e9:200")])
    task = (design_to_mapping(design), one[0], "ei", "residual_vibration",
            {"dt": MoveSpec().dt}, False)
    evaluate_point(task)  # the nominal shaper, designed once per worker
    start = time.perf_counter()
    for point in one:
        evaluate_point((*task[:1], point, *task[2:]))
    steady = len(one) / (time.perf_counter() - start)
    ok = elapsed <= 60.0 and per_core >= 60.0 and failed == 0
    print(json.dumps({"name": "sweep_100_plants_ei_2_workers", "elapsed_s": elapsed,
                      "target_s": 60.0, "points": len(result.rows), "failed": failed,
                      "moves_per_s_per_core": per_core, "target_moves_per_s_per_core": 60.0,
                      "one_worker_steady_moves_per_s": steady, "meets_target": ok}, indent=2))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
