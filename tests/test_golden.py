"""Controller regression: golden metrics per controller on the seed plant, with stated tolerances
(tests/golden/controllers.json; regenerate with tests/golden/regenerate.py after a deliberate change)."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

GOLDEN_DIR = Path(__file__).with_name("golden")
GOLDEN = json.loads((GOLDEN_DIR / "controllers.json").read_text())
_spec = importlib.util.spec_from_file_location("regenerate", GOLDEN_DIR / "regenerate.py")
regenerate = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(regenerate)


@pytest.fixture(scope="module")
def current():
    return regenerate.current()


def _close(key, got, want):
    tol = GOLDEN["tolerances"][key]
    if want is None or got is None:
        assert got == want, key
        return
    np.testing.assert_allclose(got, want, rtol=tol.get("rel", 0.0), atol=tol.get("abs", 0.0),
                               err_msg=key)


@pytest.mark.parametrize("name", sorted(GOLDEN["controllers"]))
def test_controller_has_not_regressed(current, name):
    for key, want in GOLDEN["controllers"][name].items():
        _close(key, current[name][key], want)


def test_golden_covers_every_controller():
    import mdfms_ctrl

    assert set(GOLDEN["controllers"]) == set(mdfms_ctrl.CONTROLLERS)
    assert set(regenerate.TOLERANCES) == set(GOLDEN["tolerances"])
