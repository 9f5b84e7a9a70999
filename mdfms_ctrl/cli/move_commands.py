"""``move``, ``sweep`` and ``export``: a controller on a move, over many plants, or for the machine.

Every option is checked before any design work: its value, whether the controller uses it
(:func:`~mdfms_ctrl.cli.options.check_applicable`), the outputs that will be written.
"""

from __future__ import annotations

import argparse
import math
import re
import sys
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..checks import check_integer, check_number
from ..console import eng, progress_bar, unit_of_key
from ..errors import FallbackWarning, ParameterError
from ..model.closed_loop import Sensors
from ..model.parameters import Design, apply_overrides
from .options import (
    check_applicable,
    check_move_overrides,
    distinct_outputs,
    emit,
    move_spec,
    number_list,
    output_file,
    output_folder,
    payload_change,
    workers,
)

__all__ = ["cmd_cycle", "cmd_export", "cmd_move", "cmd_sweep"]


def _payload(text: str | None, design: Design) -> tuple[float, float] | None:
    """``--payload-change``, its mass checked as the design's ``arm.tip_mass`` is."""
    if text is None:
        return None
    change = payload_change(text)
    try:
        design.replace(**{"arm.tip_mass": change[1]})
    except ParameterError as exc:
        raise ParameterError(f"--payload-change mass: {exc}") from None
    return change


def cmd_move(args: argparse.Namespace, design: Design) -> None:
    """``move``: one move on the nonlinear plant."""
    from ..control.bands import settling_band
    from ..control.controllers import (
        check_load_torque,
        controller_spec,
        limits_of_run,
        make_controller,
        move_limits,
        simulate_move,
    )
    from ..model.closed_loop import MAX_SIMULATION_STEPS

    check_integer("--delay", args.delay, low=0, high=100, unit="samples")
    spec = move_spec(args, design, compute_delay=0 if args.delay_untold else args.delay)
    check_applicable(args, design)
    check_move_overrides(args.overrides, "--set")
    check_move_overrides(args.plant_overrides, "--plant-set")
    if args.duration is not None:
        check_number("--duration", args.duration, "s", low=0, low_open=True)
    check_number("--load-torque", args.load_torque, "N m")
    sensors = Sensors(seed=check_integer("--seed", args.seed, low=0, high=2**63 - 1))
    plant_design = apply_overrides(design, args.plant_overrides)
    payload = _payload(args.payload_change, plant_design)
    if args.plant_fmu is not None:
        _check_fmu_plant(args)
    csv_path = output_file("--csv", args.csv)
    plot_path = output_file("--plot", args.plot)
    record_path = output_file("--record", args.record)
    distinct_outputs(("--csv", csv_path), ("--plot", plot_path), ("--record", record_path))
    spec = controller_spec(args.controller, design, spec)
    spec.check_stroke(plant_design)
    check_load_torque(plant_design, spec, args.load_torque)
    dt = spec.sample_time
    if args.duration is not None:
        steps = args.duration / dt * max(1, math.ceil(dt / 1e-3 - 1e-9))
        if steps > MAX_SIMULATION_STEPS:
            raise ParameterError(
                f"--duration {args.duration:g} s at --ts {dt:g} s needs {steps:.3g} "
                f"integration steps (of at most 1 ms): at most {MAX_SIMULATION_STEPS:.3g} "
                "allowed; shorten --duration")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", FallbackWarning)
        setup = make_controller(args.controller, design, spec, progress=progress_bar(
            "designing the MPC bank", enabled=not args.json))
    fallbacks = _fallbacks(caught)
    run_for = (setup.planned_duration + spec.settle_time if args.duration is None
               else args.duration)
    if payload is not None and payload[0] >= run_for:
        raise ParameterError(f"--payload-change at {payload[0]:g} s is after the run's end "
                             f"({run_for:g} s): it would change nothing; give an earlier time or "
                             "a longer --duration")
    if args.plant_fmu is not None:
        from ..deploy.fmu_plant import simulate_move_on_fmu

        result = simulate_move_on_fmu(setup, args.plant_fmu, design, spec, sensors=sensors,
                                      duration=run_for, load_torque=args.load_torque,
                                      delay_samples=args.delay)
    else:
        result = simulate_move(setup, plant_design, spec, sensors=sensors, duration=run_for,
                               load_torque=args.load_torque, delay_samples=args.delay,
                               payload_change=payload)
    out = _move_payload(setup, result, spec)
    out["plant"] = ({"fmu": str(args.plant_fmu)} if args.plant_fmu is not None
                    else _plant_of(plant_design, spec))
    # the machine's own limits, the robust one for the controller made for the band
    out.update(limits_of_run(move_limits(design, spec, robust=args.controller == "robust-plan"),
                             result, spec))
    out["warnings"] = [*fallbacks, *out["warnings"],
                       *(f"broke a limit it was given: {line}" for line in out["broken_limits"])]
    if args.settling_band:
        band = settling_band(setup, design, spec, progress=progress_bar(
            "settling band", enabled=not args.json))
        out["settling_band"] = None if band is None else {
            "first_mode_error_low": band[0], "first_mode_error_high": band[1]}
    if csv_path is not None:
        _write_csv(str(csv_path), result.sampled)
    if plot_path is not None:
        from ..studies.plotting import plot_result

        plot_result(result).savefig(plot_path, dpi=110)
    if record_path is not None:
        from ..rig.records import record_from_result, write_record

        write_record(record_path, record_from_result(
            result, comments=(f"move --controller {args.controller}, distance {spec.distance:g} m",
                              *plant_comment(args.plant_overrides))))
    for warning in out["warnings"]:
        print(f"mdfms-ctrl: warning: {warning}", file=sys.stderr)
    if args.json:
        emit(out)
        return
    _print_move(args.controller, setup, out)


