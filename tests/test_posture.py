"""Tests of handmodel.motion.posture: exact joint angles on noise-free data, gaps, clipping."""

from __future__ import annotations

import numpy as np
import pytest
from helpers import index_abduction_past_a_limit, wrist_postures

from handmodel.hand import anthropometry as anth
from handmodel.hand.model import HandModel
from handmodel.motion.ik import IKOptions, estimate_posture
from handmodel.names import (
    DIGIT_JOINTS,
    DIGITS,
    FOREARM_MARKERS,
    REQUIRED_MARKERS,
    WRIST_JOINTS,
    digit_markers,
)
from handmodel.simulate import synth
from handmodel.simulate.synth import GraspSpec, SkinArtefacts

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
    # the simulated thumb rests at MCP abduction 0, SANTOS's adduction limit: counted as "at a
    # limit" where the solution lands on it; no other joint of the simulation reaches a limit
    assert np.all(true_q[:, model.q_index("thumb_mcp_abd")] == model.lower[model.q_index(
        "thumb_mcp_abd")])  # fmt: skip
    assert set(posture.clipped) <= {"thumb_mcp_abd"}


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


def test_wrong_lengths_give_a_least_squares_posture(case):
    """With other link lengths the IK's markers fit no worse than the true angles do."""
    from handmodel.hand.markermodel import MarkerKinematics

    sim, model, _, true_q = case
    other = sim.truth.with_digit(
        "index", lengths_m=tuple(v * 1.1 for v in sim.truth.index.lengths_m)
    )
    post = estimate_posture(sim.trial, other, model.joint_names, IKOptions(loss="l2"))
    qd = {d: true_q[:, [model.q_index(j) for j in DIGIT_JOINTS[d]]] for d in DIGITS}
    labels, pos = MarkerKinematics(other).positions(qd)
    lab = np.einsum("tij,tmj->tmi", sim.palm_rotation, pos) + sim.palm_origin_m[:, None]
    meas = sim.trial.positions_m[:, [sim.trial.index(x) for x in labels]]
    sq_true = np.sum((lab - meas) ** 2, axis=(1, 2))
    cols = [post.model_labels.index(x) for x in labels]
    sq_ik = np.sum(post.residuals_m[:, cols] ** 2, axis=1)
    assert np.all(sq_ik <= sq_true * (1 + 1e-6)) and sq_true.min() > 1e-6


def test_gap_marks_the_digit_invalid_and_the_other_markers_pose_it(case):
    sim, model, _, true_q = case
    pos = np.array(sim.trial.positions_m)
    pos[40:55, sim.trial.index("RING_DIP")] = np.nan
    pos[100:104, sim.trial.index("THUMB_TIP")] = np.nan
    post = estimate_posture(sim.trial.with_positions(pos), sim.truth, model.joint_names)
    expected = np.ones_like(post.valid)
    expected[40:55, DIGITS.index("ring")] = False
    expected[100:104, DIGITS.index("thumb")] = False
    np.testing.assert_array_equal(post.valid, expected)
    ring = [model.q_index(j) for j in DIGIT_JOINTS["ring"]]
    thumb = [model.q_index(j) for j in DIGIT_JOINTS["thumb"]]
    assert np.isfinite(post.q).all()
    # noise-free: the digit's remaining markers still determine its angles
    np.testing.assert_allclose(post.q[40:55][:, ring], true_q[40:55][:, ring], atol=1e-5)
    np.testing.assert_allclose(post.q[100:104][:, thumb], true_q[100:104][:, thumb], atol=1e-4)
    assert np.isnan(post.residual("RING_DIP")[40:55]).all()
    ok = expected.all(axis=1)
    np.testing.assert_allclose(post.q[ok], true_q[ok], atol=1e-6)
    others = [model.q_index(j) for d in ("index", "middle", "little") for j in DIGIT_JOINTS[d]]
    np.testing.assert_allclose(post.q[:, others], true_q[:, others], atol=1e-6)


