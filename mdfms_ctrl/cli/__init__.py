"""The ``mdfms-ctrl`` command (also ``python -m mdfms_ctrl``).

Every subcommand takes ``--design FILE`` and repeatable ``--set section.key=value``; ``--json`` prints
one JSON object (keys in docs/cli.md). Bad input prints one line naming the key, its value with the
unit and the allowed range, and exits with status 2, before any work; a solver or numerical failure
exits with 3; a sweep whose points partly failed with 1. The parts:

``options``          the parser's building blocks, the shared options, output checks, JSON output
``parser``           every subcommand's arguments
``design_commands``  modes, plant, bode, paper, report, bench, cache
``move_commands``    move, sweep, export
``rig_commands``     excite, identify
"""

from __future__ import annotations

import argparse
import gc
import os
import sys
from collections.abc import Callable, Sequence
from typing import NoReturn

from ..errors import MdfmsError, SolverError
from ..model.parameters import Design, load_design
from ..threads import single_threaded_blas
from .design_commands import (
    cmd_bench,
    cmd_bode,
    cmd_cache,
    cmd_limits,
    cmd_modes,
    cmd_paper,
    cmd_plant,
    cmd_report,
)
from .move_commands import cmd_cycle, cmd_export, cmd_move, cmd_sweep
from .parser import build_parser
from .rig_commands import cmd_excite, cmd_identify

__all__ = ["EXIT_BAD_INPUT", "EXIT_PARTIAL", "EXIT_SOLVER", "main", "run"]

EXIT_PARTIAL = 1
"""A sweep wrote every point, and some of them failed (their errors are in its files)."""
EXIT_BAD_INPUT = 2
"""Bad input: a parameter, design file, record, option or output path (one line names it)."""
EXIT_SOLVER = 3
"""A solver or numerical method failed on valid input (one line says which)."""

COMMANDS: dict[str, Callable[[argparse.Namespace, Design], int | None]] = {
    "modes": cmd_modes, "plant": cmd_plant, "limits": cmd_limits, "move": cmd_move,
    "cycle": cmd_cycle, "report": cmd_report,
    "paper": cmd_paper, "bode": cmd_bode, "sweep": cmd_sweep, "bench": cmd_bench,
    "excite": cmd_excite, "identify": cmd_identify, "export": cmd_export, "cache": cmd_cache}
"""Each subcommand's function: ``(arguments, design) -> exit status (None: 0)``."""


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
        args = build_parser().parse_args(argv)
    except SystemExit as exc:  # --help, --version, and argparse's one-line errors
        return exc.code if isinstance(exc.code, int) else 2
    try:
        design = load_design(getattr(args, "design", None), getattr(args, "overrides", ()))
        # the toolbox's matrices are small: BLAS threads only cost (measured on `move --controller
        # mpc`: 17.6 s of CPU for 10.1 s wall with two threads, 8.9 s for 9.1 s with one)
        with single_threaded_blas():
            status = COMMANDS[args.command](args, design)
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
