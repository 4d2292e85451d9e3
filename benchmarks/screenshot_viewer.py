#!/usr/bin/env python
"""Screenshot a standalone viewer page in headless Chromium (for the README).

Result: docs/images/viewer.png (the README's viewer figure).

Usage: python benchmarks/screenshot_viewer.py out/demo/viewer/S01.html docs/images/viewer.png
       [--at 3.3]   (seconds into the trial: the grip)

Needs Debian's chromium (/usr/bin/chromium) and the playwright Python package.
"""

from __future__ import annotations

import argparse
import shutil
from pathlib import Path

ARGS = ["--headless", "--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader"]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("page", type=Path)
    ap.add_argument("png", type=Path)
    ap.add_argument("--at", type=float, default=3.3, help="trial time to show (s)")
    args = ap.parse_args(argv)
    from playwright.sync_api import sync_playwright

    exe = shutil.which("chromium") or "/usr/bin/chromium"
    args.png.parent.mkdir(parents=True, exist_ok=True)
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=exe, args=ARGS)
        page = browser.new_page(viewport={"width": 1100, "height": 700})
        page.goto(args.page.resolve().as_uri())
        page.wait_for_function(
            "typeof viewer !== 'undefined' && viewer.animator.duration > 0", timeout=30_000
        )
        page.wait_for_timeout(800)
        page.evaluate(f"viewer.animator.pause(); viewer.animator.seek({args.at})")
        page.wait_for_timeout(500)
        page.screenshot(path=str(args.png))
        browser.close()
    print(args.png)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
