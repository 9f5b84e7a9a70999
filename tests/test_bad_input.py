"""The catalogue of bad input: every case is refused with one line on standard error that names the
key, exit status 2 and no traceback (the CLI), or with the toolbox's ParameterError (the API).

The classes: design files that are not text a person could have meant; physically degenerate
designs that pass the per-key ranges; moves that cannot be run; output paths that cannot be written
(refused before any work); sweep options that cannot mean anything; arguments of the Python API that
are NaN, infinite, of the wrong type or out of range (numpy scalars are accepted).
"""

from __future__ import annotations

import math
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import mdfms_ctrl as mc
from mdfms_ctrl.cli import main
from mdfms_ctrl.control.moves import FeedforwardController
from mdfms_ctrl.control.mpc import MPCLimits, MPCSettings
from mdfms_ctrl.model.closed_loop import run_closed_loop

ROOT = Path(__file__).resolve().parents[1]
SEED_TEXT = (ROOT / "designs" / "seed.toml").read_text(encoding="utf-8")


def _variant(old: str, new: str) -> str:
    assert old in SEED_TEXT, old
    return SEED_TEXT.replace(old, new, 1)


DESIGN_FILES: dict[str, bytes] = {
    "binary.toml": bytes(range(256)) * 4,
    "latin1.toml": _variant("# m, seed L", "# m, Länge").encode("latin-1"),
    "nested.toml": ("x = " + "[" * 100_000 + "]" * 100_000 + "\n").encode(),
    "bigint.toml": _variant("youngs_modulus = 197e9", "youngs_modulus = 1" + "0" * 400).encode(),
    "bigint_modes.toml": _variant("modes = 6", "modes = 1" + "0" * 5000).encode(),
    "thin300.toml": _variant("thickness = 0.002", "thickness = 1e-300").encode(),
    "thin9.toml": _variant("tip_mass = 0.050", "tip_mass = 0.0").replace(
        "thickness = 0.002", "thickness = 1e-9").encode(),
    "tiny200.toml": _variant("width = 0.080", "width = 1e-200").replace(
        "thickness = 0.002", "thickness = 1e-200").encode(),
    "hair_slip.toml": _variant("rated_speed_rpm = 1430.0", "rated_speed_rpm = 1499.99999").encode(),
    "grams.toml": _variant("mass = 0.500 ", "mass = 500.0 ").encode(),
    "stall.toml": _variant("efficiency = 0.9", "efficiency = 1e-5").replace(
        "friction = 0.004", "friction = 0.9").encode(),
    "empty.toml": b"",
    "not_toml.toml": b"this is not toml\n",
    "array_value.toml": _variant("length = 0.800 ", "length = [0.8] ").encode(),
    "string_value.toml": _variant("density = 7850.0 ", 'density = "7850" ').encode(),
    "table_value.toml": _variant("tip_mass = 0.050", "tip_mass = {kg = 0.05}").encode(),
    "bool_value.toml": _variant("tip_mass = 0.050", "tip_mass = true").encode(),
    "unknown_key.toml": _variant("tip_mass = 0.050", "tip_mass = 0.050\ncolour = 1").encode(),
    "unknown_section.toml": (SEED_TEXT + "\n[gearbox]\nratio = 3\n").encode(),
    "missing_key.toml": _variant("rotor_inertia = 0.0054", "").encode(),
    "nan.toml": _variant("youngs_modulus = 197e9", "youngs_modulus = nan").encode(),
    "inf.toml": _variant("youngs_modulus = 197e9", "youngs_modulus = inf").encode(),
    "gpa.toml": _variant("youngs_modulus = 197e9", "youngs_modulus = 197").encode(),
    "mm.toml": _variant("length = 0.800 ", "length = 800.0 ").encode(),
    "float_poles.toml": _variant("pole_pairs = 2 ", "pole_pairs = 2.5 ").encode(),
    "p3.toml": _variant("pole_pairs = 2 ", "pole_pairs = 3 ").encode(),
    "lead_missing.toml": _variant('transmission = "seed"', 'transmission = "lead"').encode(),
}


