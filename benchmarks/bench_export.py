"""Benchmark of the exported C controller (issue 14): the LQG's step time in C beside the Python
step, and the static memory of the export (target: the LQG under 2 us on this machine; the best of
200 replays is reported).

The export is compiled with the system compiler (``cc -std=c99 -Wall -Wextra -Werror -O2``) with a
small C harness that replays a recorded run's measurements through ``mdfms_step`` and times it
with ``clock_gettime``; the static memory is the object's text, data and bss (``size``).

Run: python benchmarks/bench_export.py
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import mdfms_ctrl as mc
from mdfms_ctrl.export import export_controller

HARNESS = r"""
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <time.h>
#include "mdfms_controller.h"
#include "samples.h"
int main(void)
{
    struct timespec a, b;
    double best = 1e9, sink = 0;
    int round, i;
    for (round = 0; round < 200; ++round) {
        mdfms_init();
        clock_gettime(CLOCK_MONOTONIC, &a);
        for (i = 0; i < NSAMPLES; ++i) sink += mdfms_step(0.0, POS[i], STRAIN[i]);
        clock_gettime(CLOCK_MONOTONIC, &b);
        double per = ((b.tv_sec - a.tv_sec) * 1e9 + (b.tv_nsec - a.tv_nsec)) / NSAMPLES;
        if (per < best) best = per;
    }
    printf("%.3f %g\n", best, sink);
    return 0;
}
"""


def main() -> int:
    if shutil.which("cc") is None:
        print(json.dumps({"name": "lqg_c_step", "skipped": "no C compiler"}))
        return 0
    design = mc.load_design()
    spec = mc.MoveSpec(dt=mc.default_sample_time("lqg"))
    setup = mc.make_controller("lqg", design, spec)
    seen = []

    class Recorder:
        dt = setup.controller.dt

        def reset(self):
            setup.controller.reset()

        def step(self, t, m):
            seen.append((m.slider_pos, m.root_strain))
            return setup.controller.step(t, m)

    import dataclasses

    mc.simulate_move(dataclasses.replace(setup, controller=Recorder()),
                     mc.scale_first_mode(design, -0.17), spec)
    folder = Path(tempfile.mkdtemp())
    export_controller(setup, design, spec, fmt="c", out_dir=folder)
    pos, strain = np.array(seen).T
    (folder / "samples.h").write_text(
        f"#define NSAMPLES {len(pos)}\nstatic const double POS[] = {{"
        + ",".join(f"{v:.17g}" for v in pos) + "};\nstatic const double STRAIN[] = {"
        + ",".join(f"{v:.17g}" for v in strain) + "};\n")
    (folder / "harness.c").write_text(HARNESS)
    flags = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-O2"]
    subprocess.run(["cc", *flags, "-c", "mdfms_controller.c"], cwd=folder, check=True)
    subprocess.run(["cc", "-std=c99", "-O2", "-o", "harness", "harness.c", "mdfms_controller.o",
                    "-lm"], cwd=folder, check=True)
    c_step_ns = float(subprocess.run(["./harness"], cwd=folder, check=True, capture_output=True,
                                     text=True).stdout.split()[0])
    memory = None
    if shutil.which("size"):
        fields = subprocess.run(["size", "mdfms_controller.o"], cwd=folder, check=True,
                                capture_output=True, text=True).stdout.splitlines()[1].split()
        memory = {"text": int(fields[0]), "data": int(fields[1]), "bss": int(fields[2])}
    controller = setup.controller
    controller.reset()
    measurements = [mc.Measurement(slider_pos=p, root_strain=s) for p, s in seen]
    started = time.perf_counter()
    for k, m in enumerate(measurements):
        controller.step(k * spec.dt, m)
    python_step = (time.perf_counter() - started) / len(measurements)
    result = {"name": "lqg_c_step", "c_step_best_s": c_step_ns * 1e-9,
              "c_step_note": "best of 200 replays of the recorded run (per step)",
              "python_step_s": python_step, "target_s": 2e-6,
              "meets_target": c_step_ns * 1e-9 <= 2e-6, "static_memory_bytes": memory,
              "samples": len(measurements)}
    print(json.dumps(result, indent=2))
    shutil.rmtree(folder)
    return 0 if result["meets_target"] else 1


if __name__ == "__main__":
    sys.exit(main())
