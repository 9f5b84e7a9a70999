"""Quick start: load the plant, Bode plot, ZV shaper, simulate, plot.

Run: python examples/quick_start.py [OUTPUT_DIR]
"""

import sys
from pathlib import Path

import control as ct
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

import mdfms_ctrl as mc

out = Path(sys.argv[1] if len(sys.argv) > 1 else ".")
out.mkdir(parents=True, exist_ok=True)
design = mc.load_design()                             # the seed plant (designs/seed.toml)
model = mc.build_model(design, modes=4)               # two-way coupling, V/f law
print("modes [Hz]:", [round(f, 3) for f, _ in mc.coupled_modes(model)])
ct.bode_plot(mc.linear_model(model)["tip_deflection", "supply_freq"], Hz=True)
plt.savefig(out / "quick_start_bode.png")
spec = mc.MoveSpec(distance=0.2, v_max=0.15, a_max=2.0)
zv = mc.make_controller("zv", design, spec)           # ZV on both modes of the design model
result = mc.simulate_move(zv, design, spec)           # on the 6-mode nonlinear plant
print(f"settled at {result.metrics.settling_time:.3f} s, "
      f"residual {1e3 * result.metrics.residual_vibration:.4f} mm")
mc.plot_result(result).savefig(out / "quick_start_move.png")
