"""Benchmark of `mdfms-ctrl move --controller mpc` from the shell (target: at most 5 s wall on 2
cores, the controller's design included; on the seed design, which states its arm uncertain, `mpc`
is the re-planner, `mpc-replan`; `mpc-bank` for the adaptive bank): once with an empty plan cache
(every minimum-time plan solved) and three times with the plans on disk, the cache a temporary
folder.

Run: python benchmarks/bench_move_mpc.py [mpc-bank]
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
import time


def main() -> int:
    controller = sys.argv[1] if len(sys.argv) > 1 else "mpc"
    command = [shutil.which("mdfms-ctrl") or "mdfms-ctrl", "move", "--controller", controller]
    times = []
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "MDFMS_CACHE_DIR": cache}
        for _ in range(4):
            start = time.perf_counter()
            subprocess.run(command, env=env, check=True, capture_output=True)
            times.append(time.perf_counter() - start)
    warm = sorted(times[1:])[1]
    print(json.dumps({"name": f"move_{controller.replace('-', '_')}_from_the_shell",
                      "cold_s": times[0], "warm_median_s": warm,
                      "target_s": 5.0, "meets_target_warm": warm <= 5.0,
                      "meets_target_cold": times[0] <= 5.0}, indent=2))
    return 0 if warm <= 5.0 else 1


if __name__ == "__main__":
    sys.exit(main())
