"""The MPC as portable C: OSQP's generated embedded solver and the loop around it.

:func:`write_mpc_c` writes, into one folder, everything a real-time target compiles:

- ``mdfms_controller.h``, the export API every C export has (``mdfms_init``, ``mdfms_step``,
  ``mdfms_status``);
- ``mdfms_controller.c``: :meth:`~mdfms_ctrl.control.mpc.MPCController.step` line for line: the Kalman
  filter (a sample that is not finite is not used; with a strain roll-off the strain's deviation
  runs through it first, as :func:`~mdfms_ctrl.control.lqg.measurement_update` does), the condensed QP's
  vectors ``q``, ``l``, ``u`` from the estimate and the plan's tables, OSQP's update, warm start
  (the previous solution shifted by one sample) and solve, the plausibility check of a "solved"
  answer, the fallback (the previous solution's next correction), the drive's range and rate, the
  integrator; designed for a computation delay, the estimate carried across the commands in flight
  and the QP started at the sample the command reaches; fixed-size static arrays, no heap;
- OSQP's own sources and the generated workspace (``mdfms_workspace.c``), written by OSQP's
  ``codegen`` from the same solver set-up the Python controller uses, flattened into the folder so
  that ``cc -std=c99 -Wall -Wextra -Werror -O2 *.c -lm`` builds it. OSQP's code is unchanged but
  for a block of ``#pragma GCC diagnostic`` lines at the top of each of its ``.c`` files, which
  silences the five warnings its own code raises under ``-Wextra`` (so ``-Werror`` holds for ours);
- ``CMakeLists.txt`` (a static and a shared library).

The solver is generated in OSQP's embedded mode 2, which keeps the factorisation code that adapting
the step size ``rho`` needs: the C solver adapts it as the Python controller's does (by iteration
count). With the same set-up (the same ``q`` at set-up: OSQP's cost scaling depends on it), the
same warm starts and bounds clipped to ``OSQP_INFTY`` as OSQP's Python interface clips them, the two
take the same ADMM iterations and their commands agree to rounding (tests/test_export.py asks
1e-6 Hz).
"""

from __future__ import annotations

import re
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import osqp

from ..control.mpc import MAX_PLAUSIBLE_SLACK, MPCController
from ..errors import ParameterError
from .c_source import c_array
from .daqp_c import DAQP_PRELUDE, DAQP_SOLVER, daqp_tables, vendor_daqp

__all__ = ["OSQP_WARNINGS", "ROLL_OFF_STEP", "roll_off_tables", "write_mpc_c"]

OSQP_WARNINGS = ("-Wempty-body", "-Wmissing-field-initializers", "-Wparentheses",
                 "-Wunused-function", "-Wunused-parameter")
"""The warnings OSQP's generated sources raise under ``-Wall -Wextra`` (gcc 12), silenced in them."""

_PYTHON_BINDING_FILES = ("emosqp.c", "bindings.cpp", "setup.py", "Makefile", "CMakeLists.txt")


def roll_off_tables(roll_off: tuple[np.ndarray, ...], raw_strain_row: np.ndarray) -> list[str]:
    """The C tables :data:`ROLL_OFF_STEP` reads: the roll-off's matrices ``(a, b, c, d)``
    (:func:`~mdfms_ctrl.control.lqg.roll_off_filter`) as ``RO_A`` (flat, ``NF x NF``), ``RO_B``,
    ``RO_C``,
    ``RO_D`` and the model's unfiltered strain row ``RAW``; the file defines ``NF``, ``NX``."""
    a, b, c, d = roll_off
    return [c_array("RO_A", a, "real"), c_array("RO_B", b[:, 0], "real"),
            c_array("RO_C", c[0], "real"), f"static const real RO_D = {float(d[0, 0]):.17g};",
            c_array("RAW", raw_strain_row, "real")]


ROLL_OFF_STEP = """\
    /* the strain's deviation through the roll-off (fed the estimate's own strain through a
       sample that is not finite, which the filter then predicts through), as
       lqg.measurement_update: out = c f + d dev, then f = a f + b dev */
    if (!ok) {
        dev[1] = 0;
        for (j = 0; j < NX; ++j) dev[1] += RAW[j] * x[j];
    }
    {
        real filtered = 0, next[NF];
        for (i = 0; i < NF; ++i) filtered += RO_C[i] * f[i];
        filtered += RO_D * dev[1];
        for (i = 0; i < NF; ++i) {
            next[i] = 0;
            for (j = 0; j < NF; ++j) next[i] += RO_A[i * NF + j] * f[j];
            next[i] += RO_B[i] * dev[1];
        }
        for (i = 0; i < NF; ++i) f[i] = next[i];
        dev[1] = filtered;
    }
"""
"""One sample of the strain roll-off in C, shared by the LQG's and the MPC's exports: reads
``ok`` (the sample is finite), ``dev[1]`` (the strain's deviation), ``x`` (the estimate) and the
state ``f[NF]``; ``i``, ``j`` and ``real`` declared by the caller (:func:`roll_off_tables`)."""


