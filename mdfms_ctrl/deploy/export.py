"""Controllers leave the simulator: command tables for a drive, and the LQG as portable C.

docs/deploy.md says how each export maps onto a drive, a PLC or a microcontroller. What is exported:

- open-loop controllers (``unshaped``, every shaper, ``mpc-plan``): the command table ``t_s,
  supply_freq_hz`` at the controller's sample time, as CSV (a ``#`` header block) and JSON, with the
  design file's SHA-256 digest, the move, the drive's limits, the controller and the move and
  settling times expected on the design's nonlinear plant; shapers add their impulse sequence;
- ``lqg``: the discrete controller as JSON (the filter's and the regulator's matrices, the
  feedforward and the reference tables, the drive's limits) and as C99: ``mdfms_controller.h`` with
  ``mdfms_init``, ``mdfms_step`` and ``mdfms_status``, ``mdfms_controller.c`` (no heap, fixed-size
  static arrays, ``double`` or, with ``float32``, ``float``) and a ``CMakeLists.txt`` that builds a
  static and a shared library. The C step is :meth:`~mdfms_ctrl.control.lqg.LQGController.step` line for
  line: the filter (a non-finite sample is not used, ``mdfms_status`` counts them), the regulator,
  the drive's range and rate, the integrator held while clipped.

- ``mpc-bank`` (and ``mpc`` on a design that states no uncertainty, where it is the bank): every
  member of the adaptive bank (one for ``--model-bank 0``) as data tables in JSON:
  its filter, its plan and the plan's reference tables, its condensed QP (``P`` and ``A`` in CSC
  form, and the matrices that make ``q``, ``l``, ``u`` from the state at each sample), OSQP's
  settings, its limits; and the supervisor's settings and each member's strain predictor. Enough to
  rebuild the loop on a target with any QP solver (tests/test_export.py does, and solves it).

  As C (:mod:`mdfms_ctrl.deploy.codegen`): the loop of the member the bank starts with, around OSQP's
  generated embedded solver, beside ``mpc.json``.

- ``lqr`` feeds back the plant's full state, which the export API's encoder and gauge do not give:
  JSON only (its gains, projections and tables, for a simulator or an observer of one's own).
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..control.adaptive import AdaptiveMPC
from ..control.controllers import FullStateLQR, simulate_move
from ..control.lqg import LQGController, LQGDesign
from ..control.moves import FeedforwardController
from ..control.mpc import SOFT_KINDS, MPCController
from ..control.spec import ControllerSetup, MoveSpec
from ..errors import ParameterError
from ..model.parameters import Design, design_to_toml
from .c_source import c_array
from .codegen import ROLL_OFF_STEP, roll_off_tables, write_mpc_c

__all__ = ["EXPORT_FORMATS", "MANIFEST", "check_export_folder", "export_controller",
           "mpc_tables", "refusal"]

EXPORT_FORMATS = ("csv", "json", "c")


def _digest(design: Design) -> str:
    return hashlib.sha256(design_to_toml(design).encode()).hexdigest()


def _header(setup: ControllerSetup, design: Design, spec: MoveSpec) -> dict[str, Any]:
    result = simulate_move(setup, design, spec)
    return {"controller": setup.name, "design_sha256": _digest(design),
            "move": {"distance_m": spec.distance, "v_max_m_s": spec.v_max,
                     "a_max_m_s2": spec.a_max, "profile": spec.profile},
            "sample_time_s": spec.dt,
            "limits": {"max_frequency_hz": design.drive.max_frequency,
                       "max_frequency_rate_hz_s": design.drive.max_frequency_rate},
            "expected_move_time_s": result.metrics.move_time,
            "expected_settling_time_s": result.metrics.settling_time}


def export_controller(setup: ControllerSetup, design: Design, spec: MoveSpec, *, fmt: str,
                      out_dir: str | Path, float32: bool = False) -> list[Path]:
    """Write the controller ``setup`` (made from ``design`` and ``spec``) in format ``fmt``
    (``csv``, ``json`` or ``c``) into ``out_dir``; returns the files written (and lists them in
    :data:`MANIFEST` beside them). The folder must be empty or hold an earlier export, whose files
    this one replaces (:func:`check_export_folder`).

    Raises
    ------
    ParameterError
        For a format that does not fit the controller (a command table has no C; the LQG has no
        CSV), ``lqr`` and ``mpc-bank``; for ``mpc-replan`` and ``mpc`` on a design that states an
        uncertain arm (which re-plans on line).
    """
    # the spec the controller was made from, every default taken (a setup made by hand has none)
    spec = setup.spec if setup.spec is not None else spec.for_controller(setup.name, design)
    reason = refusal(setup.name, fmt, design, spec.compute_delay)
    if reason:
        raise ParameterError(reason)
    lqg, full_state = setup.lqg, isinstance(setup.controller, FullStateLQR)
    written = (isinstance(setup.controller, LQGController | AdaptiveMPC | MPCController)
               and not full_state)  # the exports that write the prediction and the roll-off
    if lqg is not None and (lqg.delay or lqg.roll_off is not None) and not written:
        raise ParameterError(
            f"--controller {setup.name} was designed for a computation delay of "
            f"{lqg.delay} samples (compute_delay) and a strain roll-off of "
            f"{lqg.strain_roll_off} Hz (strain_roll_off): the exports write the prediction "
            "across the delay and the roll-off for the LQG and the MPC only; export this "
            "controller designed with compute_delay = 0 and strain_roll_off = 0 "
            "(docs/notes, note 14)")
    out = Path(out_dir)
    check_export_folder(out)
    header = _header(setup, design, spec)
    _remove_earlier_export(out)
    out.mkdir(parents=True, exist_ok=True)
    files = _write_export(setup, design, spec, header, out, fmt=fmt, float32=float32)
    manifest = {"controller": setup.name, "format": fmt, "design_sha256": header["design_sha256"],
                "files": [f.name for f in files]}
    (out / MANIFEST).write_text(json.dumps(manifest, indent=2))
    return files


def _write_export(setup: ControllerSetup, design: Design, spec: MoveSpec,
                  header: dict[str, Any], out: Path, *, fmt: str, float32: bool) -> list[Path]:
    """:func:`export_controller`'s files, written into ``out``."""
    controller = setup.controller
    if isinstance(controller, FeedforwardController):
        return [_write_table(setup, controller, header, out, fmt)]
    if isinstance(controller, FullStateLQR):
        path = out / "lqr.json"
        path.write_text(json.dumps({**header, **_lqr_data(controller, design, spec.plant_modes)},
                                   indent=2))
        return [path]
    if isinstance(controller, LQGController):
        data = _lqg_data(controller)
        if fmt == "json":
            path = out / "lqg.json"
            path.write_text(json.dumps({**header, **_listed(data)}, indent=2))
            return [path]
        return _write_c(data, header, out, float32=float32)
    if isinstance(controller, AdaptiveMPC | MPCController):
        path = out / "mpc.json"
        path.write_text(json.dumps({**header, **mpc_tables(controller)}, indent=2))
        if fmt == "json":
            return [path]
        # C: the loop of the member the bank starts with (the nominal model); the bank's other
        # members are in mpc.json (the supervisor is not in C yet)
        member = (controller.members[controller.nominal_index]
                  if isinstance(controller, AdaptiveMPC) else controller)
        return [*write_mpc_c(member, header, out, header_text=HEADER_TEXT,
                             cmake_text=CMAKE_TEXT, float32=float32), path]
    raise ParameterError(f"--controller {setup.name} cannot be exported")


