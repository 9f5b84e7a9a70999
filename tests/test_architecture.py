"""The package's modules depend one way, in the order of the architecture (mdfms_ctrl/__init__)."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
ORDER = [
    "errors", "checks", "parameters", "beam", "drive", "plant", "compiled_step", "simulate",
    "closed_form", "analysis", "metrics", "closed_loop", "records", "moves", "shaping", "lqg",
    "interior_point", "mpc", "mpc_reference", "band_planner", "planner", "adaptive", "replanning",
    "paper", "controllers", "excitation", "identification", "codegen", "export", "console",
    "plotting", "sweep", "report", "bench", "cli",
]


@pytest.mark.parametrize("module", ORDER)
def test_module_imports_only_modules_above_it(module):
    tree = ast.parse((ROOT / "mdfms_ctrl" / f"{module}.py").read_text())
    imported = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.level == 1:
            imported.add((node.module or "").split(".")[0])
    above = set(ORDER[: ORDER.index(module)]) | {""}
    assert imported <= above, f"{module} imports {imported - above}"


def test_every_module_is_in_the_order():
    modules = {p.stem for p in (ROOT / "mdfms_ctrl").glob("*.py")} - {"__init__", "__main__"}
    assert modules == set(ORDER)


@pytest.mark.parametrize("script", sorted((ROOT / "examples").glob("*.py")), ids=lambda p: p.name)
def test_examples_run(script, tmp_path):
    proc = subprocess.run([sys.executable, str(script), str(tmp_path)], capture_output=True,
                          text=True, timeout=120, check=False)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip()
