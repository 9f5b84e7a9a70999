"""Bode plots of every transfer path of the seed plant, one-way against two-way, 1 to N modes.

Run: python designs/bode.py OUT_DIR
"""

import json
import sys
from pathlib import Path

import mdfms_ctrl as mc
from mdfms_ctrl.model.analysis import bode_summary, modal_table

DESIGN = mc.load_design()


def main(out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    saved = mc.plotting.save_bode_figures(DESIGN, out)
    model = mc.build_model(DESIGN)
    summary = {"paths": bode_summary(model), "modal_table": modal_table(model), **saved}
    (out / "bode_summary.json").write_text(json.dumps(summary, indent=2))
    (out / "bode_parameters.json").write_text(json.dumps(mc.design_to_mapping(DESIGN), indent=2))
    for path, result in summary["paths"].items():
        print(path, [round(p["freq_hz"], 4) for p in result["resonances"]])


if __name__ == "__main__":
    main(Path(sys.argv[1] if len(sys.argv) > 1 else "out/bode"))
