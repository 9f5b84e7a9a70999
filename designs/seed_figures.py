"""The seed's Figs. 2-9 in the seed-faithful and the corrected configurations, and its claims.

Run: python designs/seed_figures.py OUT_DIR   (edit the design below to study another arm)
"""

import json
import sys
from pathlib import Path

import mdfms_ctrl as mc
from mdfms_ctrl.studies.paper import write_paper

DESIGN = mc.load_design()  # e.g. mc.load_design(None, ["arm.thickness=0.003"])


def main(out: Path) -> None:
    result = write_paper(DESIGN, out)
    (out / "seed_figures_parameters.json").write_text(
        json.dumps(mc.design_to_mapping(DESIGN), indent=2))
    for row in result["claims"]:
        print(f"[{row['verdict']:^13}] {row['claim']}")


if __name__ == "__main__":
    main(Path(sys.argv[1] if len(sys.argv) > 1 else "out/seed_figures"))