def _record_files(folder: Path) -> None:
    """A good record (a simulated excitation test of the seed rig) and its bad variants: damaged
    files, values no rig gives, and records that tell nothing about the arm."""
    from mdfms_ctrl.rig.excitation import excitation_test, run_test
    from mdfms_ctrl.rig.records import record_from_result, write_record

    design = mc.seed_design()
    test = excitation_test(design, duration=15.0)
    good = record_from_result(run_test(design, test.command, test.dt))
    write_record(folder / "good.csv", good)
    text = (folder / "good.csv").read_text().splitlines()
    header = next(i for i, line in enumerate(text) if not line.startswith("#"))
    rows = [line.split(",") for line in text[header + 1:]]

    def table(name: str, change, head: str = text[header]) -> None:
        lines = [head] + [",".join(change(i, list(row))) for i, row in enumerate(rows)]
        (folder / name).write_text("\n".join(lines) + "\n")

    def column(j: int, value):
        def change(i: int, row: list[str]) -> list[str]:
            row[j] = value(i, float(row[j]))
            return row
        return change

    rng = np.random.default_rng(3)
    spread = float(np.std(good.root_strain))
    table("zero_strain.csv", column(3, lambda i, v: "0"))
    table("constant_strain.csv", column(3, lambda i, v: "1e-4"))
    table("microstrain.csv", column(3, lambda i, v: f"{1e6 * v:.9g}"))
    table("millistrain.csv", column(3, lambda i, v: f"{1e3 * v:.9g}"))
    table("tiny_strain.csv", column(3, lambda i, v: f"{1e-30 * v:.9g}"))
    table("still_slider.csv", column(2, lambda i, v: "0.05"))
    table("zero_slider.csv", column(2, lambda i, v: "0"))
    table("noise_strain.csv", column(3, lambda i, v: f"{rng.normal(0, spread):.9g}"))
    table("nan_value.csv", column(3, lambda i, v: "nan" if i == 50 else f"{v:.12g}"))
    table("inf_value.csv", column(2, lambda i, v: "inf" if i == 7 else f"{v:.12g}"))
    table("text_value.csv", column(1, lambda i, v: "fast" if i == 9 else f"{v:.12g}"))
    table("backwards_time.csv", column(0, lambda i, v: "0.5" if i == 600 else f"{v:.12g}"))
    table("uneven_time.csv", column(0, lambda i, v: f"{v * 1.5 if i > 300 else v:.12g}"))
    table("slow_rate.csv", column(0, lambda i, v: f"{i * 0.02:.12g}"))
    table("fast_rate.csv", column(0, lambda i, v: f"{i * 2e-5:.12g}"))
    table("no_output.csv", lambda i, row: row[:3], head="t_s,supply_freq_hz,slider_pos_m")
    table("no_position.csv", lambda i, row: [row[0], row[1], row[3]],
          head="t_s,supply_freq_hz,root_strain")
    (folder / "short.csv").write_text("\n".join(text[: header + 1 + 60]) + "\n")
    (folder / "quarter_period.csv").write_text("\n".join(text[: header + 1 + 150]) + "\n")
    (folder / "few_values.csv").write_text("\n".join(text[: header + 3]) + "\n0.002,1.0\n")
    (folder / "header_only.csv").write_text(text[header] + "\n")
    (folder / "empty.csv").write_text("")
    (folder / "quoted.csv").write_text(text[header] + '\n0,0,0,"1\n0.001,0,0,1\n')
    (folder / "big_field.csv").write_text(text[header] + "\n0,0,0," + "1" * 200_000 + "\n")
    (folder / "binary.csv").write_bytes(b"\x89PNG\r\n\x1a\n" + bytes(range(256)) * 8)
    (folder / "latin1.csv").write_bytes(("# Prüfstand\n" + "\n".join(text[header:])).encode(
        "latin-1"))
    stiff = design.replace(**{"arm.youngs_modulus": 900e9})
    write_record(folder / "stiff_rig.csv", record_from_result(run_test(stiff, test.command,
                                                                      test.dt)))


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    folder = tmp_path_factory.mktemp("designs")
    for name, data in DESIGN_FILES.items():
        (folder / name).write_bytes(data)
    (folder / "bom.toml").write_bytes(b"\xef\xbb\xbf" + SEED_TEXT.encode())
    (folder / "a_folder").mkdir()
    (folder / "a_folder" / "notes.txt").write_text("a user's file")
    _record_files(folder)
    return folder


def _move(*extra: str) -> list[str]:
    return ["move", "--controller", "zv", *extra]


def _sweep(*extra: str, out: str = "{tmp}/sweep") -> list[str]:
    return ["sweep", "--controller", "zv", *extra, "--out", out]


def _identify(record: str, *extra: str) -> list[str]:
    return ["identify", "--data", f"{{d}}/{record}", *extra]


def _export(controller: str, fmt: str, *extra: str, out: str = "{tmp}/export") -> list[str]:
    return ["export", "--controller", controller, "--format", fmt, *extra, "--out", out]