MANIFEST = "mdfms-export.json"
"""The file every export writes beside its own, listing them: the next export into the folder
replaces exactly those."""


def check_export_folder(out: Path) -> None:
    """Refuse, before any work, a folder holding files that no earlier export wrote (an export
    replaces an earlier export's files, listed in its :data:`MANIFEST`, and nothing else)."""
    if not out.is_dir():
        return
    present = {p.name for p in out.iterdir()}
    earlier = set(_earlier_files(out))
    foreign = sorted(present - earlier - {MANIFEST})
    if foreign:
        shown = ", ".join(foreign[:4]) + (", ..." if len(foreign) > 4 else "")
        what = ("files that are not the earlier export's" if MANIFEST in present
                else "files that are not an mdfms-ctrl export")
        raise ParameterError(f"--out {out} holds {what} ({shown}): give an empty folder (an "
                             "export replaces only an earlier export's files)")


def _earlier_files(out: Path) -> list[str]:
    """The files the export in ``out`` wrote (its manifest's list; none without one)."""
    try:
        listed = json.loads((out / MANIFEST).read_text())["files"]
    except (OSError, ValueError, KeyError, TypeError):
        return []
    return [name for name in listed if isinstance(name, str) and "/" not in name
            and name not in ("", ".", "..")]


def _remove_earlier_export(out: Path) -> None:
    for name in _earlier_files(out):
        (out / name).unlink(missing_ok=True)
    (out / MANIFEST).unlink(missing_ok=True)


