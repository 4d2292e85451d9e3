"""The viewer poses what it says it poses, read from what the user gets (the page's own scene).

The standalone page's embedded meshcat commands (and the live server's websocket messages)
are decoded by ``tests/meshcat_scene.py`` without handmodel's viewer code; the fingertip
marker is placed on the drawn distal segment with the URDF's own offset (ElementTree). The
drawn fingertip must equal the page's predicted fingertip (which the evaluation computed with
its own kinematics, not Pinocchio's), and sit on the measured fingertip at the distance the
page's error table reports. The caliscope hand is checked in ``tests/test_viewer_real.py``.
"""

from __future__ import annotations

import dataclasses
import html

import numpy as np
import pytest
from meshcat_scene import (
    DIGITS,
    Scene,
    drawn_fingertips,
    drawn_points,
    live_commands,
    page_commands,
)

from handmodel import synth, viewer
from handmodel.apps.study import viewer_data
from handmodel.errors import HandModelError
from handmodel.estimate.fit import fit_trial
from handmodel.evaluation.accuracy import DEFINITION_TEXT, evaluate
from handmodel.hand.model import HandModel
from handmodel.hand.parameters import HandParameters
from handmodel.names import JOINT_NAMES

SPEC = synth.GraspSpec(duration_s=2.0, rate_hz=30.0, cycles=1)
PREFIX = "/meshcat/handmodel"


def _subject(side: str):
    sim = synth.simulate_cohort(1, 5, side, SPEC, synth.SkinArtefacts())[0]
    fit = fit_trial(sim.trial, subject=f"S_{side}")
    ev = evaluate(sim.trial, fit.params, truth=sim.truth, trial_name="grasp.trc")
    data = viewer_data(sim.trial, ev, truth_arrays=sim.truth_arrays())
    return HandModel.from_parameters(fit.params), data, ev, sim


@pytest.fixture(scope="module", params=["right", "left"])
def subject(request):
    return _subject(request.param)[:3]


@pytest.fixture(scope="module")
def right_sim():
    return _subject("right")


def check_scene_poses_the_hand(
    scene: Scene, model: HandModel, data: viewer.ViewerData, error_mm: np.ndarray
):
    """Drawn fingertip = predicted fingertip (< 1 mm median per digit, and in every frame),
    and its distance to the drawn measured fingertip is the evaluation's error in every frame
    it measured (``error_mm``, (T, 5)), whose mean the page's table reports."""
    assert scene.n_frames == data.n_frames
    drawn = drawn_fingertips(scene, model.urdf, f"{PREFIX}/hand")
    predicted = np.stack(
        [drawn_points(scene, f"{PREFIX}/tips/predicted/{d}")[0] for d in DIGITS], axis=1
    )
    gap_mm = np.linalg.norm(drawn - predicted, axis=-1) * 1e3
    assert np.all(np.median(gap_mm, axis=0) < 1.0), np.round(np.median(gap_mm, axis=0), 2)
    assert np.all(gap_mm < 1.0), np.round(gap_mm.max(axis=0), 2)
    # the page's points are the data's (the page draws what it was given)
    np.testing.assert_allclose(predicted, data.predicted_tips_m, atol=1e-6)
    table = data.error_table["model"]["digits"]
    for k, d in enumerate(DIGITS):
        measured, shown = drawn_points(scene, f"{PREFIX}/tips/measured/{d}")
        used = np.isfinite(error_mm[:, k])
        assert used.sum() == table[d]["n"] > 0 and np.all(shown[used]), d
        err_mm = np.linalg.norm(drawn[used, k] - measured[used], axis=-1) * 1e3
        np.testing.assert_allclose(err_mm, error_mm[used, k], atol=1.0, err_msg=d)
        assert abs(err_mm.mean() - table[d]["mean_mm"]) < 0.1, d


