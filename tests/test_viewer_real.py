"""The viewer on a real recording (caliscope's markerless keypoints, ../shared/data/real).

A headless Chromium renders the standalone page of the first 10 s of the right hand; the hand
must fill a good part of the view as the page opens. Skipped when the recording, Playwright
or Chromium is absent (see tests/test_viewer.py for the browser helpers).
"""

from __future__ import annotations

import dataclasses
import io
from pathlib import Path

import numpy as np
import pytest
from meshcat_scene import Scene, page_commands
from test_viewer import assert_framed, colour_counts, launch_chromium, render_page
from test_viewer_pose import check_scene_poses_the_hand

from handmodel.apps import viewer
from handmodel.apps.study import viewer_data
from handmodel.estimate.fit import fit_trial
from handmodel.evaluation.accuracy import evaluate
from handmodel.hand.kinematics import rot_x, rot_z
from handmodel.hand.model import HandModel
from handmodel.trials.formats import load_trial

REPO = Path(__file__).resolve().parents[1]
REAL = REPO.parent / "shared" / "data" / "real"  # shared/ lies beside the checkout
if not REAL.exists():
    REAL = Path("/work/shared/data/real")
CALISCOPE = REAL / "caliscope_holistic" / "xyz_SIMPLE_HOLISTIC.csv"
SCREENSHOT_REAL = Path("/tmp/viewer_screenshot_caliscope.png")
FRAMES = 150  # 10 s at 15 Hz, with the recording's gaps at the start and near frame 110

pytestmark = pytest.mark.skipif(not CALISCOPE.exists(), reason=f"{CALISCOPE} is not present")


def _scene(trial):
    fit = fit_trial(trial, subject="caliscope")
    ev = evaluate(trial, fit.params, trial_name=CALISCOPE.name)
    data = dataclasses.replace(viewer_data(trial, ev), baseline_q=None)
    return HandModel.from_parameters(fit.params), data, ev


@pytest.fixture(scope="module")
def trial():
    full = load_trial(CALISCOPE, markerset="mediapipe", side="right")
    return full.slice_frames(0, FRAMES)


@pytest.fixture(scope="module")
def scene(trial):
    return _scene(trial)


def test_real_recording_page_shows_the_hand_large(scene, tmp_path):
    from PIL import Image

    model, data, _ = scene
    page = viewer.write_html(model, data, tmp_path / "real.html")
    with launch_chromium() as browser:
        png, errors, _, _ = render_page(browser, page.as_uri(), SCREENSHOT_REAL, pause_at_s=0.0)
    assert not errors, errors
    w, h = Image.open(io.BytesIO(png)).size
    counts = colour_counts(png)
    # the hand's bones alone, over the whole picture (the panel hides a part of it)
    assert counts["bone"] / (w * h) >= 0.05, counts
    assert counts["skin"] < 0.05 * counts["bone"], f"capsules are shown: {counts}"
    assert_framed(png)
    assert counts["measured"] > 50 and counts["predicted"] > 20, counts


def test_view_does_not_depend_on_the_capture_systems_axes(trial, scene):
    """The same recording in a lab with another up axis (and origin) gives the same view."""
    model, data, _ = scene
    rot = rot_z(np.float64(0.7)) @ rot_x(np.float64(np.pi / 2))  # y up -> z up, turned
    moved = trial.with_positions(trial.positions_m @ rot.T + np.array([1.0, -2.0, 0.5]))
    model2, data2, _ = _scene(moved)
    # the palm pose comes from an iterative IK that stops in the flat valleys of these noisy
    # keypoints at slightly different places for different lab frames: the view agrees to
    # 0.1 mm in nine frames of ten, and the camera, placed from the first frame, to 0.1 mm
    diff = np.nanmax(np.abs(data2.markers_m - data.markers_m), axis=(1, 2))
    placed = np.isfinite(diff)  # frames where the palm could be located at all
    assert placed.mean() > 0.8 and np.mean(diff[placed] < 1e-4) >= 0.9, np.round(diff * 1e3, 3)
    for a, b in zip(viewer.camera_placement(model, data), viewer.camera_placement(model2, data2)):
        np.testing.assert_allclose(a, b, atol=1e-4)
    # the camera frames the hand: it looks at the hand's box, from a hand-sized distance
    lo, hi = viewer.hand_box(model, data)
    centre, offset = viewer.camera_placement(model, data)
    assert np.all(lo <= centre) and np.all(centre <= hi)
    assert 0.5 * np.linalg.norm(hi - lo) < np.linalg.norm(offset) < 2.0 * np.linalg.norm(hi - lo)


def test_gaps_of_the_recording_are_shown(trial, scene):
    """A keypoint missing from the recording is hidden in exactly the frames it is missing
    (and where the palm cannot be located, as no point can be placed in its frame)."""
    model, data, _ = scene
    anim = viewer.build_animation(model, data)
    missing = ~trial.visible()
    assert missing.any(axis=0).sum() >= 1  # the recording has gaps in these frames
    unplaced = ~np.isfinite(data.markers_m).all(axis=-1)
    assert np.all(unplaced[missing])  # never shown where the recording has no point
    assert unplaced[~missing].mean() < 0.1  # and shown nearly everywhere else
    clips = {p.lower(): c for p, c in anim.clips.items()}
    for k, path in enumerate(viewer.marker_paths(data.marker_labels)):
        visible = clips[f"/meshcat/{path}"].tracks["visible"].values
        assert visible == list(~unplaced[:, k]), data.marker_labels[k]


def test_page_draws_the_predicted_fingertips_of_the_recording(scene, tmp_path):
    """Decoded from the page: the drawn hand's fingertips are the predicted ones and sit on
    the measured keypoints at the table's error (the right hand, first 10 s)."""
    model, data, ev = scene
    page = viewer.write_html(model, data, tmp_path / "real.html")
    scene_ = Scene(page_commands(page.read_text(encoding="utf-8")))
    check_scene_poses_the_hand(scene_, model, data, ev.model.error_mm)
