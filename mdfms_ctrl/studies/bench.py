"""Speed benchmarks of the plant model, shared by ``mdfms-ctrl bench`` and ``benchmarks/``.

Each benchmark returns its median and 90th-percentile wall time with its target, so the numbers
come from one place. Tests never assert on these times.
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Callable
from dataclasses import replace
from typing import Any

import numpy as np

from ..model.parameters import Design, seed_design
from ..model.plant import build_model, linear_model
from ..model.simulate import load_compiled_loop, simulate

__all__ = ["design_benchmark", "mpc_benchmark", "run_benchmarks", "time_call"]


def time_call(fn: Callable[[], object], *, repeat: int, warmup: int = 1) -> dict[str, float]:
    """Median, 90th percentile and minimum wall time (s) of ``fn()`` over ``repeat`` calls."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    arr = np.array(times)
    return {"median_s": float(np.median(arr)), "p90_s": float(np.percentile(arr, 90)),
            "min_s": float(arr.min()), "repeat": repeat}


def run_benchmarks(design: Design | None = None, *, quick: bool = False) -> list[dict[str, Any]]:
    """Time the plant benchmarks on ``design`` (default: the seed plant).

    - ``build_model_10_modes``: :func:`build_model` and :func:`linear_model` with 10 modes
      (target 50 ms);
    - ``simulate_1s_1khz_6_modes``: one second of the nonlinear plant (Kloss law, two-way
      coupling) on a 1 kHz grid with 6 modes, from standstill on a 10 Hz supply (target 0.2 s);
      ``..._dq_flux`` and ``..._dq_vf`` the same on the ``dq`` plant (the machine's flux
      dynamics) under each inverter (the same target);
    - ``closed_loop_zv_5s_6_modes``: 5 s of a ZV-shaped move in closed loop (target: 500 times
      faster than real time; 100 times before the compiled inner loop); ``..._dq`` on the ``dq``
      plant under the ``flux`` inverter (target 100 times);
    - ``design_mpc_bank``, ``design_mpc_replan``, ``design_robust_plan``: :func:`design_benchmark`;
      ``design_mpc_plan_dq_vf``: the plan on the ``dq`` plant under the plain V/f inverter, its
      command corrected on the machine (:mod:`~mdfms_ctrl.control.vf_inversion`; the same target);
    - ``mpc_step_median``: :func:`mpc_benchmark`.
    """
    design = seed_design() if design is None else design
    # the simulations' times are those of a process that runs many (a short run in a fresh
    # process steps in Python instead: simulate.COMPILED_FROM_STEPS)
    load_compiled_loop()
    repeat = 3 if quick else 20
    results = []

    def build() -> None:
        linear_model(build_model(design, modes=10))

    results.append({"name": "build_model_10_modes", "target_s": 0.05,
                    **time_call(build, repeat=repeat)})
    model = build_model(design, modes=6, coupling="two-way", torque_law="kloss")
    t = np.arange(1001) * 1e-3

    def run() -> None:
        simulate(model, t, 10.0)

    results.append({"name": "simulate_1s_1khz_6_modes", "target_s": 0.2,
                    **time_call(run, repeat=max(3, repeat // 4))})
    for inverter in ("flux", "vf"):  # the induction machine's flux dynamics, in sub-steps
        dq_design = design.replace(**{"model.torque_law": "dq", "drive.inverter": inverter})
        dq_model = build_model(dq_design, modes=6, coupling="two-way")

        def run_dq(dq_model=dq_model) -> None:
            simulate(dq_model, t, 10.0)

        results.append({"name": f"simulate_1s_1khz_6_modes_dq_{inverter}", "target_s": 0.2,
                        **time_call(run_dq, repeat=max(3, repeat // 4))})
    results.append(_closed_loop_benchmark(design, repeat=max(3, repeat // 4)))
    results.append(_closed_loop_benchmark(design, repeat=max(3, repeat // 4), law="dq"))
    results.append(design_benchmark(design, quick=quick))
    results.append(design_benchmark(design, quick=quick, controller="mpc-replan"))
    results.append(design_benchmark(design, quick=quick, controller="robust-plan"))
    plain_vf = design.replace(**{"model.torque_law": "dq", "drive.inverter": "vf"})
    results.append(design_benchmark(plain_vf, quick=quick, controller="mpc-plan"))
    mpc = mpc_benchmark(design, steps=100 if quick else 300)
    results.append({"name": "mpc_step_median", "target_s": mpc["target_median_s"],
                    "median_s": mpc["mpc_median_s"], "p99_s": mpc["mpc_p99_s"],
                    "repeat": mpc["steps"], "details": mpc})
    for row in results:
        row["meets_target"] = row["median_s"] <= row["target_s"]
        if "cold_s" in row:  # the designs: the target holds for a design from scratch too
            row["meets_target_cold"] = row["cold_s"] <= row["target_s"]
    results[-1]["meets_ratio_targets"] = results[-1]["details"]["meets_target"]
    return results


def design_benchmark(design: Design | None = None, *, quick: bool = False,
                     controller: str = "mpc-bank") -> dict[str, Any]:
    """Building the MPC (the adaptive bank of 14 models; 3 with ``quick``), ``mpc-replan`` (its
    nominal plan and the two plans of its duration curve) or ``robust-plan`` (its plan for the
    +/-30 % band; +/-5 % with ``quick``) at 5 ms, from an empty plan cache (``cold_s``: every
    minimum-time plan solved) and again with the plans on disk (``warm_s``, the ``median_s``;
    target 2 s). The cache is a temporary folder."""
    import os
    import tempfile

    from ..control.controllers import make_controller
    from ..control.spec import MODEL_BANK, MoveSpec

    design = seed_design() if design is None else design
    spec = MoveSpec(dt=0.005, model_bank=(-0.1, 0.0, 0.1) if quick else MODEL_BANK,
                    robust_band=0.05 if quick else 0.3)
    before = os.environ.get("MDFMS_CACHE_DIR")
    times = []
    with tempfile.TemporaryDirectory() as cache:
        os.environ["MDFMS_CACHE_DIR"] = cache
        try:
            for _ in range(2):
                start = time.perf_counter()
                make_controller(controller, design, spec)
                times.append(time.perf_counter() - start)
        finally:
            if before is None:
                os.environ.pop("MDFMS_CACHE_DIR", None)
            else:
                os.environ["MDFMS_CACHE_DIR"] = before
    name = f"design_{controller.replace('-', '_')}"
    if design.model.torque_law == "dq":
        name += f"_dq_{design.drive.inverter or 'flux'}"
    return {"name": name, "target_s": 2.0, "median_s": times[1], "cold_s": times[0],
            "warm_s": times[1], "members": len(spec.model_bank) if controller == "mpc-bank" else 1,
            "repeat": 1}


def mpc_benchmark(design: Design | None = None, *, steps: int = 200) -> dict[str, Any]:
    """The MPC step on the benchmark problem in three layouts, measured in one run.

    Seed plant, 2 modes, two-way coupling, ``vf`` law, 10 ms, horizon 50, the MPC's constraints.
    The MPC runs a nominal closed-loop move on that plant; each step's state is recorded and
    replayed through the textbook sparse OSQP layout and through cvxpy (Parameters, OSQP with the
    same settings). (Until this was written the move ran on the 6-mode Kloss plant, on which this
    2-mode, 10 ms loop rings after the move, docs/notes, note 5: its late steps took
    hundreds of OSQP iterations, and the median was 0.16 ms, the 99th percentile 3-4 ms.)
    Returns medians and 99th percentiles (s) and the ratios.
    """
    from ..control.lqg import LQGWeights, design_lqg
    from ..control.mpc import CondensedMPC, MPCController, MPCSettings, build_reference
    from ..control.mpc_reference import CvxpyMPC, ProxsuiteMPC, TextbookSparseMPC
    from ..control.planned import mpc_limits, plan_for_move
    from ..control.spec import MoveSpec
    from ..model.closed_loop import run_closed_loop
    from ..model.plant import build_model, linear_model

    design = seed_design() if design is None else design
    spec = MoveSpec(dt=0.01)
    model = build_model(design, modes=2, coupling="two-way", torque_law="vf")
    lqg = design_lqg(model, spec.dt, LQGWeights())
    plan = plan_for_move(model, spec)
    settings = MPCSettings(horizon_samples=50)
    reference = build_reference(lqg, linear_model(model, supply_freq=0.0, dt=spec.dt)[:, "supply_freq"],
                                plan.command, ratio=model.ratio, pole_pairs=model.drive.pole_pairs,
                                dt=spec.dt, padding=400)
    limits = mpc_limits(design, spec, model)
    controller = MPCController(lqg, reference, limits, settings,
                               pole_pairs=model.drive.pole_pairs, ratio=model.ratio)
    recorded: list[tuple[np.ndarray, float, float, int]] = []
    original = controller.qp.qp_vectors

    def recording(x0, du_prev, u_prev, ref, k):  # type: ignore[no-untyped-def]
        recorded.append((x0.copy(), du_prev, u_prev, k))
        return original(x0, du_prev, u_prev, ref, k)

    controller.qp.qp_vectors = recording  # type: ignore[method-assign]
    started = time.perf_counter()
    run_closed_loop(model, controller, target=spec.distance,
                    duration=steps * spec.dt)
    loop_wall = time.perf_counter() - started
    ours = np.array(controller.solve_times[1:])
    textbook, cvx = TextbookSparseMPC(controller.qp), CvxpyMPC(controller.qp)

    def replay(layout) -> np.ndarray:  # type: ignore[no-untyped-def]
        times = []
        for x0, du_prev, u_prev, k in recorded:
            start = time.perf_counter()
            layout.step(x0, du_prev, u_prev, reference, k)
            times.append(time.perf_counter() - start)
        return np.array(times[1:])

    sparse_times = replay(textbook)
    # the condensed QP on each solver, replayed in this process: OSQP (as in the loop), DAQP
    # (the dual active-set solver, its working set carried) and proxsuite's dense ProxQP
    condensed = {solver: CondensedMPC(lqg, limits, replace(settings, solver=solver),
                                      pole_pairs=model.drive.pole_pairs, ratio=model.ratio)
                 for solver in ("osqp", "daqp")}
    solver_times = {f"condensed_{solver}": replay(_CondensedLayout(qp))
                    for solver, qp in condensed.items()}
    solver_times["condensed_proxsuite"] = replay(ProxsuiteMPC(condensed["osqp"]))
    with warnings.catch_warnings():  # cvxpy warns of OSQP's "inaccurate" at the same tolerances
        warnings.simplefilter("ignore", UserWarning)
        cvxpy_times = replay(cvx)
    out: dict[str, Any] = {"name": "mpc_step_benchmark", "horizon": settings.horizon_samples,
                           "sample_time_s": spec.dt, "steps": len(ours),
                           "variables": controller.qp.n_vars, "constraints": controller.qp.n_rows}
    for key, values in (("mpc", ours), ("textbook_sparse", sparse_times), ("cvxpy", cvxpy_times),
                        *solver_times.items()):
        out[f"{key}_median_s"] = float(np.median(values))
        out[f"{key}_p99_s"] = float(np.percentile(values, 99))
    out["closed_loop_real_time_factor"] = steps * spec.dt / loop_wall
    out["target_median_s"] = 150e-6
    out["ratio_to_textbook_sparse"] = out["mpc_median_s"] / out["textbook_sparse_median_s"]
    out["ratio_to_cvxpy"] = out["mpc_median_s"] / out["cvxpy_median_s"]
    out["meets_target"] = bool(out["ratio_to_textbook_sparse"] <= 0.5
                               and out["ratio_to_cvxpy"] <= 1 / 30)
    out["meets_aim"] = bool(out["mpc_median_s"] <= out["target_median_s"])
    out["daqp_to_osqp"] = out["condensed_daqp_median_s"] / out["condensed_osqp_median_s"]
    return out


class _CondensedLayout:
    """A :class:`~mdfms_ctrl.control.mpc.CondensedMPC` replayed as the reference layouts are:
    its vectors at a sample, solved (warm: OSQP from the last solution, DAQP its working set)."""

    def __init__(self, qp: Any) -> None:
        self.qp = qp
        self._last: np.ndarray | None = None

    def step(self, x0: np.ndarray, du_prev: float, u_prev: float, ref: Any, k: int) -> Any:
        q, lower, upper = self.qp.qp_vectors(x0, du_prev, u_prev, ref, k)
        outcome, solution, _ = self.qp.solve(q, lower, upper, self._last)
        self._last = solution
        return outcome


def _closed_loop_benchmark(design: Design, *, repeat: int, law: str = "kloss") -> dict[str, Any]:
    """A ZV-shaped 0.2 m move on the 6-mode nonlinear plant, simulated for 5 s.

    Target: 500 times faster than real time, i.e. 10 ms for the 5 s run; on the ``dq`` plant
    (``law="dq"``, the ``flux`` inverter: ten Runge-Kutta sub-steps a millisecond) 100 times.
    """
    from ..control.controllers import make_controller, simulate_move
    from ..control.spec import MoveSpec

    spec = MoveSpec()
    setup = make_controller("zv", design, spec)
    plant = design if law == "kloss" else design.replace(**{"model.torque_law": "dq",
                                                            "drive.inverter": "flux"})

    def run() -> None:
        simulate_move(setup, plant, spec, duration=5.0)

    name = "closed_loop_zv_5s_6_modes" + ("" if law == "kloss" else "_dq")
    row = {"name": name, "target_s": 5.0 / (500 if law == "kloss" else 100),
           **time_call(run, repeat=repeat)}
    row["real_time_factor"] = 5.0 / row["median_s"]
    return row
