"""The design scripts run with the public API, write their figures and parameters, and the figures
open as images with content."""

from __future__ import annotations

import json
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import matplotlib.image as mpimg
import pytest

ROOT = Path(__file__).resolve().parents[1]
SCRIPTS = {
    "shaping.py": ["shaping_responses.png", "shaping_sensitivity.png", "shaping_bands.png",
                   "shaping_metrics.md", "shaping_parameters.json"],
    "lqg.py": ["lqg_responses.png", "lqg_bode.png", "lqg_metrics.md", "lqg_parameters.json"],
    "seed_figures.py": ["fig2.png", "fig9.png", "claims.json", "seed_figures_parameters.json"],
    "bode.py": ["bode_modes.png", "pole_zero.png", "bode_summary.json", "bode_parameters.json"],
    "mpc.py": ["mpc_robustness.png", "mpc_responses.png", "mpc_metrics.md", "mpc_metrics.json",
               "mpc_parameters.json"],
    "robustness.py": ["robustness.png", "robustness.md", "robustness.json", "robustness.csv"],
}
ARGUMENTS = {"mpc.py": ["--step", "0.1"],  # the 10 % grid: the 1.25 % one takes minutes
             "robustness.py": ["--points", "2"]}  # the study takes 200: about half an hour
SCRIPT_TIMEOUT = 300
"""Seconds a design script may take: a hang guard, not a speed test. designs/mpc.py on the 10 % grid
takes 22 s wall (34 s CPU) on a quiet 2-core machine, and about twice that with another process
busy; the limit was 60 s, which a loaded machine could miss."""


LONGEST_FIRST = ("mpc.py", "robustness.py", "shaping.py", "bode.py", "seed_figures.py", "lqg.py")
"""The scripts by their run time (quiet 2-core machine: 24, 15, 11, 8, 7, 5 s), the order they are
started in, two at a time."""

SLOW_SCRIPTS = ("mpc.py", "robustness.py", "shaping.py", "bode.py", "seed_figures.py")
"""Run with the slow checks: all but the quickest, lqg.py, which the main suite runs to hold that a
design script works at all (shaping.py's settling bands, seven shapers' bisections, took 37-46 s
in the main suite; bode.py and seed_figures.py with lqg.py, two at a time, 37 s of a loaded
machine)."""


def _run_scripts(scripts: tuple[str, ...], tmp_path_factory) -> dict[str, Path]:
    """Each of ``scripts`` run once into its own folder, two at a time (each is a process of its
    own, and the plan cache's files are written whole: concurrent scripts share it safely)."""
    folders = {script: tmp_path_factory.mktemp(script.removesuffix(".py")) for script in scripts}

    def run(script: str) -> subprocess.CompletedProcess:
        return subprocess.run([sys.executable, str(ROOT / "designs" / script),
                               str(folders[script]), *ARGUMENTS.get(script, [])],
                              capture_output=True, text=True, timeout=SCRIPT_TIMEOUT,
                              check=False)

    with ThreadPoolExecutor(max_workers=2) as pool:
        done = dict(zip(scripts, pool.map(run, scripts), strict=True))
    for script, proc in done.items():
        assert proc.returncode == 0, f"{script}: {proc.stderr}"
    return folders


@pytest.fixture(scope="module")
def ran(tmp_path_factory):
    """The design scripts but :data:`SLOW_SCRIPTS`, run."""
    assert set(LONGEST_FIRST) == set(SCRIPTS)
    return _run_scripts(tuple(s for s in LONGEST_FIRST if s not in SLOW_SCRIPTS), tmp_path_factory)


@pytest.fixture(scope="module")
def ran_slow(tmp_path_factory):
    """:data:`SLOW_SCRIPTS`, run."""
    return _run_scripts(SLOW_SCRIPTS, tmp_path_factory)


def _check_outputs(folder: Path, outputs: list[str]) -> None:
    for name in outputs:
        path = folder / name
        assert path.exists(), name
        if name.endswith(".png"):
            image = mpimg.imread(path)
            assert image.shape[0] > 200 and image.std() > 0.01  # a real figure, not blank
        if name.endswith(".json"):
            assert json.loads(path.read_text())


@pytest.mark.parametrize(("script", "outputs"),
                         [(k, v) for k, v in SCRIPTS.items() if k not in SLOW_SCRIPTS])
def test_design_script(ran, script, outputs):
    _check_outputs(ran[script], outputs)


@pytest.mark.slow
@pytest.mark.parametrize(("script", "outputs"),
                         [(k, v) for k, v in SCRIPTS.items() if k in SLOW_SCRIPTS])
def test_long_design_script(ran_slow, script, outputs):
    _check_outputs(ran_slow[script], outputs)


@pytest.mark.slow
def test_shaping_script_reports_every_band(ran_slow):
    rows = json.loads((ran_slow["shaping.py"] / "shaping_metrics.json").read_text())
    for row in rows:
        if row["controller"] != "unshaped":
            assert row["band_low_pct"] is not None and row["band_low_pct"] <= 0
            assert row["band_high_pct"] >= 0