def _fallbacks(caught: list[warnings.WarningMessage]) -> list[str]:
    """The :class:`~mdfms_ctrl.errors.FallbackWarning` messages among ``caught``, each once; the
    other warnings shown as Python shows them."""
    messages: list[str] = []
    for warning in caught:
        if issubclass(warning.category, FallbackWarning):
            if str(warning.message) not in messages:
                messages.append(str(warning.message))
        else:
            warnings.showwarning(warning.message, warning.category, warning.filename,
                                 warning.lineno)
    return messages


def _check_fmu_plant(args: argparse.Namespace) -> None:
    """Refuse with ``--plant-fmu`` what changes the toolbox's own plant (the FMU is the plant)."""
    for option, given in (("--plant-set", args.plant_overrides),
                          ("--payload-change", args.payload_change),
                          ("--record", args.record), ("--settling-band", args.settling_band)):
        if given:
            raise ParameterError(f"{option} has no effect with --plant-fmu: the FMU is the plant "
                                 "(change it in the tool that made it)")
    if not Path(args.plant_fmu).is_file():
        raise ParameterError(f"--plant-fmu = {args.plant_fmu!r}: no such file")


def _plant_of(plant_design: Design, spec: Any) -> dict[str, Any]:
    """What the move ran on: the torque law (``kloss``, or ``dq`` with its inverter) and the
    arm's modes."""
    from ..control.spec import plant_law

    law = plant_law(plant_design)
    inverter = (plant_design.drive.inverter or "flux") if law == "dq" else None
    return {"torque_law": law, "inverter": inverter, "modes": spec.plant_modes}


