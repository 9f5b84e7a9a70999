"""A custom design file: a lighter, stiffer arm on a real ball screw (10 mm lead), checked on load.

Run: python examples/custom_design.py [OUTPUT_DIR]
"""

import sys
from pathlib import Path

import mdfms_ctrl as mc

out = Path(sys.argv[1] if len(sys.argv) > 1 else ".")
out.mkdir(parents=True, exist_ok=True)
text = (Path(mc.__file__).parent / "data" / "seed.toml").read_text()
text = text.replace("thickness = 0.002", "thickness = 0.003").replace(
    'transmission = "seed"', 'transmission = "lead"\nlead = 0.010')
path = out / "my_arm.toml"
path.write_text(text)

design = mc.load_design(path)  # validated: a unit slip or a typo would stop here
model = mc.build_model(design, modes=3)
print("transmission ratio", model.ratio, "m/rad; shaft inertia", model.drive.shaft_inertia)
for i, (freq, damping) in enumerate(mc.coupled_modes(model), start=1):
    print(f"mode {i}: {freq:.3f} Hz, damping {damping:.4f}")
try:
    mc.load_design(path, ["arm.youngs_modulus=197"])  # GPa typed instead of Pa
except mc.ParameterError as exc:
    print("rejected:", exc)
