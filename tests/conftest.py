"""Shared fixtures and the tolerances of the test suite, declared once."""

from __future__ import annotations

import matplotlib
import pytest

from mdfms_ctrl import Design, seed_design

matplotlib.use("Agg")

#: relative tolerance for results that are exact up to floating point (closed forms, roots)
EXACT_RTOL = 1e-9
#: relative tolerance that the issue asks of the exact modal frequencies
MODES_RTOL = 1e-6


@pytest.fixture(scope="session")
def seed() -> Design:
    """The embedded seed plant."""
    return seed_design()
