"""The IK converges on noisy real keypoints with its default options (issues 11 and 12).

The fixture is 17 frames of the caliscope recording's left hand (tests/data, BSD 2-Clause):
noisy triangulated keypoints on which Gauss-Newton's model (``J^T W J``) is far from the
true Hessian in weakly determined directions, so its steps overshoot and zig-zag.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from handmodel.estimate.scaling import keypoint_hand
from handmodel.hand.markermodel import MarkerKinematics
from handmodel.motion import ik
from handmodel.motion.ik import IKOptions, _Problem, _rodrigues, solve
from handmodel.motion.posture import closed_form_posture
from handmodel.names import DIGIT_JOINTS, DIGITS, FINGERS
from handmodel.trials.formats import load_trial
from handmodel.trials.markerset import builtin_markerset

DATA = Path(__file__).parent / "data" / "caliscope_left_frames" / "xyz_frames_10_29_left.csv"


@pytest.fixture(scope="module")
def frames():
    trial = load_trial(DATA, markerset=builtin_markerset("mediapipe"), side="left", rate_hz=15.0)
    return trial, keypoint_hand(trial, side="left", subject="fixture")


def _start(prob, trial, hand):
    R0, o0, q0 = closed_form_posture(trial, hand)
    q0 = {d: prob.full_q(d, np.clip(v, prob.lo[d], prob.hi[d])) for d, v in q0.items()}
    return q0, R0, o0


def test_the_defaults_converge_where_gauss_newton_needs_more_than_30_iterations(frames):
    trial, hand = frames
    prob = _Problem(trial, MarkerKinematics(hand), IKOptions())
    q0, R0, o0 = _start(prob, trial, hand)
    idx = np.arange(trial.n_frames)
    gn = ik._solve_frames(prob, q0, R0, o0, idx, max_iterations=30, second_order=False)
    assert (~gn[4]).sum() >= 2  # the fixture is hard for Gauss-Newton
    post = solve(trial, hand)  # the default options
    seen = np.isfinite(trial.positions_m).all(axis=2).any(axis=1)
    assert (~seen).sum() == 3  # frames with no point at all have no pose: not converged
    assert (post.converged == seen).all()
    # converged (the last, barely damped step lowered the cost by less than cost_tolerance =
    # 1e-5 of it) and little left to gain: 300 more iterations lower no frame's cost by 0.1 %
    # (measured: at most 1.1e-4; the angles may still drift in a flat direction, a nearly
    # straight thumb's axial rotation by up to some degrees)
    q = {d: post.q[:, [post.joint_names.index(n) for n in DIGIT_JOINTS[d]]]
         for d in DIGITS}  # fmt: skip
    more = ik._solve_frames(prob, q, post.palm_rotation, post.palm_origin_m, idx, 300)
    assert np.all(more[3] >= post.cost * (1 - 1e-3))


def _flexion_first(hand):
    """The hand with every finger's MCP flexing before it abducts, about tilted axes."""
    from handmodel.hand.kinematics import standard_axes

    tilt = np.array([0.1, -0.15, 0.05])
    digits = {}
    for d in FINGERS:
        axes = [tuple((a + tilt * (k + 1) / 4) / np.linalg.norm(a + tilt * (k + 1) / 4))
                for k, a in enumerate(np.array(standard_axes(d, hand.mirror_sign)))]  # fmt: skip
        digits[d] = dataclasses.replace(hand.digit(d), mcp_flexion_first=True,
                                        joint_axes=tuple(axes))  # fmt: skip
    return hand.replace(**digits)


@pytest.mark.parametrize("structure", ["standard", "flexion first"])
@pytest.mark.parametrize("coupled", [False, True])
def test_the_full_hessian_model_equals_finite_differences_for_rigid_markers(
    frames, coupled, structure
):
    """Keypoint markers are rigid: Gauss-Newton's J^T J plus the residual curvature term is
    the cost's exact Hessian (least squares, so no robust weights), checked by central
    differences of the cost over every variable; J^T J alone is far from it. Also for
    fingers whose MCP flexes first (the term's joint order is the chain's, not q's)."""
    trial, hand = frames
    if structure == "flexion first":
        hand = _flexion_first(hand)
    opt = IKOptions(loss="l2", coupling={"index": (0.1, 0.6), "thumb": (0.05, 0.5)}
                    if coupled else {})  # fmt: skip
    full = np.nonzero(np.isfinite(trial.positions_m).all(axis=(1, 2)))[0]
    sub = dataclasses.replace(trial, positions_m=trial.positions_m[full[[0, 5, 9]]])
    prob = _Problem(sub, MarkerKinematics(hand), opt)
    q, R, o = _start(prob, sub, hand)
    rng = np.random.default_rng(3)
    for d in q:  # inside the bounds, away from them
        f = prob.free[d]
        mid = 0.5 * (prob.lo[d][f] + prob.hi[d][f])
        q[d][:, f] = 0.7 * q[d][:, f] + 0.3 * mid + rng.normal(0, 0.02, q[d][:, f].shape)
        q[d] = prob.full_q(d, q[d])
    prob.second_order = True
    n = sub.n_frames
    idx = np.arange(n)
    P, jac = prob.palm_frame_markers(q, idx)
    r, _, w, _ = prob.cost_terms(P, R, o, idx)
    Hgn, _ = ik._normal_equations(prob, P, jac, r, w)
    H = ik._add_second_order(prob, Hgn, P, jac, r, w)
    nv, h = prob.nvar, 1e-4
    E = np.eye(nv) * h
    signs = ((1, 1), (1, -1), (-1, 1), (-1, -1))
    for t in range(n):
        DX = np.array([si * E[i] + sj * E[j] for i in range(nv) for j in range(nv)
                       for si, sj in signs])  # fmt: skip
        m = len(DX)
        Rt, ot = np.repeat(R[t : t + 1], m, 0), np.repeat(o[t : t + 1], m, 0)
        on = ot + np.einsum("tij,tj->ti", Rt, DX[:, :3])
        Rn = Rt @ _rodrigues(DX[:, 3:6])
        qn = {}
        for d in q:
            qd = np.repeat(q[d][t : t + 1], m, 0)
            qd[:, prob.free[d]] += DX[:, prob.cols[d]]
            qn[d] = prob.full_q(d, qd)
        fr = np.full(m, t)
        Pn, _ = prob.palm_frame_markers(qn, fr)
        c = prob.cost_terms(Pn, Rn, on, fr)[3].reshape(nv, nv, 4)
        Hfd = (c[..., 0] - c[..., 1] - c[..., 2] + c[..., 3]) / (4 * h * h)
        s = 1 / np.sqrt(np.diag(Hgn[t]))  # each variable in its own scale
        assert np.abs((H[t] - Hfd) * s[:, None] * s[None, :]).max() <= 1e-4
        assert np.abs((Hgn[t] - Hfd) * s[:, None] * s[None, :]).max() > 0.05  # it matters
