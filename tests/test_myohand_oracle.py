"""Tests of the MyoHand oracle (its true hand in our model's form) and the "blend" marker kind.

MyoHand's markers are recomputed here from MuJoCo (the trial's markers and ``mj_kinematics``
of MyoHand's own bodies), never from the oracle's tables.
"""

from __future__ import annotations

import ast
import dataclasses
import inspect

import mujoco  # mujoco and myo-sim are in the test extra
import numpy as np
import pytest
from helpers import assert_digit_jacobians_match_differences

import handmodel.estimate.fit
import handmodel.estimate.markerfit
import handmodel.estimate.result
import handmodel.hand.landmarks
from handmodel.errors import ParameterError
from handmodel.evaluation.accuracy import evaluate_hand, oracle_hand, oracle_markers
from handmodel.hand.kinematics import digit_fk
from handmodel.hand.markermodel import MarkerKinematics, MarkerModel, MarkerPlacement
from handmodel.motion.ik import solve
from handmodel.names import (
    DIGIT_JOINTS,
    DIGITS,
    FINGERS,
    JOINT_NAMES,
    REQUIRED_MARKERS,
    WRIST_MARKER,
)
from handmodel.simulate import myohand, synth
from handmodel.simulate.synth import GraspSpec, SkinArtefacts

NONE = SkinArtefacts.none()
SPEC = GraspSpec(duration_s=3.0, cycles=1)


@pytest.fixture(scope="module")
def clean():
    """A clean MyoHand grasp of a random right-hand subject and of its left mirror image."""
    out = {}
    for side in ("right", "left"):
        ((sim, _),) = myohand.simulate_study(1, 4, side, SPEC, NONE, False)
        out[side] = sim
    return out


def _palm_markers(sim, labels) -> np.ndarray:
    """The trial's markers (MyoHand's, from MuJoCo) in the palm frame (T, M, 3)."""
    idx = [sim.trial.labels.index(lab) for lab in labels]
    rel = sim.trial.positions_m[:, idx] - sim.palm_origin_m[:, None]
    return np.einsum("tji,tmj->tmi", sim.palm_rotation, rel)


def _rest_frames(sim) -> np.ndarray:
    """Frames at which MyoHand is at the rest posture (where the markers were placed)."""
    model = myohand.subject_model(sim.subject_info)
    rest = myohand.rest_qpos(model)
    return np.nonzero(np.all(np.abs(sim.q - rest) < 1e-12, axis=1))[0]


def test_oracle_carries_myohand_geometry(clean):
    """Joint centres, lengths and the WRIST marker from MyoHand's MuJoCo kinematics, computed
    here."""
    sim = clean["right"]
    model = myohand.subject_model(sim.subject_info)
    data = mujoco.MjData(model)
    data.qpos[:] = myohand.rest_qpos(model)
    mujoco.mj_kinematics(model, data)

    def anchor(j):
        return data.xanchor[model.joint(j).id].copy()

    o, m3, m2, m5 = (anchor(j) for j in ("flexion_r", "mcp3_flexion_r", "mcp2_flexion_r",
                                         "mcp5_flexion_r"))  # fmt: skip
    x = (m3 - o) / np.linalg.norm(m3 - o)
    y = m2 - m5 - ((m2 - m5) @ x) * x
    y /= np.linalg.norm(y)
    palm = np.stack([x, y, np.cross(x, y)], axis=1)
    hand = oracle_hand(sim)
    assert hand.markers is not None and hand.markers == oracle_markers(sim)
    firsts = {"thumb": ("cmc_flexion_r", "mp_flexion_r", "ip_flexion_r"),
              **{f: (f"mcp{k}_flexion_r", f"pm{k}_flexion_r", f"md{k}_flexion_r")
                 for k, f in enumerate(FINGERS, start=2)}}  # fmt: skip
    for d, joints in firsts.items():
        a = [palm.T @ (anchor(j) - o) for j in joints]
        np.testing.assert_allclose(hand.digit(d).base_in_palm_m, a[0], atol=1e-9)
        np.testing.assert_allclose(hand.digit(d).lengths_m[:2],
                                   [np.linalg.norm(a[1] - a[0]), np.linalg.norm(a[2] - a[1])],
                                   atol=1e-9)  # fmt: skip
    wrist = hand.markers[WRIST_MARKER]
    assert (wrist.kind, wrist.link) == ("segment", "palm")
    true_wrist = _palm_markers(sim, [WRIST_MARKER])[0, 0]
    np.testing.assert_allclose(wrist.offset_m, true_wrist, atol=1e-9)


