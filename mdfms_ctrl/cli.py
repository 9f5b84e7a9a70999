"""The ``mdfms-ctrl`` command (also ``python -m mdfms_ctrl``).

Subcommands: ``modes``, ``plant``, ``move``, ``bench``. Every one takes ``--design FILE`` and repeatable
``--set section.key=value``; ``--json`` prints one JSON object (keys in docs/cli.md). A bad
parameter prints one line naming the key and exits with status 2, without a traceback.
"""

from __future__ import annotations

import argparse
import gc
import json
import math
import os
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any, NoReturn

import numpy as np

from . import __version__
from .checks import check_integer, check_number
from .console import eng, progress_bar, unit_of_key
from .control.latency import LATENCY_CLOCKS
from .control.spec import CONTROLLERS, MoveSpec, default_sample_time
from .errors import MdfmsError, ParameterError, SolverError
from .model.beam import exact_frequencies_hz, tip_mass_roots
from .model.closed_loop import Sensors
from .model.parameters import Design, apply_overrides, design_to_mapping, load_design
from .model.plant import build_model, coupled_modes, linear_model, operating_point
from .studies.sweep import MAX_SWEEP_POINTS, METRIC_UNITS, METRICS
from .threads import single_threaded_blas

__all__ = ["main"]


class _Formatter(argparse.HelpFormatter):
    """Help with every option's default (where it has one that the text does not already say)."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        default = action.default
        if ("default" not in text and default not in (None, False, [], argparse.SUPPRESS)
                and action.option_strings):
            text += f" (default: {default})"
        return text


class _Parser(argparse.ArgumentParser):
    """argparse with its errors on one line (no usage block) and exit status 2."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("formatter_class", _Formatter)
        super().__init__(*args, **kwargs)

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


DESCRIPTIONS = {
    "modes": "The arm's exact natural frequencies (the frequency equation with the tip mass) and the "
             "linear coupled plant's modes (frequency and damping).",
    "plant": "The drive train's derived constants and the linear plant's A, B, C, D with the names "
             "of its signals.",
    "move": "Simulate a rest-to-rest move under a controller on the 6-mode nonlinear plant (two-way "
            "coupling, Kloss law): metrics, the controller's statistics and, with --band, the "
            "settling band over first-mode error. Controllers run at their own default sample time.",
    "report": "The main job: modes, Bode plots, the seed's study and claims, every controller with "
              "its robustness band, and a robustness sweep, as an offline HTML page.",
    "paper": "Reproduce the seed paper's Figs. 2-9 (PNG and CSV) and check its claims.",
    "bode": "Bode plots of every input-output path, resonances and anti-resonances, the modal "
            "table and a pole-zero map.",
    "sweep": "A controller's metric over a grid (--param KEY=START:STOP:COUNT, repeatable) or a "
             "Monte Carlo set (--samples N) of plants, on local processes or a Dask cluster. "
             "Exit status 1 when some points failed (their errors are in the CSV).",
    "excite": "Build an excitation test for identification: a supply-frequency command table "
              "that excites the lowest modes safely (docs/identification.md).",
    "identify": "Fit Young's modulus, the tip mass, per-mode damping and the gauge's gain to rig "
                "records, with 95 % intervals; write a calibrated design file.",
    "bench": "Time the model's and the MPC's benchmarks against their targets.",
    "cache": "Where minimum-time plans are kept between runs, how many and how large (bounded by "
             "MDFMS_CACHE_MAX_MB, least recently used first out); --clear empties it.",
    "export": "Export a controller for the machine: open-loop controllers as command tables (CSV, "
              "JSON) a drive or PLC replays, the LQG as JSON or portable C99 with a CMakeLists "
              "(docs/deploy.md).",
}


def _design_options() -> argparse.ArgumentParser:
    common = _Parser(add_help=False)
    common.add_argument("--design", metavar="FILE", default=None,
                        help="TOML design file (default: the embedded seed plant)")
    common.add_argument("--set", metavar="SECTION.KEY=VALUE", action="append", default=[],
                        dest="overrides", help="override a design key (repeatable)")
    common.add_argument("--json", action="store_true", help="print one JSON object")
    return common


LATENCY_HELP = ("what mpc's re-plans are timed by: model (each done within the latency it is "
                "given: the same numbers on every machine and load) or wall (measured on this "
                "computer; late ones applied when ready)")


