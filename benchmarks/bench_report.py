"""Benchmark of `mdfms-ctrl report --design FILE` from the shell on each machine of
designs/machines and on the seed (target: at most 30 s wall on 2 cores): once with an empty plan
cache (a user's first report on a design: every plan, limit and bank solved) and once more with
the plans on disk, each design's cache a temporary folder of its own.

The machine's speed drifts (up to 2x within an hour here): each design's times are printed with
the seed's warm report, run first in the same process, as ``reference_s``, and ``relative`` is
each time over it, which compares runs made at different hours.

Run: python benchmarks/bench_report.py [NAME ...]   (names of designs/machines, or "seed"). Exit
status 1 when a report from an empty cache misses the target (a user's first report on a design
is that one), 0 otherwise.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

TARGET_S = 30.0
MACHINES = Path(__file__).resolve().parent.parent / "designs" / "machines"


def _report_seconds(design: str | None, cache: str) -> float:
    """One report's wall time, s (``design`` None: the seed's)."""
    command = [shutil.which("mdfms-ctrl") or "mdfms-ctrl", "report"]
    if design is not None:
        command += ["--design", design]
    with tempfile.TemporaryDirectory() as out:
        start = time.perf_counter()
        subprocess.run([*command, "--out", out], env={**os.environ, "MDFMS_CACHE_DIR": cache},
                       check=True, capture_output=True)
        return time.perf_counter() - start


def _cold_and_warm(design: str | None) -> tuple[float, float]:
    with tempfile.TemporaryDirectory() as cache:
        return _report_seconds(design, cache), _report_seconds(design, cache)


def main() -> int:
    names = sys.argv[1:] or ["seed", *sorted(p.stem for p in MACHINES.glob("*.toml"))]
    reference = _cold_and_warm(None)[1]
    rows = []
    for name in names:
        cold, warm = _cold_and_warm(None if name == "seed" else str(MACHINES / f"{name}.toml"))
        rows.append({"design": name, "cold_s": round(cold, 1), "warm_s": round(warm, 1),
                     "relative_cold": round(cold / reference, 2),
                     "relative_warm": round(warm / reference, 2),
                     "meets_target_cold": cold <= TARGET_S, "meets_target_warm": warm <= TARGET_S})
    print(json.dumps({"name": "report_from_the_shell", "target_s": TARGET_S, "workers": 2,
                      "reference_s": round(reference, 1), "designs": rows}, indent=2))
    return 0 if all(r["meets_target_cold"] for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
