#!/usr/bin/env python
"""Picture of a subject's boned hand (the README's docs/images/bones.png).

Usage: python benchmarks/bone_picture.py out/demo/models/S01.params.json docs/images/bones.png

Draws the hand's bone meshes (handmodel.export.bones) with its marker frames in the standalone
viewer, in a light grasp (every joint set by name), and screenshots it in headless Chromium. Needs
Debian's chromium (/usr/bin/chromium) and the playwright Python package.
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
from pathlib import Path

import numpy as np

from handmodel import names as anth
from handmodel.apps import viewer
from handmodel.hand.model import HandModel
from handmodel.hand.parameters import HandParameters

ARGS = ["--headless", "--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader"]
GRASP_RAD = {"mcp_flex": 0.45, "pip_flex": 0.6, "dip_flex": 0.35}
# camera offset from the hand's centre, in meshcat's y-up camera frame (palm x, z, -y): distal
# of the wrist, dorsal and radial (a right hand)
CAMERA_Y_UP_M = (-0.06, 0.26, -0.1)
THUMB_RAD = {"thumb_cmc_abd": 0.35, "thumb_mcp_flex": 0.25, "thumb_ip_flex": 0.3}


def posture(model: HandModel) -> np.ndarray:
    q = np.zeros(model.nq)
    for f in anth.FINGERS:
        for joint, angle in GRASP_RAD.items():
            q[model.q_index(f"{f}_{joint}")] = angle
    for joint, angle in THUMB_RAD.items():
        q[model.q_index(joint)] = angle
    return q


def scene_data(model: HandModel) -> viewer.ViewerData:
    q = np.repeat(posture(model)[None], 2, axis=0)
    names = (model.model.frames[i].name for i in range(model.model.nframes))
    labels = list(dict.fromkeys(n[len("marker_") :] for n in names if n.startswith("marker_")))
    markers = np.stack(
        [[model.frame_in_palm(qi, f"marker_{lab}")[:3, 3] for lab in labels] for qi in q]
    )
    tips = np.stack([model.fingertips(qi) for qi in q])
    return viewer.ViewerData(
        q=q, markers_m=markers, marker_labels=tuple(labels), measured_tips_m=tips,
        predicted_tips_m=tips, rate_hz=1.0, title=f"{model.params.subject}: bones",
        error_table={"model": {"digits": {}, "grand_mean_mm": float("nan")}},
    )  # fmt: skip


def _crop(png: bytes, path: Path, margin_px: int = 30) -> None:
    """Save the screenshot cropped to the hand (its coloured pixels) with a margin."""
    import io

    from PIL import Image

    image = Image.open(io.BytesIO(png)).convert("RGB")
    rgb = np.asarray(image).astype(float) / 255.0
    sat = (rgb.max(axis=-1) - rgb.min(axis=-1)) / np.maximum(rgb.max(axis=-1), 1e-9)
    ys, xs = np.nonzero((sat > 0.09) & (rgb.max(axis=-1) > 0.3))
    h, w = sat.shape
    box = (max(int(xs.min()) - margin_px, 0), max(int(ys.min()) - margin_px, 0),
           min(int(xs.max()) + margin_px, w), min(int(ys.max()) + margin_px, h))  # fmt: skip
    image.crop(box).save(path)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("params", type=Path, help="a .params.json")
    ap.add_argument("png", type=Path)
    args = ap.parse_args(argv)
    from playwright.sync_api import sync_playwright

    model = HandModel.from_parameters(HandParameters.load(args.params))
    with tempfile.TemporaryDirectory() as tmp:
        page_path = viewer.write_html(model, scene_data(model), Path(tmp) / "bones.html")
        exe = shutil.which("chromium") or "/usr/bin/chromium"
        args.png.parent.mkdir(parents=True, exist_ok=True)
        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=exe, args=ARGS)
            page = browser.new_page(viewport={"width": 1000, "height": 620},
                                    device_scale_factor=2)  # fmt: skip
            page.goto(page_path.resolve().as_uri())
            page.wait_for_function(
                "typeof viewer !== 'undefined' && viewer.animator.duration > 0", timeout=30_000
            )
            page.wait_for_timeout(800)
            page.evaluate(
                "viewer.animator.pause(); viewer.animator.seek(0);"
                "document.getElementById('hm-overlay').classList.add('hm-hidden');"
                "viewer.set_property(['Grid'], 'visible', false);"
                f"viewer.set_property(['Cameras', 'default', 'rotated', '<object>'], 'position', "
                f"{list(CAMERA_Y_UP_M)}); viewer.set_dirty();"
            )
            page.wait_for_timeout(500)
            png = page.screenshot()
            browser.close()
    _crop(png, args.png)
    print(args.png)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