def _vendor_osqp(member: MPCController, out: Path, *, float32: bool) -> None:
    """OSQP's ``codegen`` of ``member``'s QP, flattened into ``out`` with the pragma block."""
    qp = member.qp
    st = qp.settings
    # set up as the controller's own solver is (OSQP's cost scaling depends on q)
    solver = osqp.OSQP()
    tables = qp.tables
    solver.setup(tables.p, tables.q_setup, tables.a, -np.ones(qp.n_rows), np.ones(qp.n_rows),
                 verbose=False,
                 eps_abs=st.eps_abs, eps_rel=st.eps_rel, max_iter=st.max_iter, rho=st.rho_admm,
                 polishing=st.polish, check_termination=st.check_termination,
                 warm_starting=True, scaling=st.scaling, adaptive_rho=st.adaptive_rho,
                 adaptive_rho_interval=st.adaptive_rho_interval)
    with tempfile.TemporaryDirectory() as scratch:
        generated = Path(scratch) / "osqp"
        # embedded mode 2 ("matrices"): it has the refactorisation that adapting rho needs
        solver.codegen(str(generated), prefix="mdfms_", parameters="matrices",
                       force_rewrite=True, use_float=float32, compile=False)
        for path in sorted(generated.rglob("*")):
            if not path.is_file() or path.name in _PYTHON_BINDING_FILES:
                continue
            if (out / path.name).exists():
                raise ParameterError(f"OSQP's generated file {path.name} would overwrite one of "
                                     f"the export's in {out}")
            text = path.read_text()
            if path.suffix == ".c":
                pragmas = "".join(f'#pragma GCC diagnostic ignored "{w}"\n' for w in OSQP_WARNINGS)
                text = (f"/* OSQP {osqp.__version__}: generated by osqp.OSQP.codegen for "
                        "mdfms-ctrl, unchanged below these lines, which silence the warnings of "
                        "OSQP's own code under -Wextra (docs/deploy.md). */\n" + pragmas + text)
            # the generated tree includes by file name; flattened, quotes find the same folder
            text = re.sub(r'#include\s+<(osqp[^>]*|qdldl[^>]*)>', r'#include "\1"', text)
            (out / path.name).write_text(text)


