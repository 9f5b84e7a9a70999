"""The main job: one command that tells everything about a manipulator, as an offline HTML page.

:func:`write_report` runs, on a design (the seed plant by default): the modal analysis, the Bode plots,
the seed's study, the machine's own limits of its move (the design's ``[move]``, else 0.2 m, 0.15 m/s,
2 m/s^2; :func:`~mdfms_ctrl.control.controllers.move_limits`), every controller the command line
offers on that move with its distance to those limits and its worst settling over the design's band
of first-mode error, each controller's band over which its residual vibration stays below 5 % of
the unshaped move's, a pick-and-place cycle of its move (out and back, :func:`default_cycle`) and
a robustness sweep; it writes ``index.html`` (figures beside it as PNG, so
it opens offline) and ``report.json``.
"""

from __future__ import annotations

import html
import json
import math
import time
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, Executor, Future, ProcessPoolExecutor, wait
from pathlib import Path
from typing import Any

import numpy as np

from ..console import eng
from ..control.bands import band_edge, run_at
from ..control.controllers import broken_limits, make_controller, move_limits, simulate_move
from ..control.cycles import Cycle, CycleResult, run_cycle
from ..control.planner import rigid_minimum_time
from ..control.shaping import SHAPER_KINDS, single_mode_shaper
from ..control.spec import (
    CONTROLLERS,
    MoveSpec,
    move_band,
)
from ..model.analysis import bode_summary, modal_table
from ..model.closed_loop import ClosedLoopResult
from ..model.drive import drive_constants
from ..model.metrics import MoveMetrics
from ..model.parameters import Design, describe_keys, design_from_mapping, design_to_mapping
from ..model.plant import build_model
from ..model.simulate import load_compiled_loop
from ..rig.result import IdentificationResult
from ..threads import single_threaded_blas
from .paper import write_paper
from .plotting import (
    FIGURE_DPI,
    identification_figures,
    plot_cycle,
    plot_families,
    plot_robustness,
    plot_sensitivity,
    save_bode_figures,
)
from .sweep import SweepResult, run_sweep

__all__ = ["SECTIONS", "calibration_section", "write_identification_report", "write_report"]

SECTIONS = ("Summary", "Plant", "Modes", "Frequency responses", "Controllers", "Time responses",
            "Pick-and-place cycle", "Sensitivity", "Robustness sweep", "Seed claims")
CYCLE_CONTROLLERS = ("zv", "mpc-plan")
"""The controllers the report runs its default cycle under: the shaper and the minimum-time plan."""
CYCLE_DWELL = 0.3
"""The default cycle's dwell at each stop, s (a gripper's time)."""
SETTLING_TOLERANCE = 1e-4
"""The settling tolerance of the tip, m (the metrics' 0.1 mm), from which the EI shapers' V is set."""
REPORTED = CONTROLLERS
"""The controllers on the page: every one the command line offers. ``mpc`` is the row of the
controller it is on the design (``mpc-replan`` where the design states an uncertain arm, else
``mpc-bank``), run once."""
NO_5PCT_BAND = ("mpc", "mpc-bank", "mpc-replan", "robust-plan")
"""Controllers without the 5 % band search (a bisection of a dozen runs each: the MPCs' runs
solve a QP a sample, the re-planner's re-plan, the robust plan's band is its design; the bank's
two edges were 20 s of a family member's 95 s of report): their worst settling over the
design's band is in the summary."""
BAND_POINTS = (-1.0, -0.5, 0.5, 1.0)
"""Where in the design's band (fractions of it) the worst settling time is taken, beside the
nominal arm."""
BAND_RESOLUTION = 0.01
"""The band search's resolution (a fraction): bands are printed to it."""
BAND_LEVEL = 0.05
"""Residual vibration, as a fraction of the unshaped move's, that bounds a controller's band."""
BAND_LIMIT = 0.35
"""The band is searched within +/-35 % of first-mode error (a band at the limit is at least that
wide; the controllers are asked to cover +/-30 %): past about -38 % the MPC's plants take up to
15 s each to simulate, its solver at its iteration limit every sample."""


def _controller_row(task: tuple[dict, str, float, str, str]) -> dict[str, Any]:
    """One controller on the nominal plant and its 5 % band (a picklable unit of work).

    ``part``: ``"all"`` (the row and both band edges), ``"design"`` (only build the controller,
    which leaves the MPC's minimum-time plans in the plan cache for the others) or ``"limits"``
    (the machine's limits of the spec's move).
    """
    load_compiled_loop()  # a worker runs dozens of moves: the compiled loop pays for itself
    with single_threaded_blas():  # the workers share the cores: no BLAS threads of their own
        return _controller_row_work(*task)


