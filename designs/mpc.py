"""MPC robustness: the adaptive bank, the single-model MPC and the LQG over first-mode errors.

Settling time of the seed move against the first-mode frequency error of the simulated plant, on a
grid over -30 % .. +30 % (the seed design's band), with the 2.8 s line; the responses at -30 %; the
bank's
plans and which member the supervisor picked at every error.

Run: python designs/mpc.py OUT_DIR [--step 0.0125]   (copy and edit: design, move, bank at the top)
"""

import argparse
import dataclasses
import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

import mdfms_ctrl as mc
from mdfms_ctrl.console import progress_bar
from mdfms_ctrl.control.adaptive import AdaptiveMPC
from mdfms_ctrl.control.spec import MODEL_BANK

DESIGN = mc.load_design()
SPEC = mc.MoveSpec(dt=mc.default_sample_time("mpc-bank"))  # 0.2 m, 0.15 m/s, 2 m/s^2, 5 ms
BANK = MODEL_BANK  # first-mode frequency errors of the adaptive MPC's models
LIMIT = 2.8  # the settling limit the bank is held to over +/-30 %, s
RUN = 8.0  # simulated seconds per plant (a settling time needs 2 s of run after it)
CONTROLLERS = {
    "mpc (adaptive bank)": ("mpc-bank", dataclasses.replace(SPEC, model_bank=BANK)),
    "mpc (single model)": ("mpc-bank", dataclasses.replace(SPEC, model_bank=(0.0,))),
    "lqg": ("lqg", SPEC),
}


def main(out: Path, step: float) -> None:
    out.mkdir(parents=True, exist_ok=True)
    errors = np.round(np.arange(-0.3, 0.3 + step / 2, step), 6)
    rows, curves, at_minus_30, bank = [], {}, [], None
    bar = progress_bar("plants")  # on a terminal only
    for index, (label, (name, spec)) in enumerate(CONTROLLERS.items()):
        setup = mc.make_controller(name, DESIGN, spec)
        settle = []
        for j, error in enumerate(errors):
            if bar:
                bar(index * len(errors) + j + 1, len(CONTROLLERS) * len(errors))
            result = mc.simulate_move(setup, mc.scale_first_mode(DESIGN, float(error)), spec,
                                      duration=RUN)
            m, stats = result.metrics, result.controller_stats
            settle.append(np.nan if m.settling_time is None else m.settling_time)
            rows.append({"controller": label, "first_mode_error": float(error),
                         "settling_time_s": m.settling_time,
                         "peak_tip_deflection_mm": 1e3 * m.peak_tip_deflection,
                         "identified_frequency_error": stats.get("identified_frequency_error"),
                         "fallbacks": stats.get("fallbacks")})
            if error == errors[0]:
                result.name = f"{label}, plant {100 * error:+.0f} %"
                at_minus_30.append(result)
        curves[label] = np.array(settle)
        if isinstance(setup.controller, AdaptiveMPC):
            bank = setup.controller
    _plot_settling(errors, curves, out / "mpc_robustness.png")
    mc.plot_overlay(at_minus_30, title="First mode 30 % below the design model").savefig(
        out / "mpc_responses.png", dpi=110)
    plt.close("all")
    lines = ["| controller | worst settle s | at error % | not settled in the run |",
             "|---|---|---|---|"]
    for label, settle in curves.items():
        worst = int(np.nanargmax(settle)) if np.any(np.isfinite(settle)) else 0
        lines.append(f"| {label} | {np.nanmax(settle):.3f} | {100 * errors[worst]:+.2f} | "
                     f"{int(np.sum(np.isnan(settle)))} of {len(settle)} |")
    (out / "mpc_metrics.md").write_text("\n".join(lines) + "\n")
    (out / "mpc_metrics.json").write_text(json.dumps(rows, indent=2))
    (out / "mpc_parameters.json").write_text(json.dumps({
        "design": mc.design_to_mapping(DESIGN), "sample_time_s": SPEC.dt,
        "model_bank": list(BANK),
        "supervisor": None if bank is None else dataclasses.asdict(bank.settings),
        "plan_duration_s": None if bank is None else {
            f"{e:+.3f}": len(np.trim_zeros(m.reference.feedforward, "b")) * SPEC.dt
            for e, m in zip(bank.frequency_errors, bank.members, strict=True)},
        "error_grid_step": step}, indent=2))
    print("\n".join(lines))


def _plot_settling(errors, curves, path: Path) -> None:
    fig, ax = plt.subplots(figsize=(8, 4.5))
    for label, settle in curves.items():
        ax.plot(100 * errors, settle, marker="o", markersize=3, label=label)
    ax.axhline(LIMIT, color="k", linestyle="--", linewidth=1, label=f"{LIMIT} s")
    ax.set_xlabel("first-mode frequency error of the plant [%]")
    ax.set_ylabel(f"settling time [s] (gaps: not settled in {RUN:.0f} s)")
    ax.set_title("Settling to 0.1 mm of the 0.2 m seed move")
    ax.grid(True, alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", nargs="?", default="out/mpc", type=Path)
    parser.add_argument("--step", type=float, default=0.0125,
                        help="spacing of the first-mode error grid (fraction)")
    args = parser.parse_args()
    main(args.out, args.step)
