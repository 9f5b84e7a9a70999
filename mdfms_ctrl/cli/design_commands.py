"""The commands about the design itself: ``modes``, ``plant``, ``limits``, ``bode``, ``paper``,
``report``, ``bench`` and ``cache``."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np

from ..console import progress_bar
from ..model.beam import exact_frequencies_hz, tip_mass_roots
from ..model.parameters import Design, design_to_mapping
from ..model.plant import build_model, coupled_modes, linear_model, operating_point
from .options import emit, finite, output_folder, workers

__all__ = ["cmd_bench", "cmd_bode", "cmd_cache", "cmd_limits", "cmd_modes", "cmd_paper",
           "cmd_plant", "cmd_report"]


def _modes_payload(design: Design, n: int | None) -> dict[str, Any]:
    if n is not None:
        design = design.replace(**{"model.modes": n})
    n = design.model.modes
    arm = design.arm
    roots = tip_mass_roots(n, arm.tip_mass / arm.mass)
    freqs = exact_frequencies_hz(arm, n)
    model = build_model(design)
    plant = coupled_modes(model)
    return {
        "modes": n,
        "coupling": model.coupling,
        "torque_law": model.torque_law,
        "tip_mass_ratio": arm.tip_mass / arm.mass,
        "arm_modes": [
            {"index": i + 1, "lambda_l": float(roots[i]), "freq_hz": float(freqs[i])}
            for i in range(n)
        ],
        "plant_modes": [
            {"index": i + 1, "freq_hz": f, "damping_ratio": z} for i, (f, z) in enumerate(plant)
        ],
    }

def cmd_modes(args: argparse.Namespace, design: Design) -> None:
    payload = _modes_payload(design, args.modes)
    if args.json:
        emit(payload)
        return
    print(f"Arm: clamped, tip mass ratio m_t/(rho A L) = {payload['tip_mass_ratio']:.6g}; "
          "exact frequency equation")
    print(f"{'mode':>4}  {'lambda*L':>12}  {'freq_hz':>14}")
    for row in payload["arm_modes"]:
        print(f"{row['index']:>4}  {row['lambda_l']:>12.8f}  {row['freq_hz']:>14.8f}")
    print(f"\nLinear coupled plant ({payload['coupling']}, {payload['torque_law']} law, "
          f"{payload['modes']} assumed modes)")
    print(f"{'mode':>4}  {'freq_hz':>14}  {'damping':>10}")
    for row in payload["plant_modes"]:
        print(f"{row['index']:>4}  {row['freq_hz']:>14.8f}  {row['damping_ratio']:>10.6f}")

def _plant_payload(design: Design) -> dict[str, Any]:
    model = build_model(design)
    c = model.drive
    op = operating_point(model)
    sys_lin = linear_model(model)
    arm = design.arm
    return {
        "coupling": model.coupling,
        "torque_law": model.torque_law,
        "modes": model.modes,
        "constants": {
            "shaft_inertia_kg_m2": c.shaft_inertia,
            "rotor_inertia_kg_m2": c.rotor_inertia,
            "screw_inertia_kg_m2": c.screw_inertia,
            "rated_torque_n_m": c.rated_torque,
            "breakdown_torque_n_m": c.breakdown_torque,
            "rated_slip": c.rated_slip,
            "critical_slip": c.critical_slip,
            "critical_slip_speed_rad_s": c.critical_slip_speed,
            "synchronous_speed_rad_s": c.synchronous_speed,
            "vf_gradient_n_m_s_rad": c.vf_gradient,
            "drive_time_constant_s": c.drive_time_constant,
            "load_torque_n_m": c.load_torque,
            "transmission_ratio_m_rad": c.transmission_ratio,
            "reflected_mass_kg": c.shaft_inertia / c.transmission_ratio**2,
            "slider_mass_kg": design.slider.mass,
            "arm_mass_kg": arm.mass,
            "tip_mass_kg": arm.tip_mass,
            "carried_mass_kg": c.carried_mass,
            "moving_mass_kg": design.slider.mass + arm.mass + arm.tip_mass,
        },
        "operating_point": {
            "supply_freq_hz": op.supply_freq,
            "motor_speed_rad_s": op.motor_speed,
            "slider_vel_m_s": op.slider_vel,
            "motor_torque_n_m": op.motor_torque,
            "slip": op.slip,
        },
        "state_space": {
            "states": list(sys_lin.state_labels),
            "inputs": list(sys_lin.input_labels),
            "outputs": list(sys_lin.output_labels),
            "A": sys_lin.A, "B": sys_lin.B, "C": sys_lin.C, "D": sys_lin.D,
        },
        "design": design_to_mapping(design),
    }

def _print_matrix(name: str, m: np.ndarray, rows: list[str], cols: list[str]) -> None:
    width = 12
    print(f"\n{name}:")
    print(" " * 16 + "".join(f"{c[:width]:>{width + 1}}" for c in cols))
    for r, row in zip(rows, m, strict=True):
        print(f"{r[:15]:<16}" + "".join(f"{v:>{width + 1}.4e}" for v in row))

def cmd_plant(args: argparse.Namespace, design: Design) -> None:
    payload = _plant_payload(design)
    if args.json:
        emit(payload)
        return
    print(f"Plant: {payload['coupling']} coupling, {payload['torque_law']} torque law, "
          f"{payload['modes']} modes")
    for key, value in payload["constants"].items():
        print(f"  {key:<28} {value:.6g}")
    print("Operating point (rated supply frequency):")
    for key, value in payload["operating_point"].items():
        print(f"  {key:<28} {value:.6g}")
    ss = payload["state_space"]
    _print_matrix("A", ss["A"], ss["states"], ss["states"])
    _print_matrix("B", ss["B"], ss["states"], ss["inputs"])
    _print_matrix("C", ss["C"], ss["outputs"], ss["states"])
    _print_matrix("D", ss["D"], ss["outputs"], ss["inputs"])

def cmd_limits(args: argparse.Namespace, design: Design) -> None:
    """``limits``: the machine's own minimum times of a move, whatever the controller."""
    from ..checks import check_number
    from ..control.controllers import move_limits
    from ..control.spec import MoveSpec
    from ..control.tuning import tip_bound

    given: dict[str, Any] = {}
    for option, dest, field, unit, bounds in (
            ("--distance", "distance", "distance", "m", {}),
            ("--vmax", "vmax", "v_max", "m/s", {"low": 0, "low_open": True}),
            ("--amax", "amax", "a_max", "m/s^2", {"low": 0, "low_open": True}),
            ("--tip-bound", "tip_bound", "tip_bound", "m", {"low": 0, "low_open": True}),
            ("--band", "band", "robust_band", "(fraction)", {"low": 0, "high": 0.6})):
        value = getattr(args, dest)
        if value is not None:
            given[field] = check_number(option, value, unit, **bounds)
    spec = MoveSpec.for_design(design, **given).for_controller("mpc-plan", design)
    limits = move_limits(design, spec)
    bound = (f"tip bound {1e3 * spec.tip_bound:.3g} mm (--tip-bound)" if args.tip_bound
             is not None else tip_bound(design).describe())
    out = {"distance_m": spec.distance, "v_max_m_s": spec.v_max, "a_max_m_s2": spec.a_max,
           **limits.as_json(), "tip_bound_source": bound}
    if args.json:
        emit(out)
        return
    print(f"move {spec.distance:g} m at {spec.v_max:g} m/s, {spec.a_max:g} m/s^2; {bound}")
    for label, value in (("rigid minimum", limits.rigid_s),
                         ("vibration-free minimum", limits.vibration_free_s),
                         (f"robust minimum (+/-{100 * limits.band:.0f} %)", limits.robust_s)):
        text = ("none within the search" if value is None else f"{value:.3f} s")
        if value is None and "robust" in label and limits.band == 0:
            text = "not asked (band 0)"
        print(f"  {label:<28} {text}")
    print(f"  {limits.resting_modes} modes left at rest; grid {1e3 * limits.grid_s:.3g} ms")


