"""Benchmark of the MPC step: ours against the textbook sparse OSQP layout and cvxpy; and
the default adaptive MPC on the seed move (its bank's build time, its step in the loop).

Run ``python benchmarks/bench_mpc.py`` (the first part is also in ``mdfms-ctrl bench``). Required:
median at most half the textbook layout's and at most 1/30 of cvxpy's; aim: 150 us. The adaptive
MPC has no target; it is measured so that its cost is known (docs/notes, note 8).
"""

from __future__ import annotations

import json
import sys
import time

from mdfms_ctrl import MoveSpec, make_controller, scale_first_mode, seed_design, simulate_move
from mdfms_ctrl.studies.bench import mpc_benchmark


def adaptive_move() -> dict[str, float]:
    """Build the default MPC bank and run the seed move on a plant 20 % low (5 s simulated)."""
    design = seed_design()
    spec = MoveSpec(dt=0.005)
    started = time.perf_counter()
    setup = make_controller("mpc-bank", design, spec)
    built = time.perf_counter() - started
    plant = scale_first_mode(design, -0.2)
    started = time.perf_counter()
    result = simulate_move(setup, plant, spec, duration=5.0)
    wall = time.perf_counter() - started
    stats = result.controller_stats
    return {"name": "adaptive_mpc_move", "members": len(spec.model_bank), "build_s": built,
            "step_median_s": stats["step_time_median_s"], "step_p99_s": stats["step_time_p99_s"],
            "real_time_factor": 5.0 / wall,
            "settling_time_s": result.metrics.settling_time,
            "identified_frequency_error": stats["identified_frequency_error"]}


def main() -> int:
    result = mpc_benchmark(steps=300)
    print(json.dumps(result, indent=2))
    print(json.dumps(adaptive_move(), indent=2))
    return 0 if result["meets_target"] else 1


if __name__ == "__main__":
    sys.exit(main())