def test_simulated_gaps_are_invalid_frames():
    sim = synth.simulate_cohort(1, 3, "right", SPEC, SkinArtefacts(noise_m=0.0, gaps=True))[0]
    model = HandModel.from_parameters(sim.truth)
    post = estimate_posture(sim.trial, sim.truth, model.joint_names)
    seen = np.isfinite(sim.trial.positions_m).all(axis=2)
    assert not seen.all()
    for k, d in enumerate(DIGITS):
        cols = [sim.trial.index(m) for m in digit_markers(d)]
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
    expected[60:70, DIGITS.index(digit)] = False
    np.testing.assert_array_equal(post.valid, expected)
    others = [model.q_index(j) for d in DIGITS if d != digit for j in DIGIT_JOINTS[d]]
    np.testing.assert_allclose(post.q[:, others], true_q[:, others], atol=1e-6)
    ok = post.valid
    np.testing.assert_allclose(model.fingertips(post.q)[ok], post.tips_in_palm_m[ok], atol=1e-6)


def test_angles_beyond_the_limits_are_clipped_and_counted(case):
    """A rest orientation turned by delta shifts the measured MCP abduction by delta."""
    sim, model, _, true_q = case
    name = "index_mcp_abd"
    lo, hi = anth.JOINT_LIMITS_RAD[name]
    true = true_q[:, model.q_index(name)]
    params, measured, _ = index_abduction_past_a_limit(sim.truth, true, hi)
    post = estimate_posture(sim.trial, params, model.joint_names)
    beyond = int(np.sum(measured > hi))
    assert 0 < beyond < sim.trial.n_frames
    # besides the thumb's MCP abduction, which the simulation holds at its limit (0)
    assert post.clipped[name] == beyond and set(post.clipped) <= {name, "thumb_mcp_abd"}
    got = post.q[:, model.q_index(name)]
    np.testing.assert_allclose(got, np.minimum(measured, hi), atol=1e-6)
    assert got.max() <= hi and got.min() >= lo


# ---------------------------------------------------------------- sampled survivors (issue 15)
def _rotation(rng: np.random.Generator) -> np.ndarray:
    """A random proper rotation (QR of a Gaussian matrix, signs fixed)."""
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


def test_closed_form_gaps_hold_the_last_palm_and_angles():
    """Protects ``closed_form_posture``'s holds (the IK's start; a sampled survivor of ``make
    mutation`` dropped the digits' forward fill): a digit without its markers keeps the true
    angles of the frame before the gap, frames without the WRIST marker keep the palm pose
    (and every digit's angles) of the frame before, the leading ones the first good frame's."""
    from handmodel.motion.posture import closed_form_posture

    sim = synth.simulate_cohort(1, 3, "right", SPEC, SkinArtefacts.none())[0]
    pos = np.array(sim.trial.positions_m)
    pos[40:50, sim.trial.index("RING_DIP")] = np.nan
    pos[0:3, sim.trial.index("WRIST")] = np.nan
    pos[100:104, sim.trial.index("WRIST")] = np.nan
    R, o, q = closed_form_posture(sim.trial.with_positions(pos), sim.truth)
    src = np.arange(sim.trial.n_frames)
    src[0:3], src[100:104] = 3, 99
    np.testing.assert_allclose(R, sim.palm_rotation[src], atol=1e-8)
    np.testing.assert_allclose(o, sim.palm_origin_m[src], atol=1e-9)
    for d in DIGITS:
        true_q = sim.q[:, [sim.joint_names.index(n) for n in DIGIT_JOINTS[d]]]
        want = true_q[src]
        if d == "ring":
            want[40:50] = true_q[39]
        np.testing.assert_allclose(q[d][3:], want[3:], atol=1e-8, err_msg=d)
    ring = sim.q[:, [sim.joint_names.index(n) for n in DIGIT_JOINTS["ring"]]]
    assert np.abs(ring[39] - ring[0]).max() > 0.1  # frame 0's angles would be told apart


def test_without_any_palm_frame_the_closed_form_starts_at_the_markers_centroid():
    """Protects ``closed_form_posture`` without a WRIST marker in any frame (a sampled
    survivor): the start is the identity at the centroid of every marker seen, finite, so
    the IK can move it."""
    from handmodel.motion.posture import closed_form_posture

    sim = synth.simulate_cohort(1, 3, "right", GraspSpec(duration_s=0.5), SkinArtefacts.none())[0]
    pos = np.array(sim.trial.positions_m)
    pos[:, sim.trial.index("WRIST")] = np.nan
    R, o, _ = closed_form_posture(sim.trial.with_positions(pos), sim.truth)
    seen = pos[np.isfinite(pos).all(axis=2)]  # (N, 3) every measured point
    np.testing.assert_array_equal(R, np.broadcast_to(np.eye(3), R.shape))
    np.testing.assert_allclose(o, np.broadcast_to(seen.sum(axis=0) / len(seen), o.shape))


