"""Rewrite tests/golden/controllers.json from the current code (review the diff before committing).

Run: python tests/golden/regenerate.py
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

import mdfms_ctrl as mc
from mdfms_ctrl.control.spec import default_sample_time

GOLDEN = Path(__file__).with_name("controllers.json")
TOLERANCES = {
    "move_time_s": {"abs": 0.002},
    "settling_time_s": {"abs": 0.002},
    "residual_vibration_m": {"rel": 0.05, "abs": 1e-6},
    "peak_tip_deflection_m": {"rel": 0.01, "abs": 1e-6},
    "peak_torque_n_m": {"rel": 0.01, "abs": 1e-4},
    "lqg_gain": {"rel": 1e-6, "abs": 1e-9},
    # the poles to 1e-7: the bank's estimator (with its 5 Hz roll-off) moved by 4e-9 between a
    # fresh install of 2026-12-15 and one of 2026-12-20 (SciPy 1.17.1, NumPy 2.4.6), the same
    # code; a change of weights or model moves them by 1e-3 and more
    "lqg_regulator_pole_magnitudes": {"abs": 1e-7},
    "lqg_estimator_pole_magnitudes": {"abs": 1e-7},
    "settling_time_s_minus_30pct": {"abs": 0.002},
    "settling_time_s_plus_30pct": {"abs": 0.002},
}
FEEDBACK = ("lqr", "lqg", "mpc-bank", "robust-plan")
"""Controllers whose settling is also held on the plants with the first mode 30 % off (the
feedback controllers, and the open-loop plan made for that band)."""


def current(names: tuple[str, ...] = mc.CONTROLLERS) -> dict:
    """Golden metrics of the controllers on the seed plant (0.2 m, 0.15 m/s, 2 m/s^2)."""
    design = mc.seed_design()
    out = {}
    for name in names:
        spec = mc.MoveSpec(dt=default_sample_time(name))
        setup = mc.make_controller(name, design, spec)
        metrics = mc.simulate_move(setup, design, spec).metrics.as_json()
        row = {k: metrics[k] for k in ("move_time_s", "settling_time_s", "residual_vibration_m",
                                       "peak_tip_deflection_m", "peak_torque_n_m")}
        if setup.lqg is not None:
            row["lqg_gain"] = setup.lqg.gain.ravel().tolist()
            row["lqg_regulator_pole_magnitudes"] = np.sort(np.abs(setup.lqg.regulator_poles)).tolist()
            row["lqg_estimator_pole_magnitudes"] = np.sort(np.abs(setup.lqg.estimator_poles)).tolist()
        if name in FEEDBACK:
            for error, key in ((-0.3, "minus_30pct"), (0.3, "plus_30pct")):
                plant = mc.scale_first_mode(design, error)
                off = mc.simulate_move(setup, plant, spec, duration=setup.planned_duration + 4.5)
                row[f"settling_time_s_{key}"] = off.metrics.settling_time
        out[name] = row
    return out


if __name__ == "__main__":
    GOLDEN.write_text(json.dumps({"tolerances": TOLERANCES, "controllers": current()}, indent=2)
                      + "\n")
    print(f"wrote {GOLDEN}")
