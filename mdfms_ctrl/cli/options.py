"""The command line's building blocks: its argument parser, the options several commands share, the
checks of output paths before any work, and its JSON output.

A controller's options (:func:`add_move_options`) are the same for ``move`` and ``export``, so that
the exported controller is the one ``move`` ran; an option the chosen controller does not use is
refused (:func:`check_applicable`), never silently ignored.
"""

from __future__ import annotations

import argparse
import math
import os
import tempfile
from pathlib import Path
from typing import Any, NoReturn

import numpy as np

from ..checks import check_integer, check_number
from ..control.mpc import MPC_SOLVERS
from ..control.spec import MoveSpec, move_ignores
from ..control.tuning import LQG_REFERENCES
from ..errors import MdfmsError, ParameterError
from ..model.parameters import Design

__all__ = ["MAX_WORKERS", "HelpFormatter", "Parser", "add_move_options", "add_travel_options",
           "check_applicable",
           "check_move_overrides", "design_options", "distinct_outputs", "emit", "finite",
           "move_spec", "number_list", "output_file", "output_folder", "payload_change", "workers"]


class HelpFormatter(argparse.HelpFormatter):
    """Help with every option's default (where it has one that the text does not already say)."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        default = action.default
        if ("default" not in text and default not in (None, False, [], argparse.SUPPRESS)
                and action.option_strings):
            text += f" (default: {default})"
        return text


class Parser(argparse.ArgumentParser):
    """argparse with its errors on one line (no usage block) and exit status 2."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("formatter_class", HelpFormatter)
        super().__init__(*args, **kwargs)

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def design_options() -> argparse.ArgumentParser:
    """``--design``, ``--set`` and ``--json``: every command's."""
    common = Parser(add_help=False)
    common.add_argument("--design", metavar="FILE", default=None,
                        help="TOML design file (default: the embedded seed plant)")
    common.add_argument("--set", metavar="SECTION.KEY=VALUE", action="append", default=[],
                        dest="overrides", help="override a design key (repeatable)")
    common.add_argument("--json", action="store_true", help="print one JSON object")
    return common


LATENCY_HELP = ("what mpc's re-plans are timed by: model (each done within the latency it is "
                "given: the same numbers on every machine and load) or wall (measured on this "
                "computer; late ones applied when ready); default model")


def add_travel_options(parser: argparse.ArgumentParser) -> None:
    """The move's travel and limits, shared by ``move``, ``export`` and ``limits``."""
    parser.add_argument("--distance", type=float, default=None,
                        help="travel, m (default: the design's move.distance, else 0.2)")
    parser.add_argument("--vmax", type=float, default=None,
                        help="speed limit, m/s (default: the design's move.v_max, else 0.15)")
    parser.add_argument("--amax", type=float, default=None,
                        help="acceleration limit, m/s^2 (default: the design's move.a_max, else 2)")


def add_move_options(parser: argparse.ArgumentParser) -> None:
    """The move and the controller's options, shared by ``move`` and ``export``."""
    add_travel_options(parser)
    parser.add_argument("--profile", choices=("trapezoid", "s-curve"), default="trapezoid",
                        help="the reference move's profile")
    parser.add_argument("--jmax", type=float, default=40.0, help="jerk limit of s-curve, m/s^3")
    parser.add_argument("--ts", type=float, default=None,
                        help="controller sample time, s (default: the first-mode period over "
                             "40 for the open-loop commands, over 80 for lqr, lqg, the planners "
                             "and the mpc controllers, rounded down: 0.01 and 0.005 on the seed)")
    parser.add_argument("--tip-tol", type=float, default=None, metavar="M",
                        help="ei, ei2, ei3: settling tolerance of the tip (m) from which the "
                             "shaper chooses V")
    parser.add_argument("--tip-bound", type=float, default=None, metavar="M",
                        help="the planners and MPCs: soft bound on the tip deflection, m (the "
                             "plan keeps 60 %% of it; default: the design's "
                             "arm.max_tip_deflection, else the arm's strength)")
    parser.add_argument("--model-bank", default=None, metavar="E1,E2,...",
                        help="mpc-bank: first-mode frequency errors of the adaptive bank's "
                             "models (fractions, must hold 0; '0' is the single-model MPC; "
                             "default: docs/controllers.md; write --model-bank=-0.1,0,0.1)")
    parser.add_argument("--payload-bank", metavar="M1,M2,...", default=None,
                        help="mpc-bank: end-effector masses (kg) the adaptive bank adds models "
                             "for, the parts it may pick (not told which); default: none")
    parser.add_argument("--band", type=float, default=None, metavar="FRACTION",
                        help="robust-plan, mpc-replan: first-mode frequency error to cover, +/- "
                             "(0.3: +/-30 %%; default: the design's model.first_mode_uncertainty, "
                             "else 0.3)")
    parser.add_argument("--horizon", type=float, default=None, metavar="S",
                        help="mpc, mpc-bank, mpc-replan: prediction horizon, s (default 1.155 "
                             "first-mode periods: 0.5 on the seed)")
    parser.add_argument("--roll-off", type=float, default=None, metavar="HZ",
                        help="lqr, lqg, the MPCs: cutoff of the low-pass the filters see the "
                             "strain through; 0: none; default: 0.86 sqrt(f1 f2) for the MPC "
                             "bank, 1.03 sqrt(f1 f2) for the others with a delay they are told "
                             "of, none otherwise (5 and 6 Hz on the seed)")
    parser.add_argument("--lqg-reference", choices=LQG_REFERENCES, default=None,
                        help="lqr, lqg: the move tracked: zvd (ZVD-shaped, robust by itself, a "
                             "first-mode period longer) or plan (the minimum-time plan, the band "
                             "the feedback's alone); default: zvd where its move ends within 25 "
                             "%% of the machine's vibration-free limit, else plan")
    parser.add_argument("--solver", choices=MPC_SOLVERS, default=None,
                        help="the MPCs: the QP solver in the loop and in the C export: daqp "
                             "(dual active set, exact; the default) or osqp (ADMM)")
    parser.add_argument("--delay", type=int, default=0, metavar="N",
                        help="computation delay: each command reaches the drive N samples late; "
                             "the feedback controllers are designed for it (predicting across it)")


