"""Shared fixtures and the tolerances of the test suite, declared once; and the clean-tree guard:
the session fails if the tests left a file in the repository (outputs go to temporary folders)."""

from __future__ import annotations

import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import matplotlib
import pytest

from mdfms_ctrl import Design, seed_design

matplotlib.use("Agg")

# minimum-time plans are cached on disk between runs (mdfms_ctrl.control.plan_cache): every test
# plans in a cache of its own, and every module's fixtures in one of the module's (subprocesses
# and workers inherit it), so that no test passes on a plan another test computed; the tests of
# sharing (tests/test_plan_cache.py) set their own
_PLAN_CACHE = tempfile.mkdtemp(prefix="mdfms-test-cache-")
os.environ["MDFMS_CACHE_DIR"] = _PLAN_CACHE
os.environ.pop("MDFMS_NO_CACHE", None)
os.environ.pop("MDFMS_CACHE_MAX_MB", None)


@pytest.fixture(scope="module", autouse=True)
def _module_plan_cache(request):
    """The plan cache of a module's fixtures."""
    folder = tempfile.mkdtemp(prefix="module-", dir=_PLAN_CACHE)
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("MDFMS_CACHE_DIR", folder)
        yield folder


@pytest.fixture(autouse=True)
def _own_plan_cache(_module_plan_cache, monkeypatch):
    """Each test's own plan cache."""
    monkeypatch.setenv("MDFMS_CACHE_DIR", tempfile.mkdtemp(prefix="test-", dir=_PLAN_CACHE))


ROOT = Path(__file__).resolve().parents[1]

#: relative tolerance for results that are exact up to floating point (closed forms, roots)
EXACT_RTOL = 1e-9
#: relative tolerance asked of the exact modal frequencies
MODES_RTOL = 1e-6


@pytest.fixture(scope="session")
def seed() -> Design:
    """The embedded seed plant."""
    return seed_design()


def _tree_status() -> set[str] | None:
    """``git status`` of the repository (untracked files one by one), or None outside git."""
    if shutil.which("git") is None:
        return None
    proc = subprocess.run(["git", "status", "--porcelain", "--untracked-files=all", "-z"],
                          cwd=ROOT, capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        return None
    return {line for line in proc.stdout.split("\0") if line}


def pytest_sessionstart(session: pytest.Session) -> None:
    session.config.stash[_STATUS] = _tree_status()


def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    shutil.rmtree(_PLAN_CACHE, ignore_errors=True)
    before = session.config.stash.get(_STATUS, None)
    after = _tree_status()
    if before is None or after is None:
        return
    left = sorted(after - before)
    if left:
        reporter = session.config.pluginmanager.get_plugin("terminalreporter")
        text = "the tests changed the repository's tree (git status): " + ", ".join(left[:20])
        if reporter is not None:
            reporter.write_line(text, red=True)
        session.exitstatus = pytest.ExitCode.TESTS_FAILED


_STATUS = pytest.StashKey[set[str] | None]()


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Each test module one xdist group, unless its tests name their own (the machine family's
    tests, a group per machine and per random draw): ``.ci/run``'s slow step distributes the
    groups (``--dist loadgroup``), so that a module's fixtures are made once and the family's
    machines spread over the workers. ``--dist loadfile`` (the README's command) ignores them."""
    for item in items:
        if item.get_closest_marker("xdist_group") is None:
            item.add_marker(pytest.mark.xdist_group(item.path.stem))
