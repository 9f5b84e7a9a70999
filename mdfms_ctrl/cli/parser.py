"""The ``mdfms-ctrl`` command's arguments: every subcommand and its options (docs/cli.md)."""

from __future__ import annotations

import argparse

from .. import __version__
from ..control.latency import LATENCY_CLOCKS
from ..control.spec import CONTROLLERS
from ..studies.sweep import METRICS
from .options import (
    LATENCY_HELP,
    MAX_WORKERS,
    Parser,
    add_move_options,
    add_travel_options,
    design_options,
)

__all__ = ["DESCRIPTIONS", "build_parser"]

DESCRIPTIONS = {
    "modes": "The arm's exact natural frequencies (the frequency equation with the tip mass) and the "
             "linear coupled plant's modes (frequency and damping).",
    "plant": "The drive train's derived constants and the linear plant's A, B, C, D with the names "
             "of its signals.",
    "limits": "The machine's own limits of a move, whatever the controller, each by a linear "
              "program: the rigid-body minimum time, the vibration-free minimum (an ideal slider "
              "that leaves the lowest modes at rest within the tip bound) and the robust minimum "
              "over the first-mode band. The move is the design's [move], else --distance, "
              "--vmax, --amax.",
    "move": "Simulate a rest-to-rest move under a controller on the 6-mode nonlinear plant (two-way "
            "coupling, Kloss law): metrics, the controller's statistics and, with --settling-band, "
            "the settling band over first-mode error. Controllers run at their own default sample "
            "time.",
    "cycle": "Run a pick-and-place cycle on the nonlinear plant: moves between stops, a dwell at each "
             "stop inside the window, the end effector's mass on each segment (a pick or a place "
             "at a stop, told to the controller); segment by segment, the plant carried across. "
             "Per segment its settling and time in the window, the cycle time and cycles per "
             "minute.",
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
                "records, with 95 % intervals; write a calibrated design file. A record that "
                "tells nothing about the arm is refused with its reason.",
    "bench": "Time the model's and the MPC's benchmarks against their targets.",
    "export": "Export a controller for the machine: open-loop controllers as command tables (CSV, "
              "JSON) a drive or PLC replays, the LQG as JSON or portable C99 with a CMakeLists "
              "(docs/deploy.md). It takes move's options: the controller exported is the one move "
              "runs. With --plant --format fmu: the design's plant as an FMI 2.0 co-simulation "
              "FMU.",
    "cache": "Where minimum-time plans are kept between runs, how many and how large (bounded by "
             "MDFMS_CACHE_MAX_MB, least recently used first out); --clear empties it.",
}


def _plant_set(parser: argparse.ArgumentParser, text: str) -> None:
    parser.add_argument("--plant-set", metavar="SECTION.KEY=VALUE", action="append", default=[],
                        dest="plant_overrides", help=text)


def _add_move(sub: argparse._SubParsersAction, common: argparse.ArgumentParser) -> None:
    move = sub.add_parser("move", parents=[common], description=DESCRIPTIONS["move"],
                          help="simulate a rest-to-rest move under a controller")
    move.add_argument("--controller", required=True, choices=CONTROLLERS,
                      help="the controller (docs/controllers.md)")
    add_move_options(move)
    move.add_argument("--duration", type=float, default=None,
                      help="simulated time, s (default: planned move + 3.5 s)")
    _plant_set(move, "change only the simulated plant (repeatable): the robustness check")
    move.add_argument("--load-torque", type=float, default=0.0,
                      help="load disturbance at the shaft, N m (default 0)")
    move.add_argument("--seed", type=int, default=0, help="sensor-noise seed, >= 0 (default 0)")
    move.add_argument("--settling-band", action="store_true",
                      help="also search the settling band over first-mode frequency error "
                           "(10-25 more runs)")
    move.add_argument("--no-band", action="store_true", help=argparse.SUPPRESS)  # the default now
    move.add_argument("--csv", metavar="FILE", help="write the sampled series as CSV")
    move.add_argument("--plot", metavar="FILE", help="write a PNG of the run")
    move.add_argument("--record", metavar="FILE",
                      help="write the run's record (docs/identification.md) for identify")
    move.add_argument("--payload-change", metavar="T:MASS", default=None,
                      help="the end effector's mass becomes MASS kg at T s (a part picked or "
                           "dropped), unknown to the controller")
    move.add_argument("--delay-untold", action="store_true",
                      help="with --delay: the controllers are not told of the delay")
    move.add_argument("--latency", choices=LATENCY_CLOCKS, default=None, help=LATENCY_HELP)
    move.add_argument("--plant-fmu", metavar="FILE.fmu", default=None,
                      help="run the controller against this FMI 2.0 co-simulation FMU as the "
                           "plant (export --plant --format fmu writes the design's; needs "
                           "FMPy) instead of the toolbox's simulator")


