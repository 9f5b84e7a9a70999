"""LQG on the seed plant against the ZV and ZVD moves: metrics on plants 30 % off, responses, Bode.

Run: python designs/lqg.py OUT_DIR   (copy and edit: design, move and weights are at the top)
"""

import json
import sys
from pathlib import Path

import control as ct
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

import mdfms_ctrl as mc

DESIGN = mc.load_design()
WEIGHTS = mc.LQGWeights()  # Bryson maxima and noise levels: see its docstring
ERRORS = [-0.3, -0.15, 0.0, 0.15, 0.3]  # first-mode frequency error of the simulated plant
CONTROLLERS = ["zv", "zvd", "lqg"]


def main(out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    table, nominal = [], []
    for name in CONTROLLERS:
        spec = mc.MoveSpec(dt=mc.default_sample_time(name))
        setup = mc.make_controller(name, DESIGN, spec, lqg_weights=WEIGHTS)
        for error in ERRORS:
            result = mc.simulate_move(setup, mc.scale_first_mode(DESIGN, error), spec,
                                      duration=setup.planned_duration + 3.5)
            m = result.metrics
            table.append({"controller": name, "first_mode_error": error,
                          "settling_time_s": m.settling_time, "move_time_s": m.move_time,
                          "residual_vibration_mm": None if m.residual_vibration is None
                          else 1e3 * m.residual_vibration,
                          "peak_tip_deflection_mm": 1e3 * m.peak_tip_deflection})
            if error == -0.3:
                result.name = f"{name} (plant -30 %)"
                nominal.append(result)
        if name == "lqg":
            lqg = setup.lqg
    mc.plot_overlay(nominal, title="First mode 30 % below the design model").savefig(
        out / "lqg_responses.png", dpi=110)
    _bode(lqg, out / "lqg_bode.png")
    lines = ["| controller | error % | settle s | residual mm |", "|---|---|---|---|"]
    for r in table:
        settle = "never" if r["settling_time_s"] is None else f"{r['settling_time_s']:.3f}"
        residual = "-" if r["residual_vibration_mm"] is None else f"{r['residual_vibration_mm']:.4f}"
        error = 100 * r["first_mode_error"]
        lines.append(f"| {r['controller']} | {error:+.0f} | {settle} | {residual} |")
    (out / "lqg_metrics.md").write_text("\n".join(lines) + "\n")
    (out / "lqg_metrics.json").write_text(json.dumps(table, indent=2))
    (out / "lqg_parameters.json").write_text(json.dumps({
        "design": mc.design_to_mapping(DESIGN), "weights": WEIGHTS.__dict__,
        "sample_time_s": lqg.dt, "gain": lqg.gain.ravel().tolist(),
        "regulator_pole_magnitudes": np.sort(np.abs(lqg.regulator_poles)).tolist(),
        "estimator_pole_magnitudes": np.sort(np.abs(lqg.estimator_poles)).tolist(),
        "gain_margin": None if not np.isfinite(lqg.gain_margin) else lqg.gain_margin,
        "phase_margin_deg": lqg.phase_margin_deg, "crossover_hz": lqg.crossover_hz}, indent=2))
    print("\n".join(lines))


def _bode(lqg: mc.LQGDesign, path: Path) -> None:
    """Loop gain at the plant input and the closed loop from a load torque to the tip."""
    plant = lqg.plant[["slider_pos", "root_strain"], :]
    loop = -(lqg.controller * plant)
    loop.name = "loop gain at the plant input"
    sensitivity = ct.feedback(1, loop)
    sensitivity.name = "sensitivity"
    plt.figure(figsize=(8, 6))
    ct.bode_plot([loop, sensitivity], omega_limits=(0.1, np.pi / lqg.dt), dB=True)
    plt.suptitle(f"LQG at {lqg.dt * 1e3:.0f} ms: phase margin {lqg.phase_margin_deg:.0f} deg")
    plt.savefig(path, dpi=110)
    plt.close("all")


if __name__ == "__main__":
    main(Path(sys.argv[1] if len(sys.argv) > 1 else "out/lqg"))
