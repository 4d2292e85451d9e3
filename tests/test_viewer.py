"""Tests of handmodel.apps.viewer: scene data, the standalone page and the live server in Chromium.

The browser helpers (:func:`chromium_path`, :func:`launch_chromium`, :func:`render_page`,
:func:`assert_scene_pixels`, :func:`check_live_viewer`) are meant to be reused by other tests
(e.g. the CLI's ``handmodel view --no-browser``).
"""

from __future__ import annotations

import base64
import contextlib
import dataclasses
import io
import os
import re
import shutil
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any, NamedTuple
from urllib.parse import urlparse

import numpy as np
import pytest

from handmodel.apps import viewer
from handmodel.errors import DependencyError, HandModelError, OutputExistsError
from handmodel.hand.model import HandModel
from handmodel.hand.parameters import HandParameters
from handmodel.names import DIGITS, FINGERS

CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
]
SCREENSHOT = Path("/tmp/viewer_screenshot.png")
VIEWPORT = {"width": 900, "height": 650}
N_FRAMES = 30


# ---------------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def hand() -> HandModel:
    return HandModel.from_parameters(HandParameters.from_buchholz(0.19, 0.085))


@pytest.fixture(scope="module")
def baseline_hand() -> HandModel:
    return HandModel.from_parameters(HandParameters.from_buchholz(0.18, 0.08))


def _table(offset: float) -> dict:
    digits = {
        d: {"mean_mm": offset + i, "sd_mm": 0.5 + 0.1 * i, "n": N_FRAMES}
        for i, d in enumerate(DIGITS)
    }
    return {"digits": digits, "grand_mean_mm": offset + 2.0}


def make_data(model: HandModel, n: int = N_FRAMES, baseline: bool = False) -> viewer.ViewerData:
    """A grasp-like trial: MCP/PIP/DIP flex from 0 to ~1 rad; measured tips offset a little."""
    s = np.linspace(0.0, 1.0, n)
    q = np.zeros((n, model.nq))
    for f in FINGERS:
        q[:, model.q_index(f"{f}_mcp_flex")] = 1.0 * s
        q[:, model.q_index(f"{f}_pip_flex")] = 1.0 * s
        q[:, model.q_index(f"{f}_dip_flex")] = 0.7 * s
    q[:, model.q_index("thumb_mcp_flex")] = 0.5 * s
    q[:, model.q_index("thumb_ip_flex")] = 0.6 * s
    predicted = model.fingertips(q)
    measured = predicted + np.array([0.002, -0.0015, 0.0025])
    joints = [f"{f}_pip_flex" for f in FINGERS] + ["thumb_ip_flex", "wrist_rot"]
    origins = [model.joint_origins_in_palm(qi) for qi in q]
    markers = np.array([[o[j] + [0.0, 0.0, 0.011] for j in joints] for o in origins])
    markers[5:9, 1] = np.nan  # a gap
    labels = tuple(j.split("_")[0].upper() + "_" + j.split("_")[1].upper() for j in joints)
    table = {"model": _table(2.0), "baseline": _table(5.0), "oracle": _table(1.5)}
    return viewer.ViewerData(
        q=q,
        joint_names=model.joint_names,
        markers_m=markers,
        marker_labels=labels,
        measured_tips_m=measured,
        predicted_tips_m=predicted,
        rate_hz=60.0,
        title="S01 - S01.trc <&>",
        error_table=table,
        baseline_q=q * 0.8 if baseline else None,
    )


# ---------------------------------------------------------------------------------- browser helpers
class Rendered(NamedTuple):
    """A rendered page: screenshot, JavaScript errors, overlay boxes, evaluated value."""

    png: bytes
    errors: list[str]
    boxes: list[tuple[int, int, int, int]]
    """(x0, y0, x1, y1) pixels of HTML overlays (our panel, meshcat's controls) to ignore."""
    value: Any = None


def chromium_path() -> str | None:
    """The Chromium executable for Playwright ($HANDMODEL_CHROMIUM or the usual names)."""
    env = os.environ.get("HANDMODEL_CHROMIUM")
    if env:
        return env if Path(env).exists() else None
    for name in ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable"):
        found = shutil.which(name)
        if found:
            return found
    return None


