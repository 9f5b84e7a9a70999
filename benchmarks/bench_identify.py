"""Benchmark of the identification: a 60 s record at 1 kHz, the default free parameters
and bootstrap, on whatever cores the machine has (target: 60 s on 2 cores).

The record is the 60 s chirp of ``mdfms-ctrl excite`` run on a rig 15 % soft with a 0.08 kg end
effector and 1.5 % damping (the 6-mode nonlinear Kloss plant, default sensors).

Run: python benchmarks/bench_identify.py
"""

from __future__ import annotations

import json
import sys
import time

import mdfms_ctrl as mc
from mdfms_ctrl.rig.excitation import excitation_test, run_test
from mdfms_ctrl.rig.identification import identify
from mdfms_ctrl.rig.records import record_from_result


def main() -> int:
    design = mc.load_design()
    test = excitation_test(design, duration=60.0)
    rig = mc.scale_first_mode(design, -0.15).replace(
        **{"arm.tip_mass": 0.08, "model.damping_ratio": 0.015})
    record = record_from_result(run_test(rig, test.command, test.dt,
                                         sensors=mc.Sensors(strain_gain=0.95)))
    start = time.perf_counter()
    result = identify(record, design)
    elapsed = time.perf_counter() - start
    error = result.estimates["arm.youngs_modulus"] / rig.arm.youngs_modulus - 1
    print(json.dumps({"name": "identify_60s_record_1khz", "elapsed_s": elapsed, "target_s": 60.0,
                      "samples": len(record.t), "rate_hz": 1.0 / record.dt,
                      "youngs_modulus_error": error, "meets_target": elapsed <= 60.0}, indent=2))
    return 0 if elapsed <= 60.0 else 1


if __name__ == "__main__":
    sys.exit(main())
