"""Tests of handmodel.posture: exact joint angles on noise-free data, gaps, clipping."""

from __future__ import annotations

import numpy as np
import pytest

from handmodel import anthropometry as anth
from handmodel import synth
from handmodel.model import HandModel
from handmodel.posture import estimate_posture
from handmodel.synth import GraspSpec, SkinArtefacts

SPEC = GraspSpec(duration_s=3.0)


@pytest.fixture(scope="module", params=["right", "left"])
def case(request):
    """Per side: a noise-free simulated subject, its true model and the estimated posture."""
    sim = synth.simulate_cohort(1, 3, request.param, SPEC, SkinArtefacts.none())[0]
    model = HandModel.from_parameters(sim.truth)
    posture = estimate_posture(sim.trial, sim.truth, model.joint_names)
    true_q = sim.q[:, [sim.joint_names.index(n) for n in model.joint_names]]
    return sim, model, posture, true_q


def test_recovers_the_true_angles(case):
    sim, model, posture, true_q = case
    assert posture.joint_names == model.joint_names
    assert posture.q.shape == (sim.trial.n_frames, 25)
    err = np.abs(posture.q - true_q).max(axis=0)
    worst = int(np.argmax(err))
    assert err.max() < 1e-6, f"{model.joint_names[worst]} is off by {err.max():.2e} rad"
    assert posture.valid.all()
    assert posture.clipped == {} and posture.n_clipped_frames == 0


def test_forward_kinematics_reproduces_the_measured_tips(case):
    """The issue's "postures and FK agree exactly": FK(q) of the true hand = measured tips."""
    sim, model, posture, _ = case
    np.testing.assert_allclose(model.fingertips(posture.q), posture.tips_in_palm_m, atol=1e-6)
    # the measured tips are the tip markers in the palm frame, which is the true one here
    np.testing.assert_allclose(posture.tips_in_palm_m, sim.centres_in_palm_m[:, :, 3], atol=1e-6)
    np.testing.assert_allclose(posture.centres_in_palm_m, sim.centres_in_palm_m, atol=1e-6)
    np.testing.assert_allclose(posture.palm_rotation, sim.palm_rotation, atol=1e-9)
    np.testing.assert_allclose(posture.palm_origin_m, sim.palm_origin_m, atol=1e-9)


def test_markers_in_palm_frame(case):
    sim, _, posture, _ = case
    d = sim.trial.positions_m - sim.palm_origin_m[:, None, :]
    expected = np.einsum("tji,tmj->tmi", sim.palm_rotation, d)
    np.testing.assert_allclose(posture.markers_in_palm_m, expected, atol=1e-9)


def test_wrong_lengths_do_not_change_the_angles(case):
    """Angles come from segment directions only: other link lengths give the same q, except
    the DIP, whose distal segment lies asin(h / l3) below the line to the nail marker."""
    sim, model, posture, _ = case
    p = sim.truth.index
    other = sim.truth.with_digit("index", lengths_m=tuple(v * 1.1 for v in p.lengths_m))
    q = estimate_posture(sim.trial, other, model.joint_names).q
    dip = model.joint_names.index("index_dip_flex")
    keep = [i for i in range(q.shape[1]) if i != dip]
    np.testing.assert_allclose(q[:, keep], posture.q[:, keep], atol=1e-9)
    assert p.tip_height_m > 0.003  # the simulated nail marker sits above the distal axis
    shift = np.arcsin(p.tip_height_m / (1.1 * p.lengths_m[2])) - np.arcsin(
        p.tip_height_m / p.lengths_m[2]
    )
    unclipped = (posture.q[:, dip] < 1.5) & (posture.q[:, dip] > -0.5)
    np.testing.assert_allclose(q[unclipped, dip] - posture.q[unclipped, dip], shift, atol=1e-9)


