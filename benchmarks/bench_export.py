"""Benchmark of the exported C controllers: the LQG's and the MPC's step time in C beside the
Python step, and the static memory of each export (targets on this machine: the LQG under 2 us,
the MPC under 50 us median: measured with its default 0.5 s horizon and with 0.15 s, which settles
the recorded move the same), the MPC's QP on OSQP's generated solver and on the vendored DAQP.

Each export is compiled with the system compiler (``cc -std=c99 -Wall -Wextra -Werror -O2``, every
C file of the export) with a small C harness that replays a recorded off-nominal run's
measurements through ``mdfms_step`` and times every step with ``clock_gettime``, 20 times: the
per-step median and 99th percentile over all replays are reported. The static memory is the sum of
the objects' text, data and bss (``size``).

Run: python benchmarks/bench_export.py
"""

from __future__ import annotations

import dataclasses
import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import mdfms_ctrl as mc
from mdfms_ctrl.deploy.export import export_controller

HARNESS = r"""
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <time.h>
#include "mdfms_controller.h"
#include "samples.h"
int main(void)
{
    struct timespec a, b;
    double sink = 0;
    int round, i;
    for (round = 0; round < 20; ++round) {
        mdfms_init();
        for (i = 0; i < NSAMPLES; ++i) {
            clock_gettime(CLOCK_MONOTONIC, &a);
            sink += mdfms_step(0.0, POS[i], STRAIN[i]);
            clock_gettime(CLOCK_MONOTONIC, &b);
            printf("%.1f\n", (b.tv_sec - a.tv_sec) * 1e9 + (b.tv_nsec - a.tv_nsec));
        }
    }
    fprintf(stderr, "%g\n", sink);
    return 0;
}
"""

TARGETS = {"lqg": 2e-6, "mpc-bank": 50e-6}


def bench(name: str, horizon: float = 0.5, solver: str = "daqp") -> dict:
    """Export ``name`` (the MPC with ``horizon`` s, its QP on ``solver``), replay a recorded run
    through it in C and in Python, time both."""
    design = mc.load_design()
    spec = mc.MoveSpec(dt=mc.default_sample_time(name), mpc_horizon=horizon, mpc_solver=solver,
                       **({"model_bank": (0.0,)} if name == "mpc-bank" else {}))
    setup = mc.make_controller(name, design, spec)
    seen = []

    class Recorder:
        dt = setup.controller.dt

        def reset(self):
            setup.controller.reset()

        def step(self, t, m):
            seen.append((m.slider_pos, m.root_strain))
            return setup.controller.step(t, m)

    settled = mc.simulate_move(dataclasses.replace(setup, controller=Recorder()),
                               mc.scale_first_mode(design, -0.12), spec).metrics.settling_time
    folder = Path(tempfile.mkdtemp())
    export_controller(setup, design, spec, fmt="c", out_dir=folder)
    pos, strain = np.array(seen).T
    (folder / "samples.h").write_text(
        f"#define NSAMPLES {len(pos)}\nstatic const double POS[] = {{"
        + ",".join(f"{v:.17g}" for v in pos) + "};\nstatic const double STRAIN[] = {"
        + ",".join(f"{v:.17g}" for v in strain) + "};\n")
    sources = sorted(p.name for p in folder.glob("*.c"))
    (folder / "harness.c").write_text(HARNESS)
    flags = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-O2"]
    subprocess.run(["cc", *flags, "-c", *sources], cwd=folder, check=True)
    objects = [Path(s).with_suffix(".o").name for s in sources]
    subprocess.run(["cc", "-std=c99", "-O2", "-o", "harness", "harness.c", *objects, "-lm"],
                   cwd=folder, check=True)
    out = subprocess.run(["./harness"], cwd=folder, check=True, capture_output=True, text=True)
    steps = np.array([float(v) for v in out.stdout.split()]) * 1e-9
    memory = None
    if shutil.which("size"):
        rows = subprocess.run(["size", *objects], cwd=folder, check=True, capture_output=True,
                              text=True).stdout.splitlines()[1:]
        totals = np.sum([[int(v) for v in row.split()[:3]] for row in rows], axis=0)
        memory = {"text": int(totals[0]), "data": int(totals[1]), "bss": int(totals[2]),
                  "objects": len(objects)}
    controller = setup.controller
    controller.reset()
    measurements = [mc.Measurement(slider_pos=p, root_strain=s) for p, s in seen]
    python_steps = []
    for k, m in enumerate(measurements):
        started = time.perf_counter()
        controller.step(k * spec.dt, m)
        python_steps.append(time.perf_counter() - started)
    shutil.rmtree(folder)
    median = float(np.median(steps))
    return {"name": f"{name.replace('-', '_')}_c_step"
            + (f"_{solver}_horizon_{horizon:g}_s" if name == "mpc-bank" else ""),
            "settling_time_s": settled, "c_step_median_s": median,
            "c_step_p99_s": float(np.percentile(steps, 99)),
            "python_step_median_s": float(np.median(python_steps)),
            "target_median_s": TARGETS[name], "meets_target": median <= TARGETS[name],
            "static_memory_bytes": memory, "samples": len(measurements),
            "note": "per-step times over 20 replays of a recorded run on an arm 12 % soft"}


def main() -> int:
    if shutil.which("cc") is None:
        print(json.dumps({"name": "c_step", "skipped": "no C compiler"}))
        return 0
    results = [bench("lqg"), *(bench("mpc-bank", horizon=h, solver=s)
                               for s in ("osqp", "daqp") for h in (0.5, 0.15))]
    print(json.dumps(results, indent=2))
    return 0 if results[0]["meets_target"] and results[-1]["meets_target"] else 1


if __name__ == "__main__":
    sys.exit(main())
