"""Tests of per-joint axes, fixed rotations and the finger MCP's order (DigitParameters'
``joint_axes``, ``joint_rpy_rad``, ``mcp_flexion_first``): the numpy kinematics, the marker
Jacobians and the IK against Pinocchio, MuJoCo, yourdfpy and central differences, on hands
whose axes are neither parallel nor square to the bones."""

from __future__ import annotations

import dataclasses
import io
import json
import math

import numpy as np
import pytest
from helpers import assert_digit_jacobians_match_differences

from handmodel.errors import ModelError, ParameterError
from handmodel.hand import anthropometry as anth
from handmodel.hand.digit import DigitParameters
from handmodel.hand.kinematics import digit_fk, rot_z, standard_axes
from handmodel.hand.markermodel import MarkerKinematics, MarkerModel, MarkerPlacement
from handmodel.hand.model import HandModel
from handmodel.hand.parameters import HandParameters
from handmodel.hand.template import _joints, check_urdf, parameters_from_urdf, render_urdf
from handmodel.motion.ik import solve
from handmodel.names import DIGIT_JOINTS, DIGITS, JOINT_NAMES, WRIST_JOINTS, digit_markers
from handmodel.simulate import synth
from handmodel.trials.markers import MarkerTrial


def _unit(v):
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v)


def _tilted(side: str, seed: int = 5, flexion_first: bool = True) -> HandParameters:
    """A simulated subject whose every joint axis is tilted 5-20 degrees off the standard
    one, whose segments meet at fixed rotations of up to 0.25 rad, and whose fingers flex
    at the MCP before they abduct (``flexion_first``); built as a right hand, mirrored for
    a left one (the mirror is part of what is tested)."""
    rng = np.random.default_rng(seed)
    right = synth.sample_subject(np.random.default_rng(11), "S", "right")
    digits = {}
    for d in DIGITS:
        p = right.digit(d)
        axes = []
        for a in standard_axes(d, 1):
            tilt = rng.uniform(math.radians(5), math.radians(20))
            other = _unit(np.cross(a, rng.normal(size=3)))
            axes.append(tuple(_unit(math.cos(tilt) * np.array(a) + math.sin(tilt) * other)))
        first = 1 if (flexion_first and d != "thumb") else 0
        rpys = [tuple(rng.uniform(-0.25, 0.25, 3)) for _ in axes]
        rpys[first] = (0.0, 0.0, 0.0)
        digits[d] = dataclasses.replace(
            p, joint_axes=tuple(axes), joint_rpy_rad=tuple(rpys),
            mcp_flexion_first=flexion_first and d != "thumb",
        )  # fmt: skip
    hand = right.replace(**digits)
    return hand if side == "right" else hand.mirrored()


def _blend_markers(hand: HandParameters, w: float = 0.4) -> MarkerModel:
    """Every joint marker a blend marker of weight w near its derived rest position."""
    rng = np.random.default_rng(3)
    out = []
    for p in MarkerModel.from_parameters(hand).placements:
        if p.kind == "skin":
            offset = tuple(np.array(p.offset_m) + rng.uniform(-0.003, 0.003, 3))
            p = MarkerPlacement(p.label, "blend", p.link, offset, w)
        out.append(p)
    return MarkerModel(tuple(out))


@pytest.fixture(scope="module", params=["right", "left"])
def tilted(request):
    hand = _tilted(request.param)
    return hand, HandModel.from_parameters(hand)


def test_the_defaults_are_the_standard_chain():
    """A hand given the standard axes, zero rotations and abduction first explicitly renders
    the same joints as one given none of them."""
    for side in ("right", "left"):
        hand = synth.sample_subject(np.random.default_rng(1), "S", side)
        s = hand.mirror_sign
        explicit = hand.replace(**{d: dataclasses.replace(
            hand.digit(d), joint_axes=standard_axes(d, s),
            joint_rpy_rad=((0.0, 0.0, 0.0),) * len(DIGIT_JOINTS[d]),
        ) for d in DIGITS})  # fmt: skip
        assert _joints(render_urdf(explicit), "") == _joints(render_urdf(hand), "")
        assert _joints(render_urdf(_tilted(side)), "") != _joints(render_urdf(hand), "")