@pytest.mark.parametrize("side", ["right", "left"])
def test_oracle_reproduces_myohand_markers_at_rest(clean, side):
    """Where MyoHand placed its markers the oracle's IK reproduces all 21 of them within
    0.1 mm and its angles are MyoHand's rest posture in the oracle's joints (0.5 deg)."""
    sim = clean[side]
    frames = _rest_frames(sim)
    assert frames.size >= 3
    hand = myohand.oracle_parameters(sim)
    assert hand.side == side
    trial = dataclasses.replace(sim.trial, positions_m=sim.trial.positions_m[frames])
    post = solve(trial, hand)
    labels = post.model_labels
    assert set(labels) == set(REQUIRED_MARKERS)
    # residuals: the oracle's markers against the trial's (MyoHand's, from MuJoCo) in the lab
    assert np.nanmax(post.residuals_m) < 1e-4, dict(zip(labels, np.nanmax(post.residuals_m, 0)))
    true_q = myohand.true_joint_angles(sim, post.joint_names)[frames]
    np.testing.assert_allclose(post.q, true_q, atol=np.radians(0.5))


@pytest.mark.parametrize(
    "joint",
    ["mp_flexion_r", "cmc_flexion_r", "cmc_abduction_r", "ip_flexion_r", "mcp2_flexion_r",
     "mcp5_abduction_r", "pm3_flexion_r", "md4_flexion_r"],
)  # fmt: skip
def test_oracle_follows_every_myohand_joint(clean, joint):
    """A motion of one MyoHand joint from rest to full grip (abduction: 0.15 rad): the
    oracle's IK reproduces all 21 markers within 1e-6 m and MyoHand's angles within 0.01 deg
    (its axes, the finger MCP's flexion before abduction and the blend from rest are
    MyoHand's)."""
    subject = clean["right"].subject_info
    rest = myohand.model._REST_Q[joint]
    amp = (
        0.15
        if "abduction" in joint and joint.startswith("mcp")
        else myohand.model._SYNERGY_Q[joint]
    )
    traj = rest + amp * np.sin(np.linspace(0, np.pi, 40)) ** 2
    sim = myohand.simulate_motion(subject, {joint: traj}, np.random.default_rng(0), skin=NONE)
    post = solve(sim.trial, myohand.oracle_parameters(sim))
    assert np.nanmax(post.residuals_m) < 1e-6
    true_q = myohand.true_joint_angles(sim, post.joint_names)
    assert np.ptp(true_q, axis=0).max() > 0.1  # it moved (radians)
    np.testing.assert_allclose(post.q, true_q, atol=np.radians(0.01))


@pytest.mark.parametrize("side", ["right", "left"])
def test_oracle_is_exact_on_the_whole_clean_grasp(clean, side):
    """All joints at once, both hands: the oracle's markers at MyoHand's true motion in its
    joints are MyoHand's (MuJoCo's) to 1e-9 m, and its IK finds those angles (0.01 deg)."""
    sim = clean[side]
    hand = myohand.oracle_parameters(sim)
    q = myohand.true_joint_angles(sim)
    kin = MarkerKinematics(hand)
    labels, pos = kin.positions(
        {d: q[:, [JOINT_NAMES.index(n) for n in DIGIT_JOINTS[d]]] for d in DIGITS}
    )
    np.testing.assert_allclose(pos, _palm_markers(sim, labels), atol=1e-9)
    post = solve(sim.trial, hand)
    assert np.nanmax(post.residuals_m) < 1e-6
    np.testing.assert_allclose(post.q, myohand.true_joint_angles(sim, post.joint_names),
                               atol=np.radians(0.01))  # fmt: skip


def test_oracle_beats_our_marker_geometry_on_myohand(clean):
    """On the whole clean grasp the oracle with MyoHand's markers has a smaller fingertip
    error than the true skeleton with our simulator's marker geometry (the old oracle)."""
    sim = clean["right"]
    new = evaluate_hand(sim.trial, oracle_hand(sim), "oracle")
    old = evaluate_hand(sim.trial, sim.truth, "oracle", MarkerModel.from_parameters(sim.truth))
    assert new.grand_mean_mm < 0.01 and old.grand_mean_mm > 0.5
    assert new.tip_left_out_grand_mean_mm < old.tip_left_out_grand_mean_mm


def test_oracle_is_built_from_myohand_alone(clean, monkeypatch):
    """The oracle's code imports nothing from the fitter's geometry, and building it calls
    no function of handmodel.hand.landmarks or of the fit (estimate.fit, markerfit, result)."""
    fitter = ("handmodel.hand.landmarks", "handmodel.estimate.fit", "handmodel.estimate.markerfit",
              "handmodel.estimate.result")  # fmt: skip
    for fn in (myohand.oracle._build_oracle, myohand.oracle_parameters, myohand.true_joint_angles,
               myohand.oracle._oracle_of):  # fmt: skip
        tree = ast.parse(inspect.getsource(fn))
        mods = {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)}
        assert not {
            m for m in mods if m and m.split(".")[-1] in ("landmarks", "fit", "markerfit", "result")
        }
        used = {n.id for n in ast.walk(tree) if isinstance(n, ast.Name)} & set(fn.__globals__)
        origins = {getattr(fn.__globals__[n], "__module__", None) for n in used}
        assert not origins & set(fitter), fn.__name__

    def refuse(*a, **k):
        raise AssertionError("the oracle used the fitter's geometry")

    for module in (handmodel.hand.landmarks, handmodel.estimate.fit, handmodel.estimate.markerfit,
                   handmodel.estimate.result):  # fmt: skip
        for name, obj in list(vars(module).items()):
            if callable(obj) and getattr(obj, "__module__", "") == module.__name__:
                monkeypatch.setattr(module, name, refuse)
    hand = myohand.oracle_parameters(clean["right"])
    assert len(hand.markers) == len(REQUIRED_MARKERS)


