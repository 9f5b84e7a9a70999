"""Benchmark of a sweep (issue 6): 100 plants with the EI shaper on 2 local workers (target: 60 s).

Run: python benchmarks/bench_sweep.py
"""

from __future__ import annotations

import json
import sys
import time

import mdfms_ctrl as mc
from mdfms_ctrl.sweep import grid_points, parse_axis, run_sweep


def main() -> int:
    design = mc.load_design()
    points = grid_points([parse_axis("arm.youngs_modulus=97e9:333e9:100")])  # -30 % .. +30 %
    start = time.perf_counter()
    result = run_sweep(design, points, controller="ei", metric="residual_vibration", workers=2)
    elapsed = time.perf_counter() - start
    failed = sum(1 for row in result.rows if "error" in row)
    print(json.dumps({"name": "sweep_100_plants_ei_2_workers", "elapsed_s": elapsed,
                      "target_s": 60.0, "points": len(result.rows), "failed": failed,
                      "meets_target": elapsed <= 60.0}, indent=2))
    return 0 if elapsed <= 60.0 and failed == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