def test_digit_fk_agrees_with_pinocchio(tilted):
    """Joint centres, segment frames and fingertips of the numpy chain equal Pinocchio's
    link frames of the rendered URDF (1e-9), for random postures within the limits."""
    hand, model = tilted
    qs = model.random_configuration(np.random.default_rng(4), 12)
    tips = model.fingertips(qs)
    moved = 0.0
    for k, d in enumerate(DIGITS):
        cols = [model.q_index(j) for j in DIGIT_JOINTS[d]]
        centres, frames = digit_fk(d, hand.digit(d), qs[:, cols], hand.mirror_sign)
        np.testing.assert_allclose(centres[:, 3], tips[:, k], atol=1e-9, err_msg=d)
        links = (
            ("thumb_metacarpal", "thumb_proximal", "thumb_distal")
            if d == "thumb"
            else (f"{d}_proximal", f"{d}_middle", f"{d}_distal")
        )
        for t in (0, 5, 11):
            for s, link in enumerate(links):
                T = model.frame_in_palm(qs[t], link)
                np.testing.assert_allclose(T[:3, 3], centres[t, s], atol=1e-9, err_msg=link)
                np.testing.assert_allclose(T[:3, :3], frames[t, s], atol=1e-9, err_msg=link)
        std = hand.digit(d)
        plain = dataclasses.replace(std, joint_axes=None, joint_rpy_rad=None,
                                    mcp_flexion_first=False)  # fmt: skip
        other = digit_fk(d, plain, qs[:, cols], hand.mirror_sign)[0]
        moved = max(moved, float(np.abs(other - centres).max()))
    assert moved > 0.005  # the tilted axes do change the kinematics


def test_flexion_first_turns_the_abduction_axis_with_the_flexion():
    """At 90 deg of MCP flexion (the proximal phalanx pointing palmar) and 0.3 rad of
    abduction, in closed form: abduction first turns the phalanx about its own long axis
    (the PIP stays put); flexion first carries the abduction axis with the flexion, and the
    PIP moves radially."""
    base = synth.sample_subject(np.random.default_rng(1), "S", "right").middle
    L = base.lengths_m[0]
    q = np.array([0.3, math.pi / 2, 0.0, 0.0])  # abduction, flexion, PIP, DIP
    first = digit_fk("middle", dataclasses.replace(base, mcp_flexion_first=True), q)[0][1]
    second = digit_fk("middle", base, q)[0][1]
    b = np.array(base.base_in_palm_m)
    # flexion first: Ry(pi/2) Rz(0.3) x = Ry(pi/2) (cos, sin, 0) = (0, sin, -cos)
    np.testing.assert_allclose(first - b, L * np.array([0.0, math.sin(0.3), -math.cos(0.3)]),
                               atol=1e-12)  # fmt: skip
    # abduction first: Rz(0.3) Ry(pi/2) x = Rz(0.3) (0, 0, -1)
    np.testing.assert_allclose(second - b, L * np.array([0.0, 0.0, -1.0]), atol=1e-12)


def test_marker_jacobians_match_finite_differences_and_pinocchio(tilted):
    """Blend and rigid markers on the tilted chain: the analytic Jacobians equal central
    differences; the rigid ones (the fingertips) equal Pinocchio's frame Jacobians; the
    grouped path (the IK's) equals the single-digit one."""
    import pinocchio as pin

    hand, _ = tilted
    markers = _blend_markers(hand)
    kin = MarkerKinematics(hand, markers)
    assert_digit_jacobians_match_differences(kin, np.random.default_rng(1))
    full = HandModel.from_parameters(hand.replace(markers=markers))
    qs = full.random_configuration(np.random.default_rng(6), 4)
    qs[:, [full.q_index(j) for j in WRIST_JOINTS]] = 0.0  # forearm = palm frame
    q = {d: qs[:, [full.q_index(j) for j in DIGIT_JOINTS[d]]] for d in DIGITS}
    ev = kin.evaluate(q)
    for t in range(len(qs)):
        pin.computeJointJacobians(full.model, full.data, qs[t])
        pin.framesForwardKinematics(full.model, full.data, qs[t])
        for d in DIGITS:
            single = kin.digit_positions_and_jacobian(d, q[d][t])
            np.testing.assert_allclose(ev[d][0][t], single[0], atol=1e-12)
            np.testing.assert_allclose(ev[d][1][t], single[1], atol=1e-12)
            cols = [full.model.joints[full.model.getJointId(j)].idx_v
                    for j in DIGIT_JOINTS[d]]  # fmt: skip
            lab = digit_markers(d)[3]
            k = kin.labels(d).index(lab)
            fid = full.model.getFrameId(f"marker_{lab}")
            np.testing.assert_allclose(ev[d][0][t, k], full.data.oMf[fid].translation,
                                       atol=1e-9)  # fmt: skip
            Jp = pin.getFrameJacobian(full.model, full.data, fid, pin.LOCAL_WORLD_ALIGNED)[:3]
            np.testing.assert_allclose(ev[d][1][t, k], Jp[:, cols], atol=1e-9, err_msg=lab)


