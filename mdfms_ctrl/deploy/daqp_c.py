"""The MPC's QP on DAQP in the C export: the vendored solver and its part of the loop.

DAQP (Arnström, Bemporad and Axehill, IEEE TAC 67 (2022) 4362-4369; MIT licence, kept as
``DAQP_LICENSE`` beside its sources) is plain C99. Its sources ship with the package
(``deploy/daqp/``, version 0.11.0, the Python package's own, unchanged) and are copied into the
export's folder. The loop around it is :data:`~mdfms_ctrl.deploy.codegen._LOOP` with the solver's
parts below: the condensed QP as the Python controller gives it to DAQP
(:class:`~mdfms_ctrl.control.daqp_qp.DaqpQP`: the box and the slacks' signs as simple bounds,
the other rows as general ones, ``P`` full and dense), the workspace set up at the first solve
after :c:func:`mdfms_init` with that sample's vectors, each later sample updating ``f`` and the
bounds so that the working set of one sample is where the next starts, the iteration bound
``max_iter``. DAQP allocates its workspace on the heap once, at that first solve (``n^2`` and
``m n`` doubles: 30 kB on the seed's 53 variables and 163 rows), never in a step.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from ..control.mpc import MPCController
from ..errors import ParameterError
from .c_source import c_array

__all__ = ["DAQP_PRELUDE", "DAQP_SOLVER", "DAQP_VERSION", "daqp_tables", "vendor_daqp"]

DAQP_VERSION = "0.11.0"
"""The vendored DAQP's version (the ``daqp`` Python package the loop calls is pinned with it)."""

DAQP_PRELUDE = ('#include <string.h>', '#include "api.h"', '#include "utils.h"',
                "typedef c_float sfloat;", "#define INF DAQP_INF", "#define SOLUTION dq_x")

DAQP_SOLVER = {
    "@SOLVER_STATE@": """\
static c_float dq_h[NV * NV], dq_a[(NR - NV) * NV + 1], dq_f[NV], dq_bu[NR], dq_bl[NR];
static c_float dq_x[NV], dq_lam[NR];
static int dq_sense[NR];
static DAQPProblem dq_qp;
static DAQPWorkspace dq_work;
static int dq_ready;   /* the workspace is set up: its working set carries over */
""",
    "@SOLVER_INIT@": """\
    /* a fresh workspace at the next solve, as the Python controller's reset */
    if (dq_ready) {
        free_daqp_workspace(&dq_work);
        free_daqp_ldp(&dq_work);
    }
    dq_ready = 0;
""",
    "@SOLVER_SOLVE@": """\
        for (i = 0; i < NV; ++i) dq_f[i] = qv[i];
        for (i = 0; i < NR; ++i) {
            dq_bl[i] = lv[DQ_ORDER[i]];
            dq_bu[i] = uv[DQ_ORDER[i]];
        }
        if (!dq_ready) {
            memcpy(dq_h, DQ_H, sizeof dq_h);
            memcpy(dq_a, DQ_A, sizeof DQ_A);
            memset(dq_sense, 0, sizeof dq_sense);
            memset(&dq_work, 0, sizeof dq_work);
            memset(&dq_qp, 0, sizeof dq_qp);
            dq_qp.n = NV; dq_qp.m = NR; dq_qp.ms = NV;
            dq_qp.H = dq_h; dq_qp.f = dq_f; dq_qp.A = dq_a;
            dq_qp.bupper = dq_bu; dq_qp.blower = dq_bl; dq_qp.sense = dq_sense;
            allocate_daqp_settings(&dq_work);
            ok = setup_daqp(&dq_qp, &dq_work, NULL) >= 0;
            if (ok) {
                dq_work.settings->iter_limit = DQ_ITER_LIMIT;
                dq_ready = 1;
            } else {
                free_daqp_workspace(&dq_work);
            }
        } else {
            daqp_update_ldp(DAQP_UPDATE_v + DAQP_UPDATE_d, &dq_work, &dq_qp);
        }
        if (ok) {
            DAQPResult res = {dq_x, dq_lam, 0, 0, 0, 0, 0, 0, 0};
            daqp_solve(&res, &dq_work);
            ok = (res.exitflag == 1 || res.exitflag == 2) && plausible(dq_x);
        }
""",
}
"""DAQP's parts of the loop (:data:`~mdfms_ctrl.deploy.codegen._LOOP`'s markers; module
docstring)."""


def daqp_tables(member: MPCController) -> list[str]:
    """The QP's fixed data as DAQP takes it: ``DQ_H`` (``P`` full, dense), ``DQ_A`` (the general
    rows), ``DQ_ORDER`` (DAQP's rows in the OSQP layout's numbering: the simple bounds first) and
    the iteration bound ``DQ_ITER_LIMIT``."""
    qp = member.qp
    daqp = qp.daqp
    if daqp is None:
        raise ParameterError("the MPC solves on OSQP: its C export is OSQP's (--solver osqp)")
    return [c_array("DQ_H", daqp.hessian, "c_float"),
            c_array("DQ_A", daqp.general_rows, "c_float"),
            c_array("DQ_ORDER", daqp.order, "int"),
            f"#define DQ_ITER_LIMIT {int(qp.settings.max_iter)}", ""]


def vendor_daqp(out: Path) -> list[Path]:
    """DAQP's sources and licence, copied into ``out`` (none of the export's own names)."""
    written = []
    folder = resources.files("mdfms_ctrl.deploy") / "daqp"
    for entry in sorted(folder.iterdir(), key=lambda e: e.name):
        name = "DAQP_LICENSE" if entry.name == "LICENSE" else entry.name
        if not (name.endswith((".c", ".h")) or name == "DAQP_LICENSE"):
            continue
        if (out / name).exists() and name.startswith("mdfms_"):
            raise ParameterError(f"DAQP's file {name} would overwrite one of the export's in "
                                 f"{out}")
        (out / name).write_bytes(entry.read_bytes())
        written.append(out / name)
    return written