def _move_payload(setup: Any, result: Any, spec: Any) -> dict[str, Any]:
    """``move --json``'s object (docs/cli.md)."""
    out = result.as_json()
    out["planned_duration_s"] = setup.planned_duration
    if setup.shaper is not None:
        out["shaper"] = {"name": setup.shaper.name, "amplitudes": setup.shaper.amplitudes,
                         "times_s": setup.shaper.times, "duration_s": setup.shaper.duration}
    if setup.ei_tolerance is not None:
        out["ei_tolerance"] = setup.ei_tolerance
    if setup.lqg is not None:
        lqg = setup.lqg

        def margin(value: float) -> float | None:  # null where the margin is infinite
            return value if math.isfinite(value) else None

        out["lqg"] = {
            "gain": lqg.gain, "gain_margin": margin(lqg.gain_margin),
            "phase_margin_deg": margin(lqg.phase_margin_deg),
            "crossover_hz": margin(lqg.crossover_hz),
            "regulator_poles": [[p.real, p.imag] for p in lqg.regulator_poles],
            "estimator_poles": [[p.real, p.imag] for p in lqg.estimator_poles],
        }
        if setup.spec is not None and setup.spec.lqg_reference is not None:
            out["lqg"]["reference"] = setup.spec.lqg_reference  # the move the LQR/LQG tracks
    if setup.plan is not None:
        from ..control.planner import rigid_minimum_time

        rigid = rigid_minimum_time(spec.distance, spec.v_max, spec.a_max)
        out["plan"] = {"duration_s": setup.plan.duration,
                       "predicted_residual_m": setup.plan.residual,
                       "rigid_minimum_time_s": rigid,
                       "gap_to_rigid_s": setup.plan.duration - rigid}
    return out


def _print_move(controller: str, setup: Any, out: dict[str, Any]) -> None:
    """``move``'s text output."""
    print(f"controller {controller}: planned move {setup.planned_duration:.3f} s")
    plant = out["plant"]
    if "fmu" in plant:
        print(f"  plant: the FMU {plant['fmu']}")
    else:
        drive = ("the induction machine's flux dynamics, " + plant["inverter"] + " inverter"
                 if plant["torque_law"] == "dq" else "the Kloss torque law")
        print(f"  plant: {plant['modes']} modes, {drive}")
    for key, value in out["metrics"].items():
        print(f"  {key:<28} {eng(value, unit_of_key(key))}")
    limits, distance = out["limits"], out["distance_to_limits"]
    for key, label in (("vibration_free", "vibration-free"), ("robust", "robust")):
        limit = limits[f"{key}_minimum_s"]
        if limit is not None:
            pct = distance[f"{key}_pct"]
            print(f"  {label + ' limit':<28} {limit:.3f} s"
                  + ("" if pct is None else f" (settling {pct:+.1f} % from it)"))
    if "settling_band" in out:
        band = out["settling_band"]
        text = "none (the nominal move does not settle)" if band is None else (
            f"{100 * band['first_mode_error_low']:+.1f} % to "
            f"{100 * band['first_mode_error_high']:+.1f} % first-mode frequency error")
        print(f"  settling band (0.1 mm)       {text}")
    stats = out.get("controller_stats", {})
    if "fallbacks" in stats or "rejected_samples" in stats:
        outcomes = ", ".join(f"{k} {v}" for k, v in stats.get("solver_outcomes", {}).items())
        print(f"  solver fallbacks             {stats.get('fallbacks', 0)}"
              + (f" (outcomes: {outcomes})" if outcomes else ""))
        print(f"  rejected sensor samples      {stats.get('rejected_samples', 0)}")
    if "model_bank" in stats:
        print(f"  identified model             first-mode error "
              f"{100 * stats['identified_frequency_error']:+.1f} % of a bank of "
              f"{len(stats['model_bank'])} (hand-overs: {len(stats['switches'])})")
    if "identified_arm" in stats:
        arm = stats["identified_arm"]
        applied = sum(1 for r in stats["replans"] if not r.get("dropped"))
        dropped = len(stats["replans"]) - applied
        walls = [r["wall_time_s"] for r in stats["replans"]]
        clock = stats.get("latency_clock", "model")
        print(f"  identified arm               first-mode error "
              f"{100 * stats['identified_frequency_error']:+.1f} %, damping "
              f"{100 * arm['zeta']:.2f} %, end effector {arm['mass']:.3f} kg")
        print(f"  re-plans                     {applied} applied ({stats['late_replans']} late), "
              f"{dropped} dropped, {stats['failed_replans']} without a plan"
              + (f"; wall time {eng(min(walls), 's')} - {eng(max(walls), 's')}"
                 if walls and clock == "wall" else ""))