def _parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="mdfms-ctrl",
        description="Control design for motor-driven flexible manipulators.",
    )
    parser.add_argument("--version", action="version", version=f"mdfms-ctrl {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    common = _design_options()
    modes = sub.add_parser("modes", parents=[common], description=DESCRIPTIONS["modes"],
                           help="the arm's exact modes and the coupled plant's modes")
    modes.add_argument("--modes", type=int, default=None, metavar="N",
                       help="number of modes (default: model.modes of the design)")
    sub.add_parser("plant", parents=[common], description=DESCRIPTIONS["plant"],
                   help="derived constants and the linear state-space matrices")
    move = sub.add_parser("move", parents=[common], description=DESCRIPTIONS["move"],
                          help="simulate a rest-to-rest move under a controller")
    move.add_argument("--controller", required=True, choices=CONTROLLERS,
                      help="the controller (docs/controllers.md)")
    move.add_argument("--distance", type=float, default=0.2, help="travel, m (default 0.2)")
    move.add_argument("--vmax", type=float, default=0.15, help="speed limit, m/s (default 0.15)")
    move.add_argument("--amax", type=float, default=2.0, help="acceleration limit, m/s^2")
    move.add_argument("--profile", choices=("trapezoid", "s-curve"), default="trapezoid",
                      help="the reference move's profile")
    move.add_argument("--jmax", type=float, default=40.0, help="jerk limit of s-curve, m/s^3")
    move.add_argument("--ts", type=float, default=None,
                      help="controller sample time, s (default 0.01 for the open-loop commands; "
                           "0.005 for lqr, lqg, robust-plan and the mpc controllers)")
    move.add_argument("--duration", type=float, default=None,
                      help="simulated time, s (default: planned move + 3.5 s)")
    move.add_argument("--plant-set", metavar="SECTION.KEY=VALUE", action="append", default=[],
                      dest="plant_overrides",
                      help="change only the simulated plant (repeatable): the robustness check")
    move.add_argument("--tip-tol", type=float, default=None, metavar="M",
                      help="settling tolerance of the tip (m) from which EI shapers choose V")
    move.add_argument("--load-torque", type=float, default=0.0,
                      help="load disturbance at the shaft, N m (default 0)")
    move.add_argument("--tip-bound", type=float, default=10e-3, metavar="M",
                      help="MPC's soft bound on the tip deflection, m (the plan keeps 60 %% of it)")
    move.add_argument("--model-bank", default=None, metavar="E1,E2,...",
                      help="mpc-bank: first-mode frequency errors of the adaptive bank's models "
                           "(fractions, must hold 0; '0' is the single-model MPC; default: "
                           "docs/controllers.md section 8; write --model-bank=-0.1,0,0.1)")
    move.add_argument("--seed", type=int, default=0, help="sensor-noise seed, >= 0 (default 0)")
    move.add_argument("--settling-band", action="store_true",
                      help="also search the settling band over first-mode frequency error "
                           "(10-25 more runs)")
    move.add_argument("--band", type=float, default=None, metavar="FRACTION",
                      help="robust-plan, mpc-replan: first-mode frequency error to cover, +/- "
                           "(0.3: +/-30 %%; default: the design's model.first_mode_uncertainty, "
                           "else 0.3)")
    move.add_argument("--no-band", action="store_true", help=argparse.SUPPRESS)  # the default now
    move.add_argument("--csv", metavar="FILE", help="write the sampled series as CSV")
    move.add_argument("--plot", metavar="FILE", help="write a PNG of the run")
    move.add_argument("--horizon", type=float, default=0.5, metavar="S",
                      help="mpc: prediction horizon, s")
    move.add_argument("--payload-bank", metavar="M1,M2,...", default=None,
                      help="mpc-bank: end-effector masses (kg) the adaptive bank adds models for, "
                           "the parts it may pick (not told which); default: none")
    move.add_argument("--payload-change", metavar="T:MASS", default=None,
                      help="the end effector's mass becomes MASS kg at T s (a part picked or "
                           "dropped), unknown to the controller")
    move.add_argument("--delay", type=int, default=0, metavar="N",
                      help="computation delay: each command reaches the drive N samples late; "
                           "the feedback controllers are designed for it (predicting across it)")
    move.add_argument("--delay-untold", action="store_true",
                      help="with --delay: the controllers are not told of the delay")
    move.add_argument("--roll-off", type=float, default=None, metavar="HZ",
                      help="cutoff of the low-pass the LQR/LQG/MPC filters see the strain "
                           "through; 0: none; default: 5 Hz for the MPC bank (mpc-bank), 6 Hz for "
                           "the others with a delay they are told of, none otherwise")
    move.add_argument("--record", metavar="FILE",
                      help="write the run's record (docs/identification.md) for identify")
    move.add_argument("--latency", choices=LATENCY_CLOCKS, default="model", help=LATENCY_HELP)
    report = sub.add_parser("report", parents=[common], description=DESCRIPTIONS["report"],
                            help="the main job: modes, Bode, seed study, every controller, sweep")
    report.add_argument("--out", metavar="DIR", default="mdfms-report",
                        help="output folder (default mdfms-report)")
    report.add_argument("--data", action="append", default=None, metavar="REC.csv",
                        help="calibrate the design from a rig's record first (repeatable; "
                             "docs/identification.md): the report is of the calibrated design")
    report.add_argument("--workers", type=int, default=2,
                        help=f"local worker processes, 1 to {MAX_WORKERS} (default 2)")
    report.add_argument("--latency", choices=LATENCY_CLOCKS, default="model", help=LATENCY_HELP)
    paper = sub.add_parser("paper", parents=[common], description=DESCRIPTIONS["paper"],
                           help="reproduce the seed's Figs. 2-9 and check its claims")
    paper.add_argument("--out", metavar="DIR", required=True, help="output folder")
    bode = sub.add_parser("bode", parents=[common], description=DESCRIPTIONS["bode"],
                          help="Bode plots of every path, resonances, anti-resonances, modes")
    bode.add_argument("--out", metavar="DIR", default=None, help="write the PNGs here")
    sweep = sub.add_parser("sweep", parents=[common], description=DESCRIPTIONS["sweep"],
                           help="a controller's metric over a grid or Monte Carlo set of plants")
    sweep.add_argument("--param", action="append", default=[], metavar="SECTION.KEY=START:STOP:COUNT",
                       help="a swept key (repeatable, each key once; several make a grid); with "
                            "--samples, START:STOP is the range and COUNT is left out")
    sweep.add_argument("--samples", type=int, default=None,
                       help="Monte Carlo points instead of a grid")
    sweep.add_argument("--seed", type=int, default=0, help="Monte Carlo seed")
    sweep.add_argument("--controller", required=True, choices=CONTROLLERS,
                       help="the controller (docs/controllers.md)")
    sweep.add_argument("--metric", default="residual_vibration", choices=METRICS,
                       help="move metric (default residual_vibration)")
    sweep.add_argument("--workers", type=int, default=2,
                       help=f"local worker processes, 1 to {MAX_WORKERS} (default 2)")
    sweep.add_argument("--scheduler", default=None, metavar="ADDRESS",
                       help="run on the Dask scheduler at ADDRESS (tcp://host:port)")
    sweep.add_argument("--latency", choices=LATENCY_CLOCKS, default="model", help=LATENCY_HELP)
    sweep.add_argument("--redesign", action="store_true",
                       help="design the controller on each point (default: on the nominal design)")
    sweep.add_argument("--out", required=True, metavar="FILE",
                       help="results as FILE.csv, FILE.json and FILE.png")
    excite = sub.add_parser("excite", parents=[common], description=DESCRIPTIONS["excite"],
                            help="an excitation test for identification: a safe command table")
    excite.add_argument("--kind", choices=("chirp", "multisine", "moves"), default="chirp",
                        help="sweeps per mode band, multisines per band, or out-and-back moves "
                             "(default chirp)")
    excite.add_argument("--duration", type=float, default=40.0,
                        help="length of the test, s, 10 to 60 (default 40)")
    excite.add_argument("--ts", type=float, default=0.005,
                        help="the drive's control period, s (default 0.005)")
    excite.add_argument("--tip-bound", type=float, default=10e-3, metavar="M",
                        help="largest tip deflection, m (the design's model keeps half; "
                             "default 0.01)")
    excite.add_argument("--modes", type=int, default=3, choices=(1, 2, 3),
                        help="lowest modes to cover (default 3)")
    excite.add_argument("--out", required=True, metavar="FILE",
                        help="the test command, CSV: t_s, supply_freq_hz")
    excite.add_argument("--record", metavar="FILE", default=None,
                        help="also run the test on the simulated rig and write its record")
    excite.add_argument("--plant-set", metavar="SECTION.KEY=VALUE", action="append", default=[],
                        dest="plant_overrides",
                        help="the simulated rig's differences from the design (repeatable)")
    excite.add_argument("--gauge-gain", type=float, default=1.0,
                        help="the simulated rig's strain-gauge gain and sign (default 1)")
    excite.add_argument("--accelerometer", action="store_true",
                        help="the simulated rig has a tip accelerometer")
    excite.add_argument("--strain-noise", type=float, default=1e-7,
                        help="the simulated gauge's noise, strain (default 1e-7)")
    excite.add_argument("--seed", type=int, default=0, help="noise seed, >= 0 (default 0)")
    identify = sub.add_parser("identify", parents=[common], description=DESCRIPTIONS["identify"],
                              help="fit the design's physical parameters to records")
    identify.add_argument("--data", action="append", required=True, metavar="REC.csv",
                          help="a record (repeatable; docs/identification.md has the format)")
    identify.add_argument("--free", action="extend", nargs="+", metavar="KEY", default=None,
                          help="parameters to fit (default: arm.youngs_modulus arm.tip_mass "
                               "model.mode_damping[0..2] gauge.strain_gain; the drive's "
                               "slider.friction motor.rotor_inertia motor.overload_factor can be "
                               "added)")
    identify.add_argument("--out", metavar="FILE", default=None,
                          help="write the calibrated design file")
    identify.add_argument("--report", metavar="DIR", default=None,
                          help="write the plots and a short HTML page")
    export = sub.add_parser("export", parents=[common], description=DESCRIPTIONS["export"],
                            help="a controller as command tables or C, for the machine")
    export.add_argument("--controller", required=True, choices=CONTROLLERS,
                        help="the controller to export")
    export.add_argument("--format", required=True, choices=("csv", "json", "c"),
                        help="csv/json for command tables, json/c for the lqg and the mpc")
    export.add_argument("--out", required=True, metavar="DIR", help="output folder")
    export.add_argument("--float32", action="store_true", help="C in float instead of double")
    export.add_argument("--delay", type=int, default=0, metavar="N",
                        help="lqg, mpc: design for a computation delay of N samples (the "
                             "rig's computer answers a measurement N samples later)")
    export.add_argument("--distance", type=float, default=0.2, help="travel, m")
    export.add_argument("--vmax", type=float, default=0.15, help="speed limit, m/s")
    export.add_argument("--amax", type=float, default=2.0, help="acceleration limit, m/s^2")
    export.add_argument("--ts", type=float, default=None,
                        help="sample time, s (default: the controller's own)")
    export.add_argument("--horizon", type=float, default=0.5, metavar="S",
                        help="mpc: prediction horizon, s (0.15: the C step under 50 us here)")
    export.add_argument("--band", type=float, default=None, metavar="FRACTION",
                        help="robust-plan: first-mode frequency error its plan must cover, +/- "
                             "(default: the design's model.first_mode_uncertainty, else 0.3)")
    bench = sub.add_parser("bench", parents=[common], description=DESCRIPTIONS["bench"],
                           help="time the model's benchmarks")
    bench.add_argument("--quick", action="store_true", help="fewer repetitions")
    cache = sub.add_parser("cache", description=DESCRIPTIONS["cache"],
                           help="the plan cache: its folder and size; --clear empties it")
    cache.add_argument("--clear", action="store_true", help="remove every cached plan")
    cache.add_argument("--json", action="store_true", help="print one JSON object")
    return parser


def _finite(value: Any) -> Any:
    """Recursively turn numpy values into JSON-ready Python values; refuse NaN and infinity."""
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite(v) for v in value]
    if isinstance(value, np.ndarray):
        return _finite(value.tolist())
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, float | np.floating):
        if not math.isfinite(value):
            raise MdfmsError(f"a result is not finite ({value}); refusing to print it")
        return float(value)
    return value


