"""Benchmarks of the plant model: build the 10-mode model; simulate 1 s at 1 kHz, 6 modes.

Run ``python benchmarks/bench_plant.py`` (or ``mdfms-ctrl bench``). Targets: 50 ms and 0.2 s.
"""

from __future__ import annotations

import json
import sys

from mdfms_ctrl.studies.bench import run_benchmarks


def main() -> int:
    rows = run_benchmarks()
    print(json.dumps(rows, indent=2))
    return 0 if all(row["meets_target"] for row in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