def number_list(option: str, text: str, what: str, unit: str, **bounds: Any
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


def move_spec(args: argparse.Namespace, design: Design, *, compute_delay: int) -> MoveSpec:
    """The :class:`~mdfms_ctrl.control.spec.MoveSpec` of :func:`add_move_options`' values (the
    design's move and the spec's own defaults where an option is not given, as the API takes
    them: :meth:`~mdfms_ctrl.control.spec.MoveSpec.for_design`)."""
    given: dict[str, Any] = {}
    for name, dest, field, unit in (("--distance", "distance", "distance", "m"),
                                    ("--vmax", "vmax", "v_max", "m/s"),
                                    ("--amax", "amax", "a_max", "m/s^2"),
                                    ("--jmax", "jmax", "j_max", "m/s^3")):
        value = getattr(args, dest)
        if value is not None:
            given[field] = check_number(name, value, unit, low=None if name == "--distance"
                                        else 0, low_open=name != "--distance")
    for dest, field, unit, bounds in (
            ("ts", "dt", "s", {"low": 0, "low_open": True}),
            ("tip_tol", "tip_tolerance", "m", {"low": 0, "low_open": True}),
            ("tip_bound", "tip_bound", "m", {"low": 0, "low_open": True}),
            ("band", "robust_band", "(fraction)", {"low": 0, "high": 0.6}),
            ("horizon", "mpc_horizon", "s", {"low": 0, "low_open": True}),
            ("roll_off", "strain_roll_off", "Hz", {"low": 0})):
        value = getattr(args, dest)
        if value is not None:
            given[field] = check_number("--" + dest.replace("_", "-"), value, unit, **bounds)
    if args.model_bank is not None:
        given["model_bank"] = number_list(
            "--model-bank", args.model_bank,
            "first-mode frequency errors (fractions, e.g. -0.1,0,0.1)", "(fraction)", low=-0.9,
            high=3, low_open=True, high_open=True)
    if args.payload_bank is not None:
        given["payload_bank"] = number_list("--payload-bank", args.payload_bank,
                                             "masses in kg (e.g. 0.1,0.15)", "kg", low=0)
    if getattr(args, "lqg_reference", None) is not None:
        given["lqg_reference"] = args.lqg_reference
    if getattr(args, "solver", None) is not None:
        given["mpc_solver"] = args.solver
    latency = getattr(args, "latency", None)
    return MoveSpec.for_design(design, profile=args.profile, compute_delay=compute_delay,
                               latency=latency or "model", **given)


#: option -> (its dest, the controllers it applies to, said in words)
_APPLIES = {
    "--tip-tol": ("tip_tol", "the EI shapers (ei, ei2, ei3)"),
    "--tip-bound": ("tip_bound", "the planners and MPCs (mpc-plan, robust-plan, mpc, mpc-bank, "
                                 "mpc-replan)"),
    "--model-bank": ("model_bank", "the MPC bank (mpc-bank, and mpc on a design that states no "
                                   "model.first_mode_uncertainty)"),
    "--payload-bank": ("payload_bank", "the MPC bank (mpc-bank, and mpc on a design that states "
                                       "no model.first_mode_uncertainty)"),
    "--band": ("band", "robust-plan and the re-planner (mpc-replan, and mpc on a design that "
                       "states model.first_mode_uncertainty)"),
    "--horizon": ("horizon", "the MPCs (mpc, mpc-bank, mpc-replan)"),
    "--roll-off": ("roll_off", "the feedback controllers (lqr, lqg, mpc, mpc-bank, mpc-replan)"),
    "--latency": ("latency", "the re-planner (mpc-replan, and mpc on a design that states "
                             "model.first_mode_uncertainty)"),
    "--lqg-reference": ("lqg_reference", "lqr and lqg"),
    "--solver": ("solver", "the MPCs (mpc, mpc-bank, mpc-replan)"),
}


def _uses(name: str, design: Design) -> set[str]:
    """The options of :data:`_APPLIES` controller ``name`` on ``design`` uses."""
    uncertain = bool(design.model.first_mode_uncertainty)
    bank = name == "mpc-bank" or (name == "mpc" and not uncertain)
    replan = name == "mpc-replan" or (name == "mpc" and uncertain)
    uses = set()
    if name in ("ei", "ei2", "ei3"):
        uses.add("--tip-tol")
    if name in ("mpc-plan", "robust-plan", "mpc", "mpc-bank", "mpc-replan"):
        uses.add("--tip-bound")
    if bank:
        uses |= {"--model-bank", "--payload-bank"}
    if name == "robust-plan" or replan:
        uses.add("--band")
    if replan:
        uses.add("--latency")
    if name in ("mpc", "mpc-bank", "mpc-replan"):
        uses |= {"--horizon", "--solver"}
    if name in ("lqr", "lqg", "mpc", "mpc-bank", "mpc-replan"):
        uses.add("--roll-off")
    if name in ("lqr", "lqg"):
        uses.add("--lqg-reference")
    return uses


def check_applicable(args: argparse.Namespace, design: Design) -> None:
    """Refuse an option given that ``args.controller`` does not use (it would change nothing)."""
    uses = _uses(args.controller, design)
    for option, (dest, who) in _APPLIES.items():
        if getattr(args, dest, None) is not None and option not in uses:
            raise ParameterError(f"{option} has no effect on --controller {args.controller}: "
                                 f"it applies to {who}")


def check_move_overrides(overrides: list[str], flag: str) -> None:
    """Refuse ``--set`` / ``--plant-set`` keys a simulated move does not use."""
    for text in overrides:
        key, _, value = text.partition("=")
        reason = move_ignores(key.strip(), value)
        if reason is not None:
            raise ParameterError(f"{flag} {key.strip()} has no effect on a move: {reason}")


def payload_change(text: str) -> tuple[float, float]:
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
    check_number("--payload-change mass", change[1], "kg", low=0)
    return change


MAX_WORKERS = 64
"""The most local worker processes a command starts (this is a 2-core tool; 64 is already many)."""


def workers(value: int) -> int:
    """``--workers``, checked."""
    return check_integer("--workers", value, low=1, high=MAX_WORKERS, unit="processes")


def _probe_folder(flag: str, path: str, folder: Path) -> None:
    """Write and remove a scratch file in ``folder``: the only sure test that outputs can land."""
    try:
        with tempfile.NamedTemporaryFile(dir=folder, prefix=".mdfms-write-check-"):
            pass
    except OSError as exc:
        raise ParameterError(f"{flag} {path}: cannot write into {folder} ({exc.strerror})"
                             ) from None


def output_file(flag: str, path: str | None) -> Path | None:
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


def output_folder(flag: str, path: str | None) -> Path | None:
    """Check, before any work, that the folder ``path`` exists and is writable or can be made
    (its nearest existing parent is a writable folder); nothing is made here: the command makes
    it when it writes, so a command refused later leaves no folder behind."""
    if path is None:
        return None
    if not path.strip():
        raise ParameterError(f"{flag} '' is an empty folder name: give a folder to write into")
    folder = Path(path)
    if folder.exists() and not folder.is_dir():
        raise ParameterError(f"{flag} {path} is a file: give a folder")
    existing = folder
    while not existing.exists():
        existing = existing.parent
    if not existing.is_dir():
        raise ParameterError(f"{flag} {path}: cannot make the folder ({existing} is a file)")
    if not os.access(existing, os.W_OK | os.X_OK):
        raise ParameterError(f"{flag} {path}: cannot make the folder ({existing} is not "
                             "writable)")
    try:
        _probe_folder(flag, path, existing)
    except ParameterError:
        if existing == folder:
            raise
        raise ParameterError(f"{flag} {path}: cannot make the folder (cannot write into "
                             f"{existing})") from None
    return folder


def distinct_outputs(*outputs: tuple[str, Path | None]) -> None:
    """Refuse two output options that name one file (one output would be lost)."""
    seen: dict[str, str] = {}
    for flag, path in outputs:
        if path is None:
            continue
        key = os.path.realpath(path)
        if key in seen:
            raise ParameterError(f"{seen[key]} and {flag} name the same file {path}: give each "
                                 "its own")
        seen[key] = flag


def finite(value: Any) -> Any:
    """Recursively turn numpy values into JSON-ready Python values; refuse NaN and infinity."""
    if isinstance(value, dict):
        return {k: finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [finite(v) for v in value]
    if isinstance(value, np.ndarray):
        return finite(value.tolist())
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, float | np.floating):
        if not math.isfinite(value):
            raise MdfmsError(f"a result is not finite ({value}); refusing to print it")
        return float(value)
    return value


def emit(payload: dict[str, Any]) -> None:
    """Print one JSON object."""
    import json

    print(json.dumps(finite(payload), indent=2))