#: (arguments, fragments the one line must hold); {d} is the folder of design files, {tmp} a
#: temporary folder
CLI_CASES: list[tuple[list[str], list[str]]] = [
    # design files that are not text or not TOML a person could have meant
    (["modes", "--design", "{d}/binary.toml"], ["binary"]),
    (["modes", "--design", "{d}/latin1.toml"], ["not UTF-8", "0xe4"]),
    (["modes", "--design", "{d}/nested.toml"], ["nested too deeply"]),
    (["modes", "--design", "{d}/bigint.toml"], ["arm.youngs_modulus", "too large", "Pa"]),
    (["modes", "--design", "{d}/bigint_modes.toml"], ["too long to read"]),
    (["modes", "--design", "/dev/zero"], ["binary"]),
    (["modes", "--design", "{d}/a_folder"], ["--design", "cannot read"]),
    (["modes", "--design", "{d}/no_such_file.toml"], ["--design", "cannot read"]),
    (["modes", "--design", "{d}/empty.toml"], ["[arm] is missing"]),
    (["modes", "--design", "{d}/not_toml.toml"], ["not valid TOML"]),
    (["modes", "--design", "{d}/array_value.toml"], ["arm.length", "wrong type"]),
    (["modes", "--design", "{d}/string_value.toml"], ["arm.density", "wrong type"]),
    (["modes", "--design", "{d}/table_value.toml"], ["arm.tip_mass", "wrong type"]),
    (["modes", "--design", "{d}/bool_value.toml"], ["arm.tip_mass", "wrong type"]),
    (["modes", "--design", "{d}/unknown_key.toml"], ["arm.colour", "not a design key"]),
    (["modes", "--design", "{d}/unknown_section.toml"], ["[gearbox]"]),
    (["modes", "--design", "{d}/missing_key.toml"], ["motor.rotor_inertia", "missing"]),
    (["modes", "--design", "{d}/nan.toml"], ["arm.youngs_modulus", "not finite"]),
    (["modes", "--design", "{d}/inf.toml"], ["arm.youngs_modulus", "not finite"]),
    (["modes", "--design", "{d}/gpa.toml"], ["arm.youngs_modulus", "GPa"]),
    (["modes", "--design", "{d}/mm.toml"], ["arm.length", "millimetres"]),
    (["modes", "--design", "{d}/float_poles.toml"], ["motor.pole_pairs", "not an integer"]),
    (["modes", "--design", "{d}/p3.toml"], ["motor.rated_speed_rpm", "synchronous"]),
    (["modes", "--design", "{d}/lead_missing.toml"], ["screw.lead", "missing"]),
    # physically degenerate designs that pass the per-key ranges
    (_move("--design", "{d}/thin300.toml"), ["arm.thickness", "underflows"]),
    (_move("--design", "{d}/thin9.toml"), ["arm.thickness", "first mode", "Hz"]),
    (_move("--design", "{d}/tiny200.toml"), ["arm.width", "arm.thickness", "underflows"]),
    (_move("--design", "{d}/hair_slip.toml"), ["motor.rated_speed_rpm", "synchronous"]),
    (_move("--design", "{d}/grams.toml"), ["slider.mass", "grams"]),
    (_move("--design", "{d}/stall.toml"), ["slider.friction", "breakdown torque"]),
    (_move("--set", "arm.thickness=1e-9", "--set", "arm.tip_mass=0"), ["arm.thickness",
                                                                       "first mode"]),
    (_move("--plant-set", "arm.thickness=1e-300"), ["arm.thickness"]),
    (_move("--load-torque", "1e6"), ["load_torque", "breakdown torque"]),
    (_move("--load-torque", "-30"), ["load_torque", "breakdown torque"]),
    (["modes", "--set", "arm.length=1.19e-235"], ["arm.length", "underflows"]),  # hypothesis
    (["modes", "--set", "arm.tip_mass=nan"], ["arm.tip_mass", "not finite"]),
    (["modes", "--set", "arm.tip_mass=200"], ["arm.tip_mass", "grams"]),
    (["modes", "--set", "arm"], ["--set", "section.key=value"]),
    (["modes", "--modes", "100"], ["model.modes", "[1, 30]"]),
    (["modes", "--modes", "-1"], ["model.modes", "[1, 30]"]),
    # moves that cannot be run
    (_move("--distance", "5"), ["distance", "screw.length", "0.8 m"]),
    (_move("--distance=-1e300"), ["distance", "stroke"]),
    (_move("--distance", "0"), ["distance", "non-zero"]),
    (_move("--distance", "nan"), ["--distance", "not finite"]),
    (_move("--vmax", "inf"), ["--vmax", "not finite"]),
    (_move("--amax", "-2"), ["--amax", "outside"]),
    (_move("--jmax", "0"), ["--jmax", "outside"]),
    (_move("--ts", "1e-7"), ["dt", "0.0005"]),
    (_move("--ts", "5"), ["dt", "0.1"]),
    (_move("--duration", "1e7"), ["--duration", "--ts", "shorten --duration"]),
    (_move("--duration", "-1"), ["--duration", "outside"]),
    (_move("--seed", "-1"), ["--seed", "outside"]),
    (_move("--tip-tol", "0"), ["--tip-tol", "outside"]),
    (_move("--tip-bound", "nan"), ["--tip-bound", "not finite"]),
    (_move("--payload-change", "0.15"), ["--payload-change", "T:MASS"]),
    (_move("--payload-change", "0:-1"), ["--payload-change mass", "outside"]),
    (_move("--delay", "-1"), ["--delay", "outside"]),
    (["move", "--controller", "mpc-bank", "--model-bank", "0.1,x"], ["--model-bank"]),
    (["move", "--controller", "mpc-bank", "--model-bank", "0,inf"], ["--model-bank", "not finite"]),
    (["move", "--controller", "mpc-bank", "--model-bank=-0.1,0.1"], ["model_bank", "hold 0"]),
    (_move("--profile", "sine"), ["--profile", "invalid choice"]),
    (["move", "--controller", "zz"], ["--controller", "invalid choice"]),
    (["move"], ["--controller"]),
    (["launch"], ["invalid choice"]),
    # output paths that cannot be written, checked before any work
    (_move("--csv", "{d}/a_folder"), ["--csv", "is a folder"]),
    (_move("--csv="), ["--csv", "empty file name"]),
    (_move("--plot="), ["--plot", "empty file name"]),
    (_move("--plot", "{tmp}/no/such/folder/run.png"), ["--plot", "does not exist"]),
    (_move("--csv", "/proc/run.csv"), ["--csv", "cannot write"]),  # a read-only place
    (["report", "--out", "/proc/mdfms"], ["--out", "cannot make the folder"]),
    (["report", "--out", "{d}/empty.toml"], ["--out", "is a file"]),
    (["report", "--out="], ["--out", "empty folder name"]),
    (["report", "--workers", "0"], ["--workers", "outside"]),
    (["paper", "--out", "/proc"], ["--out", "cannot write"]),
    (["bode", "--out", "/proc/mdfms"], ["--out", "cannot make the folder"]),
    (_sweep("--param", "arm.tip_mass=0.01:0.1:2", out="{d}/a_folder"), ["--out", "is a folder"]),
    (_sweep("--param", "arm.tip_mass=0.01:0.1:2", out=""), ["--out", "empty file name"]),
    (_sweep("--param", "arm.tip_mass=0.01:0.1:2", out="/proc/s"), ["--out", "cannot write"]),
    # sweep options that cannot mean anything
    (_sweep("--param", "arm.tip_mass=0.01:0.1:3", "--scheduler", "notanaddress"),
     ["--scheduler", "host:port"]),
    (_sweep("--param", "arm.tip_mass=0.01:0.1:3", "--scheduler", "tcp://host:99999"),
     ["--scheduler", "65535"]),
    (_sweep("--param", "arm.tip_mass=0.01:0.1:100000000000"), ["COUNT", "100000"]),
    (_sweep("--param", "arm.tip_mass=0.01:0.1:1000", "--param", "arm.length=0.5:0.9:1000"),
     ["grid", "points"]),
    (_sweep("--param", "arm.tip_mass=0.01:0.1"), ["no COUNT", "--samples"]),
    (_sweep("--param", "arm.tip_mass=0.01:0.1:2", "--param", "arm.tip_mass=0.02:0.1:2"),
     ["arm.tip_mass", "twice"]),
    (_sweep("--param", "model.modes=2:6:2"), ["model.modes", "no effect"]),
    (_sweep("--param", "model.torque_law=1:2:2"), ["model.torque_law", "no effect"]),
    (_sweep("--param", "arm.tip_mass=-1:0.1:3"), ["arm.tip_mass", "outside"]),
    (_sweep("--param", "arm.tip_mass=0.01:nan:3"), ["--param", "finite"]),
    (_sweep("--param", "arm.tip_mass=0.01:0.1:2", "--samples", "1000000000"),
     ["--samples", "outside"]),
    (_sweep("--param", "arm.tip_mass=0.01:0.1", "--samples", "4", "--seed", "-2"),
     ["--seed", "outside"]),
    (_sweep("--param", "arm.tip_mass=0.01:0.1:2", "--workers", "100000"),
     ["--workers", "outside"]),
    (_sweep("--param", "arm.tip_mass=0.01:0.1:2", "--metric", "speed"), ["--metric",
                                                                         "invalid choice"]),
    (_sweep(), ["--param"]),
    # records that cannot be read, or are not a rig's record
    (_identify("binary.csv"), ["binary"]),
    (_identify("latin1.csv"), ["not UTF-8"]),
    (_identify("quoted.csv"), ["line 2", "quote"]),
    (_identify("big_field.csv"), ["not a record's CSV", "field"]),
    (["identify", "--data", "/dev/zero"], ["binary"]),
    (_identify("a_folder"), ["--data", "cannot read"]),
    (_identify("no_such.csv"), ["--data", "cannot read"]),
    (_identify("empty.csv"), ["no header line"]),
    (_identify("header_only.csv"), ["no data rows"]),
    (_identify("few_values.csv"), ["line 5 has 2 values", "the header 4"]),
    (_identify("no_position.csv"), ["slider_pos_m"]),
    (_identify("no_output.csv"), ["root_strain", "tip_accel_m_s2"]),
    (_identify("nan_value.csv"), ["root_strain", "not finite", "sample 50"]),
    (_identify("inf_value.csv"), ["slider_pos_m", "not finite"]),
    (_identify("text_value.csv"), ["not a number"]),
    (_identify("backwards_time.csv"), ["t_s", "not increasing"]),
    (_identify("uneven_time.csv"), ["t_s", "not uniform"]),
    (_identify("slow_rate.csv"), ["50 Hz", "200"]),
    (_identify("fast_rate.csv"), ["50000 Hz", "10000"]),
    (_identify("short.csv"), ["long", "at least one first-mode period"]),
    (_identify("quarter_period.csv"), ["shorter than one first-mode period"]),
    # records that tell nothing about the arm: refused, never a calibration
    (_identify("zero_strain.csv"), ["root_strain is constant"]),
    (_identify("constant_strain.csv"), ["root_strain is constant"]),
    (_identify("microstrain.csv"), ["microstrain"]),
    (_identify("millistrain.csv"), ["millistrain"]),
    (_identify("tiny_strain.csv"), ["1e-30 times", "gauge's range"]),
    (_identify("still_slider.csv"), ["slider did not move"]),
    (_identify("zero_slider.csv"), ["slider did not move"]),
    (_identify("noise_strain.csv"), ["noise"]),
    (_identify("stiff_rig.csv"), ["another rig"]),
    # identify's own options and outputs
    (_identify("good.csv", "--out", "{d}/good.csv"), ["--out", "overwrite", "--data"]),
    (_identify("good.csv", "--free", "arm.colour"), ["--free arm.colour", "cannot be identified"]),
    (_identify("good.csv", "--free", "arm.tip_mass", "arm.tip_mass"), ["--free", "twice"]),
    (_identify("good.csv", "--free", "slider.friction"), ["--free", "arm's parameters"]),
    (_identify("good.csv", "--out", "{d}/a_folder"), ["--out", "is a folder"]),
    (_identify("good.csv", "--report", "/proc/mdfms"), ["--report", "cannot make the folder"]),
    (_identify("good.csv", "--report", "{d}/empty.toml"), ["--report", "is a file"]),
    # options a controller does not use: refused, not silently ignored
    (_move("--horizon", "0.5"), ["--horizon", "no effect", "zv", "the MPCs"]),
    (_move("--payload-bank", "0.1"), ["--payload-bank", "no effect", "MPC bank"]),
    (_move("--model-bank", "0"), ["--model-bank", "no effect"]),
    (_move("--roll-off", "5"), ["--roll-off", "no effect", "feedback"]),
    (_move("--tip-bound", "0.01"), ["--tip-bound", "no effect", "planners"]),
    (_move("--band", "0.2"), ["--band", "no effect", "robust-plan"]),
    (_move("--latency", "wall"), ["--latency", "no effect", "re-planner"]),
    (["move", "--controller", "lqg", "--tip-tol", "1e-4"], ["--tip-tol", "no effect", "EI"]),
    (["move", "--controller", "mpc-bank", "--band", "0.2"], ["--band", "no effect"]),
    (["move", "--controller", "mpc", "--model-bank", "0"], ["--model-bank", "no effect"]),
    (_move("--set", "model.modes=3"), ["--set model.modes", "no effect on a move"]),
    (_move("--plant-set", "model.torque_law=vf"), ["--plant-set model.torque_law",
                                                   "no effect"]),
    (_move("--set", "model.coupling=one-way"), ["model.coupling", "no effect"]),
    # option values a controller cannot take
    (["move", "--controller", "mpc-bank", "--horizon", "0.01"],
     ["mpc_horizon = 0.01 s", "2 samples", "--horizon"]),
    (["move", "--controller", "mpc-bank", "--horizon", "5"], ["1000 samples", "allowed 5 to 400"]),
    (["move", "--controller", "mpc-bank", "--horizon", "-1"], ["--horizon", "outside"]),
    (["move", "--controller", "lqg", "--roll-off", "150"], ["strain_roll_off", "Nyquist"]),
    (["move", "--controller", "lqg", "--roll-off", "-5"], ["--roll-off", "outside"]),
    (["move", "--controller", "robust-plan", "--band", "0.9"], ["--band", "outside"]),
    (["move", "--controller", "mpc-plan", "--tip-bound", "nan"], ["--tip-bound", "not finite"]),
    (["move", "--controller", "mpc-plan", "--tip-bound", "0"], ["--tip-bound", "outside"]),
    (["move", "--controller", "mpc-bank", "--payload-bank", "0.1,-3"],
     ["--payload-bank entry", "outside"]),
    (_move("--payload-change", "0:50"), ["--payload-change mass", "arm.tip_mass"]),
    (_move("--payload-change", "x:0.1"), ["--payload-change", "T:MASS"]),
    (_move("--ts", "0"), ["--ts", "outside"]),
    # outputs that would lose one another, or land on an input
    (_move("--csv", "{tmp}/run.txt", "--record", "{tmp}/run.txt"),
     ["--csv and --record", "same file"]),
    (_move("--csv", "{tmp}/run.png", "--plot", "{tmp}/run.png"), ["--csv and --plot"]),
    (["excite", "--out", "{tmp}/t.csv", "--record", "{tmp}/t.csv"],
     ["--out and --record", "same file"]),
    # exports: the move's options, checked the same, and their folder
    (_export("zv", "csv", "--horizon", "0.5"), ["--horizon", "no effect"]),
    (_export("lqg", "c", "--model-bank", "0"), ["--model-bank", "no effect"]),
    (["move", "--controller", "lqg", "--solver", "osqp"], ["--solver", "no effect"]),
    (["move", "--controller", "mpc", "--lqg-reference", "plan"], ["--lqg-reference",
                                                                   "no effect"]),
    (_export("zv", "csv", "--float32"), ["--float32", "--format c"]),
    (_export("mpc-bank", "c", "--float32"), ["--float32", "DAQP", "--solver osqp"]),
    (_export("mpc-bank", "c", "--horizon", "5"), ["1000 samples", "400"]),
    (_export("mpc-bank", "c", "--horizon", "0.01"), ["mpc_horizon", "--horizon"]),
    (_export("zv", "csv", "--set", "model.modes=2"), ["model.modes", "no effect"]),
    (_export("zv", "csv", "--delay", "-1"), ["--delay", "outside"]),
    (_export("zv", "c"), ["command table", "csv or json"]),
    (_export("lqg", "csv"), ["feedback controller", "json or c"]),
    (_export("mpc-replan", "json"), ["plans on line"]),
    (_export("zv", "csv", out="{d}/a_folder"), ["--out", "not an mdfms-ctrl export",
                                                  "notes.txt"]),
    (_export("zv", "csv", out="{d}/empty.toml"), ["--out", "is a file"]),
    (_export("zv", "csv", out="/proc/mdfms"), ["--out", "cannot make the folder"]),
    (_export("zv", "csv", "--distance", "5"), ["distance", "screw.length"]),
    (_export("zv", "csv", "--vmax", "0"), ["--vmax", "outside"]),
    (["report", "--out", "{tmp}/new/report", "--workers", "0"], ["--workers", "outside"]),
    # a cycle's payload ranges
    (["cycle", "--controller", "zv", "--waypoints", "0,0.2", "--payloads", "0.3-0.1"],
     ["payloads[0]", "0.3-0.1 kg", "below its high"]),
    (["cycle", "--controller", "zv", "--waypoints", "0,0.2", "--payloads", "0.1-"],
     ["--payloads", "'0.1-'", "LOW-HIGH"]),
    (["cycle", "--controller", "zv", "--waypoints", "0,0.2", "--payloads", "0-5"],
     ["payload range 0-5 kg", "0.6", "narrow the range"]),
]


