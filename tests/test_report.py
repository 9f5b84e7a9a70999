"""The main job: the report writes an offline HTML page whose every section and figure is there."""

from __future__ import annotations

import json
import os
import re
from html.parser import HTMLParser
from pathlib import Path

import matplotlib.image as mpimg
import pytest

import mdfms_ctrl as mc
from mdfms_ctrl.cli import main
from mdfms_ctrl.studies.report import SECTIONS

# The seed's whole report is made once for these checks (about 40 s on two cores): they run with
# the slow checks, beside CI's renderings of the same report in Chromium.
pytestmark = pytest.mark.slow


class _Page(HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.headings: list[str] = []
        self.ids: list[str] = []
        self.images: list[str] = []
        self.links: list[str] = []
        self.captions: list[str] = []
        self.tables: list[list[list[str]]] = []
        self._in: set[str] = set()
        self._text = ""

    def handle_starttag(self, tag, attrs):
        attrs = dict(attrs)
        if "id" in attrs:
            self.ids.append(attrs["id"])
        if tag in ("h2", "figcaption", "td", "th"):
            self._in.add(tag)
            self._text = ""
        if tag == "table":
            self.tables.append([])
        if tag == "tr":
            self.tables[-1].append([])
        if tag == "img":
            self.images.append(attrs["src"])
        if tag == "a":
            self.links.append(attrs["href"])

    def handle_endtag(self, tag):
        if tag in self._in:
            self._in.discard(tag)
            text = " ".join(self._text.split())
            if tag == "h2":
                self.headings.append(text)
            elif tag == "figcaption":
                self.captions.append(text)
            else:
                self.tables[-1][-1].append(text)

    def handle_data(self, data):
        if self._in:
            self._text += data


@pytest.fixture(scope="module")
def report_dir(tmp_path_factory):
    """The seed design's report, made once for the module: in the folder CI names in
    ``MDFMS_TEST_REPORT_DIR`` where it does (its browser check then opens this report instead of
    making the same one again), else in a temporary one."""
    kept = os.environ.get("MDFMS_TEST_REPORT_DIR")
    out = Path(kept) if kept else tmp_path_factory.mktemp("report")
    assert main(["report", "--out", str(out), "--json"]) == 0
    return out


def test_page_has_every_section_and_figure(report_dir):
    page = _Page()
    page.feed((report_dir / "index.html").read_text(encoding="utf-8"))
    assert page.headings == list(SECTIONS)
    assert len(page.images) >= 6
    for src in page.images + [link for link in page.links if not link.startswith("#")]:
        assert not re.match(r"https?://", src)  # opens offline
        image = mpimg.imread(report_dir / src)
        assert image.std() > 0.01, src
    # numbered figures, each with a caption that says what to look at
    assert len(page.captions) == len(page.images)
    for i, caption in enumerate(page.captions, start=1):
        assert caption.startswith(f"Figure {i}. ") and len(caption) > 80, caption
    # the table of contents points at the sections
    anchors = [link[1:] for link in page.links if link.startswith("#")]
    assert len(anchors) == len(SECTIONS) - 1 and set(anchors) <= set(page.ids)


def test_summary_comes_first_with_a_verdict_per_controller(report_dir):
    """Every controller the command line offers, each with its settling time, its distance to the
    machine's limits, its worst settling over the design's band, and a verdict."""
    page = _Page()
    page.feed((report_dir / "index.html").read_text(encoding="utf-8"))
    report = json.loads((report_dir / "report.json").read_text())
    summary = page.tables[0]
    assert summary[0] == ["controller", "settling time", "from the vibration-free limit",
                          "from the robust limit", "worst over the band", "peak tip", "verdict"]
    names = [row[0].split(" (=")[0] for row in summary[1:]]
    assert names == [r["controller"] for r in report["controllers"]] == list(mc.CONTROLLERS)
    verdicts = {name: row[-1] for name, row in zip(names, summary[1:], strict=True)}
    assert verdicts["unshaped"].startswith("broke a limit it was given: tip")  # 14 mm > 10 mm
    assert verdicts["mpc-bank"].startswith("at the vibration-free limit")
    assert "over the vibration-free limit" in verdicts["zvd"]
    rows = dict(zip(names, summary[1:], strict=True))
    assert rows["mpc"][0] == "mpc (= mpc-replan)"  # the seed states an uncertain arm
    for row in summary[1:]:  # engineering notation with units, never raw floats
        assert re.fullmatch(r"(\d+(\.\d+)? (s|ms)|never)", row[1]), row
        assert re.fullmatch(r"([-+]\d+\.\d %|-)", row[2]) and re.fullmatch(r"([-+]\d+\.\d %|-)", row[3])
        assert re.fullmatch(r"(\d+(\.\d+)? (s|ms)|never)", row[4]), row
        assert re.fullmatch(r"\d+(\.\d+)? (m|mm|um|nm)", row[5]), row
    limits = report["limits"]
    by_name = {r["controller"]: r for r in report["controllers"]}
    # the distances are the settling times over the LP's limits, not over a controller's plan
    assert by_name["mpc-plan"]["distance_to_limits"]["vibration_free_pct"] == pytest.approx(
        100 * (by_name["mpc-plan"]["settling_time_s"] / limits["vibration_free_minimum_s"] - 1))
    assert limits["rigid_minimum_s"] < limits["vibration_free_minimum_s"] < limits[
        "robust_minimum_s"]
    # the worst over the band is never sooner than the nominal arm's settling
    for r in report["controllers"]:
        if r["worst_band_settling_s"] is not None:
            assert r["worst_band_settling_s"] >= r["settling_time_s"]
    assert by_name["robust-plan"]["worst_band_settling_s"] is not None  # its band is the design's
    plant = dict(row for row in page.tables[1][1:])
    assert plant["arm.youngs_modulus"] == "197 GPa" and plant["arm.thickness"] == "2 mm"


def test_seed_claims_show_their_numbers_and_one_verdict(report_dir):
    page = _Page()
    page.feed((report_dir / "index.html").read_text(encoding="utf-8"))
    claims = next(t for t in page.tables if t[0][:3] == ["claim", "figure", "verdict"])
    assert len(claims) == 1 + 9
    for row in claims[1:]:
        assert re.search(r"\d", row[3]), row  # the numbers behind the verdict
        assert row[2].count("does not hold") + row[2].count("holds") >= 1


def test_robustness_sweep_is_over_first_mode_error_and_matches_the_table(report_dir):
    report = json.loads((report_dir / "report.json").read_text())
    sweep = report["sweep"]
    errors = sweep["first_mode_error"]
    assert errors[0] == pytest.approx(-0.3) and errors[-1] == pytest.approx(0.3)
    nominal = sweep["rows"][errors.index(min(errors, key=abs))]
    ei = next(r for r in report["controllers"] if r["controller"] == "ei")
    # the swept shaper is the table's (V from the 0.1 mm tolerance), on the same nominal plant
    assert nominal["value"] == pytest.approx(ei["residual_vibration_m"], rel=1e-9)


def test_report_json_holds_the_comparison(report_dir):
    report = json.loads((report_dir / "report.json").read_text())
    names = [row["controller"] for row in report["controllers"]]
    assert names[0] == "unshaped" and "mpc-bank" in names and "lqg" in names
    mpc = next(row for row in report["controllers"] if row["controller"] == "mpc-bank")
    timings = json.loads((report_dir / "timings.json").read_text())
    assert timings["controllers"]["mpc-bank"]["solve_time_median_s"] > 0
    assert "solve_time_median_s" not in mpc  # measured times are not the design's results
    planner = report["planner"]  # the plan's time beside rigid-body minimum, ZV, ZVD
    assert planner["rigid_minimum_time_s"] == pytest.approx(0.2 / 0.15 + 0.15 / 2.0)
    assert 0 < planner["gap_to_rigid_s"] < 0.3
    assert planner["plan_duration_s"] < planner["zv_duration_s"] < planner["zvd_duration_s"]
    assert planner["plan_settling_time_s"] <= planner["zv_duration_s"]
    assert len(report["sweep"]["rows"]) == 25
    assert len(report["claims"]) == 9
    # the cycle out and back: each controller's run is the cycle command's, and the plan's cycle
    # is shorter than ZV's, as its move is
    cycles = {r["controller"]: r for r in report["cycle"]["runs"]}
    assert set(cycles) == {"zv", "mpc-plan"} and all(r["settled"] for r in cycles.values())
    assert cycles["mpc-plan"]["cycle_time_s"] < cycles["zv"]["cycle_time_s"]
    zv = mc.run_cycle(mc.Cycle(waypoints=(0.0, 0.2, 0.0), dwell=0.3), mc.seed_design(), "zv")
    assert cycles["zv"]["cycle_time_s"] == pytest.approx(zv.cycle_time, abs=1e-12)
    assert "elapsed_s" not in report and timings["elapsed_s"] > 0


def test_the_same_report_twice_on_other_workers_gives_the_same_json(report_dir, tmp_path):
    """report.json is what the design gives: the same on one worker process as on two (the
    re-planner on the model clock, every worker on one BLAS thread); measured times are apart, in
    timings.json."""
    assert main(["report", "--out", str(tmp_path), "--workers", "1", "--json"]) == 0
    assert (tmp_path / "report.json").read_bytes() == (report_dir / "report.json").read_bytes()
    assert (tmp_path / "timings.json").read_bytes() != (report_dir / "timings.json").read_bytes()