def mpc_tables(controller: AdaptiveMPC | MPCController) -> dict[str, Any]:
    """The MPC (a single one, or the adaptive bank) as JSON-ready data tables.

    Per member (``members[]``): ``first_mode_error``; the filter ``estimator`` (``a``, ``b``,
    ``c`` for slider position and root strain, the Kalman gain ``m``); the plan ``reference``
    (``feedforward`` Hz per sample, ``measured`` (2 x L: slider position m, root strain) and
    ``soft`` (3 x L: tip m, slider position m, slip rad/s), held at their last value past the end);
    the ``qp``: ``P`` (upper triangle) and ``A`` in CSC form (``data``, ``indices``, ``indptr``,
    ``shape``), the constant ``q``, and for each sample ``k`` from the estimate ``x`` (with the
    integrator appended) ``q[:N] = 2 linear_x x``, ``q[0] -= 2 rate_q du_prev``; rows
    ``box`` (``|u_ff + du| <= max_frequency``), ``rate`` (``|u_j - u_j-1| <= max_rate dt``),
    ``soft upper/lower`` (``soft_lower <= soft[kind, k + step] + soft_gx x + ... <= soft_upper``,
    with slacks), slacks ``>= 0``: docs/deploy.md, section 4. The adaptive bank adds its
    ``supervisor`` (window, threshold, strain scale) and each member's ``predictor`` (``a``,
    ``b``, ``c``: the reference model's root strain).
    """
    bank = controller if isinstance(controller, AdaptiveMPC) else None
    members = bank.members if bank else [controller]
    errors = bank.frequency_errors if bank else [0.0]
    out: dict[str, Any] = {"soft_kinds": list(SOFT_KINDS), "members": []}
    for i, (member, error) in enumerate(zip(members, errors, strict=True)):
        qp, ref = member.qp, member.reference
        qt = qp.tables
        box, rate, upper, lower = qt.rows
        table = {
            "first_mode_error": error,
            "dt": member.dt,
            "delay": member.delay,
            "estimator": _listed({**member.design.filter_matrices._asdict(),
                                  **_roll_off_data(member.design)}),
            "reference": {"feedforward": ref.feedforward.tolist(),
                          "measured": ref.measured.tolist(), "soft": ref.soft_table.tolist()},
            "limits": {"max_frequency_hz": member.limits.max_frequency,
                       "max_rate_hz_s": member.limits.max_rate},
            "qp": {"horizon": qp.n, "n_vars": qp.n_vars, "n_rows": qp.n_rows,
                   "P": _csc(qt.p), "A": _csc(qt.a), "q_constant": qt.q_constant.tolist(),
                   "linear_x": qt.linear_x.tolist(),
                   "rate_q": qp.settings.rate_weight * qp.cost_factor,
                   "rows": {"box": [box.start, box.stop], "rate": [rate.start, rate.stop],
                            "soft_upper": [upper.start, upper.stop],
                            "soft_lower": [lower.start, lower.stop],
                            "slacks": [lower.stop, qp.n_rows]},
                   "soft_gx": qt.soft_gx.tolist(), "soft_kind": qt.soft_kind.tolist(),
                   "soft_step": qt.soft_step.tolist(), "soft_lower": qt.soft_lower.tolist(),
                   "soft_upper": qt.soft_upper.tolist(),
                   "osqp": {k: getattr(qp.settings, k) for k in (
                       "eps_abs", "eps_rel", "max_iter", "rho_admm", "polish",
                       "check_termination", "scaling", "adaptive_rho_interval")}},
        }
        if bank:
            table["predictor"] = _listed(dict(zip("abc", bank.predictor(i), strict=True)))
        out["members"].append(table)
    if bank:
        st = bank.settings
        out["supervisor"] = {"window_s": st.window, "threshold": st.threshold,
                             "strain_scale": st.strain_scale,
                             "starts_with_member": bank.nominal_index}
    return out


