"""The repository holds only its documented entries, and CI runs the README's own test command."""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: the top level of the repository, as README.md documents it
DOCUMENTED = {"README.md", "pyproject.toml", ".gitignore", ".ci", "mdfms_ctrl", "designs", "tests",
              "examples", "docs", "benchmarks"}


def _git(*args: str) -> list[str]:
    proc = subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True, check=True)
    return [line for line in proc.stdout.split("\0") if line]


def _is_git_tree() -> bool:
    if shutil.which("git") is None:
        return False
    proc = subprocess.run(["git", "rev-parse", "--show-toplevel"], cwd=ROOT, capture_output=True,
                          text=True, check=False)
    return proc.returncode == 0 and Path(proc.stdout.strip()).resolve() == ROOT


needs_git = pytest.mark.skipif(not _is_git_tree(), reason="not a git work tree")


@needs_git
def test_top_level_holds_only_the_documented_entries():
    tracked = {path.split("/")[0] for path in _git("ls-files", "-z")}
    untracked = {path.split("/")[0] for path in _git("ls-files", "-z", "--others",
                                                     "--exclude-standard")}
    assert tracked <= DOCUMENTED, f"undocumented tracked entries: {sorted(tracked - DOCUMENTED)}"
    assert untracked <= DOCUMENTED, f"untracked entries: {sorted(untracked - DOCUMENTED)}"


def test_readme_lists_the_top_level():
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    for entry in DOCUMENTED:
        assert f"`{entry}" in readme, entry


def test_ci_runs_the_readme_test_command():
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    commands = re.findall(r"```sh\n(.*?)\n```", readme, flags=re.DOTALL)
    test_command = next(c for c in commands if "pytest" in c)
    ci = (ROOT / ".ci" / "run").read_text(encoding="utf-8")
    assert test_command in ci.splitlines()
    assert "python3 -m venv" in ci and "--system-site-packages" not in ci


VENDORED = ("mdfms_ctrl/deploy/daqp/", "mdfms_ctrl/deploy/fmi2/")
"""Third-party sources kept as their authors wrote them (their own change logs cite their trackers)."""

WORKPLACE = re.compile(r"\bissues? #?\d+|\btasks? #?\d+|\.\./shared\b", re.IGNORECASE)
"""How a text would point outside the product: a tracker's issue or task number, or the
workplace's shared folder."""


@needs_git
def test_the_product_speaks_of_itself_only():
    """No tracked text file (code, docs, designs, benchmarks, tests) points at a tracker's issue
    numbers or at the folders beside the repository: the product is read without them."""
    found = []
    for path in _git("ls-files", "-z"):
        if path.startswith(VENDORED):
            continue
        try:
            text = (ROOT / path).read_text(encoding="utf-8")
        except (UnicodeDecodeError, FileNotFoundError):  # a binary file, or deleted in the tree
            continue
        found += [f"{path}: {m.group(0)}" for m in WORKPLACE.finditer(text)]
    assert found == []
