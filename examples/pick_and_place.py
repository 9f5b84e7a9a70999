"""A pick-and-place cycle on the seed: out to 0.2 m, pick a 0.1 kg part, place it at 0.05 m, back
to 0.2 m and home, 0.3 s inside a 0.1 mm window at every stop; ZV and the minimum-time plan, each
segment designed for the part it carries. Then a point passed without stopping: 0 -> 0.1 m
(passed) -> 0.25 m against stopping at 0.1 m. Last, a part known only to weigh 0.08-0.2 kg: the
default MPC, told the range, finds a 0.2 kg part from the strain during the move.

Run: python examples/pick_and_place.py [OUTPUT_DIR]
"""

import sys
from pathlib import Path

import mdfms_ctrl as mc

out = Path(sys.argv[1] if len(sys.argv) > 1 else ".")
out.mkdir(parents=True, exist_ok=True)
design = mc.load_design()
empty = design.arm.tip_mass
part = 0.1  # kg
cycle = mc.Cycle(waypoints=(0.0, 0.2, 0.05, 0.2, 0.0), dwell=0.3,
                 payloads=(empty, empty + part, empty, empty))
for name in ("zv", "mpc-plan"):
    result = mc.run_cycle(cycle, design, name)
    settled = ", ".join(f"{s.settling_time:.3f}" for s in result.segments)
    print(f"{name}: cycle {result.cycle_time:.3f} s ({result.cycles_per_minute:.2f} per minute); "
          f"segments settled at {settled} s")
    mc.plotting.plot_cycle(result).savefig(out / f"cycle_{name}.png", dpi=100)

waypoints = (0.0, 0.1, 0.25)
passing = mc.run_cycle(mc.Cycle(waypoints=waypoints, passing=(1,)), design, "mpc-plan")
stopping = mc.run_cycle(mc.Cycle(waypoints=waypoints), design, "mpc-plan")
(point, when), = passing.segments[0].passed
print(f"passing {point:g} m (at {when:.3f} s): cycle {passing.cycle_time:.3f} s; stopping there: "
      f"{stopping.cycle_time:.3f} s ({100 * (1 - passing.cycle_time / stopping.cycle_time):.0f} % "
      "shorter passing)")

told = (empty, (empty + 0.08, empty + 0.2), empty, empty)  # the part's range, kg
unknown = mc.Cycle(waypoints=cycle.waypoints, dwell=0.3, payloads=told,
                   actual_payloads=(empty, empty + 0.2, empty, empty))
found = mc.run_cycle(unknown, design, "mpc")
limit = mc.cycle_limit(unknown, design)
print(f"a 0.2 kg part told as 0.08-0.2 kg, mpc: cycle {found.cycle_time:.3f} s, "
      f"{100 * (found.cycle_time / limit - 1):.1f} % over the cycle's limit {limit:.3f} s")