def _csc(matrix: Any) -> dict[str, Any]:
    matrix = matrix.tocsc()
    return {"shape": list(matrix.shape), "data": matrix.data.tolist(),
            "indices": matrix.indices.tolist(), "indptr": matrix.indptr.tolist()}


def refusal(name: str, fmt: str, design: Design | None = None, delay: int = 0) -> str | None:
    """Why controller ``name`` (made from ``design`` for a computation delay of ``delay``
    samples) cannot be exported as ``fmt`` (one line), or ``None``."""
    if fmt not in EXPORT_FORMATS:
        return f"--format {fmt!r} is not one of " + ", ".join(EXPORT_FORMATS)
    if delay and name == "lqr":
        return (f"--controller {name} designed for a computation delay ({delay} samples) is not "
                "exported yet (the prediction across it is written for lqg and mpc only): export "
                "lqg, or this controller without --delay")
    if name == "mpc" and design is not None and design.model.first_mode_uncertainty:
        return ("--controller mpc re-plans on line for this design (its "
                f"model.first_mode_uncertainty = {design.model.first_mode_uncertainty:g}), which "
                "no table or C export holds yet: export mpc-bank, the adaptive bank, instead")
    if name == "mpc-replan":
        return ("--controller mpc-replan plans on line (an estimator and the planner's QP in the "
                "loop), which no table or C export holds yet: export mpc-bank (the adaptive "
                "bank) instead")
    if name == "lqr" and fmt != "json":
        return ("--controller lqr feeds back the plant's full state, which the export API's "
                "encoder and gauge do not give: export it as json (its gains and tables), or "
                "lqg, its output-feedback form, as c")
    if name in ("lqg", "mpc", "mpc-bank") and fmt == "csv":  # lqr: json only, above
        return f"--controller {name} is a feedback controller: export it as json" + (
            " or c" if name == "lqg" else "")
    if name not in ("lqg", "mpc", "mpc-bank", "lqr") and fmt == "c":
        return (f"--controller {name} is a command table: export it as csv or json (a drive or "
                "PLC replays it)")
    return None


def _write_table(setup: ControllerSetup, controller: FeedforwardController,
                 header: dict[str, Any], out: Path, fmt: str) -> Path:
    command = controller.command
    t = np.arange(len(command)) * controller.dt
    if setup.shaper is not None:
        header["shaper"] = {"name": setup.shaper.name,
                            "times_s": setup.shaper.times.tolist(),
                            "amplitudes": setup.shaper.amplitudes.tolist()}
    if fmt == "json":
        path = out / f"{setup.name}.json"
        path.write_text(json.dumps({**header, "t_s": t.tolist(),
                                    "supply_freq_hz": command.tolist()}, indent=2))
        return path
    path = out / f"{setup.name}.csv"
    lines = [f"# {key}: {json.dumps(value)}" for key, value in header.items()]
    lines.append("t_s,supply_freq_hz")
    lines += [f"{a:.6f},{b:.17g}" for a, b in zip(t, command, strict=True)]
    path.write_text("\n".join(lines) + "\n")
    return path