def write_mpc_c(member: MPCController, header: dict[str, Any], out: Path, *,
                header_text: str, cmake_text: str, float32: bool = False) -> list[Path]:
    """Write the C export of one MPC (module docstring) into ``out``; returns the files written.

    Raises
    ------
    ParameterError
        For a full-state MPC, or one whose first QP had no solution.
    """
    qp, ref = member.qp, member.reference
    st = qp.settings
    if member.full_state:
        raise ParameterError("a full-state MPC cannot be exported: a rig measures no state")
    daqp = st.solver == "daqp"
    if daqp and float32:
        raise ParameterError("--float32 with the MPC on DAQP: the vendored DAQP is built in double "
                             "precision (export with --solver osqp for float)")
    out.mkdir(parents=True, exist_ok=True)
    before = {p.name for p in out.iterdir()}
    if daqp:
        vendor_daqp(out)
    else:
        _vendor_osqp(member, out, float32=float32)
    primed = member.primed_start
    if primed is None:
        raise ParameterError("the MPC's first QP had no solution: nothing to start the C from")
    real = "float" if float32 else "double"
    nx, big_n = qp.nx - 1, qp.n  # the filter's states; the QP's state adds the integrator
    qt = qp.tables
    box, rate, upper, lower = qt.rows
    a_csc = qt.a.tocsc()
    lim = member.limits
    length = len(ref.feedforward)
    est = member.design.filter_matrices
    tables = [
        c_array("FF", ref.feedforward, "real"), c_array("MEAS", ref.measured, "real"),
        c_array("SOFT", ref.soft_table, "real"),
        c_array("EST_A", est.a, "real"), c_array("EST_B", est.b, "real"),
        c_array("EST_C", est.c, "real"), c_array("EST_M", est.m, "real"),
        c_array("LIN_X", qt.linear_x, "real"), c_array("SOFT_GX", qt.soft_gx, "real"),
        c_array("SOFT_KIND", qt.soft_kind, "int"), c_array("SOFT_STEP", qt.soft_step, "int"),
        c_array("SOFT_LO", qt.soft_lower, "real"), c_array("SOFT_HI", qt.soft_upper, "real"),
        c_array("Q_CONST", qt.q_constant, "real"),
        c_array("PRIMED_X", primed[0], "real"),
        c_array("A_DATA", a_csc.data, "real"), c_array("A_ROW", a_csc.indices, "int"),
        c_array("A_COL", a_csc.indptr, "int"),
    ]
    if not daqp:  # OSQP's dual start (DAQP starts from its working set)
        tables.append(c_array("PRIMED_Y", primed[1], "real"))
    # without a roll-off, a one-state filter that passes the strain's deviation unchanged: the
    # same loop, and the same arithmetic (times 1, plus 0) as the Python controller's
    roll_off = member.design.roll_off or (np.zeros((1, 1)), np.zeros((1, 1)), np.zeros((1, 1)),
                                          np.ones((1, 1)))
    tables += roll_off_tables(roll_off, member.design.raw_strain_row
                              if member.design.roll_off is not None else np.zeros(nx))
    defines = {"NX": nx, "NQ": nx + 1, "N": big_n, "NV": qp.n_vars, "NR": qp.n_rows,
               "NS": len(qt.soft_kind), "L": length, "BOX0": box.start, "RATE0": rate.start,
               "UP0": upper.start, "LO0": lower.start, "SLACK0": lower.stop, "NF": roll_off[0].shape[0],
               "ND": member.delay}
    scalars = {"DT": member.dt, "MAX_F": lim.max_frequency, "MAX_STEP": lim.max_rate * member.dt,
               "RATE_Q": st.rate_weight * qp.cost_factor, "EPS_ABS": st.eps_abs,
               "EPS_REL": st.eps_rel, "MAX_SLACK": MAX_PLAUSIBLE_SLACK}
    parts, prelude = OSQP_SOLVER, OSQP_PRELUDE
    if daqp:  # no step size, no dual start: DAQP starts from its working set
        parts, prelude = DAQP_SOLVER, DAQP_PRELUDE
        tables += daqp_tables(member)
    else:
        scalars["RHO0"] = st.rho_admm
    loop = _LOOP.replace("@ROLL_OFF_STEP@\n", ROLL_OFF_STEP)
    for marker, text in parts.items():
        loop = loop.replace(marker + "\n", text).replace(marker, text)
    source = [
        f"/* mdfms_controller.c: the MPC exported by mdfms-ctrl for {header['controller']}, design "
        f"sha256 {header['design_sha256'][:16]}..., {member.dt * 1e3:g} ms, horizon {big_n}, "
        f"solver {st.solver}. Generated: edit the design, not this file (docs/deploy.md). */",
        "#include <math.h>", *prelude, '#include "mdfms_controller.h"', "",
        *(f"#define {k} {v}" for k, v in defines.items()),
        f"typedef {real} real;", "",
        *(f"static const real {k} = {v:.17g};" for k, v in scalars.items()), "",
        *tables,
        loop,
    ]
    (out / "mdfms_controller.c").write_text("\n".join(source))
    (out / "mdfms_controller.h").write_text(_mpc_header(header_text, member.dt))
    sources = sorted(p.name for p in out.glob("*.c"))
    (out / "CMakeLists.txt").write_text(cmake_text.replace("mdfms_controller.c",
                                                           " ".join(sources)))
    return sorted(p for p in out.iterdir() if p.name not in before or p.name in (
        "mdfms_controller.c", "mdfms_controller.h", "CMakeLists.txt"))


OSQP_SOLVER = {
    "@SOLVER_STATE@": "",
    "@SOLVER_INIT@": """\
    /* the solver back to its set-up step size and the primed solution, as the Python
       controller's reset (a fresh solver, warm-started) */
    osqp_update_rho(&mdfms_solver, RHO0);
    for (i = 0; i < NV; ++i) warm[i] = PRIMED_X[i];
    {
        static OSQPFloat y0[NR];
        for (i = 0; i < NR; ++i) y0[i] = PRIMED_Y[i];
        osqp_warm_start(&mdfms_solver, warm, y0);
    }
""",
    "@SOLVER_SOLVE@": """\
        osqp_update_data_vec(&mdfms_solver, qv, lv, uv);
        osqp_warm_start(&mdfms_solver, warm, OSQP_NULL);
        ok = osqp_solve(&mdfms_solver) == 0
             && (mdfms_solver.info->status_val == OSQP_SOLVED
                 || mdfms_solver.info->status_val == OSQP_SOLVED_INACCURATE)
             && plausible(mdfms_solver.solution->x);
""",
}
"""The OSQP solver's parts of the loop (:data:`_LOOP`'s markers): OSQP's generated workspace
``mdfms_solver``, warm-started at the previous solution shifted."""