def _fill(argv: list[str], files: Path, tmp: Path) -> list[str]:
    return [a.replace("{d}", str(files)).replace("{tmp}", str(tmp)) for a in argv]


@pytest.mark.parametrize(("argv", "fragments"), CLI_CASES,
                         ids=[" ".join(a)[:60] for a, _ in CLI_CASES])
def test_cli_refuses_with_one_line_naming_the_key(argv, fragments, files, tmp_path, capsys,
                                                  monkeypatch):
    import mdfms_ctrl.control.controllers as controllers
    import mdfms_ctrl.studies.sweep as sweep

    def no_work(*args, **kwargs):
        raise AssertionError("the work began before its input was checked")

    monkeypatch.setattr(sweep, "run_sweep", no_work)
    monkeypatch.setattr(controllers, "make_controller", no_work)
    before = {p: p.read_bytes() for p in files.rglob("*") if p.is_file()}
    status = main(_fill(argv, files, tmp_path))
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert status == 2, captured.err
    assert len(lines) == 1, captured.err
    assert lines[0].startswith("mdfms-ctrl") and "error:" in lines[0]
    assert "Traceback" not in captured.err and captured.out == ""
    for fragment in fragments:
        assert fragment in lines[0], lines[0]
    assert not list(tmp_path.iterdir())  # nothing written, no folder made
    assert {p: p.read_bytes() for p in files.rglob("*") if p.is_file()} == before  # or changed


