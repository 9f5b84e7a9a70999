"""The main job: one command that tells everything about a manipulator, as an offline HTML page.

:func:`write_report` runs, on a design (the seed plant by default): the modal analysis, the Bode plots,
the seed's study, every controller on the reference move (0.2 m, 0.15 m/s, 2 m/s^2), each controller's
band of first-mode frequency error over which its residual vibration stays below 5 % of the unshaped
move's, and a robustness sweep; it writes ``index.html`` (figures beside it as PNG, so it opens
offline) and ``report.json``.
"""

from __future__ import annotations

import html
import json
import math
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from .analysis import bode_summary, modal_table
from .console import eng
from .controllers import (
    CONTROLLERS,
    MoveSpec,
    default_sample_time,
    error_band,
    make_controller,
    simulate_move,
)
from .drive import drive_constants
from .identification import IdentificationResult
from .paper import write_paper
from .parameters import Design, describe_keys, design_from_mapping, design_to_mapping
from .planner import rigid_minimum_time
from .plant import build_model
from .plotting import identification_figures, plot_overlay, plot_sensitivity, save_bode_figures
from .shaping import SHAPER_KINDS, single_mode_shaper
from .sweep import grid_points, parse_axis, run_sweep

__all__ = ["SECTIONS", "calibration_section", "write_identification_report", "write_report"]

SECTIONS = ("Plant", "Modes", "Frequency responses", "Controllers", "Time responses",
            "Sensitivity", "Robustness sweep", "Seed claims")
SETTLING_TOLERANCE = 1e-4
"""The settling tolerance of the tip, m (the metrics' 0.1 mm), from which the EI shapers' V is set."""
BAND_RESOLUTION = 0.01
"""The band search's resolution (a fraction): bands are printed to it."""
BAND_LEVEL = 0.05
"""Residual vibration, as a fraction of the unshaped move's, that bounds a controller's band."""
BAND_LIMIT = 0.4
"""The band is searched within +/-40 % of first-mode error (a band at the limit is at least that
wide): past it the MPC's plants take seconds each to simulate, its solver at its iteration limit."""


def _controller_row(task: tuple[dict, str, float]) -> dict[str, Any]:
    """One controller on the nominal plant and its 5 % band (a picklable unit of work)."""
    design_map, name, unshaped_residual = task
    design = design_from_mapping(design_map)
    # the EI family's V from the settling tolerance, as docs/controllers.md designs them (with V at
    # the band's own 5 % they never settled)
    spec = MoveSpec(dt=default_sample_time(name), tip_tolerance=SETTLING_TOLERANCE)
    setup = make_controller(name, design, spec)
    result = simulate_move(setup, design, spec)
    level = BAND_LEVEL * unshaped_residual

    def accept(r: Any) -> bool:
        return r.metrics.residual_vibration is not None and r.metrics.residual_vibration <= level

    band = None if name == "unshaped" else error_band(setup, design, spec, accept,
                                                      limit=BAND_LIMIT,
                                                      resolution=BAND_RESOLUTION)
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
    }
    if "step_time_median_s" in stats:
        row["solve_time_median_s"] = stats["step_time_median_s"]
        row["solve_time_p99_s"] = stats["step_time_p99_s"]
    for key in ("fallbacks", "rejected_samples", "solver_outcomes"):
        if key in stats:
            row[key] = stats[key]
    row["warnings"] = result.warnings()
    return {"row": row, "series": {k: result.series[k].tolist() for k in
                                   ("t", "slider_pos", "tip_deflection")}}


