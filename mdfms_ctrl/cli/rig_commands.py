"""``excite`` and ``identify``: a safe excitation test for a rig, and a calibration from its records.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

import numpy as np

from ..checks import check_integer, check_number
from ..errors import ParameterError
from ..model.closed_loop import Sensors
from ..model.parameters import Design, apply_overrides
from .move_commands import plant_comment
from .options import distinct_outputs, emit, output_file, output_folder

__all__ = ["cmd_excite", "cmd_identify"]


def cmd_excite(args: argparse.Namespace, design: Design) -> None:
    """``excite``: the test command, and its record on the simulated rig with ``--record``."""
    from ..rig.excitation import excitation_test, run_test
    from ..rig.records import record_from_result, write_record

    out = output_file("--out", args.out)
    record_path = output_file("--record", args.record)
    distinct_outputs(("--out", out), ("--record", record_path))
    plant = apply_overrides(design, args.plant_overrides)
    sensors = Sensors(seed=check_integer("--seed", args.seed, low=0, high=2**63 - 1),
                      strain_gain=check_number("--gauge-gain", args.gauge_gain, low=-10, high=10),
                      strain_noise=check_number("--strain-noise", args.strain_noise, low=0,
                                                high=1.0),
                      accelerometer=args.accelerometer)
    test = excitation_test(design, kind=args.kind, duration=args.duration, dt=args.ts,
                           tip_bound=args.tip_bound, modes=args.modes)
    assert out is not None
    t = np.arange(len(test.command)) * test.dt
    summary = test.as_json()
    header = [f"mdfms-ctrl excite --kind {test.kind}: {summary['duration_s']:.3f} s at "
              f"{1e3 * test.dt:g} ms, modes " + ", ".join(f"{f:.4g}" for f in test.modes_hz)
              + " Hz, bands " + ", ".join(f"{lo:.3g}-{hi:.3g}" for lo, hi in test.bands_hz) + " Hz",
              f"predicted on the design: stroke {summary['predicted_stroke_m'][0]:.4g} .. "
              f"{summary['predicted_stroke_m'][1]:.4g} m, peak tip "
              f"{1e3 * test.predicted_peak_tip_m:.3g} mm, final position "
              f"{1e3 * test.predicted_final_position_m:.3g} mm"]
    out.write_text("\n".join(f"# {h}" for h in header) + "\nt_s,supply_freq_hz\n"
                   + "\n".join(f"{a:.6f},{b:.9g}" for a, b in zip(t, test.command, strict=True))
                   + "\n", encoding="utf-8")
    summary["out"] = str(out)
    if record_path is not None:
        result = run_test(plant, test.command, test.dt, sensors=sensors)
        record = record_from_result(result, comments=(*header, *plant_comment(
            args.plant_overrides)))
        write_record(record_path, record)
        summary["record"] = {"file": str(record_path), "rate_hz": 1.0 / record.dt,
                             "samples": len(record.t),
                             "peak_tip_m": float(np.max(np.abs(
                                 result.series["tip_deflection"])))}
    if args.json:
        emit(summary)
        return
    print(header[0])
    print(header[1])
    print(f"wrote {out}" + (f" and the simulated record {record_path}" if record_path else ""))


def cmd_identify(args: argparse.Namespace, design: Design) -> None:
    """``identify``: the calibrated design (``--out``), a report (``--report``)."""
    from ..model.parameters import design_to_toml
    from ..rig.identification import identify
    from ..rig.records import read_record

    out = output_file("--out", args.out)
    if out is not None:
        for path in args.data:
            if Path(path).exists() and out.exists() and os.path.samefile(path, out):
                raise ParameterError(f"--out {args.out} is the record --data {path}: writing the "
                                     "calibrated design there would overwrite it; give another file")
    report = output_folder("--report", args.report)
    records = [read_record(path) for path in args.data]
    result = identify(records, design, free=args.free)
    if out is not None:
        notes = {key.split("[")[0]: "identified (95 % intervals in the header)"
                 for key in result.estimates if key != "gauge.strain_gain"}
        header = ["calibrated by mdfms-ctrl identify from " + ", ".join(result.records),
                  "every value not marked 'identified' is the input design's"]
        for key, value in result.estimates.items():
            low, high = result.intervals[key]
            header.append(f"{key} = {value:.6g}, 95 % interval {low:.6g} .. {high:.6g}")
        header += [f"held: {k}: {v}" for k, v in result.held.items()]
        header += [f"note: {n}" for n in result.not_separable]
        out.write_text(design_to_toml(result.design, header=header, notes=notes),
                       encoding="utf-8")
    if report is not None:
        from ..studies.report import write_identification_report

        write_identification_report(result, report)
    payload = result.as_json()
    payload.update({"out": None if out is None else str(out),
                    "report": None if report is None else str(report / "index.html")})
    if args.json:
        emit(payload)
        return
    print("identified from " + ", ".join(result.records))
    for key, value in result.estimates.items():
        low, high = result.intervals[key]
        print(f"  {key:<24} {value:12.6g}   95 % [{low:.6g}, {high:.6g}]")
    for key, why in result.held.items():
        print(f"  held {key}: {why}")
    for sentence in result.not_separable:
        print(f"  note: {sentence}")
    for fit in result.fit:
        print(f"  fit {fit['channel']:<12} NRMSE {fit['nrmse']:.4f}, VAF {fit['vaf_pct']:.2f} %")
    print(f"  {'mode':>4} {'design Hz':>10} {'identified Hz':>14} {'design zeta':>12} "
          f"{'identified zeta':>16}")
    for m in result.modes[:3]:
        print(f"  {m['index']:>4} {m['design_freq_hz']:>10.5g} {m['identified_freq_hz']:>14.6g} "
              f"{m['design_damping']:>12.4f} {m['identified_damping']:>16.4f}")
    if out is not None:
        print(f"wrote {out}")
    if report is not None:
        print(f"wrote {report / 'index.html'}")
