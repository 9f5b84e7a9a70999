"""CI: the report rendered in a real browser (headless Chromium, driven by Playwright).

Opens ``index.html`` from disk, fails on any console error, page error, failed request or image
that did not load, and saves screenshots (the whole page, the summary, the first Bode figure, the
time responses and the robustness plot) into the artifact folder.

Run: python .ci/browser_check.py REPORT_DIR/index.html ARTIFACT_DIR
"""

import shutil
import sys
from pathlib import Path

from playwright.sync_api import sync_playwright

# the flags the workplace's Chromium needs here: no sandbox as root, no background networking (the
# closed network refuses it), a fresh profile
FLAGS = ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync"]

SHOTS = {"summary": "h2#summary + p + p + table",
         "bode": "figure:has(img[src='bode_paths.png'])",
         "time_responses": "figure:has(img[src='responses.png'])",
         "robustness": "figure:has(img[src='sweep.png'])"}


def main(index: Path, artifacts: Path) -> int:
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    if chromium is None:
        print("browser check: no chromium on PATH (.ci/run installs Debian's package)")
        return 1
    artifacts.mkdir(parents=True, exist_ok=True)
    problems: list[str] = []
    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path=chromium, args=FLAGS)
        page = browser.new_page(viewport={"width": 1200, "height": 900})
        page.on("console", lambda m: problems.append(f"console {m.type}: {m.text}")
                if m.type in ("error", "warning") else None)
        page.on("pageerror", lambda e: problems.append(f"page error: {e}"))
        page.on("requestfailed", lambda r: problems.append(f"request failed: {r.url}"))
        page.goto(index.resolve().as_uri(), wait_until="load")
        images = page.evaluate("Array.from(document.images).map(i => [i.getAttribute('src'), "
                               "i.complete && i.naturalWidth > 0])")
        problems += [f"image did not load: {src}" for src, ok in images if not ok]
        if len(images) < 6:
            problems.append(f"only {len(images)} images on the page")
        page.screenshot(path=str(artifacts / "report_full.png"), full_page=True)
        for name, selector in SHOTS.items():
            found = page.locator(selector)
            if found.count() == 0:
                problems.append(f"nothing on the page matches {selector!r} ({name})")
                continue
            found.last.screenshot(path=str(artifacts / f"report_{name}.png"))
        browser.close()
    for problem in problems:
        print("browser check:", problem)
    loaded = sum(1 for _, ok in images if ok)
    print(f"browser check: {loaded} of {len(images)} images loaded, {len(problems)} problems; "
          f"screenshots in {artifacts}")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main(Path(sys.argv[1]), Path(sys.argv[2])))