def _write_csv(path: str, series: dict[str, np.ndarray]) -> None:
    keys = ["t", "command", "supply_freq", "motor_speed", "slider_pos", "slider_vel",
            "tip_deflection", "root_strain", "motor_torque", "slip_speed", "load_torque",
            "meas_slider_pos", "meas_root_strain"]
    if "meas_tip_accel" in series:
        keys.append("meas_tip_accel")
    # the meas_* columns are what the controller saw at each sample: a run can be replayed
    units = {"t": "s", "command": "hz", "supply_freq": "hz", "motor_speed": "rad_s",
             "slider_pos": "m", "slider_vel": "m_s", "tip_deflection": "m", "root_strain": "1",
             "motor_torque": "n_m", "slip_speed": "rad_s", "load_torque": "n_m",
             "meas_slider_pos": "m", "meas_root_strain": "1", "meas_tip_accel": "m_s2"}
    data = np.column_stack([series[k] for k in keys])
    try:
        np.savetxt(path, data, delimiter=",", header=",".join(f"{k}_{units[k]}" for k in keys),
                   comments="")
    except OSError as exc:
        raise ParameterError(f"--csv {path}: cannot write the file ({exc.strerror})") from None


def plant_comment(overrides: Sequence[str]) -> list[str]:
    """The comment line a record of a simulated rig carries."""
    return [f"simulated rig: {', '.join(overrides)}"] if overrides else []


def cmd_sweep(args: argparse.Namespace, design: Design) -> int:
    """``sweep``: a metric over plants; returns the exit status (1 when points failed)."""
    from ..control.spec import MoveSpec, default_sample_time
    from ..studies.sweep import (
        MAX_SWEEP_POINTS,
        METRIC_UNITS,
        check_sweep_axes,
        dask_executor,
        grid_points,
        parse_axis,
        parse_scheduler,
        run_sweep,
        sample_points,
        text_progress,
    )

    if not args.param:
        raise ParameterError("sweep needs at least one --param section.key=START:STOP:COUNT")
    monte_carlo = args.samples is not None
    axes = [parse_axis(p, need_count=not monte_carlo) for p in args.param]
    check_sweep_axes(design, axes, monte_carlo=monte_carlo)
    if monte_carlo:
        samples = check_integer("--samples", args.samples, low=1, high=MAX_SWEEP_POINTS,
                                unit="points")
        seed = check_integer("--seed", args.seed, low=0)
        points = sample_points(axes, samples, seed)
    else:
        points = grid_points(axes)
    workers(args.workers)
    scheduler = None if args.scheduler is None else parse_scheduler(args.scheduler)
    out = _sweep_output(args.out)
    executor, client = (None, None) if scheduler is None else dask_executor(scheduler)
    try:
        spec = MoveSpec(dt=default_sample_time(args.controller, design), latency=args.latency)
        result = run_sweep(design, points, controller=args.controller, metric=args.metric,
                           spec=spec, executor=executor, workers=args.workers,
                           redesign=args.redesign,
                           progress=None if args.json else text_progress("sweep"))
    finally:
        if client is not None:
            client.close()
    files = result.write(out)
    failed = sum(1 for row in result.rows if "error" in row)
    if args.json:
        emit({"controller": result.controller, "metric": result.metric, "keys": result.keys,
              "points": len(result.rows), "failed": failed, "files": files,
              "rows": result.rows})
    else:
        values = [v for v in result.values() if v is not None]
        unit = {"N_m": "N m", "rad_s": "rad/s"}.get(METRIC_UNITS[args.metric],
                                                    METRIC_UNITS[args.metric])
        summary = (f"min {eng(min(values), unit)}, median {eng(float(np.median(values)), unit)}, "
                   f"max {eng(max(values), unit)}" if values else "no value")
        never = sum(1 for row in result.rows if "reason" in row)
        print(f"{len(result.rows)} points, {failed} failed, {never} without a value; "
              f"{args.metric}: {summary}")
        print("wrote " + ", ".join(files))
    if failed:
        print(f"mdfms-ctrl: warning: {failed} of {len(result.rows)} sweep points failed (their "
              "errors are in the CSV and JSON)", file=sys.stderr)
        return 1
    return 0


