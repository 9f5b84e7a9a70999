"""Monte Carlo robustness study: controllers on arms, payloads, damping, friction and drives that are
none of their design points.

Each point draws, with a fixed seed (SEED below), the first-mode frequency error uniformly in
-30..+30 % (redrawn while within 0.3 % of a member of the MPC's bank or of a node of the 1.25 %
grid that designs/mpc.py uses), the tip mass in 0.02-0.15 kg, the damping ratio in 0.5-3 %, the slider
friction x0.5-x2 and the drive's slip gradient +/-20 % (the rated slip scaled by its inverse); every
other point also has a one-sample computation delay in the loop (column ``delay``). The controllers
are designed on the nominal design and run on the seed move (0.2 m, 0.15 m/s, 2 m/s^2) at their own
sample time; on the points with the delay they are designed for it (``MoveSpec.compute_delay``: a
computer's delay is known; the feedback designs predict across it and see the strain through the
roll-off, docs/notes, note 14), and the move starts when the first command arrives.
Beside each point: the arm's own vibration-free minimum time, the planner's minimum-time plan on
that arm's model under the same limits (its LP limit).

Writes ``robustness.csv`` (one row per point and controller), ``robustness.json``, ``robustness.md``
(median, 95th percentile and worst settling time per controller, with and without the delay, and the
points that never settled) and ``robustness.png``.

``--latency model`` (the default) has ``mpc-replan``'s re-plans done within the latency they are
given (``MoveSpec.latency``): results that do not depend on the machine or its load;
``--latency wall`` times them on this computer, and a re-plan that took longer is applied when it
is ready, as on a real computer (columns ``late_replans``, and ``late_rebases``: rebases slower than
their lead, ``ReplanSettings.rebase``).

Run: python designs/robustness.py OUT_DIR [--points 200] [--controllers zv,lqg,mpc,mpc-replan]
[--workers 2] [--first-mode-only] [--latency model|wall]
"""

import argparse
import csv
import json
import math
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

import mdfms_ctrl as mc
from mdfms_ctrl.console import progress_bar
from mdfms_ctrl.control.planner import minimum_time_plan
from mdfms_ctrl.control.spec import MODEL_BANK, design_model
from mdfms_ctrl.model.simulate import load_compiled_loop
from mdfms_ctrl.threads import single_threaded_blas

DESIGN = mc.load_design()
SEED = 2026
CONTROLLERS = ("zv", "lqg", "mpc", "mpc-replan")
AWAY = 0.003  # first-mode errors this close to a bank member or a 1.25 % grid node are redrawn
RUN = 7.0  # simulated seconds per move


def draw(rng: np.random.Generator, count: int, first_mode_only: bool = False) -> list[dict]:
    """The study's points (module docstring); ``first_mode_only``: the same first-mode errors,
    everything else nominal and no delay."""
    nodes = np.concatenate([np.asarray(MODEL_BANK), np.arange(-0.3, 0.3001, 0.0125)])
    points = []
    for i in range(count):
        error = rng.uniform(-0.3, 0.3)
        while np.min(np.abs(nodes - error)) < AWAY:
            error = rng.uniform(-0.3, 0.3)
        points.append({"first_mode_error": float(error),
                       "tip_mass_kg": float(rng.uniform(0.02, 0.15)),
                       "damping": float(rng.uniform(0.005, 0.03)),
                       "friction_factor": float(math.exp(rng.uniform(math.log(0.5), math.log(2)))),
                       "slip_gradient_factor": float(rng.uniform(0.8, 1.2)),
                       "delay": i % 2})
        if first_mode_only:
            points[-1].update(tip_mass_kg=DESIGN.arm.tip_mass, damping=DESIGN.model.damping_ratio,
                              friction_factor=1.0, slip_gradient_factor=1.0, delay=0)
    return points


def lp_limit(plant: mc.Design) -> float | None:
    """The arm's own vibration-free minimum time: the planner's shortest plan on its model under
    the move's and the drive's limits, with no tip bound (None if there is none within 3 s)."""
    spec = mc.MoveSpec(dt=0.005)
    model = design_model(plant, spec)
    try:
        return minimum_time_plan(model, distance=spec.distance, dt=spec.dt, v_max=spec.v_max,
                                 a_max=spec.a_max, longest=3.0).duration
    except mc.SolverError:
        return None


def plant_of(point: dict) -> mc.Design:
    motor = DESIGN.motor
    sync = 60 * motor.rated_frequency / motor.pole_pairs
    rated_slip = 1 - motor.rated_speed_rpm / sync
    return mc.scale_first_mode(DESIGN, point["first_mode_error"]).replace(**{
        "arm.tip_mass": point["tip_mass_kg"], "model.damping_ratio": point["damping"],
        "slider.friction": DESIGN.slider.friction * point["friction_factor"],
        "motor.rated_speed_rpm": sync * (1 - rated_slip / point["slip_gradient_factor"])})


_SETUPS: dict = {}


def _spec(name: str, delay: int, latency: str = "model") -> mc.MoveSpec:
    """The controller's spec: its sample time, designed for the loop's delay."""
    return mc.MoveSpec(dt=mc.default_sample_time(name), compute_delay=delay, latency=latency)


def run_point(job: tuple[dict, tuple[str, ...], str]) -> list[dict]:
    """One point's rows: its LP limit and each controller's settling time (controllers are
    designed once per process)."""
    point, names, latency = job
    load_compiled_loop()  # hundreds of short moves a process: the compiled plant pays for its load
    with single_threaded_blas():  # one core per process
        return _run_point(point, names, latency)