def test_gap_marks_the_digit_invalid_and_holds_its_angles(case):
    sim, model, _, true_q = case
    pos = np.array(sim.trial.positions_m)
    pos[40:55, sim.trial.index("RING_DIP")] = np.nan
    pos[100:104, sim.trial.index("THUMB_TIP")] = np.nan
    post = estimate_posture(sim.trial.with_positions(pos), sim.truth, model.joint_names)
    expected = np.ones_like(post.valid)
    expected[40:55, anth.DIGITS.index("ring")] = False
    expected[100:104, anth.DIGITS.index("thumb")] = False
    np.testing.assert_array_equal(post.valid, expected)
    ring = [model.q_index(j) for j in anth.DIGIT_JOINTS["ring"]]
    thumb = [model.q_index(j) for j in anth.DIGIT_JOINTS["thumb"]]
    assert np.isfinite(post.q).all()
    np.testing.assert_allclose(
        post.q[40:55][:, ring], np.repeat(true_q[39:40, ring], 15, 0), atol=1e-6
    )
    np.testing.assert_allclose(
        post.q[100:104][:, thumb], np.repeat(true_q[99:100, thumb], 4, 0), atol=1e-6
    )
    ok = expected.all(axis=1)
    np.testing.assert_allclose(post.q[ok], true_q[ok], atol=1e-6)
    others = [model.q_index(j) for d in ("index", "middle", "little") for j in anth.DIGIT_JOINTS[d]]
    np.testing.assert_allclose(post.q[:, others], true_q[:, others], atol=1e-6)


def test_simulated_gaps_are_invalid_frames():
    sim = synth.simulate_cohort(1, 3, "right", SPEC, SkinArtefacts(noise_m=0.0, gaps=True))[0]
    model = HandModel.from_parameters(sim.truth)
    post = estimate_posture(sim.trial, sim.truth, model.joint_names)
    seen = np.isfinite(sim.trial.positions_m).all(axis=2)
    assert not seen.all()
    for k, d in enumerate(anth.DIGITS):
        cols = [sim.trial.index(m) for m in anth.digit_markers(d)]
        assert not post.valid[~seen[:, cols].all(axis=1), k].any(), d
    assert post.valid[seen.all(axis=1)].all()
    assert np.isfinite(post.q).all()


@pytest.mark.parametrize("label", ["INDEX_TIP", "INDEX_PIP", "MIDDLE_DIP", "LITTLE_TIP"])
def test_missing_palm_finger_marker_invalidates_only_its_digit(case, label):
    """Posture.valid: whether each digit's own markers were all present in the frame; the
    palm frame (index, middle and little MCP centres) survives a distal gap of those fingers."""
    sim, model, _, true_q = case
    digit = label.split("_")[0].lower()
    pos = np.array(sim.trial.positions_m)
    pos[60:70, sim.trial.index(label)] = np.nan
    post = estimate_posture(sim.trial.with_positions(pos), sim.truth, model.joint_names)
    expected = np.ones_like(post.valid)
    expected[60:70, anth.DIGITS.index(digit)] = False
    np.testing.assert_array_equal(post.valid, expected)
    others = [model.q_index(j) for d in anth.DIGITS if d != digit for j in anth.DIGIT_JOINTS[d]]
    np.testing.assert_allclose(post.q[:, others], true_q[:, others], atol=1e-6)
    ok = post.valid
    np.testing.assert_allclose(model.fingertips(post.q)[ok], post.tips_in_palm_m[ok], atol=1e-6)


def test_angles_beyond_the_limits_are_clipped_and_counted(case):
    """A rest orientation turned by delta shifts the measured MCP abduction by delta."""
    sim, model, _, true_q = case
    name = "index_mcp_abd"
    lo, hi = anth.JOINT_LIMITS_RAD[name]
    true = true_q[:, model.q_index(name)]
    values = np.unique(np.round(true, 9))
    assert values.size > 10
    cut = 0.5 * (values[values.size // 2] + values[values.size // 2 + 1])
    delta = hi - cut  # frames with a true abduction above ``cut`` end up beyond the limit
    s = sim.truth.mirror_sign
    params = sim.truth.with_digit("index", rest_rpy_rad=(0.0, 0.0, -s * delta))
    post = estimate_posture(sim.trial, params, model.joint_names)
    measured = true + delta
    beyond = int(np.sum(measured > hi))
    assert 0 < beyond < sim.trial.n_frames
    assert post.clipped == {name: beyond}
    assert post.n_clipped_frames == beyond
    got = post.q[:, model.q_index(name)]
    np.testing.assert_allclose(got, np.minimum(measured, hi), atol=1e-6)
    assert got.max() <= hi and got.min() >= lo