def test_page_draws_the_predicted_fingertips(subject, tmp_path):
    model, data, ev = subject
    baseline = HandModel.from_parameters(ev.baseline_params)
    page = viewer.write_html(model, data, tmp_path / "v.html", baseline_model=baseline)
    scene = Scene(page_commands(page.read_text(encoding="utf-8")))
    check_scene_poses_the_hand(scene, model, data, ev.model.error_mm)
    # the ghost is the baseline hand posed by the baseline's own IK
    ghost = drawn_fingertips(scene, baseline.urdf, f"{PREFIX}/ghost")
    np.testing.assert_allclose(ghost, ev.baseline.predicted_tips_m, atol=1e-6)


def test_live_viewer_draws_the_predicted_fingertips(subject):
    model, data, ev = subject
    baseline = HandModel.from_parameters(ev.baseline_params)
    vis = viewer.serve(model, data, open_browser=False, baseline_model=baseline)
    try:
        scene = Scene(live_commands(vis.url()))
    finally:
        viewer.close(vis)
    check_scene_poses_the_hand(scene, model, data, ev.model.error_mm)


def test_q_order_is_named_and_mapped_by_name(subject, tmp_path):
    """The same angles in another column order (named) draw the same hand; an unnamed or
    wrongly named order is refused."""
    model, data, _ = subject
    short = data.__class__(
        **{**data.__dict__, "q": data.q[:4], "markers_m": data.markers_m[:4],
           "measured_tips_m": data.measured_tips_m[:4],
           "predicted_tips_m": data.predicted_tips_m[:4], "baseline_q": None,
           "n_recorded_frames": None, "ball_centres_m": None}
    )  # fmt: skip
    assert short.joint_names != model.joint_names  # the IK's order is not Pinocchio's
    perm = np.random.default_rng(0).permutation(25)
    shuffled = short.__class__(
        **{**short.__dict__, "q": short.q[:, perm],
           "joint_names": tuple(short.joint_names[i] for i in perm)}
    )  # fmt: skip
    a = Scene(page_commands(viewer.write_html(model, short, tmp_path / "a.html").read_text()))
    b = Scene(page_commands(viewer.write_html(model, shuffled, tmp_path / "b.html").read_text()))
    np.testing.assert_allclose(
        drawn_fingertips(a, model.urdf), drawn_fingertips(b, model.urdf), atol=1e-9
    )
    with pytest.raises(HandModelError, match="joint_names"):
        short.__class__(**{**short.__dict__, "joint_names": None})
    with pytest.raises(HandModelError, match="missing: wrist_rot"):
        names = tuple("elbow" if n == "wrist_rot" else n for n in short.joint_names)
        short.__class__(**{**short.__dict__, "joint_names": names})
    assert set(short.joint_names) == set(JOINT_NAMES)


def _overlay(page: str) -> str:
    start = page.index('<div id="hm-overlay"')
    return page[start : page.index("</div>", start) + len("</div>")]


def test_live_viewer_has_the_pages_panel(right_sim, tmp_path):
    """The live page carries the standalone page's panel: title, frames, time readout,
    legend (ball included), the error table and which error definition it shows."""
    from urllib.request import urlopen

    model, data, ev, _ = right_sim
    baseline = HandModel.from_parameters(ev.baseline_params)
    page = viewer.write_html(model, data, tmp_path / "v.html", baseline_model=baseline)
    vis = viewer.serve(model, data, open_browser=False, baseline_model=baseline)
    try:
        with urlopen(vis.url(), timeout=10) as r:
            live = r.read().decode("utf-8")
    finally:
        viewer.close(vis)
    overlay = _overlay(page.read_text(encoding="utf-8"))
    assert _overlay(live) == overlay
    assert 'id="hm-time"' in overlay and "ball (simulated grasp)" in overlay
    assert html.escape(DEFINITION_TEXT["all_markers"]) in overlay  # which definition
    assert "main.min.js" in live and "viewer.connect()" in live  # still meshcat's live page


