"""A robustness sweep on a Dask cluster: the EI shaper's residual vibration over Young's modulus.

Starts a LocalCluster here; point ``Client`` at a real scheduler's address to scale out.
Run: python examples/dask_sweep.py [OUTPUT_DIR]
"""

import sys
from pathlib import Path

from dask.distributed import Client, LocalCluster

import mdfms_ctrl as mc
from mdfms_ctrl.studies.sweep import grid_points, parse_axis, run_sweep

if __name__ == "__main__":
    out = Path(sys.argv[1] if len(sys.argv) > 1 else ".")
    design = mc.load_design()
    points = grid_points([parse_axis("arm.youngs_modulus=150e9:250e9:8")])
    # the scheduler's HTTP routes on a free port (":0"): two sweeps at once do not collide
    with LocalCluster(n_workers=2, threads_per_worker=1, dashboard_address=":0") as cluster, \
            Client(cluster) as client:
        result = run_sweep(design, points, controller="ei", metric="residual_vibration",
                           executor=client.get_executor())
    for row in result.rows:
        print(f"E = {row['point']['arm.youngs_modulus'] / 1e9:.0f} GPa: "
              f"residual {1e3 * row['value']:.3f} mm")
    print("wrote", ", ".join(result.write(out / "ei_sweep")))