def _run_point(point: dict, names: tuple[str, ...], latency: str = "model") -> list[dict]:
    delay = point["delay"]
    for name in names:
        if (name, delay) not in _SETUPS:
            _SETUPS[name, delay] = mc.make_controller(name, DESIGN, _spec(name, delay, latency))
    plant = plant_of(point)
    limit = lp_limit(plant)
    rows = []
    for name in names:
        result = mc.simulate_move(_SETUPS[name, delay], plant, _spec(name, delay), duration=RUN,
                                  delay_samples=delay)
        stats = result.controller_stats
        rows.append({**point, "controller": name, "lp_limit_s": limit,
                     "settling_time_s": result.metrics.settling_time,
                     "fallbacks": stats.get("fallbacks", 0),
                     "late_replans": stats.get("late_replans", 0),
                     "late_rebases": stats.get("late_rebases", 0)})
    return rows


def main(out: Path, count: int, names: tuple[str, ...], workers: int,
         first_mode_only: bool, latency: str = "model") -> None:
    out.mkdir(parents=True, exist_ok=True)
    points = draw(np.random.default_rng(SEED), count, first_mode_only)
    rows: list[dict] = []
    bar = progress_bar("points")
    with ProcessPoolExecutor(workers) as pool:
        for i, point_rows in enumerate(pool.map(run_point, [(p, names, latency) for p in points])):
            rows.extend(point_rows)
            if bar:
                bar(i + 1, len(points))
    with open(out / "robustness.csv", "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    summary = _summary(rows, names)
    (out / "robustness.json").write_text(json.dumps({"seed": SEED, "points": len(points),
                                                    "first_mode_only": first_mode_only,
                                                    "latency": latency,
                                                    "summary": summary, "rows": rows}, indent=2))
    (out / "robustness.md").write_text(_table(summary, len(points)))
    _plot(rows, names, out / "robustness.png")
    print(_table(summary, len(points)))


def _summary(rows: list[dict], names: tuple[str, ...]) -> list[dict]:
    out = []
    for name in names:
        for delay in (0, 1):
            picked = [r for r in rows if r["controller"] == name and r["delay"] == delay]
            if not picked:
                continue
            settled = np.array([r["settling_time_s"] for r in picked
                                if r["settling_time_s"] is not None])
            gaps = np.array([r["settling_time_s"] - r["lp_limit_s"] for r in picked
                             if r["settling_time_s"] is not None and r["lp_limit_s"] is not None])
            out.append({"controller": name, "delay_samples": delay, "points": len(picked),
                        "never_settled": len(picked) - len(settled),
                        "median_s": float(np.median(settled)) if len(settled) else None,
                        "p95_s": float(np.percentile(settled, 95)) if len(settled) else None,
                        "worst_s": float(settled.max()) if len(settled) else None,
                        "median_over_lp_limit_s": float(np.median(gaps)) if len(gaps) else None})
    return out


def _table(summary: list[dict], count: int) -> str:
    def fmt(v):
        return "-" if v is None else f"{v:.3f}"

    lines = [f"Monte Carlo robustness study: {count} points, seed {SEED} (designs/robustness.py)", "",
             "| controller | delay | points | never settled | median [s] | p95 [s] | worst [s] | "
             "median - LP limit [s] |", "|---|---|---|---|---|---|---|---|"]
    for s in summary:
        lines.append(f"| {s['controller']} | {s['delay_samples']} | {s['points']} | "
                     f"{s['never_settled']} | {fmt(s['median_s'])} | {fmt(s['p95_s'])} | "
                     f"{fmt(s['worst_s'])} | {fmt(s['median_over_lp_limit_s'])} |")
    return "\n".join(lines) + "\n"


def _plot(rows: list[dict], names: tuple[str, ...], path: Path) -> None:
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.5), sharey=True, layout="constrained")
    for ax, delay in zip(axes, (0, 1), strict=True):
        limits = sorted({(r["first_mode_error"], r["lp_limit_s"]) for r in rows
                         if r["delay"] == delay and r["lp_limit_s"] is not None})
        ax.plot([100 * e for e, _ in limits], [v for _, v in limits], "k.", ms=4,
                label="LP limit (the arm's own minimum time)")
        for name, marker in zip(names, "os^dvx", strict=False):
            picked = [r for r in rows if r["controller"] == name and r["delay"] == delay]
            ax.plot([100 * r["first_mode_error"] for r in picked],
                    [r["settling_time_s"] if r["settling_time_s"] is not None else np.nan
                     for r in picked], marker, ms=4, alpha=0.7, label=name)
        ax.set_xlabel("first-mode frequency error of the plant [%]")
        ax.set_title(f"{'one-sample' if delay else 'no'} computation delay")
        ax.grid(True, alpha=0.3)
    axes[0].set_ylabel("settling time to 0.1 mm [s] (missing: never)")
    axes[0].legend(fontsize=8)
    fig.savefig(path, dpi=100)
    plt.close(fig)


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", type=Path)
    parser.add_argument("--points", type=int, default=200)
    parser.add_argument("--controllers", default=",".join(CONTROLLERS),
                        help="comma-separated controller names")
    parser.add_argument("--workers", type=int, default=1, help="processes (one core each)")
    parser.add_argument("--first-mode-only", action="store_true",
                        help="vary only the first mode (tip mass, damping, friction, drive "
                        "nominal, no delay)")
    parser.add_argument("--latency", choices=("model", "wall"), default="model",
                        help="mpc-replan's re-plans done within their latency (model: results "
                        "independent of the machine's load) or timed on this computer (wall)")
    args = parser.parse_args()
    main(args.out, args.points, tuple(args.controllers.split(",")), args.workers,
         args.first_mode_only, args.latency)