@contextlib.contextmanager
def launch_chromium() -> Iterator[object]:
    """A headless Chromium (software WebGL) through Playwright; skips the test if unavailable."""
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        pytest.skip("the playwright package is not installed")
    exe = chromium_path()
    if exe is None:
        pytest.skip("Chromium is not installed (set HANDMODEL_CHROMIUM to its executable)")
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=exe, args=CHROMIUM_ARGS)
        try:
            yield browser
        finally:
            browser.close()


def render_page(
    browser,
    url: str,
    screenshot: str | Path | None = None,
    settle_ms: int = 800,
    pause_at_s: float | None = None,
    evaluate: str | None = None,
) -> Rendered:
    """Open ``url``, wait for the meshcat scene and its animation, and take a screenshot.

    Args:
        browser: a Playwright browser.
        url: page to load (``file://`` or ``http://``).
        screenshot: also save the PNG here.
        settle_ms: time to let the remaining scene commands arrive and render.
        pause_at_s: pause the animation and show this time (seconds), if given.
        evaluate: a JavaScript expression to evaluate after the screenshot.

    Returns:
        The screenshot, the page's JavaScript errors, the boxes of HTML overlays and the value
        of ``evaluate``.
    """
    page = browser.new_page(viewport=VIEWPORT)
    errors: list[str] = []
    page.on("pageerror", lambda exc: errors.append(f"pageerror: {exc}"))

    def on_console(msg) -> None:
        where = (msg.location or {}).get("url", "")
        if msg.type == "error" and not where.endswith("/favicon.ico"):  # no icon: not an error
            errors.append(f"{msg.text} ({where})")

    page.on("console", on_console)
    try:
        page.goto(url)
        page.wait_for_selector("canvas", timeout=20_000)
        page.wait_for_function(
            "typeof viewer !== 'undefined' && viewer.animator.duration > 0", timeout=20_000
        )
        page.wait_for_timeout(settle_ms)
        if pause_at_s is not None:
            page.evaluate(f"viewer.animator.pause(); viewer.animator.seek({pause_at_s})")
            page.wait_for_timeout(300)
        png = page.screenshot(path=None if screenshot is None else str(screenshot))
        value = None if evaluate is None else page.evaluate(evaluate)
        boxes = []
        for sel in ("#hm-overlay", ".dg.main"):
            for el in page.query_selector_all(sel):
                b = el.bounding_box()
                if b:
                    boxes.append(
                        (
                            int(b["x"]),
                            int(b["y"]),
                            int(b["x"] + b["width"]) + 1,
                            int(b["y"] + b["height"]) + 1,
                        )
                    )
    finally:
        page.close()
    return Rendered(png, errors, boxes, value)