def _controller_row_work(design_map: dict, name: str, unshaped_residual: float,
                         part: str, latency: str) -> dict[str, Any]:
    design = design_from_mapping(design_map)
    # the design's move; the EI family's V from the settling tolerance, as docs/controllers.md
    # designs them (with V at the band's own 5 % they never settled)
    spec = MoveSpec.for_design(design, tip_tolerance=SETTLING_TOLERANCE, latency=latency)
    setup = make_controller(name, design, spec)
    spec = setup.spec
    assert spec is not None and spec.tip_bound is not None  # make_controller's
    if part == "design":
        return {}
    if part == "limits":
        return move_limits(design, spec).as_json()
    level = BAND_LEVEL * unshaped_residual

    def accept(r: Any) -> bool:
        return r.metrics.residual_vibration is not None and r.metrics.residual_vibration <= level

    result = simulate_move(setup, design, spec)
    runs = {0.0: result}  # by first-mode error: the band's points and its edges' runs, once each
    search = {"limit": BAND_LIMIT, "resolution": BAND_RESOLUTION, "runs": runs}
    band: tuple[float, float] | None = None
    if name not in ("unshaped", *NO_5PCT_BAND) and accept(result):
        band = (band_edge(setup, design, spec, accept, -1.0, **search),
                band_edge(setup, design, spec, accept, 1.0, **search))
    m = result.metrics
    stats = result.controller_stats
    row: dict[str, Any] = {
        "controller": name, "sample_time_s": spec.dt,
        "planned_duration_s": setup.planned_duration,
        "move_time_s": m.move_time, "settling_time_s": m.settling_time,
        "residual_vibration_m": m.residual_vibration,
        "peak_tip_deflection_m": m.peak_tip_deflection, "peak_torque_n_m": m.peak_torque,
        "band_5pct_low": None if band is None else band[0],
        "band_5pct_high": None if band is None else band[1],
        "broken_limits": broken_limits(result, spec, tip_bound=spec.tip_bound),
        "worst_band_settling_s": _worst_over_band(setup, design, spec, runs),
    }
    for key in ("fallbacks", "rejected_samples", "solver_outcomes"):
        if key in stats:
            row[key] = stats[key]
    row["warnings"] = result.warnings()
    timing = ({"solve_time_median_s": stats["step_time_median_s"],
               "solve_time_p99_s": stats["step_time_p99_s"]} if "step_time_median_s" in stats
              else {})
    return {"row": row, "timing": timing, "series": {k: result.series[k].tolist() for k in
                                   ("t", "slider_pos", "tip_deflection")}}


def default_cycle(design: Design) -> Cycle:
    """The report's cycle on ``design``: out by the design's move and back, :data:`CYCLE_DWELL`
    at each stop inside the 0.1 mm window, the design's end effector throughout (no part)."""
    distance = abs(MoveSpec.for_design(design).distance)
    return Cycle(waypoints=(0.0, distance, 0.0), dwell=CYCLE_DWELL)


def _cycle_job(task: tuple[dict, str]) -> CycleResult:
    """One controller on the design's default cycle (a picklable unit of work)."""
    design_map, name = task
    design = design_from_mapping(design_map)
    load_compiled_loop()
    with single_threaded_blas():
        return run_cycle(default_cycle(design), design, name)


JOB_COST = {"mpc-bank design": 100.0, "mpc-replan": 20.0, "robust-plan": 5.0, "limits": 5.0,
            "mpc-bank": 4.0, "paper": 4.0, "sweep": 4.0, "cycle mpc-plan": 3.0, "lqg": 3.0,
            "lqr": 2.0, "bode": 2.0}
"""The report's jobs by their CPU time on the family's members (s, measured one at a time with an
empty plan cache: the heavy gripper axis and the short aluminium arm; the rest about 1 s): the pool
is given them longest first (the bank's design before all, since its row waits for its plans).
Given too low a cost, a long job (the robust plan's, the cycle's, the sweep's, 3-5 s each) was
left to the end, where one worker ran it while the other had nothing left to do."""


def _job_cost(name: str) -> float:
    """A job's place in the queue (:data:`JOB_COST`; the EI shapers' bands take twice the others')."""
    return JOB_COST.get(name, 2.0 if name.startswith("ei") else 1.0)


def _longest_first(pool: Executor, jobs: dict[str, tuple[Callable[[Any], Any], Any]],
                   workers: int, after: dict[str, str]) -> dict[str, Future]:
    """Submit ``jobs`` (name: (function, its task)) to ``pool`` longest first (:func:`_job_cost`),
    no more at a time than the ``workers`` can start, each of ``after`` (name: the job it waits
    for) once that one is done; returns when the last is submitted. A pool is first in, first
    out: a job submitted late (the bank's row, whose plans its design caches) would otherwise run
    last, whatever its length."""
    pending = sorted(jobs, key=_job_cost, reverse=True)
    futures: dict[str, Future] = {}
    running: set[Future] = set()
    while pending:
        ready = [n for n in pending
                 if n not in after or (after[n] in futures and futures[after[n]].done())]
        while ready and len(running) < workers:
            name = ready.pop(0)
            pending.remove(name)
            function, task = jobs[name]
            futures[name] = pool.submit(function, task)
            running.add(futures[name])
        if pending:
            done, _ = wait(running, return_when=FIRST_COMPLETED)
            running -= done
    return futures


class _InPlace(Executor):
    """An executor that runs each call as it is submitted, in this process: the robustness
    sweep as one of the report's jobs, its points one after another in the worker that took it."""

    def submit(self, fn: Callable[..., Any], /, *args: Any, **kwargs: Any) -> Future:
        future: Future = Future()
        try:
            future.set_result(fn(*args, **kwargs))
        except BaseException as exc:  # the sweep's own handling sees it, as from a pool
            future.set_exception(exc)
        return future


SWEEP_ERRORS = np.linspace(-0.3, 0.3, 25)
"""The robustness sweep's first-mode errors (Young's modulus by their square)."""