def test_a_design_file_with_a_byte_order_mark_is_accepted(files, capsys):
    assert main(["modes", "--design", str(files / "bom.toml"), "--json"]) == 0


def test_numpy_scalars_are_numbers_wherever_a_number_is(seed):
    design = seed.replace(**{"arm.tip_mass": np.float64(0.02), "motor.pole_pairs": np.int64(2)})
    model = mc.build_model(design, modes=np.int64(3))
    mc.linear_model(model, supply_freq=np.float32(10.0), dt=np.float64(0.01))
    spec = mc.MoveSpec(distance=np.float64(0.2), dt=np.float64(0.01), design_modes=np.int64(2))
    mc.trapezoidal_move(np.float64(0.2), np.float32(0.15), np.int64(2))
    mc.Sensors(seed=np.int64(3), encoder_counts=np.int32(1024))
    MPCSettings(horizon_samples=np.int64(20))
    assert spec.distance == 0.2 and isinstance(spec.distance, float)


@pytest.fixture(scope="module")
def zv(seed):
    return mc.make_controller("zv", seed, mc.MoveSpec())


LIMITS = dict(max_frequency=100.0, max_rate=500.0, stroke=0.8, tip_bound=0.01, slip_limit=10.0)
_MOVE = mc.trapezoidal_move(0.2, 0.15, 2.0)