def _hsv(rgb: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Hue (degrees), saturation and value of an (..., 3) uint8 array."""
    x = rgb.astype(float) / 255.0
    mx, mn = x.max(axis=-1), x.min(axis=-1)
    delta = mx - mn
    r, g, b = x[..., 0], x[..., 1], x[..., 2]
    safe = np.where(delta > 0, delta, 1.0)
    hue = np.select(
        [mx == r, mx == g],
        [((g - b) / safe) % 6.0, (b - r) / safe + 2.0],
        (r - g) / safe + 4.0,
    )
    hue = np.where(delta > 0, hue * 60.0, 0.0)
    sat = np.where(mx > 0, delta / np.where(mx > 0, mx, 1.0), 0.0)
    return hue, sat, mx


def colour_counts(png: bytes, exclude: list[tuple[int, int, int, int]] = ()) -> dict[str, int]:
    """Pixels of each scene colour class in a screenshot, outside the ``exclude`` boxes.

    Classes: ``measured`` (saturated blue), ``predicted`` (saturated orange), ``skin`` (the
    capsules' pale orange), ``bone`` (the bones' ivory), ``dark`` (near black), ``total``
    (pixels considered).
    """
    from PIL import Image

    rgb = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"))
    keep = np.ones(rgb.shape[:2], dtype=bool)
    for x0, y0, x1, y1 in exclude:
        keep[max(y0, 0) : max(y1, 0), max(x0, 0) : max(x1, 0)] = False
    hue, sat, val = _hsv(rgb)
    classes = {
        "measured": (hue >= 200) & (hue <= 235) & (sat > 0.6) & (val > 0.3),
        "predicted": (hue >= 18) & (hue <= 40) & (sat > 0.7) & (val > 0.45),
        "skin": (hue >= 10) & (hue <= 40) & (sat > 0.15) & (sat < 0.55) & (val > 0.3),
        "bone": (hue >= 35) & (hue <= 50) & (sat > 0.09) & (sat < 0.2) & (val > 0.3),
        "dark": val < 0.08,
    }
    out = {k: int((m & keep).sum()) for k, m in classes.items()}
    out["total"] = int(keep.sum())
    return out


def class_box(png: bytes, klass: str = "bone") -> tuple[int, int, int, int, int, int]:
    """(x0, y0, x1, y1, width, height): the box of a colour class's pixels and the canvas."""
    from PIL import Image

    rgb = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"))
    hue, sat, val = _hsv(rgb)
    mask = {"bone": (hue >= 35) & (hue <= 50) & (sat > 0.09) & (sat < 0.2) & (val > 0.3)}[klass]
    ys, xs = np.nonzero(mask)
    h, w = mask.shape
    if len(xs) == 0:
        return (0, 0, 0, 0, w, h)
    return (int(xs.min()), int(ys.min()), int(xs.max()) + 1, int(ys.max()) + 1, w, h)


def assert_framed(png: bytes, klass: str = "bone", min_fraction: float = 0.25) -> None:
    """The hand is framed: its pixels span a good part of the canvas and touch no edge."""
    x0, y0, x1, y1, w, h = class_box(png, klass)
    assert x1 > x0 and y1 > y0, f"no {klass} pixels"
    box = (x0, y0, x1, y1)
    assert x0 > 0 and y0 > 0 and x1 < w and y1 < h, f"the hand is cut by the edge: {box}"
    assert max((x1 - x0) / w, (y1 - y0) / h) >= min_fraction, f"the hand is small: {box}"


def assert_scene_pixels(
    png: bytes, exclude: list[tuple[int, int, int, int]] = (), min_marker_px: int = 20
) -> dict[str, int]:
    """Assert that a screenshot shows the hand's bones (not its capsules) and both marker
    colours, not a blank."""
    from PIL import Image

    counts = colour_counts(png, exclude)
    rgb = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"))
    assert rgb.std() > 10, f"the canvas is uniform (blank): {counts}"
    assert counts["dark"] < 0.5 * counts["total"], f"the canvas is mostly black: {counts}"
    assert counts["bone"] > 2000, f"too few hand (bone) pixels: {counts}"
    assert counts["skin"] < 0.05 * counts["bone"], f"capsules are shown: {counts}"
    assert counts["measured"] >= min_marker_px, f"too few measured-marker pixels: {counts}"
    assert counts["predicted"] >= min_marker_px, f"too few predicted-tip pixels: {counts}"
    return counts


def check_live_viewer(url: str, screenshot: str | Path | None = None) -> dict[str, int]:
    """Load a live meshcat viewer page in headless Chromium and check what it shows.

    Reusable for any server that serves a handmodel scene (``serve``, ``handmodel view``).
    """
    with launch_chromium() as browser:
        png, errors, boxes, _ = render_page(browser, url, screenshot)
    assert not errors, f"the page logged JavaScript errors: {errors}"
    return assert_scene_pixels(png, boxes)


def _port_open(url: str) -> bool:
    u = urlparse(url)
    with socket.socket() as s:
        s.settimeout(0.5)
        return s.connect_ex((u.hostname or "127.0.0.1", u.port or 80)) == 0


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True


def _embedded_commands(page: str) -> list[dict]:
    """The meshcat commands a standalone page replays (base64 msgpack in data: URLs)."""
    import umsgpack

    blobs = re.findall(r"data:application/octet-binary;base64,([A-Za-z0-9+/=]+)", page)
    return [umsgpack.unpackb(base64.b64decode(b)) for b in blobs]


# ---------------------------------------------------------------------------------- tests
def test_measured_markers_are_drawn_over_the_predicted_tips(hand, tmp_path):
    """The x-ray points carry a three.js renderOrder (later on top): every measured marker
    and fingertip after the error rods, the rods after the larger predicted fingertips.
    Sorted by depth alone, a predicted tip nearer the camera hid its measured one (seen on a
    page mid-trial: the thumb's and little finger's measured tips gone)."""
    page = viewer.write_html(hand, make_data(hand), tmp_path / "o.html").read_text()
    order = {}
    for c in _embedded_commands(page):
        if c.get("type") == "set_object" and ("/tips/" in c["path"] or "/markers/" in c["path"]):
            order[c["path"]] = c["object"]["object"].get("renderOrder")
    kinds = {"predicted": "/tips/predicted/", "error": "/tips/error/", "measured": "/markers/"}
    got = {k: {v for p, v in order.items() if part in p} for k, part in kinds.items()}
    got["measured"] |= {v for p, v in order.items() if "/tips/measured/" in p}
    assert all(len(v) == 1 and None not in v for v in got.values()), got
    assert got["predicted"].pop() < got["error"].pop() < got["measured"].pop()


def test_animation_keyframes_are_meshcats_own_per_frame(hand, baseline_hand):
    """Every keyframe as meshcat's ``set_transform`` would write it frame by frame: the
    posed joints' position and quaternion (meshcat's ``js_quaternion``), each point unrotated,
    each error rod along its tip-to-tip direction with that length as its y scale."""
    import meshcat.animation as ma

    data = make_data(hand, baseline=True)
    predicted = data.predicted_tips_m.copy()
    predicted[3, 2] = data.measured_tips_m[3, 2]  # a rod of zero length
    data = dataclasses.replace(data, predicted_tips_m=predicted)
    anim = viewer.build_animation(hand, data, baseline_hand)
    clips = {p.lower(): c for p, c in anim.clips.items()}

    def track(path, name):
        return np.array(clips[f"/meshcat/handmodel/{path}"].tracks[name].values, dtype=float)

    for prefix, model, qs in (("hand", hand, data.q), ("ghost", baseline_hand, data.baseline_q)):
        drawing = viewer._HandDrawing(model, "bones")
        for k, name in enumerate(drawing.joint_names()):
            poses = [drawing.poses(qi)[k] for qi in qs]
            np.testing.assert_allclose(track(f"{prefix}/{name}", "position"),
                                       [t[:3, 3] for t in poses], atol=1e-15)  # fmt: skip
            meshcats = [ma.js_quaternion(t) for t in poses]
            np.testing.assert_allclose(
                track(f"{prefix}/{name}", "quaternion"), meshcats, atol=1e-12
            )
    np.testing.assert_array_equal(
        track("markers/INDEX_PIP", "quaternion"), [[0, 0, 0, 1]] * N_FRAMES
    )
    for k, digit in enumerate(DIGITS):
        a, b = data.predicted_tips_m[:, k], data.measured_tips_m[:, k]
        np.testing.assert_allclose(
            track(f"tips/error/{digit}", "position"), (a + b) / 2, atol=1e-15
        )
        length = np.linalg.norm(b - a, axis=1)
        np.testing.assert_allclose(track(f"tips/error/{digit}", "scale")[:, 1],
                                   np.maximum(length, 1e-6), atol=1e-15)  # fmt: skip
        quats = track(f"tips/error/{digit}", "quaternion")
        for i in range(N_FRAMES):
            y = ma.tf.quaternion_matrix(np.roll(quats[i], 1))[:3, 1]  # meshcat's w first
            if length[i] > 0:
                np.testing.assert_allclose(y, (b[i] - a[i]) / length[i], atol=1e-12)
            else:
                np.testing.assert_allclose(quats[i], [0, 0, 0, 1])
        visible = clips[f"/meshcat/handmodel/tips/error/{digit}"].tracks["visible"].values
        assert visible == (length > 0).tolist()


def test_animation_has_one_keyframe_per_frame(hand, baseline_hand):
    data = make_data(hand, baseline=True)
    anim = viewer.build_animation(hand, data, baseline_hand)
    assert anim.default_framerate == 60.0
    paths = {p.lower() for p in anim.clips}
    assert "/meshcat/handmodel/hand/index_pip_flex" in paths
    assert "/meshcat/handmodel/ghost/index_pip_flex" in paths
    assert "/meshcat/handmodel/markers/INDEX_PIP" in paths
    for path, clip in anim.clips.items():
        for name, track in clip.tracks.items():
            assert track.frames == list(range(N_FRAMES)), (path.lower(), name)
    tips = {p.lower(): c for p, c in anim.clips.items() if "/tips/predicted/" in p.lower()}
    assert len(tips) == 5
    for k, digit in enumerate(DIGITS):
        pos = np.array(tips[f"/meshcat/handmodel/tips/predicted/{digit}"].tracks["position"].values)
        np.testing.assert_allclose(pos, data.predicted_tips_m[:, k])
        assert np.linalg.norm(pos[-1] - pos[0]) > 0.005
    # the gap hides the marker in exactly those frames
    gap = anim.clips[next(p for p in anim.clips if p.lower().endswith("markers/MIDDLE_PIP"))]
    visible = gap.tracks["visible"].values
    assert visible == [not 5 <= i < 9 for i in range(N_FRAMES)]


def test_write_html_page_content(hand, tmp_path):
    data = make_data(hand)
    out = viewer.write_html(hand, data, tmp_path / "view.html")
    page = out.read_text(encoding="utf-8")
    assert "<title>S01 - S01.trc &lt;&amp;&gt;</title>" in page
    assert "S01.trc <&>" not in page
    assert 'id="hm-errors"' in page and "2.0 (0.5)" in page and "grand mean" in page
    assert "baseline" in page and "oracle" in page
    anims = [c for c in _embedded_commands(page) if c["type"] == "set_animation"]
    assert len(anims) == 1
    for entry in anims[0]["animations"]:
        for track in entry["clip"]["tracks"]:
            assert [k["time"] for k in track["keys"]] == list(range(N_FRAMES))
    tip = next(a for a in anims[0]["animations"] if a["path"].endswith("tips/predicted/index"))
    keys = next(t for t in tip["clip"]["tracks"] if t["name"] == ".position")["keys"]
    assert np.linalg.norm(np.subtract(keys[-1]["value"], keys[0]["value"])) > 0.005
    with pytest.raises(OutputExistsError):
        viewer.write_html(hand, data, out)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["view.html"]
    viewer.write_html(hand, data, out, force=True)
    assert out.read_text(encoding="utf-8") == page  # the same inputs give the same page


def test_viewer_data_is_validated(hand):
    data = make_data(hand, n=4)
    with pytest.raises(HandModelError, match="predicted_tips_m has shape"):
        viewer.ViewerData(**{**data.__dict__, "predicted_tips_m": np.zeros((3, 5, 3))})
    with pytest.raises(HandModelError, match="marker labels"):
        viewer.ViewerData(**{**data.__dict__, "marker_labels": ("A",)})
    with pytest.raises(HandModelError, match="rate_hz"):
        viewer.ViewerData(**{**data.__dict__, "rate_hz": 0})
    with pytest.raises(HandModelError, match="non-finite"):
        q = data.q.copy()
        q[0, 0] = np.nan
        viewer.ViewerData(**{**data.__dict__, "q": q})
    assert "grand mean" in viewer.format_error_table(data.error_table)


def test_missing_meshcat_is_a_dependency_error(hand, monkeypatch, tmp_path):
    import sys

    monkeypatch.setitem(sys.modules, "meshcat", None)
    with pytest.raises(DependencyError, match="meshcat"):
        viewer.write_html(hand, make_data(hand, n=3), tmp_path / "x.html")
    assert not (tmp_path / "x.html").exists()


@pytest.mark.browser
@pytest.mark.slow
def test_standalone_page_renders_in_chromium(hand, baseline_hand, tmp_path):
    data = make_data(hand, baseline=True)
    out = viewer.write_html(hand, data, tmp_path / "view.html", baseline_model=baseline_hand)
    with launch_chromium() as browser:
        # frame 6 (0.1 s) lies in the gap of MIDDLE_PIP (frames 5-8); INDEX_PIP has no gap
        gap = render_page(
            browser,
            out.resolve().as_uri(),
            pause_at_s=0.1,
            evaluate="['MIDDLE_PIP', 'INDEX_PIP'].map(m => viewer.scene_tree"
            ".find(['meshcat', 'handmodel', 'markers', m]).object.visible)",
        )
        assert gap.value == [False, True]
        png, errors, boxes, title = render_page(
            browser,
            out.resolve().as_uri(),
            SCREENSHOT,
            pause_at_s=0.25,
            evaluate="document.getElementById('hm-title').textContent",
        )
    errors += gap.errors
    assert not errors, f"the page logged JavaScript errors: {errors}"
    assert title == data.title
    assert len(boxes) == 2, "the overlay (title, legend, error table) is missing"
    assert_scene_pixels(png, boxes)
    assert_framed(png)


@pytest.mark.browser
@pytest.mark.slow
def test_live_server_renders_and_stops(hand, capsys):
    vis = viewer.serve(hand, make_data(hand), open_browser=False)
    proc = vis.window.server_proc
    url = vis.url()
    try:
        assert url in capsys.readouterr().out
        assert urlparse(url).hostname == "127.0.0.1"
        check_live_viewer(url)
    finally:
        viewer.close(vis)
    assert proc.poll() is not None
    assert not _pid_alive(proc.pid)
    deadline = time.monotonic() + 5.0
    while _port_open(url) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not _port_open(url), "the meshcat server still listens"


# ---------------------------------------------------------------------------------- binding
def _listening(pids: list[int]) -> list[tuple[str, int]]:
    """(address, port) of every TCP socket the processes listen on (psutil)."""
    import psutil

    out = []
    for pid in pids:
        for conn in psutil.Process(pid).net_connections(kind="tcp"):
            if conn.status == psutil.CONN_LISTEN:
                out.append((conn.laddr.ip, conn.laddr.port))
    return out


def _ss_listening(port: int) -> list[str]:
    """Local addresses `ss -ltn` shows listening on ``port`` (an independent look)."""
    text = subprocess.run(["ss", "-Hltn", f"sport = :{port}"], capture_output=True, text=True,
                          check=True).stdout  # fmt: skip
    return [line.split()[3].rsplit(":", 1)[0] for line in text.splitlines() if line.strip()]


@pytest.mark.parametrize("host", ["127.0.0.1", "127.0.0.2"])
def test_live_server_listens_only_where_told(hand, host, capsys):
    vis = viewer.serve(hand, make_data(hand), open_browser=False, host=host, port=0)
    proc = vis.window.server_proc
    url = vis.url()
    try:
        assert urlparse(url).hostname == host and urlparse(url).port > 0  # port 0: a free one
        listening = _listening([proc.pid])
        assert listening, "the server listens on nothing"
        web_port = urlparse(url).port
        for address, port in listening:  # the page on host, the control socket on loopback
            assert address == (host if port == web_port else "127.0.0.1"), listening
        assert _ss_listening(web_port) == [host]
        assert f"http://{host}:{web_port}/" in capsys.readouterr().out
    finally:
        viewer.close(vis)
    assert proc.poll() is not None


def test_a_busy_port_is_an_error_not_a_move(hand):
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        with pytest.raises(HandModelError, match=f"port {port} .*in use") as exc:
            viewer.serve(hand, make_data(hand), open_browser=False, port=port)
    assert "\n" not in str(exc.value)


def test_the_server_stops_when_its_parent_dies(tmp_path):
    """A SIGKILLed parent cannot clean up; its server must notice and stop by itself."""
    import psutil

    script = (
        "from handmodel.apps import meshcat_server as m\n"
        "proc, _, url = m.start(port=0)\n"
        "print(proc.pid, url, flush=True)\n"
        "import time; time.sleep(600)\n"
    )
    parent = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    try:
        pid, url = parent.stdout.readline().split()
        assert psutil.pid_exists(int(pid)) and _port_open(url)
    finally:
        parent.kill()
        parent.wait()
        parent.stdout.close()
    # the server reads EOF on its stdin at once; its process and its listening socket go away
    # a moment apart, so wait for both (generously: the wait ends as soon as both are gone)
    deadline = time.monotonic() + 60
    while (_pid_alive_not_zombie(int(pid)) or _port_open(url)) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not _pid_alive_not_zombie(int(pid)), "the server outlived its killed parent"
    assert not _port_open(url)


def _pid_alive_not_zombie(pid: int) -> bool:
    import psutil

    try:
        return psutil.Process(pid).status() != psutil.STATUS_ZOMBIE
    except psutil.NoSuchProcess:
        return False
