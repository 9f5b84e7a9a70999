"""The public API the README and docs/api.md show: every name they use imports from where they say."""

from __future__ import annotations

import importlib
import re
from pathlib import Path

import pytest

import mdfms_ctrl as mc

ROOT = Path(__file__).resolve().parents[1]
API = (ROOT / "docs" / "api.md").read_text(encoding="utf-8")
README = (ROOT / "README.md").read_text(encoding="utf-8")


def _table(section: str) -> list[list[str]]:
    text = API.split(f"## {section}", 1)[1].split("\n## ", 1)[0]
    rows = [line.split("|")[1:-1] for line in text.splitlines() if line.startswith("| ")]
    return [[cell.strip() for cell in row] for row in rows[1:]]  # without the header


def _names(cell: str) -> list[str]:
    return re.findall(r"`([A-Za-z_][A-Za-z0-9_]*)`", cell)


TOP = sorted({name for row in _table("From `mdfms_ctrl`") for name in _names(row[1])})
LAYER = sorted({(row[1].strip("`"), name) for row in _table("From the layers")
                for name in _names(row[2])})
DOTTED = sorted(set(re.findall(r"`(mdfms_ctrl(?:\.[a-z_]+)+)`", API + README)))
MC = sorted(set(re.findall(r"\bmc\.([A-Za-z_][A-Za-z0-9_]*)", README)))


@pytest.mark.parametrize("name", TOP)
def test_every_top_level_name_is_in_the_package(name):
    assert name in mc.__all__ and getattr(mc, name) is not None


@pytest.mark.parametrize(("module", "name"), LAYER, ids=[f"{m}.{n}" for m, n in LAYER])
def test_every_layer_name_imports_from_its_module(module, name):
    assert hasattr(importlib.import_module(module), name)


@pytest.mark.parametrize("path", DOTTED)
def test_every_module_the_docs_name_imports(path):
    importlib.import_module(path)


@pytest.mark.parametrize("name", MC)
def test_every_mc_name_of_the_readme_exists(name):
    assert hasattr(mc, name)


def test_the_lists_are_not_empty():
    assert len(TOP) > 40 and len(LAYER) > 80 and len(MC) > 5
