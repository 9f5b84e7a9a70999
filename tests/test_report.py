"""The main job: the report writes an offline HTML page whose every section and figure is there."""

from __future__ import annotations

import json
import re
from html.parser import HTMLParser

import matplotlib.image as mpimg
import pytest

from mdfms_ctrl.cli import main
from mdfms_ctrl.report import SECTIONS


class _Page(HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.headings: list[str] = []
        self.images: list[str] = []
        self.links: list[str] = []
        self._in_h2 = False

    def handle_starttag(self, tag, attrs):
        attrs = dict(attrs)
        if tag == "h2":
            self._in_h2 = True
        if tag == "img":
            self.images.append(attrs["src"])
        if tag == "a":
            self.links.append(attrs["href"])

    def handle_endtag(self, tag):
        if tag == "h2":
            self._in_h2 = False

    def handle_data(self, data):
        if self._in_h2:
            self.headings.append(data.strip())


@pytest.fixture(scope="module")
def report_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("report")
    assert main(["report", "--out", str(out), "--json"]) == 0
    return out


def test_page_has_every_section_and_figure(report_dir):
    page = _Page()
    page.feed((report_dir / "index.html").read_text(encoding="utf-8"))
    assert page.headings == list(SECTIONS)
    assert len(page.images) >= 10
    for src in page.images + page.links:
        assert not re.match(r"https?://", src)  # opens offline
        image = mpimg.imread(report_dir / src)
        assert image.std() > 0.01, src


def test_report_json_holds_the_comparison(report_dir):
    report = json.loads((report_dir / "report.json").read_text())
    names = [row["controller"] for row in report["controllers"]]
    assert names[0] == "unshaped" and "mpc" in names and "lqg" in names
    mpc = next(row for row in report["controllers"] if row["controller"] == "mpc")
    assert 0 < mpc["solve_time_median_s"] < mpc["sample_time_s"]
    planner = report["planner"]  # the issue: the plan's time beside rigid-body minimum, ZV, ZVD
    assert planner["rigid_minimum_time_s"] == pytest.approx(0.2 / 0.15 + 0.15 / 2.0)
    assert 0 < planner["gap_to_rigid_s"] < 0.3
    assert planner["plan_duration_s"] < planner["zv_duration_s"] < planner["zvd_duration_s"]
    assert planner["plan_settling_time_s"] <= planner["zv_duration_s"]
    assert len(report["sweep"]["rows"]) == 25
    assert len(report["claims"]) == 9
    assert report["elapsed_s"] < 120
