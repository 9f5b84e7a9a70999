"""Input shaping on the seed plant: metrics table, time responses, sensitivity curves, settling bands.

Run: python designs/shaping.py OUT_DIR   (copy and edit: the design and the move are at the top)
"""

import json
import sys
from pathlib import Path

import mdfms_ctrl as mc

DESIGN = mc.load_design()  # or mc.load_design("my_arm.toml", ["arm.tip_mass=0.02"])
# tip_tolerance: the EI family chooses its tolerance V so that the residual meets 0.1 mm
SPEC = mc.MoveSpec(distance=0.2, v_max=0.15, a_max=2.0, dt=0.01, tip_tolerance=1e-4)
CONTROLLERS = ["unshaped", "zv", "zvd", "zvdd", "ei", "ei2", "ei3"]


def main(out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    rows, results, shapers = [], [], {}
    for name in CONTROLLERS:
        setup = mc.make_controller(name, DESIGN, SPEC)
        result = mc.simulate_move(setup, DESIGN, SPEC)
        band = mc.settling_band(setup, DESIGN, SPEC)
        m = result.metrics
        rows.append({
            "controller": name,
            "shaper_duration_s": setup.shaper.duration if setup.shaper else 0.0,
            "ei_tolerance": setup.ei_tolerance,
            "move_time_s": m.move_time,
            "settling_time_s": m.settling_time,
            "residual_vibration_mm": 1e3 * m.residual_vibration,
            "peak_tip_deflection_mm": 1e3 * m.peak_tip_deflection,
            "band_low_pct": None if band is None else 100 * band[0],
            "band_high_pct": None if band is None else 100 * band[1],
        })
        results.append(result)
    mode1 = mc.coupled_modes(mc.build_model(DESIGN, modes=2, torque_law="vf"), 0.0)[0]
    for name in CONTROLLERS[1:]:
        shapers[name] = mc.single_mode_shaper(name, *mode1)
    overlay = mc.plot_overlay(results, title="Input shapers on the seed plant")
    overlay.savefig(out / "shaping_responses.png", dpi=110)
    mc.plot_sensitivity(shapers, *mode1).savefig(out / "shaping_sensitivity.png", dpi=110)
    _band_figure(rows).savefig(out / "shaping_bands.png", dpi=110)
    (out / "shaping_metrics.json").write_text(json.dumps(rows, indent=2))
    lines = ["| controller | shaper s | move s | settle s | residual mm | peak mm | band % |",
             "|---|---|---|---|---|---|---|"]
    for r in rows:
        band = "-" if r["band_low_pct"] is None else (
            f"{r['band_low_pct']:+.1f} .. {r['band_high_pct']:+.1f}")
        settle = "never" if r["settling_time_s"] is None else f"{r['settling_time_s']:.3f}"
        lines.append(f"| {r['controller']} | {r['shaper_duration_s']:.3f} | {r['move_time_s']:.3f} "
                     f"| {settle} | {r['residual_vibration_mm']:.4f} "
                     f"| {r['peak_tip_deflection_mm']:.3f} | {band} |")
    (out / "shaping_metrics.md").write_text("\n".join(lines) + "\n")
    (out / "shaping_parameters.json").write_text(json.dumps(
        {"design": mc.design_to_mapping(DESIGN), "move": SPEC.__dict__}, indent=2))
    print("\n".join(lines))


def _band_figure(rows):
    from matplotlib.figure import Figure

    fig = Figure(figsize=(7, 4), layout="constrained")
    ax = fig.subplots()
    for i, r in enumerate(rows):
        if r["band_low_pct"] is not None:
            ax.plot([r["band_low_pct"], r["band_high_pct"]], [i, i], linewidth=8)
    ax.set_yticks(range(len(rows)), [r["controller"] for r in rows])
    ax.set_xlabel("first-mode frequency error [%]")
    ax.set_title("Band over which the move settles to 0.1 mm")
    ax.grid(True, axis="x", alpha=0.3)
    return fig


if __name__ == "__main__":
    main(Path(sys.argv[1] if len(sys.argv) > 1 else "out/shaping"))
