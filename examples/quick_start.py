"""Quick start: load the seed plant, look at its modes, Bode plot one path, simulate a start.

Run: python examples/quick_start.py [OUTPUT_DIR]
"""

import sys
from pathlib import Path

import control as ct
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

import mdfms_ctrl as mc

out = Path(sys.argv[1] if len(sys.argv) > 1 else ".")
out.mkdir(parents=True, exist_ok=True)

design = mc.load_design()  # the embedded seed plant (designs/seed.toml)
model = mc.build_model(design, modes=4)
for i, (freq, damping) in enumerate(mc.coupled_modes(model), start=1):
    print(f"mode {i}: {freq:8.3f} Hz, damping {damping:.4f}")

plant = mc.linear_model(model)
ct.bode_plot(plant["tip_deflection", "supply_freq"], omega_limits=(1, 2000))
plt.savefig(out / "quick_start_bode.png")

start = mc.simulate(mc.build_model(design, torque_law="kloss"), np.arange(0, 1.0, 1e-3), 5.0)
tip = start.outputs[start.output_labels.index("tip_deflection")]
print(f"peak tip deflection on a 5 Hz start from rest: {1e3 * np.abs(tip).max():.3f} mm")