#: (name, call, fragment of the message)
API_CASES = [
    ("load_design path not a name", lambda d, m, zv: mc.load_design(123), "not a file name"),
    ("load_design overrides not text", lambda d, m, zv: mc.load_design(None, [5]), "overrides"),
    ("load_design override nan", lambda d, m, zv: mc.load_design(None, ["arm.length=nan"]),
     "arm.length"),
    ("build_model not a design", lambda d, m, zv: mc.build_model("seed"), "not a Design"),
    ("build_model modes float", lambda d, m, zv: mc.build_model(d, modes=2.5), "model.modes"),
    ("build_model modes nan", lambda d, m, zv: mc.build_model(d, modes=math.nan), "model.modes"),
    ("build_model coupling type", lambda d, m, zv: mc.build_model(d, coupling=3),
     "model.coupling"),
    ("linear_model not a model", lambda d, m, zv: mc.linear_model("m"), "not a CoupledModel"),
    ("linear_model supply nan", lambda d, m, zv: mc.linear_model(m, supply_freq=math.nan),
     "supply_freq"),
    ("linear_model dt inf", lambda d, m, zv: mc.linear_model(m, dt=math.inf), "dt"),
    ("linear_model dt text", lambda d, m, zv: mc.linear_model(m, dt="0.1"), "dt"),
    ("Sensors noise nan", lambda d, m, zv: mc.Sensors(strain_noise=math.nan), "strain_noise"),
    ("Sensors counts 0", lambda d, m, zv: mc.Sensors(encoder_counts=0), "encoder_counts"),
    ("Sensors counts float", lambda d, m, zv: mc.Sensors(encoder_counts=4096.0),
     "encoder_counts"),
    ("Sensors seed negative", lambda d, m, zv: mc.Sensors(seed=-1), "seed"),
    ("run_closed_loop target nan", lambda d, m, zv: run_closed_loop(
        m, zv.controller, target=math.nan, duration=1.0), "target"),
    ("run_closed_loop max_step 0", lambda d, m, zv: run_closed_loop(
        m, zv.controller, target=0.2, duration=1.0, max_step=0.0), "max_step"),
    ("run_closed_loop max_step nan", lambda d, m, zv: run_closed_loop(
        m, zv.controller, target=0.2, duration=1.0, max_step=math.nan), "max_step"),
    ("run_closed_loop gigabytes", lambda d, m, zv: run_closed_loop(
        m, zv.controller, target=0.2, duration=1e9), "integration steps"),
    ("run_closed_loop load nan", lambda d, m, zv: run_closed_loop(
        m, zv.controller, target=0.2, duration=1.0, load_torque=math.nan), "load_torque"),
    ("run_closed_loop load callable nan", lambda d, m, zv: run_closed_loop(
        m, zv.controller, target=0.2, duration=1.0, load_torque=lambda t: math.nan),
     "load_torque(t)"),
    ("simulate_move load nan", lambda d, m, zv: mc.simulate_move(
        zv, d, mc.MoveSpec(), load_torque=math.nan), "load_torque"),
    ("simulate_move load stalls", lambda d, m, zv: mc.simulate_move(
        zv, d, mc.MoveSpec(), load_torque=100.0), "breakdown"),
    ("simulate_move load callable nan", lambda d, m, zv: mc.simulate_move(
        zv, d, mc.MoveSpec(), load_torque=lambda t: math.nan if t > 0.5 else 0.0),
     "load_torque(t)"),
    ("simulate_move load callable stalls", lambda d, m, zv: mc.simulate_move(
        zv, d, mc.MoveSpec(), load_torque=lambda t: 50.0 * t), "stalls"),
    ("MPCSettings nan", lambda d, m, zv: MPCSettings(soft_penalty=math.nan), "soft_penalty"),
    ("MPCSettings max_iter 0", lambda d, m, zv: MPCSettings(max_iter=0), "max_iter"),
    ("MPCSettings float horizon", lambda d, m, zv: MPCSettings(horizon_samples=10.5), "horizon"),
    ("MPCSettings polish text", lambda d, m, zv: MPCSettings(polish="yes"), "polish"),
    ("MPCLimits negative stroke", lambda d, m, zv: MPCLimits(**{**LIMITS, "stroke": -1.0}),
     "stroke"),
    ("MPCLimits nan", lambda d, m, zv: MPCLimits(**{**LIMITS, "tip_bound": math.nan}),
     "tip_bound"),
    ("MPCLimits direction", lambda d, m, zv: MPCLimits(**LIMITS, direction=0), "direction"),
    ("trapezoidal_move too long", lambda d, m, zv: mc.trapezoidal_move(1e300, 0.1, 1.0),
     "at most 3600 s"),
    ("trapezoidal_move v_max text", lambda d, m, zv: mc.trapezoidal_move(0.2, "fast", 1.0),
     "v_max"),
    ("s_curve_move j_max nan", lambda d, m, zv: mc.s_curve_move(0.2, 0.1, 1.0, math.nan),
     "j_max"),
    ("frequency_command negative samples", lambda d, m, zv: mc.frequency_command(
        m, _MOVE, 0.01, -5), "samples"),
    ("frequency_command gigabytes", lambda d, m, zv: mc.frequency_command(
        m, _MOVE, 0.01, 10**9), "samples"),
    ("frequency_command float samples", lambda d, m, zv: mc.frequency_command(
        m, _MOVE, 0.01, 100.0), "samples"),
    ("shaper hours long", lambda d, m, zv: mc.single_mode_shaper("zv", 1e-9), "at most 3600 s"),
    ("shaper frequency nan", lambda d, m, zv: mc.single_mode_shaper("zv", math.nan),
     "mode frequency"),
    ("shaper damping 1.5", lambda d, m, zv: mc.single_mode_shaper("zv", 3.0, 1.5), "damping"),
    ("shaper tolerance nan", lambda d, m, zv: mc.design_shaper("ei", [(3.0, 0.01)],
                                                               tolerance=math.nan), "tolerance"),
    ("shaper dt nan", lambda d, m, zv: mc.design_shaper("zv", [(3.0, 0.01)], dt=math.nan), "dt"),
    ("shape_move too long", lambda d, m, zv: mc.shape_move(
        mc.trapezoidal_move(1000.0, 0.3, 1.0), mc.single_mode_shaper("zvd", 0.001)),
     "at most 3600 s"),
    ("residual_vibration nan", lambda d, m, zv: mc.residual_vibration(
        mc.single_mode_shaper("zv", 3.0), math.nan), "freq_hz"),
    ("MoveSpec distance nan", lambda d, m, zv: mc.MoveSpec(distance=math.nan), "distance"),
    ("MoveSpec distance text", lambda d, m, zv: mc.MoveSpec(distance="a"), "distance"),
    ("MoveSpec float modes", lambda d, m, zv: mc.MoveSpec(design_modes=2.0), "design_modes"),
    ("MoveSpec bank text", lambda d, m, zv: mc.MoveSpec(model_bank=("0",)), "model_bank"),
    ("make_controller not a design", lambda d, m, zv: mc.make_controller(
        "zv", "seed", mc.MoveSpec()), "Design"),
    ("make_controller beyond stroke", lambda d, m, zv: mc.make_controller(
        "zv", d, mc.MoveSpec(distance=2.0)), "screw.length"),
    ("scale_first_mode nan", lambda d, m, zv: mc.scale_first_mode(d, math.nan),
     "frequency error"),
    ("FeedforwardController nan", lambda d, m, zv: FeedforwardController([1.0, math.nan], 0.01),
     "feedforward command[1]"),
    ("FeedforwardController dt 0", lambda d, m, zv: FeedforwardController([1.0], 0.0), "dt"),
    ("settling_band limit nan", lambda d, m, zv: mc.settling_band(zv, d, mc.MoveSpec(),
                                                                  limit=math.nan), "limit"),
    ("operating_point nan", lambda d, m, zv: mc.operating_point(m, math.nan), "supply_freq"),
    ("design_lqg dt nan", lambda d, m, zv: mc.design_lqg(m, math.nan), "dt"),
    ("LQGWeights nan", lambda d, m, zv: mc.LQGWeights(command=math.nan), "command"),
    ("exact_frequencies_hz 0 modes", lambda d, m, zv: mc.exact_frequencies_hz(d.arm, 0), "modes"),
    ("simulate nan time", lambda d, m, zv: mc.simulate(m, np.array([0.0, math.nan]), 10.0), "t"),
]