# ------------------------------------------------------------------ the "blend" marker kind
def _blend_hand(side: str, w: float):
    """Our simulator's hand with every joint marker a blend marker of weight w."""
    hand = synth.sample_subject(np.random.default_rng(11), "S", side)
    base = MarkerModel.from_parameters(hand)
    rng = np.random.default_rng(3)
    out = []
    for p in base.placements:
        if p.kind == "skin":
            offset = tuple(np.array(p.offset_m) + rng.uniform(-0.004, 0.004, 3))
            p = MarkerPlacement(p.label, "blend", p.link, offset, w)
        out.append(p)
    return hand, MarkerModel(tuple(out))


@pytest.mark.parametrize("side", ["right", "left"])
def test_blend_marker_turns_by_its_weight_of_the_joint(side):
    """A blend marker at weight w sits where a rigid point of its link would be with its own
    joints at w times their angles (digit_fk, a separate implementation); at weight 0 it is
    rigid on the proximal segment, at weight 1 on its own."""
    rng = np.random.default_rng(2)
    for w in (0.0, 0.35, 1.0):
        hand, markers = _blend_hand(side, w)
        kin = MarkerKinematics(hand, markers)
        for d in DIGITS:
            n = len(DIGIT_JOINTS[d])
            q = rng.uniform(-0.1, 1.0, (5, n))
            pos = kin.digit_positions(d, q)
            starts = np.array([0, 0, 0, 1, 1, 2] if d == "thumb" else [0, 0, 1, 2])
            for k, p in enumerate(kin.by_digit[d][:3]):
                scale = np.where(starts < k, 1.0, np.where(starts == k, w, 0.0))
                c, fr = digit_fk(d, hand.digit(d), q * scale, hand.mirror_sign)
                expect = c[:, k] + fr[:, k] @ np.array(p.offset_m)
                np.testing.assert_allclose(pos[:, k], expect, atol=1e-12, err_msg=f"{d} {w}")
                grouped = kin.evaluate(
                    {dd: q if dd == d else np.zeros((5, len(DIGIT_JOINTS[dd]))) for dd in DIGITS},
                    jacobian=False,
                )[d][0]
                np.testing.assert_allclose(grouped[:, k], expect, atol=1e-12)  # IK's path
                if w == 0.0:  # rigid on the proximal segment: independent of its own joints
                    q2 = q.copy()
                    q2[:, starts == k] += 0.3
                    np.testing.assert_allclose(kin.digit_positions(d, q2)[:, k], pos[:, k],
                                               atol=1e-12)  # fmt: skip


@pytest.mark.parametrize("side", ["right", "left"])
def test_blend_marker_jacobian_matches_finite_differences(side):
    hand, markers = _blend_hand(side, 0.4)
    kin = MarkerKinematics(hand, markers)
    assert_digit_jacobians_match_differences(kin, np.random.default_rng(1))


def test_blend_marker_round_trip_and_validation():
    _, markers = _blend_hand("right", 0.4)
    assert MarkerModel.from_dict(markers.to_dict()) == markers
    assert markers.mirrored().mirrored() == markers
    with pytest.raises(ParameterError, match="skin terms"):
        MarkerPlacement("INDEX_PIP", "blend", "index_middle", (0, 0, 0.01), 0.5, 0.001)
    with pytest.raises(ParameterError, match="over a digit joint"):
        MarkerPlacement("INDEX_PIP", "blend", "palm", (0, 0, 0.01), 0.5)


def test_simulate_motion_moves_only_the_given_joints():
    """A MyoHand motion of one joint: that joint follows the trajectory (clipped to
    MyoHand's range), every other joint stays at the rest posture; bad requests are one
    sentence."""
    from handmodel.errors import HandModelError

    subject = myohand.MyoHandSubject.nominal()
    traj = np.linspace(0.0, 1.0, 20)
    sim = myohand.simulate_motion(subject, {"pm3_flexion_r": traj}, np.random.default_rng(0),
                                  skin=NONE)  # fmt: skip
    model = myohand.subject_model(subject)
    rest = myohand.rest_qpos(model)
    a = model.jnt_qposadr[model.joint("pm3_flexion_r").id]
    lo, hi = model.jnt_range[model.joint("pm3_flexion_r").id]
    np.testing.assert_allclose(sim.q[:, a], np.clip(traj, lo, hi))
    others = np.delete(sim.q, a, axis=1)
    np.testing.assert_allclose(others, np.broadcast_to(np.delete(rest, a), others.shape))
    for bad, match in (({}, "one length"), ({"pm3_flexion_r": np.zeros((2, 2))}, "one length"),
                       ({"elbow": traj}, "no digit joint")):  # fmt: skip
        with pytest.raises(HandModelError, match=match) as exc:
            myohand.simulate_motion(subject, bad, np.random.default_rng(0))
        assert "\n" not in str(exc.value)