def test_each_frames_closed_form_thumb_angles_are_its_own():
    """Protects ``posture._thumb_initial``'s per-frame tests (sampled survivors took the norm
    of a straight chain's normal, and the sign of the chain's normal, across frames): a nearly
    straight thumb (no plane to its chain), a flexed and a hyperextended one get the same
    angles alone as side by side, and the flexed and hyperextended ones their true angles."""
    from handmodel.hand.kinematics import digit_fk
    from handmodel.hand.parameters import HandParameters
    from handmodel.motion.posture import _thumb_angles

    p = HandParameters.from_buchholz(0.19, 0.085).digit("thumb")
    q = np.array(
        [
            [0.3, 0.2, 0.4, 2e-8, 0.0, 0.0],  # straight
            [0.2, 0.1, -0.2, 0.5, 0.0, 0.6],
            [0.1, 0.3, 0.3, -0.15, 0.0, -0.2],  # hyperextended
            [0.0, 0.5, -0.4, -0.1, 0.0, 0.9],
        ]
    )
    c, _ = digit_fk("thumb", p, q, 1)
    d = np.diff(c, axis=-2)
    u = d / np.linalg.norm(d, axis=-1, keepdims=True)
    together = _thumb_angles(u, p, 1)
    for i in range(len(q)):
        np.testing.assert_allclose(together[i], _thumb_angles(u[i : i + 1], p, 1)[0], atol=1e-9)
    np.testing.assert_allclose(together[1:], q[1:], atol=1e-9)
    np.testing.assert_allclose(together[0, :2], q[0, :2], atol=1e-9)  # the metacarpal's way


@pytest.mark.parametrize("side", ["right", "left"])
def test_wrist_angles_do_not_depend_on_the_lab_frame(side):
    """Protects ``wrist_angles``' forearm frame (a sampled survivor stacked its axes as rows):
    the URDF's wrist angles come back from forearm markers and palm axes turned and moved by
    a random rigid motion of the lab per frame."""
    from handmodel.motion.posture import wrist_angles
    from handmodel.trials.markers import MarkerTrial

    n = 12
    model, q, s, in_forearm, rng = wrist_postures(side, seed=5, n=n)
    G = np.stack([_rotation(rng) for _ in range(n)])  # the forearm in the lab
    t = rng.normal(0, 0.5, (n, 3))
    palm_in_forearm = np.stack([model.frame_in_palm(qi, "forearm")[:3, :3].T for qi in q])
    labels = tuple(REQUIRED_MARKERS) + FOREARM_MARKERS
    positions = np.zeros((n, len(labels), 3))
    positions[:, : len(REQUIRED_MARKERS)] = rng.normal(0, 0.05, (n, 21, 3))
    for name in FOREARM_MARKERS:
        positions[:, labels.index(name)] = np.einsum("tij,j->ti", G, in_forearm[name]) + t
    trial = MarkerTrial(positions, labels, 60.0, side)
    angles = wrist_angles(trial, np.einsum("tij,tjk->tik", G, palm_in_forearm), s)
    for name in WRIST_JOINTS:
        np.testing.assert_allclose(angles[name], q[:, model.q_index(name)], atol=1e-9)


@pytest.mark.parametrize("side", ["right", "left"])
def test_closed_form_thumb_angles_are_exact_off_the_plane(side):
    """Protects ``posture._thumb_angles``' Gauss-Newton refinement (the simulated thumb keeps
    its MCP abduction at 0, where the closed-form start is already exact): thumbs with MCP
    abduction up to 0.1 rad get every true angle back from their segment directions (forward
    kinematics here). Beyond about 0.13 rad some frames keep their start: a rejected step is
    retried unchanged (the damping is fixed); the IK starts from there."""
    from handmodel.hand.kinematics import digit_fk
    from handmodel.hand.parameters import HandParameters
    from handmodel.motion.posture import _thumb_angles

    hand = HandParameters.from_buchholz(0.19, 0.085, side=side)
    p, s = hand.digit("thumb"), hand.mirror_sign
    rng = np.random.default_rng(6)
    lo, hi = np.array([[-0.2, 0.0, -0.5, 0.1, 0.0, 0.1], [0.6, 0.8, 0.5, 0.9, 0.1, 1.0]])
    q = rng.uniform(lo, hi, (200, 6))
    c, _ = digit_fk("thumb", p, q, s)
    d = np.diff(c, axis=-2)
    got = _thumb_angles(d / np.linalg.norm(d, axis=-1, keepdims=True), p, s)
    np.testing.assert_allclose(got, q, atol=1e-9)