EXIT_PARTIAL = 1
"""A sweep wrote every point, and some of them failed (their errors are in its files)."""
EXIT_BAD_INPUT = 2
"""Bad input: a parameter, design file, record, option or output path (one line names it)."""
EXIT_SOLVER = 3
"""A solver or numerical method failed on valid input (one line says which)."""

MAX_WORKERS = 64
"""The most local worker processes a command starts (this is a 2-core tool; 64 is already many)."""


def _probe_folder(flag: str, path: str, folder: Path) -> None:
    """Write and remove a scratch file in ``folder``: the only sure test that outputs can land."""
    try:
        with tempfile.NamedTemporaryFile(dir=folder, prefix=".mdfms-write-check-"):
            pass
    except OSError as exc:
        raise ParameterError(f"{flag} {path}: cannot write into {folder} ({exc.strerror})"
                             ) from None


def _output_file(flag: str, path: str | None) -> Path | None:
    """Check, before any work, that the file ``path`` can be written (its folder must exist)."""
    if path is None:
        return None
    if not path.strip():
        raise ParameterError(f"{flag} '' is an empty file name: give a file to write")
    target = Path(path)
    if target.is_dir():
        raise ParameterError(f"{flag} {path} is a folder: give a file name in it")
    folder = target.parent
    if not folder.is_dir():
        raise ParameterError(f"{flag} {path}: the folder {folder} does not exist")
    _probe_folder(flag, path, folder)
    return target