def cmd_report(args: argparse.Namespace, design: Design) -> None:
    from ..studies.report import write_report
    bar = progress_bar("report", enabled=not args.json)

    def progress(stage: str, done: int, total: int) -> None:
        if bar is not None:
            bar(done, total)

    workers(args.workers)
    output_folder("--out", args.out)
    calibration = None
    if args.data:
        from ..rig.identification import identify
        from ..rig.records import read_record

        calibration = identify([read_record(path) for path in args.data], design)
    report = write_report(design, args.out, workers=args.workers,
                          progress=None if args.json else progress, calibration=calibration,
                          latency=args.latency)
    index = Path(args.out) / "index.html"
    if args.json:
        emit({"index": str(index), "report": str(Path(args.out) / "report.json"),
               "timings": str(Path(args.out) / "timings.json"),
               "elapsed_s": report["timings"]["elapsed_s"]})
        return
    print(f"wrote {index}, report.json and timings.json in {report['timings']['elapsed_s']:.1f} s")

def cmd_paper(args: argparse.Namespace, design: Design) -> None:
    from ..studies.paper import write_paper

    output_folder("--out", args.out)
    result = write_paper(design, args.out)
    if args.json:
        emit({"out": args.out, "files": result["files"], "claims": result["claims"]})
        return
    print(f"wrote {len(result['files'])} files to {args.out}")
    for row in result["claims"]:
        print(f"  [{row['verdict']:^13}] {row['claim']} ({row['figure']})")