def test_the_thumbs_refinement_never_fits_a_frame_worse_than_its_start():
    """Protects ``posture._thumb_angles``' per-frame step test (a sampled survivor of ``make
    mutation`` compared each frame with the sum over all frames): over the thumb's whole
    range, no frame's segment directions fit worse after the Gauss-Newton refinement than at
    its closed-form start (squared direction error, forward kinematics here)."""
    from handmodel.hand.kinematics import digit_fk
    from handmodel.hand.parameters import HandParameters
    from handmodel.motion.posture import _thumb_angles, _thumb_initial

    p = HandParameters.from_buchholz(0.19, 0.085).digit("thumb")
    rng = np.random.default_rng(8)
    lo, hi = np.array([[-0.4, -0.1, -0.7, -0.1, 0.0, -0.2], [0.6, 1.0, 1.0, 0.9, 1.0, 1.3]])
    c, _ = digit_fk("thumb", p, rng.uniform(lo, hi, (300, 6)), 1)
    d = np.diff(c, axis=-2)
    u = d / np.linalg.norm(d, axis=-1, keepdims=True)

    def misfit(q):
        c, _ = digit_fk("thumb", p, q, 1)
        d = np.diff(c, axis=-2)
        return np.sum((d / np.linalg.norm(d, axis=-1, keepdims=True) - u) ** 2, axis=(1, 2))

    start, refined = misfit(_thumb_initial(u, p, 1)), misfit(_thumb_angles(u, p, 1))
    assert np.all(refined <= start * (1 + 1e-9) + 1e-20)
    assert np.sum(refined < 1e-20) > 100  # and it does refine: many frames become exact


def test_every_field_of_a_posture_of_a_noise_free_trial_is_the_truth():
    """Protects ``Posture.from_ik``'s assembly (a sampled survivor of ``make mutation`` dropped
    the centres; the module fixture's tests check them but mutmut credits a fixture's calls
    to the first test that uses it only): on a short noise-free trial, computed here, the
    centres, tips, palm pose and markers are the simulation's, the residuals zero."""
    sim = synth.simulate_cohort(1, 4, "right", GraspSpec(duration_s=0.5), SkinArtefacts.none())[0]
    model = HandModel.from_parameters(sim.truth)
    post = estimate_posture(sim.trial, sim.truth, model.joint_names)
    true_q = sim.q[:, [sim.joint_names.index(n) for n in model.joint_names]]
    np.testing.assert_allclose(post.q, true_q, atol=1e-6)
    np.testing.assert_allclose(post.centres_in_palm_m, sim.centres_in_palm_m, atol=1e-6)
    np.testing.assert_allclose(post.tips_in_palm_m, sim.centres_in_palm_m[:, :, 3], atol=1e-6)
    np.testing.assert_allclose(post.palm_rotation, sim.palm_rotation, atol=1e-9)
    np.testing.assert_allclose(post.palm_origin_m, sim.palm_origin_m, atol=1e-9)
    d = sim.trial.positions_m - sim.palm_origin_m[:, None, :]
    in_palm = np.einsum("tji,tmj->tmi", sim.palm_rotation, d)
    np.testing.assert_allclose(post.markers_in_palm_m, in_palm, atol=1e-9)
    cols = [sim.trial.index(lab) for lab in post.model_labels]
    np.testing.assert_allclose(post.model_markers_in_palm_m, in_palm[:, cols], atol=1e-6)
    np.testing.assert_allclose(post.residuals_m, 0.0, atol=1e-6)
    assert post.valid.shape == (sim.trial.n_frames, 5) and post.valid.all()
    assert post.converged.shape == (sim.trial.n_frames,) and post.converged.all()