def test_mujoco_and_yourdfpy_pose_the_tilted_urdf_like_pinocchio(tilted):
    """The rendered URDF of a tilted hand, posed at random angles in MuJoCo (the URDF and
    our MJCF export) and yourdfpy, puts every marker frame where Pinocchio does (1e-6 m)."""
    mujoco = pytest.importorskip("mujoco")
    yourdfpy = pytest.importorskip("yourdfpy")
    from handmodel.export.mjcf import urdf_to_mjcf

    hand, model = tilted
    qs = model.random_configuration(np.random.default_rng(8), 5)
    frames = [f"marker_{lab}" for lab in MarkerModel.from_parameters(hand).labels]
    robot = yourdfpy.URDF.load(io.StringIO(model.urdf))
    for kind in ("urdf", "mjcf"):
        mm = mujoco.MjModel.from_xml_string(model.urdf if kind == "urdf" else
                                            urdf_to_mjcf(model.urdf))  # fmt: skip
        md = mujoco.MjData(mm)
        for q in qs:
            ref = np.array([model.frame_in_palm(q, f)[:3, 3] for f in frames])
            for name in model.joint_names:
                md.qpos[mm.joint(name).qposadr[0]] = q[model.q_index(name)]
            mujoco.mj_kinematics(mm, md)
            Rp, op = md.body("palm").xmat.reshape(3, 3), md.body("palm").xpos
            xs = [md.site(f).xpos if kind == "mjcf" else md.body(f).xpos for f in frames]
            got = np.array([Rp.T @ (x - op) for x in xs])
            np.testing.assert_allclose(got, ref, atol=1e-6, err_msg=kind)
    for q in qs:
        ref = np.array([model.frame_in_palm(q, f)[:3, 3] for f in frames])
        robot.update_cfg({name: q[model.q_index(name)] for name in model.joint_names})
        got = np.array([robot.get_transform(frame_to=f, frame_from="palm")[:3, 3]
                        for f in frames])  # fmt: skip
        np.testing.assert_allclose(got, ref, atol=1e-6)


def test_ik_recovers_the_angles_of_a_tilted_hand(tilted):
    """Markers of the tilted hand (blend markers) at known angles, placed in a lab by a
    known palm pose: the IK returns those angles (1e-5 rad) and markers (1e-6 m)."""
    hand, _ = tilted
    hand = hand.replace(markers=_blend_markers(hand))
    trial, q = _known_motion(hand)
    post = solve(trial, hand)
    assert post.converged.all()
    assert np.nanmax(post.residuals_m) < 1e-6
    cols = [post.joint_names.index(j) for d in DIGITS for j in DIGIT_JOINTS[d]]
    want = np.concatenate([q[d] for d in DIGITS], axis=1)
    np.testing.assert_allclose(post.q[:, cols], want, atol=1e-5)


def _known_motion(hand, T=20, seed=9):
    """Markers of ``hand`` at a known smooth motion inside 60 % of the limits, placed in a lab
    by a known palm pose: (trial, angles per digit)."""
    kin = MarkerKinematics(hand)
    rng = np.random.default_rng(seed)
    lo = np.array([anth.JOINT_LIMITS_RAD[j][0] for j in JOINT_NAMES])
    hi = np.array([anth.JOINT_LIMITS_RAD[j][1] for j in JOINT_NAMES])
    phase = np.sin(np.linspace(0, np.pi, T))[:, None]
    mid, half = (lo + hi) / 2, 0.3 * (hi - lo)
    q_all = mid + half * phase * rng.uniform(-1, 1, len(lo))
    q = {d: q_all[:, [JOINT_NAMES.index(j) for j in DIGIT_JOINTS[d]]]
         for d in DIGITS}  # fmt: skip
    labels, pos = kin.positions(q)
    R = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    R = R * np.sign(np.linalg.det(R)) @ rot_z(np.linspace(0.0, 0.2, T))  # (T, 3, 3), moving
    o = np.array([0.3, -0.1, 1.0]) + np.linspace(0.0, 0.01, T)[:, None]
    lab = np.einsum("tij,tmj->tmi", R, pos) + o[:, None]
    return MarkerTrial(positions_m=lab, labels=labels, rate_hz=60.0, side=hand.side), q