def write_report(design: Design, out_dir: str | Path, *, workers: int = 2,
                 progress: Callable[[str, int, int], None] | None = None,
                 calibration: IdentificationResult | None = None) -> dict[str, Any]:
    """Write ``index.html`` and ``report.json`` into ``out_dir``; returns the report's data.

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
    steps = ["modes", "bode", "seed study", "controllers", "sweep", "page"]
    started = time.perf_counter()

    def tick(i: int) -> None:
        if progress:
            progress(steps[min(i, len(steps) - 1)], i, len(steps))

    tick(0)
    model = build_model(design)
    constants = drive_constants(design)
    report: dict[str, Any] = {"design": design_to_mapping(design),
                              "constants": {k: float(v) for k, v in vars(constants).items()},
                              "modal_table": modal_table(model)}
    tick(1)
    report["bode"] = bode_summary(model)
    report["bode_figures"] = save_bode_figures(design, out)
    tick(2)
    paper = write_paper(design, out / "paper")
    report["claims"] = paper["claims"]
    tick(3)
    design_map = design_to_mapping(design)
    unshaped = _controller_row((design_map, "unshaped", 1.0))
    residual = unshaped["row"]["residual_vibration_m"] or 1e-3
    # the longest job (the MPC's bank, about 10 s to build) first, so the others fill the other worker
    names = sorted((n for n in CONTROLLERS if n != "unshaped"), key=lambda n: n != "mpc")
    with ProcessPoolExecutor(max_workers=workers) as pool:
        done = dict(zip(names, pool.map(_controller_row, [(design_map, n, residual)
                                                           for n in names]), strict=True))
    rows = [unshaped, *(done[n] for n in CONTROLLERS if n != "unshaped")]
    report["controllers"] = [r["row"] for r in rows]
    report["planner"] = _planner_summary(report["controllers"])
    _time_responses(rows, out / "responses.png")
    mode1 = (float(model.arm_frequencies[0] / (2 * math.pi)), design.model.damping_ratio)
    plot_sensitivity({k: single_mode_shaper(k, *mode1) for k in SHAPER_KINDS}, *mode1).savefig(
        out / "sensitivity.png", dpi=100)
    tick(4)
    points = grid_points([parse_axis(
        f"arm.youngs_modulus={design.arm.youngs_modulus * 0.49}:"
        f"{design.arm.youngs_modulus * 1.69}:25")])
    sweep = run_sweep(design, points, controller="ei", metric="residual_vibration",
                      workers=workers)
    sweep.figure().savefig(out / "sweep.png", dpi=100)
    report["sweep"] = {"controller": "ei", "metric": "residual_vibration_m",
                       "key": "arm.youngs_modulus", "rows": sweep.rows}
    tick(5)
    if calibration is not None:
        report["calibration"] = calibration.as_json()
    report["elapsed_s"] = time.perf_counter() - started
    (out / "report.json").write_text(json.dumps(report, indent=2, default=_json_default))
    page = _page(report)
    if calibration_html:
        marker = "<h2 id='plant'>"
        page = (page.replace(marker, calibration_html + "\n" + marker, 1) if marker in page
                else page.replace("</body>", calibration_html + "</body>", 1))
    (out / "index.html").write_text(page, encoding="utf-8")
    tick(6)
    return report


def _planner_summary(rows: list[dict[str, Any]]) -> dict[str, float]:
    """The minimum-time plan beside the rigid-body minimum time and the ZV- and ZVD-shaped moves."""
    spec = MoveSpec()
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
    from .closed_loop import ClosedLoopResult
    from .metrics import MoveMetrics

    results = []
    for r in rows:
        series = {k: np.array(v) for k, v in r["series"].items()}
        dummy = MoveMetrics(None, None, False, None, 0.0, 0.0, 0.0, 0.0, 0.0)
        results.append(ClosedLoopResult(name=r["row"]["controller"], dt=0.0, target=0.2,
                                        series=series, sampled=series, metrics=dummy,
                                        frequency_limit_hits=0, rate_limit_hits=0))
    plot_overlay(results, title="Every controller on the reference move").savefig(path, dpi=100)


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
    body = "".join("<tr>" + "".join(f"<td>{c}</td>" for c in row) + "</tr>" for row in rows)
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def _page(report: dict[str, Any]) -> str:
    design = report["design"]
    parts = ["<!DOCTYPE html><html><head><meta charset='utf-8'><title>mdfms-ctrl report</title>",
             "<style>body{font-family:sans-serif;max-width:1100px;margin:auto}"
             "table{border-collapse:collapse;margin:8px 0}td,th{border:1px solid #bbb;"
             "padding:3px 7px;font-size:13px}img{max-width:100%}</style></head><body>",
             "<h1>mdfms-ctrl design report</h1>",
             f"<p>Generated in {report['elapsed_s']:.1f} s.</p>"]
    parts.append("<h2 id='plant'>Plant</h2>")
    units = dict((k, spec.unit) for k, spec in describe_keys())
    rows = [[f"{s}.{k}", html.escape(_with_unit(v, units.get(f"{s}.{k}", "-")))]
            for s, keys in design.items() for k, v in keys.items()]
    parts.append(_table(["key", "value"], rows))
    parts.append(_table(["derived constant", "value", "unit"],
                        [[k, _fmt(v), _UNITS.get(k, "-")] for k, v in report["constants"].items()]))
    parts.append("<h2 id='modes'>Modes</h2>")
    parts.append(_table(["mode", "exact arm [Hz]", "Rayleigh-Ritz [Hz]", "coupled plant [Hz]",
                         "damping"],
                        [[str(r["mode"]), _fmt(r["exact_arm_hz"], digits=8),
                          _fmt(r["rayleigh_ritz_arm_hz"], digits=8),
                          _fmt(r["coupled_plant_hz"], digits=8), _fmt(r["coupled_damping"])]
                         for r in report["modal_table"]]))
    parts.append("<h2 id='frequency-responses'>Frequency responses</h2>")
    for name in report["bode_figures"]:
        parts.append(f"<figure><img src='{name}' alt='{name}'><figcaption>{name}</figcaption>"
                     "</figure>")
    parts.append("<h2 id='controllers'>Controllers</h2>")
    parts.append("<p>0.2 m, 0.15 m/s, 2 m/s<sup>2</sup>. Every controller is designed on the "
                 "design's linear V/f model and runs on the 6-mode nonlinear plant (two-way "
                 "coupling, Kloss law), whatever <code>model.torque_law</code> above says. Band: "
                 "first-mode frequency error over which the residual vibration stays below 5 % "
                 "of the unshaped move's, searched in 1 % steps within +/-40 % (an edge at the "
                 "limit is shown as &gt; 40 %). The EI shapers' V comes from the 0.1 mm settling "
                 "tolerance.</p>")
    rows = []
    for r in report["controllers"]:
        band = "-" if r["band_5pct_low"] is None else (
            "narrower than the 1 % step" if r["band_5pct_low"] == r["band_5pct_high"] == 0 else
            f"{_edge(r['band_5pct_low'])} .. {_edge(r['band_5pct_high'])}")
        parts_solve = []
        if "solve_time_median_s" in r:
            parts_solve.append(f"median {1e6 * r['solve_time_median_s']:.0f} us, p99 "
                               f"{1e6 * r['solve_time_p99_s']:.0f} us of "
                               f"{1e3 * r['sample_time_s']:.0f} ms")
        if "fallbacks" in r or "rejected_samples" in r:
            parts_solve.append(f"{r.get('fallbacks', 0)} fallbacks, "
                               f"{r.get('rejected_samples', 0)} rejected samples")
        solve = "; ".join(parts_solve) or "-"
        rows.append([r["controller"], _fmt(r["planned_duration_s"]), _fmt(r["move_time_s"]),
                     _fmt(r["settling_time_s"]),
                     _fmt(r["residual_vibration_m"], 1e3), _fmt(r["peak_tip_deflection_m"], 1e3),
                     _fmt(r["peak_torque_n_m"]), band, solve])
    parts.append(_table(["controller", "planned [s]", "move time [s]", "settling [s]",
                         "residual [mm]", "peak tip [mm]", "peak torque [N m]", "5 % band",
                         "solver (step time, faults)"], rows))
    warnings = [w for r in report["controllers"] for w in r.get("warnings", [])]
    if warnings:
        parts.append("<p class='warning'><strong>Warning:</strong> "
                     + "; ".join(html.escape(w) for w in warnings) + ".</p>")
    p = report["planner"]
    parts.append(f"<p>Planner: the minimum-time plan lasts {p['plan_duration_s']:.3f} s against the "
                 f"rigid-body minimum time {p['rigid_minimum_time_s']:.3f} s (gap "
                 f"{p['gap_to_rigid_s']:.3f} s); the ZV- and ZVD-shaped moves last "
                 f"{p['zv_duration_s']:.3f} s and {p['zvd_duration_s']:.3f} s. <code>mpc</code> is "
                 "the adaptive bank (docs/controllers.md, section 8); its solve time is the "
                 "median step.</p>")
    parts.append("<h2 id='time-responses'>Time responses</h2><img src='responses.png' "
                 "alt='responses'>")
    parts.append("<h2 id='sensitivity'>Sensitivity</h2><img src='sensitivity.png' "
                 "alt='sensitivity'>")
    parts.append("<h2 id='robustness-sweep'>Robustness sweep</h2><p>EI shaper, residual "
                 "vibration over Young's modulus (first-mode frequency -30 % .. +30 %).</p>"
                 "<img src='sweep.png' alt='sweep'>")
    parts.append("<h2 id='seed-claims'>Seed claims</h2>")
    parts.append(_table(["claim", "figure", "verdict", "seed", "corrected", "assumption"],
                        [[html.escape(c["claim"]), c["figure"], c["verdict"],
                          c["per_configuration"]["seed"], c["per_configuration"]["corrected"],
                          html.escape(c["assumption"])] for c in report["claims"]]))
    parts.append("<p>Figures of the seed study: " + ", ".join(
        f"<a href='paper/fig{k}.png'>fig{k}</a>" for k in range(2, 10)) + "</p>")
    parts.append("</body></html>")
    return "\n".join(parts)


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