@pytest.mark.parametrize(("name", "call", "fragment"), API_CASES, ids=[c[0] for c in API_CASES])
def test_api_raises_parameter_error_naming_the_argument(seed, zv, name, call, fragment):
    model = mc.build_model(seed)
    with pytest.raises(mc.ParameterError) as info:
        call(seed, model, zv)
    message = str(info.value)
    assert fragment in message
    assert "\n" not in message


def test_the_catalogue_covers_sixty_inputs_and_sixty_more():
    assert len(CLI_CASES) + len(API_CASES) >= 200 and len(CLI_CASES) >= 140


def test_console_entry_refuses_in_seconds_without_traceback(files):
    # the installed entry point, as a user runs it: exit 2, one line, quickly (the design is
    # refused before any model is built)
    for argv in (["move", "--controller", "mpc-bank", "--design", str(files / "thin9.toml")],
                 ["sweep", "--controller", "mpc-bank", "--param", "model.modes=1:6:6", "--out", "x"]):
        proc = subprocess.run([sys.executable, "-m", "mdfms_ctrl", *argv], capture_output=True,
                              text=True, timeout=60, check=False)
        assert proc.returncode == 2
        assert len(proc.stderr.strip().splitlines()) == 1 and "Traceback" not in proc.stderr
        assert re.match(r"mdfms-ctrl: error: ", proc.stderr)