def _sweep_job(design_map: dict) -> SweepResult:
    """The report's robustness sweep: the EI shaper's residual over :data:`SWEEP_ERRORS`, on the
    design's move and its defaults (a picklable unit of work; the points in this worker)."""
    design = design_from_mapping(design_map)
    load_compiled_loop()
    points = [{"arm.youngs_modulus": design.arm.youngs_modulus * (1 + e) ** 2}
              for e in SWEEP_ERRORS]
    return run_sweep(design, points, controller="ei", metric="residual_vibration",
                     executor=_InPlace(), spec=MoveSpec.for_design(
                         design, tip_tolerance=SETTLING_TOLERANCE))


def _figures_job(task: tuple[dict, str, str]) -> dict[str, Any]:
    """The report's figures of one part, written into the report's folder (a picklable unit of
    work): ``"bode"`` (the frequency responses) or ``"paper"`` (the seed's study and the shapers'
    sensitivity curves)."""
    design_map, out_dir, part = task
    design, out = design_from_mapping(design_map), Path(out_dir)
    with single_threaded_blas():
        if part == "bode":
            return save_bode_figures(design, out)
        paper = write_paper(design, out / "paper")
        model = build_model(design)
        mode1 = (float(model.arm_frequencies[0] / (2 * math.pi)), design.model.damping_ratio)
        plot_sensitivity({k: single_mode_shaper(k, *mode1) for k in SHAPER_KINDS},
                         *mode1).savefig(out / "sensitivity.png", dpi=FIGURE_DPI)
        return paper


def _worst_over_band(setup: Any, design: Design, spec: MoveSpec,
                     runs: dict[float, ClosedLoopResult]) -> float | None:
    """The latest settling time over the spec's band of first-mode error (the nominal arm and the
    :data:`BAND_POINTS` of the band), ``None`` when one of them does not settle. ``runs``: the
    row's runs by first-mode error (:func:`~mdfms_ctrl.control.bands.run_at`), the nominal's
    among them."""
    assert spec.robust_band is not None  # a spec for a controller has it
    times = [runs[0.0].metrics.settling_time]
    for share in BAND_POINTS:
        if times[-1] is None:
            break
        times.append(run_at(setup, design, spec, share * spec.robust_band, runs)
                     .metrics.settling_time)
    return None if any(t is None for t in times) else max(times)  # type: ignore[type-var]