def _lqg_data(controller: LQGController) -> dict[str, NDArray | float | None]:
    """The LQG as data; with a computation delay, ``delay`` (samples, the commands in flight) and
    with a strain roll-off its matrices ``roll_off_a`` .. ``roll_off_d`` and ``raw_strain_row``
    (the model's unfiltered strain, fed to the roll-off through a sample that is not finite)."""
    design = controller.design
    n = design.plant.nstates
    kx, kz = design.regulator_gains
    est = design.filter_matrices
    data: dict[str, NDArray | float | None] = {
        "dt": controller.dt, **est._asdict(), "kx": kx, "kz": kz,
        "position_row": est.c[0], "feedforward": controller.feedforward,
        "reference": controller.reference, "max_frequency": controller.max_frequency,
        "max_rate": controller.max_rate, "states": float(n), "delay": float(design.delay)}
    return {**data, **_roll_off_data(design)}


def _roll_off_data(design: LQGDesign) -> dict[str, NDArray]:
    """A design's strain roll-off as data (none without): its matrices ``roll_off_a`` ..
    ``roll_off_d``, run on the strain's deviation before the filter's update, and
    ``raw_strain_row`` (the model's unfiltered strain, fed to it through a sample that is not
    finite)."""
    if design.roll_off is None:
        return {}
    data = {f"roll_off_{name}": matrix for name, matrix in zip("abcd", design.roll_off,
                                                                 strict=True)}
    return {**data, "raw_strain_row": design.raw_strain_row}


def _lqr_data(controller: FullStateLQR, design: Design, plant_modes: int) -> dict[str, Any]:
    """The full-state LQR as data: ``u = clip(u_ff[k] - kx x_dev - kz z)``, with ``x_dev =
    plant_projection x_plant - reference_projection reference_states[:, k]`` (the plant's state
    ``[y, w, eta_1..n, eta_1'..n']`` in the nominal design's modes, n = ``plant_modes``), ``z``
    the integral of ``position_row x_dev`` (held while the command is clipped), the drive's range,
    then its rate from the last command."""
    from ..model.plant import build_model, state_projection

    target = controller.design.model
    plant = build_model(design, modes=plant_modes, coupling=target.coupling,
                        torque_law=target.torque_law)
    reference = build_model(design, modes=(controller.reference_states.shape[0] - 2) // 2,
                            coupling=target.coupling, torque_law=target.torque_law)
    kx, kz = controller.design.regulator_gains
    return _listed({"dt": controller.dt, "kx": kx, "kz": kz,
                    "position_row": controller.design.filter_matrices.c[0],
                    "feedforward": controller.feedforward,
                    "reference_states": controller.reference_states,
                    "plant_modes": plant_modes,
                    "plant_projection": state_projection(plant, target),
                    "reference_projection": state_projection(reference, target),
                    "max_frequency": controller.max_frequency, "max_rate": controller.max_rate,
                    "state_input": "the plant's full state: a simulator's or an observer's; a "
                                   "rig measures the encoder and the gauge (export lqg)"})


def _listed(data: dict[str, Any]) -> dict[str, Any]:
    return {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in data.items()}


HEADER_TEXT = """/* mdfms_controller.h: a controller exported by mdfms-ctrl (docs/deploy.md).
 *
 *   void   mdfms_init(void);    reset to the start of the move (call once before it)
 *   double mdfms_step(double t_s, double slider_pos_m, double root_strain);
 *          one sample, every {dt_ms} ms: the encoder's slider position (m, from the start of the
 *          move, positive the move's way) and the root strain gauge's reading (the gauge's own
 *          sign and gain, as in the design); returns the supply-frequency command in Hz for this
 *          sample, already within the drive's range and rate. t_s is for the caller's logs.
 *   int    mdfms_status(void);  0 normally; > 0: sensor samples that were not finite and were
 *          not used since mdfms_init (the filter predicted through them).
 */
#ifndef MDFMS_CONTROLLER_H
#define MDFMS_CONTROLLER_H

void mdfms_init(void);
double mdfms_step(double t_s, double slider_pos_m, double root_strain);
int mdfms_status(void);

#endif
"""