def _sweep_output(path: str) -> Path:
    """The sweep's FILE (it writes FILE.csv, FILE.json and FILE.png): checked before any work."""
    base = output_file("--out", path)
    assert base is not None
    for suffix in (".csv", ".json", ".png"):
        output_file("--out", str(base.with_suffix(suffix)))
    return base


def _export_plant(args: argparse.Namespace, design: Design) -> None:
    """``export --plant --format fmu``: the design's plant as an FMU."""
    from ..control.spec import MoveSpec
    from ..deploy.fmu import export_plant_fmu

    if not args.plant or args.format != "fmu" or args.controller is not None:
        raise ParameterError("--format fmu exports the plant: give --plant --format fmu and no "
                             "--controller (the controllers export as csv, json or c)")
    check_move_overrides(args.overrides, "--set")
    out = output_folder("--out", args.out)
    assert out is not None
    fmu = export_plant_fmu(design, out, modes=MoveSpec().plant_modes, sample_time=args.ts)
    if args.json:
        emit({"plant": True, "format": "fmu", "files": [str(fmu)]})
        return
    print(f"wrote {fmu}")


def cmd_export(args: argparse.Namespace, design: Design) -> None:
    """``export``: the controller ``move`` would run, for the machine."""
    from ..control.controllers import controller_spec, make_controller
    from ..deploy.export import check_export_folder, export_controller, refusal

    if args.plant or args.format == "fmu":
        _export_plant(args, design)
        return
    if args.controller is None:
        raise ParameterError("export needs --controller NAME (or --plant --format fmu)")
    check_integer("--delay", args.delay, low=0, high=100, unit="samples")
    spec = move_spec(args, design, compute_delay=args.delay)
    check_applicable(args, design)
    check_move_overrides(args.overrides, "--set")
    if args.float32 and args.format != "c":
        raise ParameterError(f"--float32 applies to --format c (the C export's arithmetic), not "
                             f"to --format {args.format}")
    reason = refusal(args.controller, args.format, design, args.delay)
    if reason:  # before any design work
        raise ParameterError(reason)
    if (args.float32 and args.controller in ("mpc", "mpc-bank")
            and spec.mpc_solver == "daqp"):
        raise ParameterError("--float32 with the MPC on DAQP (the default solver): the vendored "
                             "DAQP is built in double precision; export with --solver osqp")
    out = output_folder("--out", args.out)
    assert out is not None
    check_export_folder(out)
    spec = controller_spec(args.controller, design, spec)
    setup = make_controller(args.controller, design, spec)
    files = export_controller(setup, design, spec, fmt=args.format, out_dir=out,
                              float32=args.float32)
    if args.json:
        emit({"controller": args.controller, "format": args.format,
              "files": [str(f) for f in files]})
        return
    print("wrote " + ", ".join(str(f) for f in files))


_MASS = r"\s*(\d*\.?\d+(?:[eE][-+]?\d+)?)\s*"
_RANGE = re.compile(_MASS + "-" + _MASS)
"""A range LOW-HIGH of ``--payloads`` (two unsigned numbers, either may have an exponent)."""