def _output_folder(flag: str, path: str | None) -> Path | None:
    """Check, before any work, that the folder ``path`` exists or can be made, and is writable."""
    if path is None:
        return None
    if not path.strip():
        raise ParameterError(f"{flag} '' is an empty folder name: give a folder to write into")
    folder = Path(path)
    if folder.exists() and not folder.is_dir():
        raise ParameterError(f"{flag} {path} is a file: give a folder")
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ParameterError(f"{flag} {path}: cannot make the folder ({exc.strerror})") from None
    _probe_folder(flag, path, folder)
    return folder


def _workers(value: int) -> int:
    return check_integer("--workers", value, low=1, high=MAX_WORKERS, unit="processes")


def _emit(payload: dict[str, Any]) -> None:
    print(json.dumps(_finite(payload), indent=2))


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


def _cmd_modes(args: argparse.Namespace, design: Design) -> None:
    payload = _modes_payload(design, args.modes)
    if args.json:
        _emit(payload)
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


def _cmd_plant(args: argparse.Namespace, design: Design) -> None:
    payload = _plant_payload(design)
    if args.json:
        _emit(payload)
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


def _cmd_report(args: argparse.Namespace, design: Design) -> None:
    from .studies.report import write_report
    bar = progress_bar("report", enabled=not args.json)

    def progress(stage: str, done: int, total: int) -> None:
        if bar is not None:
            bar(done, total)

    _workers(args.workers)
    _output_folder("--out", args.out)
    calibration = None
    if args.data:
        from .rig.identification import identify
        from .rig.records import read_record

        calibration = identify([read_record(path) for path in args.data], design)
    report = write_report(design, args.out, workers=args.workers,
                          progress=None if args.json else progress, calibration=calibration,
                          latency=args.latency)
    index = Path(args.out) / "index.html"
    if args.json:
        _emit({"index": str(index), "report": str(Path(args.out) / "report.json"),
               "timings": str(Path(args.out) / "timings.json"),
               "elapsed_s": report["timings"]["elapsed_s"]})
        return
    print(f"wrote {index}, report.json and timings.json in {report['timings']['elapsed_s']:.1f} s")