def test_ball_is_drawn_where_the_fingertips_hold_it(right_sim, tmp_path):
    """The simulated ball, decoded from the page, sits in the estimated palm frame where the
    true ball is: the measured fingertip markers hold it at the simulator's contact distance
    (ball radius + pad offset) while the hand grips."""
    model, data, ev, sim = right_sim
    baseline = HandModel.from_parameters(ev.baseline_params)
    page = viewer.write_html(model, data, tmp_path / "v.html", baseline_model=baseline)
    scene = Scene(page_commands(page.read_text(encoding="utf-8")))
    centre, shown = drawn_points(scene, f"{PREFIX}/ball")
    assert shown.all()
    obj = scene.objects[f"{PREFIX}/ball"]
    assert obj["geometries"][0]["radius"] == pytest.approx(SPEC.ball_diameter_m / 2)
    grip = sim.grip_frames
    assert grip.size >= 3
    measured = np.stack(
        [drawn_points(scene, f"{PREFIX}/tips/measured/{d}")[0] for d in DIGITS], axis=1
    )
    dist = np.linalg.norm(measured[grip] - centre[grip, None, :], axis=-1)
    contact = SPEC.ball_diameter_m / 2 + SPEC.pad_offset_m
    # the simulator closes each digit until its fingertip reaches the contact sphere; the
    # markers carry 0.3 mm noise and skin sliding (0.2 mm median here; the ball left in the
    # true palm frame instead of the estimated one is 3.8 mm off)
    assert np.median(np.abs(dist - contact)) < 0.001, np.round(dist.mean(axis=0) * 1e3, 1)


def test_long_trial_is_drawn_within_the_frame_budget(tmp_path):
    """A trial longer than the budget is drawn every k-th frame, at its real time, and the
    panel says so; the page's size stays bounded."""
    from test_viewer import make_data

    hand = HandModel.from_parameters(HandParameters.from_buchholz(0.19, 0.085))
    data = make_data(hand, n=2500)
    page = viewer.write_html(hand, data, tmp_path / "long.html", max_frames=1000)
    text = page.read_text(encoding="utf-8")
    scene = Scene(page_commands(text))
    assert scene.n_frames == 834  # ceil(2500 / 3)
    assert scene.fps == pytest.approx(60.0 / 3)  # frame i at i * 3 / 60 s
    assert "2500 frames at 60 Hz, one in 3 drawn (834 frames, frame budget 1000)" in text
    tips = drawn_points(scene, f"{PREFIX}/tips/predicted/index")[0]
    np.testing.assert_allclose(tips, data.predicted_tips_m[::3, 1], atol=1e-6)
    full = viewer.write_html(hand, data, tmp_path / "full.html", max_frames=None)
    assert page.stat().st_size < 0.45 * full.stat().st_size


def test_time_readout_follows_the_animation(right_sim, tmp_path):
    from test_viewer import launch_chromium, render_page

    model, data, ev, _ = right_sim
    baseline = HandModel.from_parameters(ev.baseline_params)
    page = viewer.write_html(model, data, tmp_path / "v.html", baseline_model=baseline)
    with launch_chromium() as browser:
        r = render_page(browser, page.as_uri(), pause_at_s=1.0,
                        evaluate="document.getElementById('hm-time').textContent")  # fmt: skip
    assert not r.errors, r.errors
    assert r.value == f"t = 1.00 s \u00b7 frame 31 of {data.n_frames}", r.value


def test_table_note_says_why_cells_are_empty(tmp_path):
    from test_viewer import make_data

    hand = HandModel.from_parameters(HandParameters.from_buchholz(0.19, 0.085))
    data = dataclasses.replace(make_data(hand, n=3), table_note="x.tsv lacks <markers>")
    page = viewer.write_html(hand, data, tmp_path / "n.html").read_text(encoding="utf-8")
    assert '<p id="hm-note">x.tsv lacks &lt;markers&gt;</p>' in _overlay(page)