def payload_list(text: str) -> tuple[float | tuple[float, float], ...]:
    """``--payloads``: comma-separated masses in kg, each a number or a range ``LOW-HIGH``
    (checked by :class:`~mdfms_ctrl.control.cycles.Cycle`)."""
    out: list[float | tuple[float, float]] = []
    for part in text.split(","):
        ends = _RANGE.fullmatch(part)
        if ends:
            out.append((float(ends[1]), float(ends[2])))
            continue
        try:
            out.append(float(part))
        except ValueError:
            raise ParameterError(f"--payloads = {text!r}: {part!r} is not a mass in kg or a "
                                 "range LOW-HIGH of masses in kg") from None
    return tuple(out)


def cmd_cycle(args: argparse.Namespace, design: Design) -> None:
    """``cycle``: a pick-and-place cycle run segment by segment."""
    from ..control.cycles import Cycle, cycle_limit, run_cycle

    waypoints = number_list("--waypoints", args.waypoints, "positions in m", "m", low=0)
    dwell = number_list("--dwell", args.dwell, "seconds", "s", low=0)
    payloads = None if args.payloads is None else payload_list(args.payloads)
    actual = (None if args.actual_payloads is None else
              number_list("--actual-payloads", args.actual_payloads, "masses in kg", "kg", low=0,
                           high=100))
    fields: dict[str, Any] = {"waypoints": waypoints, "payloads": payloads,
                              "actual_payloads": actual,
                              "dwell": dwell[0] if len(dwell) == 1 else dwell,
                              "repeat": check_integer("--repeat", args.repeat, low=1, high=100)}
    if args.passing is not None:
        indices = number_list("--passing", args.passing, "waypoint indices", "", low=1,
                              high=max(1, len(waypoints) - 2))
        if any(k != int(k) for k in indices):
            raise ParameterError(f"--passing = {args.passing!r}: waypoint indices are whole "
                                 "numbers (0 = the start)")
        fields["passing"] = tuple(int(k) for k in indices)
    if args.window is not None:
        fields["window"] = check_number("--window", args.window, "m", low=0, low_open=True,
                                        high=0.1)
    cycle = Cycle(**fields)
    plot_path = output_file("--plot", args.plot)
    result = run_cycle(cycle, design, args.controller)
    if plot_path is not None:
        from ..studies.plotting import plot_cycle
        plot_cycle(result).savefig(plot_path, dpi=120)
    out = result.as_json()
    limit = cycle_limit(cycle, design)
    out["limit_s"] = limit
    out["limit_pct"] = (None if out["cycle_time_s"] is None
                        else 100.0 * (out["cycle_time_s"] / limit - 1.0))
    if args.json:
        emit(out)
        return
    print(f"cycle of {cycle.segments} segments under {args.controller}, window "
          f"{eng(cycle.window, 'm')}, repeated {cycle.repeat}:")
    for k, seg in enumerate(out["segments"]):
        told = ("" if seg["told_payload_kg"] == seg["payload_kg"]
                else f" (told {seg['told_payload_kg']:.4g} kg)")
        if seg["payload_range_kg"] is not None:
            low, high = seg["payload_range_kg"]
            told = (f" (told {low:g}-{high:g} kg: designed for "
                    f"{seg['told_payload_kg']:.4g} kg, its band widened)")
        passed = "".join(f", passed {eng(p['position_m'], 'm')} at {eng(p['time_s'], 's')}"
                         for p in seg["passed"])
        end = (f"settled {eng(seg['settling_time_s'], 's')}, in the window "
               f"{eng(seg['time_in_window_s'], 's')}" if seg["stops"]
               else "turned back without stopping")
        print(f"  move {k}: {seg['distance_m']:+.4g} m with {seg['payload_kg']:.4g} kg{told}, "
              f"planned {eng(seg['planned_duration_s'], 's')}{passed}, {end}")
    print(f"cycle time {eng(out['cycle_time_s'], 's')}, "
          + ("never settled at every stop" if out["cycles_per_minute"] is None
             else f"{out['cycles_per_minute']:.3g} cycles per minute, "
             f"{out['limit_pct']:+.1f} % from the cycle's limit {eng(limit, 's')}"))