OSQP_PRELUDE = ('#include "osqp.h"', '#include "mdfms_workspace.h"', "typedef OSQPFloat sfloat;",
                "#define INF OSQP_INFTY", "#define SOLUTION mdfms_solver.solution->x")


_MPC_STATUS = """\
 *   int    mdfms_status(void);  0 normally; > 0: the samples since mdfms_init whose sensor
 *          values were not finite (the filter predicted through them) plus those whose QP had
 *          no usable solution (the command then follows the previous solution, shifted).
"""


def _mpc_header(header_text: str, dt: float) -> str:
    """The export API's header with the MPC's sample time and what its status counts."""
    text = header_text.replace("{dt_ms}", f"{dt * 1e3:g}")
    start = text.index(" *   int    mdfms_status")
    end = text.index(" */", start)
    return text[:start] + _MPC_STATUS + text[end:]


_LOOP = r"""
static real x[NX];        /* the filter's deviation estimate */
static real f[NF];        /* the strain roll-off's state */
#if ND > 0
static real flight[ND];   /* commands computed, not yet at the drive, oldest first */
#endif
static real z;            /* the integral of the slider's position deviation */
static real du_prev, u_prev;
static long k;
static real sol[NV];      /* the last usable solution */
static real plan[N];      /* its corrections, shifted at each fallback */
static int have_plan;
static int fallbacks, rejected;
static sfloat qv[NV], lv[NR], uv[NR], warm[NV];
@SOLVER_STATE@

static long clamp(long i) { return i < L ? i : L - 1; }

void mdfms_init(void)
{
    int i;
    for (i = 0; i < NX; ++i) x[i] = 0;
    for (i = 0; i < NF; ++i) f[i] = 0;
#if ND > 0
    for (i = 0; i < ND; ++i) flight[i] = 0;
#endif
    z = 0; du_prev = 0; u_prev = 0; k = 0;
    for (i = 0; i < NV; ++i) sol[i] = PRIMED_X[i];
    for (i = 0; i < N; ++i) plan[i] = 0;
    have_plan = 0; fallbacks = 0; rejected = 0;
@SOLVER_INIT@}

int mdfms_status(void) { return fallbacks + rejected; }

static int plausible(const sfloat *v)
{
    real rows[NR];
    int i, j;
    for (i = 0; i < NV; ++i)
        if (!isfinite(v[i])) return 0;
    for (i = N; i < NV; ++i)
        if (v[i] < -1e-3 || v[i] > MAX_SLACK) return 0;
    for (i = 0; i < NR; ++i) rows[i] = 0;
    for (j = 0; j < NV; ++j)
        for (i = A_COL[j]; i < A_COL[j + 1]; ++i) rows[A_ROW[i]] += A_DATA[i] * v[j];
    for (i = 0; i < NR; ++i) {
        real scale = fabs(rows[i]), slack;
        if (fabs(lv[i]) < INF && fabs(lv[i]) > scale) scale = fabs(lv[i]);
        if (fabs(uv[i]) < INF && fabs(uv[i]) > scale) scale = fabs(uv[i]);
        slack = 10 * (EPS_ABS + EPS_REL * scale) + 1e-6;
        if (rows[i] < lv[i] - slack || rows[i] > uv[i] + slack) return 0;
    }
    return 1;
}

double mdfms_step(double t_s, double slider_pos_m, double root_strain)
{
    real post[NX], x0[NQ], dev[2], du, u, lo, hi, za, dpa, upa, ua;
    long kk = clamp(k), ka = k;
    int i, j, ok;
#if ND > 0
    int q;
#endif
    (void)t_s;
    /* the filter */
    ok = isfinite(slider_pos_m) && isfinite(root_strain);
    dev[0] = (real)slider_pos_m - MEAS[kk];
    dev[1] = (real)root_strain - MEAS[L + kk];
@ROLL_OFF_STEP@
    if (ok) {
        for (i = 0; i < 2; ++i)
            for (j = 0; j < NX; ++j) dev[i] -= EST_C[i * NX + j] * x[j];
        for (i = 0; i < NX; ++i)
            post[i] = x[i] + EST_M[i * 2] * dev[0] + EST_M[i * 2 + 1] * dev[1];
    } else {
        ++rejected;
        for (i = 0; i < NX; ++i) post[i] = x[i];
    }
    ok = 1;
    /* the QP starts at the sample this command reaches: the estimate carried across the
       commands in flight (none without a computation delay) */
    for (i = 0; i < NX; ++i) x0[i] = post[i];
    za = z; dpa = du_prev; upa = u_prev;
#if ND > 0
    for (q = 0; q < ND; ++q) {
        real tmp[NX], df = flight[q] - FF[clamp(ka)];
        za += DT * x0[0];
        for (i = 0; i < NX; ++i) {
            real acc = 0;
            for (j = 0; j < NX; ++j) acc += EST_A[i * NX + j] * x0[j];
            tmp[i] = acc + EST_B[i] * df;
        }
        for (i = 0; i < NX; ++i) x0[i] = tmp[i];
        dpa = df; upa = flight[q]; ++ka;
    }
#endif
    x0[NX] = za;
    /* the QP's vectors at sample ka */
    for (i = 0; i < N; ++i) {
        real acc = 0;
        for (j = 0; j < NQ; ++j) acc += LIN_X[i * NQ + j] * x0[j];
        qv[i] = 2 * acc;
    }
    qv[0] -= 2 * RATE_Q * dpa;
    for (i = N; i < NV; ++i) qv[i] = Q_CONST[i - N];
    for (i = 0; i < N; ++i) {
        real u_ff = FF[clamp(ka + i)];
        real before = i == 0 ? upa : FF[clamp(ka + i - 1)];
        lv[BOX0 + i] = -MAX_F - u_ff;
        uv[BOX0 + i] = MAX_F - u_ff;
        lv[RATE0 + i] = -MAX_STEP - (u_ff - before);
        uv[RATE0 + i] = MAX_STEP - (u_ff - before);
    }
    for (i = 0; i < NS; ++i) {
        real moved = SOFT[SOFT_KIND[i] * L + clamp(ka + SOFT_STEP[i])];
        for (j = 0; j < NQ; ++j) moved += SOFT_GX[i * NQ + j] * x0[j];
        uv[UP0 + i] = SOFT_HI[i] - moved;
        lv[UP0 + i] = -INF;
        lv[LO0 + i] = SOFT_LO[i] - moved;
        uv[LO0 + i] = INF;
    }
    for (i = SLACK0; i < NR; ++i) { lv[i] = 0; uv[i] = INF; }
    for (i = 0; i < NV; ++i)
        if (!isfinite(qv[i])) ok = 0;
    for (i = 0; i < NR; ++i) {
        if (isnan(lv[i]) || isnan(uv[i]) || lv[i] > uv[i]) ok = 0;
        /* as OSQP's Python interface does: bounds beyond INF are INF */
        if (lv[i] < -INF) lv[i] = -INF;
        if (uv[i] > INF) uv[i] = INF;
    }
    if (ok) {
        for (i = 0; i < NV; ++i) warm[i] = sol[i];
        if (k > 0)
            for (i = 0; i < N - 1; ++i) warm[i] = sol[i + 1];
@SOLVER_SOLVE@    }
    if (ok) {
        for (i = 0; i < NV; ++i) sol[i] = SOLUTION[i];
        for (i = 0; i < N; ++i) plan[i] = sol[i];
        have_plan = 1;
        du = plan[0];
    } else {
        ++fallbacks;
        du = 0;
        if (have_plan) {
            for (i = 0; i < N - 1; ++i) plan[i] = plan[i + 1];
            plan[N - 1] = 0;
            du = plan[0];
        }
    }
    /* the drive's rate (from the last command sent) and range */
    u = FF[clamp(ka)] + du;
    lo = upa - MAX_STEP;
    hi = upa + MAX_STEP;
    if (u < lo) u = lo;
    if (u > hi) u = hi;
    if (u < -MAX_F) u = -MAX_F;
    if (u > MAX_F) u = MAX_F;
    /* u is sent; the drive applies the oldest command in flight (u itself without a delay) */
#if ND > 0
    ua = flight[0];
    for (q = 0; q + 1 < ND; ++q) flight[q] = flight[q + 1];
    flight[ND - 1] = u;
#else
    ua = u;
#endif
    /* the prediction to the next sample, after the command applied now */
    du = ua - FF[kk];
    z += DT * post[0];
    for (i = 0; i < NX; ++i) {
        real acc = EST_B[i] * du;
        for (j = 0; j < NX; ++j) acc += EST_A[i * NX + j] * post[j];
        x[i] = acc;
    }
    du_prev = du;
    u_prev = ua;
    ++k;
    return u;
}
"""