def _add_cycle(sub: argparse._SubParsersAction, common: argparse.ArgumentParser) -> None:
    cycle = sub.add_parser("cycle", parents=[common], description=DESCRIPTIONS["cycle"],
                           help="a pick-and-place cycle, segment by segment")
    cycle.add_argument("--controller", required=True, choices=CONTROLLERS,
                       help="the controller of every segment (docs/controllers.md)")
    cycle.add_argument("--waypoints", required=True, metavar="Y0,Y1,...",
                       help="slider positions, m: the start, then each stop")
    cycle.add_argument("--dwell", default="0.3", metavar="S[,S...]",
                       help="seconds inside the window at each stop: one, or one per stop "
                            "(default 0.3)")
    cycle.add_argument("--payloads", default=None, metavar="KG,...",
                       help="the end effector's mass on each segment, kg, or a range LOW-HIGH "
                            "where the part's mass is not known (the controller is told the "
                            "range's centre and a first-mode band covering it; default: the "
                            "design's arm.tip_mass)")
    cycle.add_argument("--actual-payloads", default=None, metavar="KG,...",
                       help="the mass the plant has on each segment, kg, where it is not the "
                            "told one (a part heavier than expected, or dropped)")
    cycle.add_argument("--window", type=float, default=None, metavar="M",
                       help="the stop's window on the slider and the tip, m (default 1e-4)")
    cycle.add_argument("--passing", default=None, metavar="K[,K...]",
                       help="indices into --waypoints (0 = the start) of points the slider passes "
                            "without stopping: no dwell and no window there; --dwell and "
                            "--payloads are then per stop")
    cycle.add_argument("--repeat", type=int, default=1, metavar="N",
                       help="cycles in a row (the last waypoint must be the first; default 1)")
    cycle.add_argument("--plot", metavar="FILE", help="write a PNG of the cycle")


def _add_export(sub: argparse._SubParsersAction, common: argparse.ArgumentParser) -> None:
    export = sub.add_parser("export", parents=[common], description=DESCRIPTIONS["export"],
                            help="a controller as command tables or C, for the machine")
    export.add_argument("--controller", choices=CONTROLLERS,
                        help="the controller to export (or --plant)")
    export.add_argument("--plant", action="store_true",
                        help="export the design's plant instead: --format fmu, an FMI 2.0 "
                             "co-simulation FMU in C")
    export.add_argument("--format", required=True, choices=("csv", "json", "c", "fmu"),
                        help="csv/json for command tables, json/c for the lqg and the mpc, fmu "
                             "for --plant")
    export.add_argument("--out", required=True, metavar="DIR",
                        help="output folder: empty, or holding an earlier export it replaces")
    export.add_argument("--float32", action="store_true",
                        help="--format c: float instead of double")
    add_move_options(export)


def _add_rig(sub: argparse._SubParsersAction, common: argparse.ArgumentParser) -> None:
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
    _plant_set(excite, "the simulated rig's differences from the design (repeatable)")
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


def _add_studies(sub: argparse._SubParsersAction, common: argparse.ArgumentParser) -> None:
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
    sweep.add_argument("--param", action="append", default=[],
                       metavar="SECTION.KEY=START:STOP:COUNT",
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
    bench = sub.add_parser("bench", parents=[common], description=DESCRIPTIONS["bench"],
                           help="time the model's benchmarks")
    bench.add_argument("--quick", action="store_true", help="fewer repetitions")
    cache = sub.add_parser("cache", description=DESCRIPTIONS["cache"],
                           help="the plan cache: its folder and size; --clear empties it")
    cache.add_argument("--clear", action="store_true", help="remove every cached plan")
    cache.add_argument("--json", action="store_true", help="print one JSON object")


def build_parser() -> argparse.ArgumentParser:
    """The command's parser (its errors on one line, exit status 2)."""
    parser = Parser(prog="mdfms-ctrl",
                    description="Control design for motor-driven flexible manipulators.")
    parser.add_argument("--version", action="version", version=f"mdfms-ctrl {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    common = design_options()
    modes = sub.add_parser("modes", parents=[common], description=DESCRIPTIONS["modes"],
                           help="the arm's exact modes and the coupled plant's modes")
    modes.add_argument("--modes", type=int, default=None, metavar="N",
                       help="number of modes (default: model.modes of the design)")
    sub.add_parser("plant", parents=[common], description=DESCRIPTIONS["plant"],
                   help="derived constants and the linear state-space matrices")
    limits = sub.add_parser("limits", parents=[common], description=DESCRIPTIONS["limits"],
                            help="the machine's own minimum times of a move")
    add_travel_options(limits)
    limits.add_argument("--tip-bound", type=float, default=None, metavar="M",
                        help="bound on the tip deflection, m (default: the design's "
                             "arm.max_tip_deflection, else the arm's strength)")
    limits.add_argument("--band", type=float, default=None, metavar="FRACTION",
                        help="the robust limit's first-mode error, +/- (default: the design's "
                             "model.first_mode_uncertainty, else 0.3; 0: none)")
    _add_move(sub, common)
    _add_cycle(sub, common)
    _add_export(sub, common)
    _add_rig(sub, common)
    _add_studies(sub, common)
    return parser