def write_report(design: Design, out_dir: str | Path, *, workers: int = 2,
                 progress: Callable[[str, int, int], None] | None = None,
                 calibration: IdentificationResult | None = None,
                 latency: str = "model") -> dict[str, Any]:
    """Write ``index.html``, ``report.json`` and ``timings.json`` into ``out_dir``; returns the
    report's data.

    ``report.json`` holds what the design and the controllers give: the same on every machine,
    load and number of ``workers`` (the re-planner's latency is ``latency``'s,
    :class:`~mdfms_ctrl.control.spec.MoveSpec`: the model's by default). What was measured
    on this computer (the solvers' step times, the report's time) is in ``timings.json`` (and
    the returned data's ``timings``).

    The controllers' rows, the machine's limits, the figures and the cycle run in ``workers``
    processes, longest first (:func:`_longest_first`; the MPC bank's design before all: its row
    waits for its plans), the robustness sweep one of them.

    With ``calibration`` (an identification of ``design`` from a rig's records) the report is of
    the calibrated design, and its page opens with the calibration (figures in
    ``out_dir/calibration/``; ``report.json`` key ``calibration``).
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    calibration_html = ""
    if calibration is not None:
        design = calibration.design
        calibration_html = calibration_section(calibration, out / "calibration").replace(
            "src='", "src='calibration/")
    steps = ["controllers started", "modes", "bode", "seed study", "controllers", "sweep", "page"]
    started = time.perf_counter()

    def tick(i: int) -> None:
        if progress:
            progress(steps[min(i, len(steps) - 1)], i, len(steps))

    tick(0)
    design_map = design_to_mapping(design)
    unshaped = _controller_row((design_map, "unshaped", 1.0, "all", latency))
    residual = unshaped["row"]["residual_vibration_m"] or 1e-3
    # mpc is the re-planner or the bank on this design: its row is theirs
    mpc_is = "mpc-replan" if design.model.first_mode_uncertainty else "mpc-bank"
    names = [n for n in REPORTED if n not in ("unshaped", "mpc-bank", "mpc")]
    with ProcessPoolExecutor(max_workers=workers) as pool:
        row = _controller_row
        jobs: dict[str, tuple[Callable[[Any], Any], Any]] = {
            "mpc-bank design": (row, (design_map, "mpc-bank", residual, "design", latency)),
            "mpc-bank": (row, (design_map, "mpc-bank", residual, "all", latency)),
            "limits": (row, (design_map, "mpc-plan", residual, "limits", latency)),
            **{n: (row, (design_map, n, residual, "all", latency)) for n in names},
            **{p: (_figures_job, (design_map, str(out), p)) for p in ("paper", "bode")},
            **{f"cycle {n}": (_cycle_job, (design_map, n)) for n in CYCLE_CONTROLLERS},
            "sweep": (_sweep_job, design_map)}
        # the bank's row builds the bank again from the plans its design leaves in the cache
        futures = _longest_first(pool, jobs, workers, after={"mpc-bank": "mpc-bank design"})
        tick(1)
        model = build_model(design)
        constants = drive_constants(design)
        report: dict[str, Any] = {"design": design_map,
                                  "constants": {k: float(v) for k, v in vars(constants).items()},
                                  "modal_table": modal_table(model)}
        tick(2)
        report["bode"] = bode_summary(model)
        bode = futures["bode"].result()
        report["bode_figures"] = bode["figures"]
        report["coupling_difference_db"] = bode["coupling_difference_db"]
        tick(3)
        report["claims"] = futures["paper"].result()["claims"]
        tick(4)
        sweep = futures["sweep"].result()
        done = {n: futures[n].result() for n in [*names, "mpc-bank"]}
        cycles = {n: futures[f"cycle {n}"].result() for n in CYCLE_CONTROLLERS}
        limits = futures["limits"].result()
    done["mpc"] = {**done[mpc_is], "row": {**done[mpc_is]["row"], "controller": "mpc",
                                            "same_as": mpc_is}}
    rows = [unshaped, *(done[n] for n in REPORTED if n != "unshaped")]
    for r in rows:
        r["row"]["distance_to_limits"] = _distances(r["row"]["settling_time_s"], limits)
    report["controllers"] = [r["row"] for r in rows]
    spec = MoveSpec.for_design(design)
    report["move"] = {"distance_m": spec.distance, "v_max_m_s": spec.v_max,
                      "a_max_m_s2": spec.a_max, "band": move_band(design, spec)}
    report["limits"] = limits
    report["planner"] = _planner_summary(report["controllers"], spec)
    _time_responses(rows, out / "responses.png")
    report["cycle"] = {"description": "out by the design's move and back, "
                                      f"{CYCLE_DWELL:g} s at each stop inside the 0.1 mm window, "
                                      "the design's end effector throughout",
                       "runs": [c.as_json() for c in cycles.values()]}
    plot_cycle(cycles["mpc-plan"]).savefig(out / "cycle.png", dpi=FIGURE_DPI)
    tick(5)
    plot_robustness(SWEEP_ERRORS, sweep.values(), controller="ei", levels={
        f"{100 * BAND_LEVEL:.0f} % of the unshaped move's residual (the bands' level)":
            BAND_LEVEL * residual,
        f"settling tolerance {1e3 * SETTLING_TOLERANCE:g} mm": SETTLING_TOLERANCE,
    }).savefig(out / "sweep.png", dpi=FIGURE_DPI)
    report["sweep"] = {"controller": "ei", "metric": "residual_vibration_m",
                       "key": "arm.youngs_modulus", "rows": sweep.rows,
                       "first_mode_error": SWEEP_ERRORS.tolist()}
    tick(6)
    if calibration is not None:
        report["calibration"] = calibration.as_json()
    (out / "report.json").write_text(json.dumps(report, indent=2, default=_json_default))
    timings = {"elapsed_s": time.perf_counter() - started, "workers": workers,
               "controllers": {r["row"]["controller"]: r["timing"] for r in rows if r["timing"]}}
    (out / "timings.json").write_text(json.dumps(timings, indent=2, default=_json_default))
    report["timings"] = timings
    page = _page(report)
    if calibration_html:
        marker = "<h2 id='summary'>"
        page = (page.replace(marker, calibration_html + "\n" + marker, 1) if marker in page
                else page.replace("</body>", calibration_html + "</body>", 1))
    (out / "index.html").write_text(page, encoding="utf-8")
    tick(7)
    return report


def _distances(settling: float | None, limits: dict[str, Any]) -> dict[str, float | None]:
    """Per cent over each of the machine's limits (``None``: no settling, or no limit)."""
    return {f"{key}_pct": (None if settling is None or limits[f"{key}_minimum_s"] is None
                           else 100.0 * (settling / limits[f"{key}_minimum_s"] - 1.0))
            for key in ("rigid", "vibration_free", "robust")}


def _planner_summary(rows: list[dict[str, Any]], spec: MoveSpec) -> dict[str, float]:
    """The minimum-time plan beside the rigid-body minimum time and the ZV- and ZVD-shaped moves."""
    by_name = {r["controller"]: r for r in rows}
    rigid = rigid_minimum_time(spec.distance, spec.v_max, spec.a_max)
    plan = by_name["mpc-plan"]["planned_duration_s"]
    return {"plan_duration_s": plan, "rigid_minimum_time_s": rigid, "gap_to_rigid_s": plan - rigid,
            "plan_settling_time_s": by_name["mpc-plan"]["settling_time_s"],
            "zv_duration_s": by_name["zv"]["planned_duration_s"],
            "zvd_duration_s": by_name["zvd"]["planned_duration_s"]}


