#!/usr/bin/env python
"""Screenshot a standalone viewer page in headless Chromium (the README's picture).

Result: docs/images/viewer.png (the README's viewer figure).

Usage: python benchmarks/screenshot_viewer.py         (runs ``handmodel demo`` into a temporary
       folder, screenshots subject S01 in the middle of its first grip, writes
       docs/images/viewer.png)
       python benchmarks/screenshot_viewer.py PAGE.html OUT.png [--at SECONDS]

Needs Debian's chromium (/usr/bin/chromium) and the playwright Python package.
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ARGS = ["--headless", "--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader"]
REPO = Path(__file__).resolve().parents[1]
README_PNG = REPO / "docs" / "images" / "viewer.png"


def grip_time_s(trial: Path) -> float:
    """The middle of the first grip of a simulated trial (from its truth file), seconds."""
    from handmodel import synth
    from handmodel.trials.formats import load_trial

    _, arrays = synth.load_truth(trial)
    grip = np.asarray(arrays["grip_frames"])
    breaks = np.flatnonzero(np.diff(grip) > 1)  # the first grip ends at the first break
    first = grip[: breaks[0] + 1] if breaks.size else grip
    return float(np.median(first)) / load_trial(trial).rate_hz


def screenshot(page: Path, png: Path, at_s: float) -> Path:
    from playwright.sync_api import sync_playwright

    exe = shutil.which("chromium") or "/usr/bin/chromium"
    png.parent.mkdir(parents=True, exist_ok=True)
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=exe, args=ARGS)
        tab = browser.new_page(viewport={"width": 1100, "height": 700})
        tab.goto(page.resolve().as_uri())
        tab.wait_for_function(
            "typeof viewer !== 'undefined' && viewer.animator.duration > 0", timeout=30_000
        )
        tab.wait_for_timeout(800)
        tab.evaluate(f"viewer.animator.pause(); viewer.animator.seek({at_s})")
        tab.wait_for_timeout(500)
        tab.screenshot(path=str(png))
        browser.close()
    return png


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("page", type=Path, nargs="?", help="a viewer page (default: run the demo)")
    ap.add_argument("png", type=Path, nargs="?", default=README_PNG)
    ap.add_argument("--at", type=float, default=None, help="trial time to show (s)")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="handmodel-screenshot-") as tmp:
        page = args.page
        at = args.at
        if page is None:
            out = Path(tmp) / "demo"
            exe = Path(sys.executable).with_name("handmodel")
            subprocess.run([str(exe), "demo", "--out", str(out)], check=True,
                           stdout=subprocess.DEVNULL)  # fmt: skip
            page = out / "viewer" / "S01.html"
            if at is None:
                at = grip_time_s(out / "trials" / "S01.trc")
        print(screenshot(page, args.png, 0.0 if at is None else at), f"at {at or 0.0:.2f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
