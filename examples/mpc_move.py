"""An MPC move on OSQP on a plant whose first mode is 15 % low: the adaptive bank identifies the arm
at the start of the move and tracks that arm's minimum-time plan with its Kalman filter.

Run: python examples/mpc_move.py [OUTPUT_DIR]
"""

import sys
from pathlib import Path

import mdfms_ctrl as mc

out = Path(sys.argv[1] if len(sys.argv) > 1 else ".")
out.mkdir(parents=True, exist_ok=True)
design = mc.load_design()
spec = mc.MoveSpec(dt=0.005)  # 0.2 m, 0.15 m/s, 2 m/s^2
setup = mc.make_controller("mpc-bank", design, spec)
plant = mc.scale_first_mode(design, -0.15)  # the real arm's first mode 15 % below the model's
result = mc.simulate_move(setup, plant, spec)
m = result.metrics
print(f"nominal plan {setup.plan.duration:.3f} s; settled at {m.settling_time} s; "
      f"peak tip {1e3 * m.peak_tip_deflection:.2f} mm")
stats = result.controller_stats
print(f"identified first-mode error {stats['identified_frequency_error']:+.3f}; "
      f"hand-overs {stats['switches']}")
print("solver:", {k: v for k, v in stats.items() if k not in ("switches", "model_bank")})
mc.plot_result(result).savefig(out / "mpc_move.png", dpi=100)
