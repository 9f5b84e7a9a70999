"""Benchmark of the MPC step (issue 5): ours against the textbook sparse OSQP layout and cvxpy.

Run ``python benchmarks/bench_mpc.py`` (also part of ``mdfms-ctrl bench``). Required: median at most
half the textbook layout's and at most 1/30 of cvxpy's; aim: 150 us.
"""

from __future__ import annotations

import json
import sys

from mdfms_ctrl.bench import mpc_benchmark


def main() -> int:
    result = mpc_benchmark(steps=300)
    print(json.dumps(result, indent=2))
    return 0 if result["meets_target"] else 1


if __name__ == "__main__":
    sys.exit(main())
