"""The package's layers are its folders, and they depend one way (mdfms_ctrl/__init__).

A module may import the package's shared modules (``errors``, ``checks``, ``console``), any module of
a layer above its own, and the modules of its own layer listed before it (each layer's ``__init__``
lists them in that order). The command line (``cli``) sits on top of everything.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "mdfms_ctrl"

#: the modules beside the layers, in their order (each may import those before it)
SHARED = ["errors", "checks", "threads", "console"]
#: the layers, top to bottom, and each one's modules in their order
LAYERS = {
    "model": ["parameters", "beam", "drive", "induction", "plant", "compiled_step", "simulate",
              "closed_form", "analysis", "metrics", "closed_loop"],
    "control": ["moves", "shaping", "tuning", "lqg", "interior_point", "daqp_qp", "qp_checks", "mpc",
                "mpc_reference", "plan_cache", "band_planner", "drive_inversion", "vf_inversion",
                "lazy_rows",
                "planner", "limits", "adaptive",
                "estimation", "latency", "rebase", "replanning", "spec", "planned", "controllers",
                "cycles", "bands"],
    "rig": ["records", "excitation", "response", "information", "result", "drive_fit",
            "identification"],
    "deploy": ["c_source", "daqp_c", "codegen", "export", "fmu", "fmu_plant"],
    "studies": ["paper", "plotting", "sweep", "report", "bench"],
}
#: the package's own top-level modules (the shared ones, the command line and the package files)
TOP_LEVEL = {*SHARED, "__init__", "__main__"}
#: the command line: a package on top of every layer (it may import any of them)
CLI_MODULES = ["options", "parser", "design_commands", "move_commands", "rig_commands"]
MAX_TOP_LEVEL_MODULES = 10

PACKAGES = {*LAYERS, "cli"}

MODULES = [(layer, module) for layer, modules in LAYERS.items() for module in modules]


def _imported(path: Path, layer: str) -> set[tuple[str, str]]:
    """The package's modules a file imports, as ``(layer, module)`` (layer ``""``: top level)."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if not (isinstance(node, ast.ImportFrom) and node.level):
            continue
        base = [layer] if layer and node.level == 1 else []
        parts = [*base, *(node.module or "").split(".")] if node.module else base
        names = [alias.name for alias in node.names]
        if len(parts) == 1 and parts[0] in PACKAGES:  # from ..control import planner
            found |= {(parts[0], name) for name in names}
        elif len(parts) >= 2 and parts[0] in PACKAGES:
            found.add((parts[0], parts[1]))
        elif parts:
            found.add(("", parts[0]))
        else:  # from .. import __version__
            found |= {("", name) for name in names}
    return found


def _allowed(layer: str, module: str) -> set[tuple[str, str]]:
    names = list(LAYERS)
    above = {(upper, m) for upper in names[: names.index(layer)] for m in LAYERS[upper]}
    own = {(layer, m) for m in LAYERS[layer][: LAYERS[layer].index(module)]}
    return {("", m) for m in SHARED} | {("", "__version__")} | above | own


@pytest.mark.parametrize(("layer", "module"), MODULES, ids=[f"{a}.{b}" for a, b in MODULES])
def test_module_imports_only_layers_above_it_and_modules_before_it(layer, module):
    imported = _imported(PACKAGE / layer / f"{module}.py", layer)
    assert imported <= _allowed(layer, module), (
        f"{layer}.{module} imports {sorted(imported - _allowed(layer, module))}")


@pytest.mark.parametrize("module", CLI_MODULES)
def test_the_command_lines_modules_import_no_module_of_its_after_them(module):
    """The command line imports any layer; within it, each part only those listed before it."""
    imported = _imported(PACKAGE / "cli" / f"{module}.py", "cli")
    own = {m for layer, m in imported if layer == "cli"}
    assert own <= set(CLI_MODULES[: CLI_MODULES.index(module)]), module


@pytest.mark.parametrize("module", SHARED)
def test_shared_modules_import_only_those_before_them(module):
    imported = _imported(PACKAGE / f"{module}.py", "")
    assert imported <= {("", m) for m in SHARED[: SHARED.index(module)]}


def test_every_module_is_in_a_layer_and_the_top_level_is_small():
    packages = {p.name for p in PACKAGE.iterdir() if (p / "__init__.py").is_file()}
    assert packages == {*LAYERS, "cli"}
    assert {p.stem for p in (PACKAGE / "cli").glob("*.py")} == {"__init__", *CLI_MODULES}
    for layer, modules in LAYERS.items():
        found = {p.stem for p in (PACKAGE / layer).glob("*.py")} - {"__init__"}
        assert found == set(modules), layer
    top = {p.stem for p in PACKAGE.glob("*.py")}
    assert top == TOP_LEVEL
    assert len(top) <= MAX_TOP_LEVEL_MODULES


def test_each_layer_lists_its_modules_in_order():
    """The layer's docstring is its map: every module, in the order they may import."""
    for layer, modules in LAYERS.items():
        doc = ast.get_docstring(ast.parse((PACKAGE / layer / "__init__.py").read_text())) or ""
        listed = [line.split("``")[1] for line in doc.splitlines() if line.startswith("``")]
        assert listed == modules, layer


def test_the_architecture_check_sees_a_wrong_way_import(tmp_path):
    """The check itself: an import from a lower layer is found (a test that cannot fail is none)."""
    bad = tmp_path / "bad.py"
    bad.write_text("from ..control.mpc import MPCController\nfrom .plant import build_model\n")
    assert _imported(bad, "model") - _allowed("model", "beam") == {("control", "mpc"),
                                                                   ("model", "plant")}


LONG_EXAMPLES = ("dask_sweep.py", "mpc_move.py", "pick_and_place.py")
"""The examples that take 10-30 s (a Dask cluster's start, the MPC bank's plans, the estimating
MPC's designs for four segments of a cycle): with the slow checks."""


@pytest.mark.parametrize("script", [
    pytest.param(p, marks=pytest.mark.slow) if p.name in LONG_EXAMPLES else p
    for p in sorted((ROOT / "examples").glob("*.py"))], ids=lambda p: p.name)
def test_examples_run(script, tmp_path):
    proc = subprocess.run([sys.executable, str(script), str(tmp_path)], capture_output=True,
                          text=True, timeout=120, check=False)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip()