def cmd_bode(args: argparse.Namespace, design: Design) -> None:
    from ..model.analysis import bode_summary, modal_table

    output_folder("--out", args.out)
    model = build_model(design)
    payload: dict[str, Any] = {"coupling": model.coupling, "torque_law": model.torque_law,
                               "modes": model.modes, "paths": bode_summary(model),
                               "one_way_paths": bode_summary(build_model(design,
                                                                         coupling="one-way")),
                               "modal_table": modal_table(model)}
    if args.out:
        from ..studies.plotting import save_bode_figures

        saved = save_bode_figures(design, args.out)
        payload["figures"] = saved["figures"]
        payload["coupling_difference_db"] = saved["coupling_difference_db"]
        (Path(args.out) / "bode.json").write_text(json.dumps(finite(payload), indent=2))
    if args.json:
        emit(payload)
        return
    print(f"Plant: {model.coupling} coupling, {model.torque_law} law, {model.modes} modes")
    for path, result in payload["paths"].items():
        res = ", ".join(f"{p['freq_hz']:.4f}" for p in result["resonances"])
        anti = ", ".join(f"{p['freq_hz']:.4f}" for p in result["antiresonances"])
        print(f"  {path:<32} resonances [Hz] {res}")
        print(f"  {'':<32} anti-resonances [Hz] {anti}")
    if args.out:
        print(f"figures in {args.out}: " + ", ".join(payload["figures"]))

def cmd_bench(args: argparse.Namespace, design: Design) -> None:
    from ..studies.bench import run_benchmarks

    rows = run_benchmarks(design, quick=args.quick)
    if args.json:
        emit({"benchmarks": rows})
        return
    for row in rows:
        verdict = "meets" if row["meets_target"] else "MISSES"
        if "cold_s" in row:
            cold = "meets" if row["meets_target_cold"] else "MISSES"
            print(f"{row['name']:<28} warm   {row['warm_s'] * 1e3:9.3f} ms  cold "
                  f"{row['cold_s'] * 1e3:9.3f} ms  target {row['target_s'] * 1e3:7.3f} ms  "
                  f"{verdict} warm, {cold} cold ({row['members']} models; warm: plans from the "
                  "disk cache)")
            continue
        spread = "p99" if "p99_s" in row else "p90"
        print(f"{row['name']:<28} median {row['median_s'] * 1e3:9.3f} ms  {spread} "
              f"{row[spread + '_s'] * 1e3:9.3f} ms  target {row['target_s'] * 1e3:7.3f} ms  "
              f"{verdict}")
        if "details" in row:
            d = row["details"]
            print(f"  MPC step (N={d['horizon']}, {d['sample_time_s'] * 1e3:.0f} ms): median "
                  f"{d['mpc_median_s'] * 1e6:.0f} us, p99 {d['mpc_p99_s'] * 1e6:.0f} us; textbook "
                  f"sparse OSQP {d['textbook_sparse_median_s'] * 1e6:.0f} us (ratio "
                  f"{d['ratio_to_textbook_sparse']:.3f}, need <= 0.5); cvxpy "
                  f"{d['cvxpy_median_s'] * 1e6:.0f} us (ratio {d['ratio_to_cvxpy']:.4f}, need "
                  f"<= 0.0333); closed loop {d['closed_loop_real_time_factor']:.0f}x real time")

def cmd_cache(args: argparse.Namespace, design: Design) -> None:
    from ..control.plan_cache import cache_usage, clear_plan_cache

    removed = clear_plan_cache() if args.clear else 0
    usage = cache_usage()
    payload = {"folder": None if usage.folder is None else str(usage.folder),
               "plans": usage.files, "size_bytes": usage.size, "bound_bytes": usage.bound,
               "removed": removed}
    if args.json:
        emit(payload)
        return
    if usage.folder is None:
        print("the plan cache is off (MDFMS_NO_CACHE)")
        return
    if args.clear:
        print(f"removed {removed} files")
    print(f"{usage.folder}: {usage.files} plans, {usage.size / 1e6:.2f} MB of "
          f"{usage.bound / 1e6:.0f} MB (MDFMS_CACHE_MAX_MB)")