def _cmd_paper(args: argparse.Namespace, design: Design) -> None:
    from .studies.paper import write_paper

    _output_folder("--out", args.out)
    result = write_paper(design, args.out)
    if args.json:
        _emit({"out": args.out, "files": result["files"], "claims": result["claims"]})
        return
    print(f"wrote {len(result['files'])} files to {args.out}")
    for row in result["claims"]:
        print(f"  [{row['verdict']:^13}] {row['claim']} ({row['figure']})")


def _cmd_bode(args: argparse.Namespace, design: Design) -> None:
    from .model.analysis import bode_summary, modal_table

    _output_folder("--out", args.out)
    model = build_model(design)
    payload: dict[str, Any] = {"coupling": model.coupling, "torque_law": model.torque_law,
                               "modes": model.modes, "paths": bode_summary(model),
                               "one_way_paths": bode_summary(build_model(design,
                                                                         coupling="one-way")),
                               "modal_table": modal_table(model)}
    if args.out:
        from .studies.plotting import save_bode_figures

        saved = save_bode_figures(design, args.out)
        payload["figures"] = saved["figures"]
        payload["coupling_difference_db"] = saved["coupling_difference_db"]
        (Path(args.out) / "bode.json").write_text(json.dumps(_finite(payload), indent=2))
    if args.json:
        _emit(payload)
        return
    print(f"Plant: {model.coupling} coupling, {model.torque_law} law, {model.modes} modes")
    for path, result in payload["paths"].items():
        res = ", ".join(f"{p['freq_hz']:.4f}" for p in result["resonances"])
        anti = ", ".join(f"{p['freq_hz']:.4f}" for p in result["antiresonances"])
        print(f"  {path:<32} resonances [Hz] {res}")
        print(f"  {'':<32} anti-resonances [Hz] {anti}")
    if args.out:
        print(f"figures in {args.out}: " + ", ".join(payload["figures"]))