def _json_default(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(type(value).__name__)


def _time_responses(rows: list[dict[str, Any]], path: Path) -> None:
    results = []
    for r in rows:
        series = {k: np.array(v) for k, v in r["series"].items()}
        dummy = MoveMetrics(None, None, False, None, 0.0, 0.0, 0.0, 0.0, 0.0)
        results.append(ClosedLoopResult(name=r["row"]["controller"], dt=0.0, target=0.2,
                                        series=series, sampled=series, metrics=dummy,
                                        frequency_limit_hits=0, rate_limit_hits=0))
    settling = {r["row"]["controller"]: r["row"]["settling_time_s"] for r in rows}
    plot_families(results, tip_tolerance=SETTLING_TOLERANCE, settling=settling).savefig(
        path, dpi=FIGURE_DPI)


_UNITS = {
    "rated_torque": "N m", "synchronous_speed": "rad/s", "critical_slip_speed": "rad/s",
    "breakdown_torque": "N m", "vf_gradient": "N m s/rad", "transmission_ratio": "m/rad",
    "rotor_inertia": "kg m^2", "screw_inertia": "kg m^2", "carried_mass": "kg",
    "shaft_inertia": "kg m^2", "load_torque": "N m", "drive_time_constant": "s",
}


def _fmt(value: Any, scale: float = 1.0, digits: int = 4) -> str:
    if value is None:
        return "never" if scale == 1.0 else "-"
    if isinstance(value, str):
        return html.escape(value)
    return f"{value * scale:.{digits}g}"


def _edge(value: float) -> str:
    """A band edge at the search's resolution; one at the search's limit as ``> +40 %``."""
    if abs(value) >= BAND_LIMIT - 1e-9:
        return f"{'&lt;' if value < 0 else '&gt;'} {100 * value:+.0f} %"
    return f"{100 * value:+.0f} %"


def _with_unit(value: Any, unit: str) -> str:
    """A design value for the page: numbers in engineering notation with the unit."""
    if isinstance(value, str) or unit in ("-", ""):
        return str(value)
    if isinstance(value, list | tuple):
        return ", ".join(eng(v, "") for v in value)
    return eng(value, {"m^3": "m3"}.get(unit, unit), digits=4)


def _table(header: list[str], rows: list[list[str]]) -> str:
    head = "".join(f"<th>{html.escape(h)}</th>" for h in header)
    body = "".join("<tr>" + "".join(f"<td class='num'>{c[4:]}</td>" if c.startswith("\x00num")
                                    else f"<td>{c}</td>" for c in row) + "</tr>" for row in rows)
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


_STYLE = ("body{font-family:sans-serif;max-width:1150px;margin:auto;padding:0 12px;"
          "line-height:1.4}table{border-collapse:collapse;margin:8px 0}td,th{border:1px solid "
          "#bbb;padding:3px 7px;font-size:13px;text-align:left}th{background:#f2f2f2}"
          "td.num{text-align:right;font-variant-numeric:tabular-nums}img{max-width:100%}"
          "figure{margin:14px 0}figcaption{font-size:13px;color:#333;margin-top:4px}"
          "nav ol{columns:2}.warning{background:#fff3cd;padding:6px}"
          ".ok{color:#1a7f37}.slow{color:#9a6700}.bad{color:#cf222e}")


class _Figures:
    """Numbered figures with captions."""

    def __init__(self) -> None:
        self.count = 0

    def __call__(self, src: str, caption: str) -> str:
        self.count += 1
        return (f"<figure id='figure-{self.count}'><img src='{src}' alt='Figure {self.count}'>"
                f"<figcaption><strong>Figure {self.count}.</strong> {caption}</figcaption>"
                "</figure>")


def _pct(value: float | None) -> str:
    return "-" if value is None else f"{value:+.1f} %"


def _fmt_s(value: float | None) -> str:
    return "none within the search" if value is None else f"{value:.3f} s"


def _band(r: dict[str, Any]) -> str:
    if r["band_5pct_low"] is None:
        return "-"
    if r["band_5pct_low"] == r["band_5pct_high"] == 0:
        return "narrower than the 1 % step"
    return f"{_edge(r['band_5pct_low'])} .. {_edge(r['band_5pct_high'])}"


def _verdict(settling: float | None, rigid: float, vibration_free: float | None
             ) -> tuple[str, str]:
    """A controller's settling time against the rigid-body and vibration-free limits."""
    if settling is None:
        return "bad", "does not settle within the run"
    if vibration_free is None:
        return "slow", f"{100 * (settling / rigid - 1):.0f} % over the rigid-body limit"
    over = settling / vibration_free - 1
    if over <= 0.02:
        return "ok", (f"at the vibration-free limit ({100 * over:+.1f} %; rigid-body limit "
                      f"{100 * (settling / rigid - 1):+.0f} %)")
    cls = "slow" if over <= 0.25 else "bad"
    return cls, f"{100 * over:.0f} % over the vibration-free limit"


def _plant_line(report: dict[str, Any]) -> str:
    d = report["design"]
    arm, motor = d["arm"], d["motor"]
    modes = [r["coupled_plant_hz"] for r in report["modal_table"][:3]]
    return (f"A {eng(arm['length'], 'm')} x {eng(arm['width'], 'm')} x "
            f"{eng(arm['thickness'], 'm')} arm (E {eng(arm['youngs_modulus'], 'Pa', digits=3)}, "
            f"end effector {eng(arm['tip_mass'], 'kg')}) clamped on a "
            f"{eng(d['slider']['mass'], 'kg')} slider, driven through a ball screw by a "
            f"{eng(motor['rated_power'], 'W')}, {motor['pole_pairs']}-pole-pair induction motor on "
            f"a V/f drive; first modes of the coupled plant "
            + ", ".join(f"{f:.3g}" for f in modes)
            + f" Hz, damping {100 * d['model']['damping_ratio']:g} %; {d['model']['modes']} "
            "modes, the 6-mode nonlinear Kloss plant for every controller run.")


_CLAIM_UNITS = {"_mm": " mm", "_hz": " Hz", "_s": " s", "_pct": " %"}


def _claim_numbers(numbers: dict[str, Any]) -> str:
    """The numbers behind a seed claim's verdict, per configuration, with their units."""
    def one(values: dict[str, Any]) -> str:
        out = []
        for key, value in values.items():
            suffix = next((k for k in _CLAIM_UNITS if key.endswith(k)), "")
            label = key[: len(key) - len(suffix)].replace("_", " ")
            unit = _CLAIM_UNITS.get(suffix, "")
            if isinstance(value, int | float) and not isinstance(value, bool):
                text = f"{value:.4g}{unit}"
            elif isinstance(value, list):
                text = ", ".join(f"{v:.4g}" if isinstance(v, int | float) else str(v)
                                 for v in value) + unit
            else:
                text = html.escape(str(value))
            out.append(f"{html.escape(label)} {text}")
        return "; ".join(out)

    return "<br>".join(f"<em>{html.escape(c)}</em>: {one(v)}" for c, v in numbers.items()
                       if isinstance(v, dict))


def _page(report: dict[str, Any]) -> str:
    design = report["design"]
    figure = _Figures()
    parts = ["<!DOCTYPE html><html><head><meta charset='utf-8'><title>mdfms-ctrl report</title>",
             f"<style>{_STYLE}</style></head><body>",
             "<h1>mdfms-ctrl design report</h1>",
             f"<p>Generated in {report['timings']['elapsed_s']:.1f} s.</p>"]
    # summary
    limits, move = report["limits"], report["move"]
    rigid, free = limits["rigid_minimum_s"], limits["vibration_free_minimum_s"]
    robust = limits["robust_minimum_s"]
    offsets = ", ".join(f"{100 * share * move['band']:+.0f} %" for share in BAND_POINTS)
    parts.append("<h2 id='summary'>Summary</h2>")
    parts.append(f"<p>{html.escape(_plant_line(report))}</p>")
    parts.append(
        f"<p>The move: {move['distance_m']:g} m at up to {move['v_max_m_s']:g} m/s and "
        f"{move['a_max_m_s2']:g} m/s<sup>2</sup>. The machine's own limits, each by a linear "
        f"program that no controller is part of: the rigid-body minimum time {rigid:.3f} s; the "
        f"vibration-free minimum (an ideal slider that leaves the lowest "
        f"{limits['resting_modes']} modes at rest, the tip within "
        f"{eng(limits['tip_bound_m'], 'm')}) {_fmt_s(free)}; the robust minimum (every arm of "
        f"+/-{100 * move['band']:.0f} % first-mode error within the tolerance) {_fmt_s(robust)}. "
        "Settled means slider and tip within 0.1 mm; the worst settling is over the nominal arm "
        f"and arms {offsets} off.</p>")
    rows = []
    for r in report["controllers"]:
        cls, verdict = _verdict(r["settling_time_s"], rigid, free)
        if r["broken_limits"]:
            cls, verdict = "bad", "broke a limit it was given: " + "; ".join(r["broken_limits"])
        distance = r["distance_to_limits"]
        rows.append([r["controller"] + (f" (= {r['same_as']})" if "same_as" in r else ""),
                     _num(eng(r["settling_time_s"], "s", digits=4)
                          if r["settling_time_s"] is not None else "never"),
                     _num(_pct(distance["vibration_free_pct"])),
                     _num(_pct(distance["robust_pct"])),
                     _num(eng(r["worst_band_settling_s"], "s", digits=4)
                          if r["worst_band_settling_s"] is not None else "never"),
                     _num(eng(r["peak_tip_deflection_m"], "m")),
                     f"<span class='{cls}'>{html.escape(verdict)}</span>"])
    parts.append(_table(["controller", "settling time", "from the vibration-free limit",
                         "from the robust limit", "worst over the band", "peak tip", "verdict"],
                        rows))
    parts.append("<nav><strong>Contents</strong><ol>" + "".join(
        f"<li><a href='#{_anchor(name)}'>{name}</a></li>" for name in SECTIONS[1:]) + "</ol></nav>")
    # plant
    parts.append("<h2 id='plant'>Plant</h2>")
    units = dict((k, spec.unit) for k, spec in describe_keys())
    rows = [[f"{s}.{k}", html.escape(_with_unit(v, units.get(f"{s}.{k}", "-")))]
            for s, keys in design.items() for k, v in keys.items()]
    parts.append(_table(["key", "value"], rows))
    parts.append(_table(["derived constant", "value"],
                        [[k, _num(html.escape(_with_unit(v, _UNITS[k])) if k in _UNITS
                                  else _fmt(v))] for k, v in report["constants"].items()]))
    parts.append("<h2 id='modes'>Modes</h2>")
    parts.append("<p>The clamped arm's exact modes (transcendental frequency equation, with the "
                 "tip mass), the assumed-modes (Rayleigh-Ritz) model's, and the coupled plant's "
                 "(arm, slider, screw and motor, two-way coupling).</p>")
    parts.append(_table(["mode", "exact arm [Hz]", "Rayleigh-Ritz [Hz]", "coupled plant [Hz]",
                         "damping [%]"],
                        [[str(r["mode"]), _num(_fmt(r["exact_arm_hz"], digits=6)),
                          _num(_fmt(r["rayleigh_ritz_arm_hz"], digits=6)),
                          _num(_fmt(r["coupled_plant_hz"], digits=6)),
                          _num(_fmt(r["coupled_damping"], 100, digits=3))]
                         for r in report["modal_table"]]))
    # frequency responses
    parts.append("<h2 id='frequency-responses'>Frequency responses</h2>")
    diff = report.get("coupling_difference_db", {})
    said = "; ".join(f"{k.replace('->', ' to ')} {v:.1f} dB" for k, v in diff.items())
    parts.append(figure("bode_paths.png",
                        "Magnitude (left) and phase (right) of every path that matters for "
                        "control, linearised at standstill: one-way coupling (solid, the seed's) "
                        "against two-way (dashed); dotted lines at the coupled plant's modes. "
                        "Look at the resonances: the largest difference between the couplings "
                        f"is {said or 'not computed'}."))
    parts.append(figure("bode_modes.png",
                        "Supply frequency to tip deflection with 1 to N assumed modes: each "
                        "added mode adds a resonance and leaves those below it in place, which "
                        "is what truncating the model at the controllers' 1-2 modes costs."))
    parts.append(figure("pole_zero.png",
                        "Poles (x) and zeros (o) of supply frequency to tip deflection, as "
                        "natural frequency against damping ratio, log scales: the arm's modes "
                        "and the anti-resonances between them at about 1 % damping, the drive's "
                        "real pole (damping 1) above; what sits at the origin is in the title."))
    # controllers
    parts.append("<h2 id='controllers'>Controllers</h2>")
    parts.append("<p>Every controller is designed on the design's linear V/f model and runs on "
                 "the 6-mode nonlinear plant (two-way coupling, Kloss law), whatever "
                 "<code>model.torque_law</code> above says. Band: first-mode frequency error over "
                 "which the residual vibration stays below 5 % of the unshaped move's, searched "
                 f"in 1 % steps within +/-{100 * BAND_LIMIT:.0f} % (an edge at the limit is shown "
                 f"as &gt; {100 * BAND_LIMIT:.0f} %). The EI shapers' V comes from the 0.1 mm "
                 "settling tolerance.</p>")
    rows = []
    for r in report["controllers"]:
        parts_solve = []
        timing = report["timings"]["controllers"].get(r["controller"])
        if timing:
            parts_solve.append(f"median {eng(timing['solve_time_median_s'], 's')}, p99 "
                               f"{eng(timing['solve_time_p99_s'], 's')} of "
                               f"{eng(r['sample_time_s'], 's')}")
        if "fallbacks" in r or "rejected_samples" in r:
            parts_solve.append(f"{r.get('fallbacks', 0)} fallbacks, "
                               f"{r.get('rejected_samples', 0)} rejected samples")
        rows.append([r["controller"], _num(eng(r["sample_time_s"], "s")),
                     _num(eng(r["planned_duration_s"], "s", digits=4)),
                     _num(eng(r["move_time_s"], "s", digits=4) if r["move_time_s"] is not None
                          else "never"),
                     _num(eng(r["settling_time_s"], "s", digits=4)
                          if r["settling_time_s"] is not None else "never"),
                     _num(eng(r["residual_vibration_m"], "m")),
                     _num(eng(r["peak_tip_deflection_m"], "m")),
                     _num(eng(r["peak_torque_n_m"], "N m")), _band(r),
                     "; ".join(parts_solve) or "-"])
    parts.append(_table(["controller", "sample", "planned", "move time", "settling",
                         "residual", "peak tip", "peak torque", "5 % band",
                         "solver (step time, faults)"], rows))
    warnings = [w for r in report["controllers"] for w in r.get("warnings", [])]
    if warnings:
        parts.append("<p class='warning'><strong>Warning:</strong> "
                     + "; ".join(html.escape(w) for w in warnings) + ".</p>")
    p = report["planner"]
    parts.append(f"<p>Planner: the minimum-time plan lasts {p['plan_duration_s']:.3f} s against the "
                 f"rigid-body minimum time {p['rigid_minimum_time_s']:.3f} s (gap "
                 f"{p['gap_to_rigid_s']:.3f} s); the ZV- and ZVD-shaped moves last "
                 f"{p['zv_duration_s']:.3f} s and {p['zvd_duration_s']:.3f} s. <code>mpc-bank</code> "
                 "is the adaptive bank (docs/notes, note 8; <code>mpc</code> is the "
                 "bank on a design that states no uncertainty, and re-plans on line on one that "
                 "does, as the seed design does: section 13); its step time is the estimator "
                 "and the QP together, per sample.</p>")
    parts.append("<h2 id='time-responses'>Time responses</h2>")
    parts.append(figure("responses.png",
                        "Every controller on the reference move, by family, on a common time "
                        "axis: slider position, tip deflection, and the tip deflection's "
                        "magnitude on a log scale with the 0.1 mm band shaded; a dot on the "
                        "band's edge marks where each run settles (slider and tip within "
                        "0.1 mm for good). Look at how much of each move is left ringing after "
                        "the slider arrives."))
    parts.append("<h2 id='pick-and-place-cycle'>Pick-and-place cycle</h2>")
    cycle = report["cycle"]
    cycle_rows = [[f"<code>{r['controller']}</code>", _fmt_s(r["cycle_time_s"]),
                   "-" if r["cycles_per_minute"] is None else f"{r['cycles_per_minute']:.2f}",
                   ", ".join(_fmt_s(g["settling_time_s"]) for g in r["segments"])]
                  for r in cycle["runs"]]
    parts.append(f"<p>The cycle: {html.escape(cycle['description'])}; each segment run by its "
                 "own controller, designed for that segment's move, the plant carried from one "
                 "segment into the next (<code>mdfms-ctrl cycle</code>).</p>")
    parts.append(_table(["controller", "cycle time", "cycles per minute",
                         "each segment's settling"], cycle_rows))
    parts.append(figure("cycle.png",
                        "The cycle under the minimum-time plan: slider position with its stops, "
                        "tip deflection with the 0.1 mm window shaded grey, supply frequency; each "
                        "stop's time inside the window, until the next move starts, shaded green. "
                        "Look at how soon after each arrival the tip is inside the window."))
    parts.append("<h2 id='sensitivity'>Sensitivity</h2>")
    parts.append(figure("sensitivity.png",
                        "The input shapers' residual vibration against the ratio of the actual "
                        "to the design first-mode frequency (linear, first mode only): the width "
                        "under the 5 % line is each shaper's robustness, paid for in duration."))
    parts.append("<h2 id='robustness-sweep'>Robustness sweep</h2>")
    parts.append(figure("sweep.png",
                        "The EI shaper (designed on the nominal arm, V from the 0.1 mm settling "
                        "tolerance, as in the controllers' table) on 25 arms whose first-mode "
                        "frequency is off by -30 % .. +30 % (Young's modulus scaled by the "
                        "square), on the nonlinear plant: residual tip vibration in mm on a log "
                        "scale, the nominal arm starred, with the bands' 5 % level and the "
                        "0.1 mm settling tolerance. Where the curve is under a line, the shaper "
                        "meets it."))
    parts.append("<h2 id='seed-claims'>Seed claims</h2>")
    parts.append("<p>Each of the seed's claims checked on the seed's own equations "
                 "(<em>seed</em>) and on the corrected model (<em>corrected</em>, "
                 "docs/paper.md); the numbers are the ones the verdict rests on.</p>")
    rows = []
    for c in report["claims"]:
        per = c["per_configuration"]
        verdict = (html.escape(per["seed"]) if per["seed"] == per["corrected"] else
                   f"seed: {html.escape(per['seed'])}; corrected: {html.escape(per['corrected'])}")
        link = f"<a href='paper/{c['figure'][:4]}.png'>{html.escape(c['figure'])}</a>"
        rows.append([html.escape(c["claim"]), link, verdict,
                     _claim_numbers(c.get("numbers", {})), html.escape(c["assumption"])])
    parts.append(_table(["claim", "figure", "verdict", "numbers", "assumption"], rows))
    parts.append("</body></html>")
    return "\n".join(parts)


def _num(text: str) -> str:
    """A table cell aligned as a number."""
    return f"\x00num{text}"


def _anchor(name: str) -> str:
    return name.lower().replace(" ", "-")


def calibration_section(result: IdentificationResult, out_dir: str | Path) -> str:
    """The calibration as an HTML section (its figures saved into ``out_dir``): the estimates
    with their intervals and where they came from, separability, the fit per channel, the modes
    of the calibrated design beside the design's, and the figures."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    parts = ["<h2 id='calibration'>Calibration from records</h2>",
             "<p>Records: " + ", ".join(html.escape(r) for r in result.records) + ".</p>"]
    rows = []
    for key, value in result.estimates.items():
        low, high = result.intervals[key]
        jac, boot = result.standard_errors[key]
        rows.append([html.escape(key), f"{value:.6g}", f"{low:.6g} .. {high:.6g}",
                     f"{jac:.3g}", "-" if math.isnan(boot) else f"{boot:.3g}"])
    parts.append(_table(["parameter (SI)", "estimate", "95 % interval", "s.e. (Jacobian)",
                         "s.e. (bootstrap)"], rows))
    notes = [*result.not_separable, *(f"{k}: {v}" for k, v in result.held.items())]
    if notes:
        parts.append("<p class='warning'><strong>Note:</strong> "
                     + "; ".join(html.escape(n) for n in notes) + ".</p>")
    parts.append(_table(["record", "channel", "NRMSE", "VAF [%]"],
                        [[html.escape(f["record"]), f["channel"], f"{f['nrmse']:.4f}",
                          f"{f['vaf_pct']:.2f}"] for f in result.fit]))
    parts.append(_table(["mode", "design [Hz]", "identified [Hz]", "95 % interval [Hz]",
                         "design damping", "identified damping"],
                        [[str(m["index"]), f"{m['design_freq_hz']:.5g}",
                          f"{m['identified_freq_hz']:.5g}",
                          " .. ".join(f"{v:.5g}" for v in m.get("freq_interval_hz", [])) or "-",
                          f"{m['design_damping']:.4f}", f"{m['identified_damping']:.4f}"]
                         for m in result.modes]))
    for name, fig in identification_figures(result).items():
        fig.savefig(out / f"{name}.png", dpi=90)
        parts.append(f"<figure><img src='{name}.png' alt='{name}'><figcaption>"
                     f"{html.escape(name.replace('_', ' '))}</figcaption></figure>")
    return "\n".join(parts)


def write_identification_report(result: IdentificationResult, out_dir: str | Path) -> Path:
    """A short offline HTML page of an identification (``identify --report DIR``)."""
    out = Path(out_dir)
    body = calibration_section(result, out)
    page = ("<!doctype html><html><head><meta charset='utf-8'><title>mdfms-ctrl identification"
            "</title><style>body{font-family:sans-serif;max-width:1000px;margin:auto}"
            "table{border-collapse:collapse}td,th{border:1px solid #ccc;padding:2px 6px}"
            "img{max-width:100%}.warning{background:#fff3cd;padding:6px}</style></head><body>"
            f"<h1>Identification</h1>{body}</body></html>")
    index = out / "index.html"
    index.write_text(page, encoding="utf-8")
    return index