def test_cli_exports_and_poses_a_tilted_hand(tilted, tmp_path):
    """A user's parameters file with its own axes: `handmodel export` writes a URDF that
    carries them, and `handmodel ik` with that URDF recovers the known angles (.mot)."""
    from handmodel.apps.cli import main
    from handmodel.trials.formats import write_trc

    hand, _ = tilted
    hand = hand.replace(markers=_blend_markers(hand))
    trial, q = _known_motion(hand)
    params = hand.save(tmp_path / "S.params.json")
    write_trc(trial, tmp_path / "S.trc")
    assert main(["export", "--params", str(params), "-o", str(tmp_path / "S.urdf")]) == 0
    assert parameters_from_urdf(tmp_path / "S.urdf") == hand
    assert main(["ik", str(tmp_path / "S.trc"), "--model", str(tmp_path / "S.urdf"),
                 "-o", str(tmp_path / "S.mot")]) == 0  # fmt: skip
    lines = (tmp_path / "S.mot").read_text().splitlines()
    names = lines[lines.index("endheader") + 1].split("\t")
    table = np.array([[float(v) for v in line.split("\t")]
                      for line in lines[lines.index("endheader") + 2:]])  # fmt: skip
    for d in DIGITS:
        for k, j in enumerate(DIGIT_JOINTS[d]):
            np.testing.assert_allclose(table[:, names.index(j)], np.degrees(q[d][:, k]),
                                       atol=1e-3, err_msg=j)  # fmt: skip


def test_json_urdf_and_mirror_round_trips(tilted):
    hand, _ = tilted
    assert HandParameters.from_json(hand.to_json()) == hand
    assert hand.mirrored().mirrored() == hand
    urdf = render_urdf(hand)
    assert parameters_from_urdf(urdf) == hand
    check_urdf(urdf, hand)
    data = json.loads(hand.to_json())
    assert data["digits"]["index"]["mcp_flexion_first"] is True
    assert len(data["digits"]["thumb"]["joint_axes"]) == 6
    # a standard hand's file has none of the new keys (old files stay as they were)
    plain = synth.sample_subject(np.random.default_rng(1), "S", "right")
    assert "joint_axes" not in plain.to_json() and "mcp_flexion_first" not in plain.to_json()
    # a URDF whose axis was edited by hand no longer matches its parameters
    a = hand.index.joint_axes[2]  # the URDF is in the hand's own coordinates
    text = " ".join(f"{v:.10g}" for v in a)
    assert text in urdf
    with pytest.raises(ModelError, match="index_pip_flex"):
        check_urdf(urdf.replace(f'<axis xyz="{text}"/>', '<axis xyz="0 1 0"/>'), hand)


@pytest.mark.parametrize(
    ("change", "match"),
    [
        ({"joint_axes": ((0, 0, 1), (0, 1, 0), (0, 1, 0))}, "one triple per joint"),
        ({"joint_axes": ((0, 0, 1), (0, 1, 0), (0, 2, 0), (0, 1, 0))}, "not a unit vector"),
        ({"joint_axes": ((0, 0, 1), (0, 1, 0), (0, "y", 0), (0, 1, 0))}, "expected 3 numbers"),
        ({"joint_rpy_rad": ((0.1, 0, 0), (0, 0, 0), (0, 0, 0), (0, 0, 0))}, "first joint"),
        ({"joint_rpy_rad": ((0, 0, 0), (0, 0, 0), (0, 4, 0), (0, 0, 0))}, r"\[-pi, pi\]"),
        ({"mcp_flexion_first": "yes"}, "true or false"),
    ],
)
def test_bad_joint_structure_is_one_sentence(change, match):
    base = HandParameters.from_buchholz(0.19, 0.085).index
    with pytest.raises(ParameterError, match=match) as exc:
        dataclasses.replace(base, **change)
    assert "\n" not in str(exc.value) and "index." in str(exc.value)


def test_flexion_first_moves_the_first_joints_rotation_check():
    """With the flexion first, the first joint's fixed rotation that must be zero is the
    flexion's (index 1), and the abduction's may be set; the thumb has no such option."""
    base = HandParameters.from_buchholz(0.19, 0.085).index
    rpys = ((0.1, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    ok = dataclasses.replace(base, mcp_flexion_first=True, joint_rpy_rad=rpys)
    assert ok.joint_rpy_rad[0] == (0.1, 0.0, 0.0)
    with pytest.raises(ParameterError, match="first joint"):
        dataclasses.replace(base, joint_rpy_rad=rpys)
    thumb = HandParameters.from_buchholz(0.19, 0.085).thumb
    with pytest.raises(ParameterError, match="finger's MCP only"):
        dataclasses.replace(thumb, mcp_flexion_first=True)
    assert isinstance(ok, DigitParameters)