CMAKE_TEXT = """cmake_minimum_required(VERSION 3.10)
project(mdfms_controller C)
set(CMAKE_C_STANDARD 99)
set(CMAKE_C_STANDARD_REQUIRED ON)
add_library(mdfms_controller_static STATIC mdfms_controller.c)
add_library(mdfms_controller SHARED mdfms_controller.c)
set_target_properties(mdfms_controller_static PROPERTIES OUTPUT_NAME mdfms_controller)
foreach(target mdfms_controller_static mdfms_controller)
  target_compile_options(${target} PRIVATE -Wall -Wextra -Werror)
  target_link_libraries(${target} m)
endforeach()
"""


def _write_c(data: dict[str, Any], header: dict[str, Any], out: Path, *, float32: bool
             ) -> list[Path]:
    """The LQG as C99: :meth:`~mdfms_ctrl.control.lqg.LQGController.step` line for line (the roll-off on
    the strain's deviation and the prediction across the commands in flight when the design has
    them)."""
    real = "float" if float32 else "double"
    n = int(data["states"])
    delay = int(data.get("delay") or 0)
    roll = data.get("roll_off_a") is not None
    nf = np.asarray(data["roll_off_a"]).shape[0] if roll else 0
    ff = np.asarray(data["feedforward"])
    ref = np.asarray(data["reference"])
    limit = data["max_frequency"]
    rate = data["max_rate"] * data["dt"]
    tables = [c_array(name, values, "real", nested=True) for name, values in (
        ("A", data["a"]), ("B", data["b"]), ("C", data["c"]), ("M", data["m"]),
        ("KX", data["kx"]), ("POS", data["position_row"]), ("FF", ff), ("REF", ref))]
    state = ["static real x[NX];", "static real z;", "static real u_prev;", "static long k;",
             "static int rejected;"]
    reset = ["    for (i = 0; i < NX; ++i) x[i] = 0;", "    z = 0; u_prev = 0; k = 0; rejected = 0;"]
    if roll:
        tables += roll_off_tables(tuple(np.asarray(data[f"roll_off_{m}"]) for m in "abcd"),
                                  np.asarray(data["raw_strain_row"]))
        state.append("static real f[NF]; /* the strain roll-off's state */")
        reset.append("    for (i = 0; i < NF; ++i) f[i] = 0;")
    if delay:
        state.append("static real flight[ND]; /* computed, not yet at the drive, oldest first */")
        reset.append("    for (i = 0; i < ND; ++i) flight[i] = 0;")
    roll_lines = ROLL_OFF_STEP.rstrip("\n").split("\n") if roll else []
    ahead_lines = ["    for (i = 0; i < NX; ++i) ahead[i] = post[i];", "    za = z; ka = k;"]
    if delay:
        ahead_lines += [
            "    /* the estimate carried across the commands in flight */",
            "    for (q = 0; q < ND; ++q) {", "        real p = 0, tmp[NX];",
            "        for (i = 0; i < NX; ++i) p += POS[i] * ahead[i];", "        za += DT * p;",
            "        for (i = 0; i < NX; ++i) {",
            "            real s = B[i] * (flight[q] - (ka < NFF ? FF[ka] : 0));",
            "            for (j = 0; j < NX; ++j) s += A[i][j] * ahead[j];",
            "            tmp[i] = s;", "        }",
            "        for (i = 0; i < NX; ++i) ahead[i] = tmp[i];", "        ++ka;", "    }"]
    applied_lines = ["    u_now = u;"] if not delay else [
        "    u_now = flight[0];", "    for (q = 0; q + 1 < ND; ++q) flight[q] = flight[q + 1];",
        "    flight[ND - 1] = u;"]
    lines = [f"/* mdfms_controller.c: the LQG exported by mdfms-ctrl for {header['controller']}, "
             f"design sha256 {header['design_sha256'][:16]}..., "
             f"{header['sample_time_s'] * 1e3:g} ms. Generated: edit the design, not this file. */",
             "#include <math.h>", '#include "mdfms_controller.h"', "",
             f"#define NX {n}", f"#define NFF {len(ff)}", f"#define NREF {ref.shape[1]}",
             *([f"#define NF {nf}"] if roll else []), *([f"#define ND {delay}"] if delay else []),
             f"typedef {real} real;", "",
             *tables,
             f"static const real KZ = {data['kz']:.17g};",
             f"static const real DT = {data['dt']:.17g};",
             f"static const real MAX_F = {limit if np.isfinite(limit) else 1e300:.17g};",
             f"static const real MAX_STEP = {rate if np.isfinite(rate) else 1e300:.17g};",
             "",
             *state, "",
             "void mdfms_init(void)", "{", "    int i;", *reset, "}", "",
             "int mdfms_status(void) { return rejected; }", "",
             "double mdfms_step(double t_s, double slider_pos_m, double root_strain)", "{",
             "    real post[NX], ahead[NX], inn[2], dev[2], correction, requested, u, u_now, lo, hi;",
             "    real za, u_ff;",
             "    long r = k < NREF ? k : NREF - 1, ka;",
             "    int i, j, ok = isfinite(slider_pos_m) && isfinite(root_strain);",
             *(["    int q;"] if delay else []),
             "    (void)t_s;",
             "    dev[0] = (real)slider_pos_m - REF[0][r];",
             "    dev[1] = (real)root_strain - REF[1][r];",
             *roll_lines,
             "    if (!ok) {",
             "        ++rejected;",
             "        for (i = 0; i < NX; ++i) post[i] = x[i];",
             "    } else {",
             "        for (j = 0; j < 2; ++j) {",
             "            inn[j] = dev[j];",
             "            for (i = 0; i < NX; ++i) inn[j] -= C[j][i] * x[i];",
             "        }",
             "        for (i = 0; i < NX; ++i)",
             "            post[i] = x[i] + M[i][0] * inn[0] + M[i][1] * inn[1];",
             "    }",
             *ahead_lines,
             "    u_ff = ka < NFF ? FF[ka] : 0;",
             "    correction = -KZ * za;",
             "    for (i = 0; i < NX; ++i) correction -= KX[i] * ahead[i];",
             "    requested = u_ff + correction;",
             "    /* as the drive will apply it: the rate from the last command, then the range */",
             "    lo = requested;",
             "    if (u_prev - MAX_STEP > lo) lo = u_prev - MAX_STEP;",
             "    if (-MAX_F > lo) lo = -MAX_F;",
             "    hi = u_prev + MAX_STEP < MAX_F ? u_prev + MAX_STEP : MAX_F;",
             "    u = lo < hi ? lo : hi;",
             "    if (u == requested) {",
             "        real p = 0;",
             "        for (i = 0; i < NX; ++i) p += POS[i] * post[i];",
             "        z += DT * p;",
             "    }",
             "    u_prev = u;",
             *applied_lines,
             "    for (i = 0; i < NX; ++i) {",
             "        real s = B[i] * (u_now - (k < NFF ? FF[k] : 0));",
             "        for (j = 0; j < NX; ++j) s += A[i][j] * post[j];",
             "        x[i] = s;",
             "    }",
             "    ++k;", "    return (double)u;", "}", ""]
    files = {"mdfms_controller.h": HEADER_TEXT.replace("{dt_ms}", f"{data['dt'] * 1e3:g}"),
             "mdfms_controller.c": "\n".join(lines), "CMakeLists.txt": CMAKE_TEXT}
    written = []
    for name, text in files.items():
        path = out / name
        path.write_text(text)
        written.append(path)
    (out / "controller.json").write_text(json.dumps({**header, **_listed(data)}, indent=2))
    written.append(out / "controller.json")
    return written