def _cmd_sweep(args: argparse.Namespace, design: Design) -> int:
    from .studies.sweep import (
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
    _workers(args.workers)
    scheduler = None if args.scheduler is None else parse_scheduler(args.scheduler)
    out = _sweep_output(args.out)
    executor, client = (None, None) if scheduler is None else dask_executor(scheduler)
    try:
        spec = MoveSpec(dt=default_sample_time(args.controller), latency=args.latency)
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
        _emit({"controller": result.controller, "metric": result.metric, "keys": result.keys,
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
        return EXIT_PARTIAL
    return 0


def _sweep_output(path: str) -> Path:
    """The sweep's FILE (it writes FILE.csv, FILE.json and FILE.png): checked before any work."""
    base = _output_file("--out", path)
    assert base is not None
    for suffix in (".csv", ".json", ".png"):
        _output_file("--out", str(base.with_suffix(suffix)))
    return base


def _cmd_bench(args: argparse.Namespace, design: Design) -> None:
    from .studies.bench import run_benchmarks

    rows = run_benchmarks(design, quick=args.quick)
    if args.json:
        _emit({"benchmarks": rows})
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


def _payload_change(text: str) -> tuple[float, float]:
    """``--payload-change T:MASS`` as ``(T s, MASS kg)``."""
    time_text, sep, mass_text = text.partition(":")
    try:
        if not sep:
            raise ValueError
        change = (float(time_text), float(mass_text))
    except ValueError:
        raise ParameterError(f"--payload-change {text!r} is not T:MASS (seconds:kilograms, "
                             "e.g. 0:0.15)") from None
    check_number("--payload-change time", change[0], "s", low=0)
    check_number("--payload-change mass", change[1], "kg", low=0, high=100)
    return change


def _number_list(option: str, text: str, what: str, unit: str, **bounds: Any
                 ) -> tuple[float, ...]:
    """A comma-separated option (``--model-bank``, ``--payload-bank``) as floats, each checked."""
    try:
        values = tuple(float(part) for part in text.split(","))
    except ValueError:
        raise ParameterError(f"{option} = {text!r} is not a comma-separated list of {what}"
                             ) from None
    for value in values:
        check_number(f"{option} entry", value, unit, **bounds)
    return values


def _payload_bank(text: str) -> tuple[float, ...]:
    """``--payload-bank`` as a tuple of masses in kg."""
    return _number_list("--payload-bank", text, "masses in kg (e.g. 0.1,0.15)", "kg", low=0,
                        high=100)


def _model_bank(text: str) -> tuple[float, ...]:
    """``--model-bank`` as a tuple of first-mode frequency errors (MoveSpec checks the set)."""
    return _number_list("--model-bank", text,
                        "first-mode frequency errors (fractions, e.g. -0.1,0,0.1)",
                        "(fraction)", low=-0.9, high=3, low_open=True, high_open=True)


def _cmd_move(args: argparse.Namespace, design: Design) -> None:
    from .control.bands import settling_band
    from .control.controllers import check_load_torque, make_controller, simulate_move
    from .control.spec import MoveSpec, default_sample_time
    from .model.closed_loop import MAX_SIMULATION_STEPS

    if args.ts is None:
        args.ts = default_sample_time(args.controller)
    for name, value, unit in (("--distance", args.distance, "m"), ("--vmax", args.vmax, "m/s"),
                              ("--amax", args.amax, "m/s^2"), ("--ts", args.ts, "s"),
                              ("--jmax", args.jmax, "m/s^3")):
        check_number(name, value, unit, low=None if name == "--distance" else 0,
                     low_open=name != "--distance")
    if args.duration is not None:
        check_number("--duration", args.duration, "s", low=0, low_open=True)
    if args.tip_tol is not None:
        check_number("--tip-tol", args.tip_tol, "m", low=0, low_open=True)
    check_number("--tip-bound", args.tip_bound, "m", low=0, low_open=True)
    check_number("--load-torque", args.load_torque, "N m")
    check_integer("--delay", args.delay, low=0, high=100, unit="samples")
    if args.roll_off is not None:
        check_number("--roll-off", args.roll_off, "Hz", low=0, high=0.5 / args.ts,
                     high_open=True)
    payload = None if args.payload_change is None else _payload_change(args.payload_change)
    sensors = Sensors(seed=check_integer("--seed", args.seed, low=0, high=2**63 - 1))
    csv_path = _output_file("--csv", args.csv)
    plot_path = _output_file("--plot", args.plot)
    record_path = _output_file("--record", args.record)
    plant_design = apply_overrides(design, args.plant_overrides)
    bank = {} if args.model_bank is None else {"model_bank": _model_bank(args.model_bank)}
    if args.payload_bank is not None:
        bank["payload_bank"] = _payload_bank(args.payload_bank)
    spec = MoveSpec(distance=args.distance, v_max=args.vmax, a_max=args.amax,
                    profile=args.profile, j_max=args.jmax, dt=args.ts,
                    tip_tolerance=args.tip_tol, tip_bound=args.tip_bound,
                    robust_band=args.band, mpc_horizon=args.horizon,
                    compute_delay=0 if args.delay_untold else args.delay,
                    strain_roll_off=args.roll_off, latency=args.latency, **bank)
    spec.check_stroke(design)
    spec.check_stroke(plant_design)
    check_load_torque(plant_design, spec, args.load_torque)
    if args.duration is not None:
        steps = args.duration / args.ts * max(1, math.ceil(args.ts / 1e-3 - 1e-9))
        if steps > MAX_SIMULATION_STEPS:
            raise ParameterError(
                f"--duration {args.duration:g} s at --ts {args.ts:g} s needs {steps:.3g} "
                f"integration steps (of at most 1 ms): at most {MAX_SIMULATION_STEPS:.3g} "
                "allowed; shorten --duration")
    setup = make_controller(args.controller, design, spec,
                            progress=progress_bar("designing the MPC bank", enabled=not args.json))
    result = simulate_move(setup, plant_design, spec, sensors=sensors,
                           duration=args.duration, load_torque=args.load_torque,
                           delay_samples=args.delay, payload_change=payload)
    payload = result.as_json()
    payload["planned_duration_s"] = setup.planned_duration
    if setup.shaper is not None:
        payload["shaper"] = {"name": setup.shaper.name, "amplitudes": setup.shaper.amplitudes,
                             "times_s": setup.shaper.times, "duration_s": setup.shaper.duration}
    if setup.ei_tolerance is not None:
        payload["ei_tolerance"] = setup.ei_tolerance
    if setup.lqg is not None:
        lqg = setup.lqg
        def margin(value: float) -> float | None:  # null where the margin is infinite
            return value if math.isfinite(value) else None

        payload["lqg"] = {
            "gain": lqg.gain, "gain_margin": margin(lqg.gain_margin),
            "phase_margin_deg": margin(lqg.phase_margin_deg),
            "crossover_hz": margin(lqg.crossover_hz),
            "regulator_poles": [[p.real, p.imag] for p in lqg.regulator_poles],
            "estimator_poles": [[p.real, p.imag] for p in lqg.estimator_poles],
        }
    if setup.plan is not None:
        from .control.planner import rigid_minimum_time

        rigid = rigid_minimum_time(spec.distance, spec.v_max, spec.a_max)
        payload["plan"] = {"duration_s": setup.plan.duration,
                           "predicted_residual_m": setup.plan.residual,
                           "rigid_minimum_time_s": rigid,
                           "gap_to_rigid_s": setup.plan.duration - rigid}
    if args.settling_band:
        band = settling_band(setup, design, spec, progress=progress_bar(
            "settling band", enabled=not args.json))
        payload["settling_band"] = None if band is None else {
            "first_mode_error_low": band[0], "first_mode_error_high": band[1]}
    if csv_path is not None:
        _write_csv(str(csv_path), result.sampled)
    if plot_path is not None:
        from .studies.plotting import plot_result

        plot_result(result).savefig(plot_path, dpi=110)
    if record_path is not None:
        from .rig.records import record_from_result, write_record

        write_record(record_path, record_from_result(
            result, comments=(f"move --controller {args.controller}, distance {args.distance} m",
                              *_plant_comment(args.plant_overrides))))
    for warning in payload["warnings"]:
        print(f"mdfms-ctrl: warning: {warning}", file=sys.stderr)
    if args.json:
        _emit(payload)
        return
    m = payload["metrics"]
    print(f"controller {args.controller}: planned move {setup.planned_duration:.3f} s")
    for key, value in m.items():
        print(f"  {key:<28} {eng(value, unit_of_key(key))}")
    if "settling_band" in payload:
        band = payload["settling_band"]
        text = "none (the nominal move does not settle)" if band is None else (
            f"{100 * band['first_mode_error_low']:+.1f} % to "
            f"{100 * band['first_mode_error_high']:+.1f} % first-mode frequency error")
        print(f"  settling band (0.1 mm)       {text}")
    stats = payload.get("controller_stats", {})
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
        print(f"  identified arm               first-mode error "
              f"{100 * stats['identified_frequency_error']:+.1f} %, damping "
              f"{100 * arm['zeta']:.2f} %, end effector {arm['mass']:.3f} kg")
        print(f"  re-plans                     {applied} applied ({stats['late_replans']} late), "
              f"{dropped} dropped, {stats['failed_replans']} without a plan"
              + (f"; wall time {eng(min(walls), 's')} - {eng(max(walls), 's')}"
                 if walls else ""))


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


def _plant_comment(overrides: Sequence[str]) -> list[str]:
    return [f"simulated rig: {', '.join(overrides)}"] if overrides else []


def _cmd_excite(args: argparse.Namespace, design: Design) -> None:
    from .rig.excitation import excitation_test, run_test
    from .rig.records import record_from_result, write_record

    out = _output_file("--out", args.out)
    record_path = _output_file("--record", args.record)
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
        record = record_from_result(result, comments=(*header, *_plant_comment(
            args.plant_overrides)))
        write_record(record_path, record)
        summary["record"] = {"file": str(record_path), "rate_hz": 1.0 / record.dt,
                             "samples": len(record.t),
                             "peak_tip_m": float(np.max(np.abs(
                                 result.series["tip_deflection"])))}
    if args.json:
        _emit(summary)
        return
    print(header[0])
    print(header[1])
    print(f"wrote {out}" + (f" and the simulated record {record_path}" if record_path else ""))


def _cmd_export(args: argparse.Namespace, design: Design) -> None:
    from .control.controllers import make_controller
    from .control.spec import MoveSpec, default_sample_time
    from .deploy.export import export_controller, refusal

    check_integer("--delay", args.delay, low=0, high=100, unit="samples")
    reason = refusal(args.controller, args.format, design, args.delay)
    if reason:  # before any design work
        raise ParameterError(reason)
    out = _output_folder("--out", args.out)
    ts = default_sample_time(args.controller) if args.ts is None else args.ts
    spec = MoveSpec(distance=args.distance, v_max=args.vmax, a_max=args.amax, dt=ts,
                    robust_band=args.band, mpc_horizon=args.horizon,
                    compute_delay=args.delay)
    spec.check_stroke(design)
    setup = make_controller(args.controller, design, spec)
    files = export_controller(setup, design, spec, fmt=args.format, out_dir=out,
                              float32=args.float32)
    if args.json:
        _emit({"controller": args.controller, "format": args.format,
               "files": [str(f) for f in files]})
        return
    print("wrote " + ", ".join(str(f) for f in files))


def _cmd_identify(args: argparse.Namespace, design: Design) -> None:
    from .model.parameters import design_to_toml
    from .rig.identification import identify
    from .rig.records import read_record

    out = _output_file("--out", args.out)
    if out is not None:
        for path in args.data:
            if Path(path).exists() and out.exists() and os.path.samefile(path, out):
                raise ParameterError(f"--out {args.out} is the record --data {path}: writing the "
                                     "calibrated design there would overwrite it; give another file")
    report = _output_folder("--report", args.report)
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
        from .studies.report import write_identification_report

        write_identification_report(result, report)
    payload = result.as_json()
    payload.update({"out": None if out is None else str(out),
                    "report": None if report is None else str(report / "index.html")})
    if args.json:
        _emit(payload)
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


def _cmd_cache(args: argparse.Namespace, design: Design) -> None:
    from .control.plan_cache import cache_usage, clear_plan_cache

    removed = clear_plan_cache() if args.clear else 0
    usage = cache_usage()
    payload = {"folder": None if usage.folder is None else str(usage.folder),
               "plans": usage.files, "size_bytes": usage.size, "bound_bytes": usage.bound,
               "removed": removed}
    if args.json:
        _emit(payload)
        return
    if usage.folder is None:
        print("the plan cache is off (MDFMS_NO_CACHE)")
        return
    if args.clear:
        print(f"removed {removed} files")
    print(f"{usage.folder}: {usage.files} plans, {usage.size / 1e6:.2f} MB of "
          f"{usage.bound / 1e6:.0f} MB (MDFMS_CACHE_MAX_MB)")


_COMMANDS = {"modes": _cmd_modes, "plant": _cmd_plant, "move": _cmd_move, "report": _cmd_report,
             "paper": _cmd_paper,
             "bode": _cmd_bode,
             "sweep": _cmd_sweep, "bench": _cmd_bench, "excite": _cmd_excite,
             "identify": _cmd_identify, "export": _cmd_export, "cache": _cmd_cache}


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit status.

    0 on success; 1 (:data:`EXIT_PARTIAL`) when a sweep wrote its results but some points
    failed; 2 (:data:`EXIT_BAD_INPUT`) for bad input (one line on standard error naming the key,
    its value and the allowed range; argparse's errors too) and outputs that cannot be written;
    3 (:data:`EXIT_SOLVER`) when a solver or a numerical method failed on valid input (one line
    saying which); 130 on Ctrl-C. A closed pipe (``mdfms-ctrl ... | head``) ends quietly. Anything
    else is a bug and ends in a traceback.
    """
    try:
        args = _parser().parse_args(argv)
    except SystemExit as exc:  # --help, --version, and argparse's one-line errors
        return exc.code if isinstance(exc.code, int) else 2
    try:
        design = load_design(getattr(args, "design", None), getattr(args, "overrides", ()))
        # the toolbox's matrices are small: BLAS threads only cost (measured on `move --controller
        # mpc`: 17.6 s of CPU for 10.1 s wall with two threads, 8.9 s for 9.1 s with one)
        with single_threaded_blas():
            status = _COMMANDS[args.command](args, design)
        sys.stdout.flush()
    except SolverError as exc:  # a numerical or solver failure: not the input's fault
        print(f"mdfms-ctrl: error: {exc}", file=sys.stderr)
        return EXIT_SOLVER
    except MdfmsError as exc:
        print(f"mdfms-ctrl: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except OSError as exc:  # writing an output failed after the checks (disk full, ...)
        if isinstance(exc, BrokenPipeError):
            return _closed_pipe()
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"mdfms-ctrl: error: {where}{exc.strerror or exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("mdfms-ctrl: interrupted", file=sys.stderr)
        return 130
    return int(status or 0)


def run() -> NoReturn:
    """The ``mdfms-ctrl`` console script and ``python -m mdfms_ctrl``: :func:`main`, then exit
    with its status.

    The imported modules' objects (a few hundred thousand: python-control, SciPy, matplotlib)
    live until the process ends, so they are moved out of the garbage collector's sight first
    (``gc.freeze``): no collection during the command scans them, nor the one at exit (measured
    on ``move --controller mpc``: 0.6-0.7 s of 5.4 s wall, most of it at exit). Not in
    :func:`main`, which tests and scripts call in a process that goes on.
    """
    gc.freeze()
    sys.exit(main())


def _closed_pipe() -> int:
    """The reader of standard output went away: leave quietly (no second error at exit)."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):
        pass
    return 0


if __name__ == "__main__":  # pragma: no cover
    run()
