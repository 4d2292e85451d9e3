"""Tests of handmodel.hand.markermodel: the marker model against the simulator and Pinocchio."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from helpers import assert_digit_jacobians_match_differences, assert_one_line

from handmodel.errors import ParameterError
from handmodel.hand.kinematics import digit_fk
from handmodel.hand.landmarks import to_frame
from handmodel.hand.markermodel import (
    MarkerKinematics,
    MarkerModel,
    MarkerPlacement,
    frame_positions_in_palm,
    link_digit,
)
from handmodel.hand.model import HandModel
from handmodel.hand.parameters import HandParameters
from handmodel.hand.template import render_urdf
from handmodel.names import (
    DIGIT_JOINTS,
    DIGITS,
    FINGERS,
    REQUIRED_MARKERS,
    WRIST_JOINTS,
    WRIST_MARKER,
    digit_markers,
)
from handmodel.simulate import synth
from handmodel.simulate.synth import GraspSpec, SkinArtefacts


def _q_by_digit(sim):
    return {d: sim.q[:, [sim.joint_names.index(j) for j in DIGIT_JOINTS[d]]] for d in DIGITS}


@pytest.mark.parametrize("side", ["right", "left"])
@pytest.mark.parametrize("artefacts", [False, True, "placements"])
def test_reproduces_the_simulators_markers(side, artefacts):
    """The derived model (plus the simulator's skin terms, and with a placement scatter each
    marker's offset along the digit) gives the simulator's markers."""
    skin = SkinArtefacts(noise_m=0.0, gaps=False) if artefacts else SkinArtefacts.none()
    if artefacts == "placements":
        skin = dataclasses.replace(skin, placement_sd_m=0.0015)
    sim = synth.simulate_cohort(1, 4, side, GraspSpec(duration_s=1.5), skin)[0]
    assert ("placement_m" in sim.skin_in_palm["index"]) == (artefacts == "placements")
    markers = MarkerModel.from_parameters(sim.truth)
    if artefacts:
        markers = markers.with_skin_terms(sim.skin_in_palm)
    labels, pos = MarkerKinematics(sim.truth, markers).positions(_q_by_digit(sim))
    measured = to_frame(sim.trial.positions_m, sim.palm_rotation, sim.palm_origin_m)
    cols = [sim.trial.labels.index(lab) for lab in labels]
    assert set(labels) == set(REQUIRED_MARKERS)
    np.testing.assert_allclose(pos, measured[:, cols], atol=1e-12)
    if artefacts:  # the skin terms matter: without them the markers are off by millimetres
        plain = MarkerKinematics(sim.truth).positions(_q_by_digit(sim))[1]
        assert np.abs(plain - measured[:, cols]).max() > 1e-3
    if artefacts == "placements":  # and the placements: without them too
        terms = {d: {k: v for k, v in t.items() if k != "placement_m"}
                 for d, t in sim.skin_in_palm.items()}  # fmt: skip
        unplaced_model = MarkerModel.from_parameters(sim.truth).with_skin_terms(terms)
        unplaced = MarkerKinematics(sim.truth, unplaced_model).positions(_q_by_digit(sim))[1]
        assert np.abs(unplaced - measured[:, cols]).max() > 1e-3


def test_json_round_trip_and_explicit_model_wins(right_params):
    derived = MarkerModel.from_parameters(right_params)
    moved = dataclasses.replace(derived["INDEX_TIP"], offset_m=(0.0184, 0.0, 0.003))
    explicit = MarkerModel(
        tuple(moved if p.label == "INDEX_TIP" else p for p in derived.placements),
        derived.back_normal,
    )
    hand = right_params.replace(markers=explicit)
    back = HandParameters.from_json(hand.to_json())
    assert back.markers == explicit and MarkerModel.from_parameters(back) == explicit
    assert HandParameters.from_json(right_params.to_json()).markers is None
    # the explicit placement reaches the URDF's marker frame
    model = HandModel(render_urdf(hand))
    tip = model.frame_in_palm(np.zeros(25), "marker_INDEX_TIP")[:3, 3]
    distal = model.frame_in_palm(np.zeros(25), "index_distal")[:3, :]
    np.testing.assert_allclose(tip, distal[:, 3] + distal[:, :3] @ [0.0184, 0.0, 0.003],
                               atol=1e-9)  # fmt: skip
    # mirrored with the hand
    left = hand.mirrored()
    assert left.markers["INDEX_TIP"].offset_m == (0.0184, -0.0, 0.003)


@pytest.mark.parametrize(
    ("kwargs", "part"),
    [
        ({"kind": "glued"}, "kind"),
        ({"link": "index_nail"}, "link"),
        ({"blend": 1.5}, "blend"),
        ({"kind": "segment", "blend": 0.5}, "rigid"),
        ({"offset_m": (0.0, 0.0, 5.0)}, "200 mm"),
        ({"link": "palm"}, "digit joint"),
        ({"kind": "blend", "depth_m_per_rad": 0.001}, "a blend marker has no skin terms"),
        ({"kind": "blend", "excursion_m_per_rad": 0.002}, "a blend marker has no skin terms"),
    ],
)
def test_placement_validation(kwargs, part):
    """Every refusal of a placement is one line naming the marker and what is wrong."""
    base = {"label": "index_pip", "kind": "skin", "link": "index_middle",
            "offset_m": (0.0, 0.0, 0.009), "blend": 0.5}  # fmt: skip
    assert MarkerPlacement(**base).label == "INDEX_PIP"
    with pytest.raises(ParameterError) as exc:
        MarkerPlacement(**{**base, **kwargs})
    assert_one_line(exc, "markers.INDEX_PIP", part)


def test_duplicate_labels_are_refused(right_params):
    p = MarkerModel.from_parameters(right_params).placements
    with pytest.raises(ParameterError) as exc:
        MarkerModel((*p, p[1]))
    assert_one_line(exc, p[1].label, "twice")


@pytest.mark.parametrize("side", ["right", "left"])
def test_jacobian_matches_finite_differences(side):
    """Analytic Jacobians of every marker kind, skin terms included, against central
    differences of the positions."""
    truth = synth.sample_subject(np.random.default_rng(7), "S", side)
    skin = {d: {"compression_m_per_rad": [-0.001, -0.0005, 0.0003],
                "excursion_m_per_rad": [0.003, 0.002, 0.001],
                "bend_ref_rad": [0.1, 0.2, 0.05]} for d in DIGITS}  # fmt: skip
    rng = np.random.default_rng(1)
    for markers in (None, MarkerModel.from_parameters(truth).with_skin_terms(skin)):
        assert_digit_jacobians_match_differences(MarkerKinematics(truth, markers), rng)


@pytest.mark.parametrize("side", ["right", "left"])
def test_rigid_markers_and_jacobians_match_pinocchio(side):
    """Tip markers (rigid): positions and Jacobians equal Pinocchio's marker frames; with the
    wrist at zero the forearm (Pinocchio's world) is the palm frame."""
    import pinocchio as pin

    params = synth.sample_subject(np.random.default_rng(3), "S", side)
    model = HandModel.from_parameters(params)
    kin = MarkerKinematics(params)
    rng = np.random.default_rng(5)
    for _ in range(10):
        q = model.random_configuration(rng)
        q[[model.q_index(j) for j in WRIST_JOINTS]] = 0.0
        pin.computeJointJacobians(model.model, model.data, q)
        pin.framesForwardKinematics(model.model, model.data, q)
        for d in DIGITS:
            names = DIGIT_JOINTS[d]
            qd = q[[model.q_index(j) for j in names]]
            pos, J = kin.digit_positions_and_jacobian(d, qd)
            k = kin.labels(d).index(digit_markers(d)[3])
            fid = model.model.getFrameId(f"marker_{digit_markers(d)[3]}")
            np.testing.assert_allclose(pos[k], model.data.oMf[fid].translation, atol=1e-9)
            Jp = pin.getFrameJacobian(model.model, model.data, fid, pin.LOCAL_WORLD_ALIGNED)[:3]
            cols = [model.model.joints[model.model.getJointId(j)].idx_v for j in names]
            np.testing.assert_allclose(J[k], Jp[:, cols], atol=1e-9)  # URDF: 10 digits


def test_urdf_frames_are_the_rest_posture(right_params):
    """At q = 0 every URDF marker frame sits where the marker model puts the marker."""
    hand = synth.sample_subject(np.random.default_rng(2), "S", "right")
    model = HandModel.from_parameters(hand)
    labels, pos = MarkerKinematics(hand).positions(
        {d: np.zeros(len(DIGIT_JOINTS[d])) for d in DIGITS}
    )
    for lab, p in zip(labels, pos):
        np.testing.assert_allclose(model.frame_in_palm(np.zeros(25), f"marker_{lab}")[:3, 3], p,
                                   atol=1e-9)  # fmt: skip
    # away from q = 0 a blend-0.5 skin marker is not rigid on its link: the URDF frame is
    # the rest-posture approximation
    q = np.zeros(25)
    q[model.q_index("index_pip_flex")] = 1.2
    exact = MarkerKinematics(hand).digit_positions(
        "index", q[[model.q_index(j) for j in DIGIT_JOINTS["index"]]]
    )
    frame = model.frame_in_palm(q, "marker_INDEX_PIP")[:3, 3]
    assert np.linalg.norm(frame - exact[1]) > 1e-3


@pytest.mark.parametrize("side", ["right", "left"])
def test_marker_frames_agree_across_simulators(side):
    """Every marker frame at 20 random postures: Pinocchio, MuJoCo (URDF and the MJCF export's
    sites) and yourdfpy agree to 1e-6 m (in the palm frame)."""
    mujoco = pytest.importorskip("mujoco")
    yourdfpy = pytest.importorskip("yourdfpy")
    import io

    from handmodel.export.mjcf import urdf_to_mjcf

    hand = synth.sample_subject(np.random.default_rng(9), "S", side)
    model = HandModel.from_parameters(hand)
    labels = MarkerModel.from_parameters(hand).labels
    frames = [f"marker_{lab}" for lab in labels]
    qs = model.random_configuration(np.random.default_rng(4), 20)
    ref = frame_positions_in_palm(model, qs, labels)
    assert np.linalg.norm(ref.std(axis=0), axis=-1)[1:].min() > 0.003  # the markers move
    robot = yourdfpy.URDF.load(io.StringIO(model.urdf))
    for t, q in enumerate(qs):
        robot.update_cfg({n: q[model.q_index(n)] for n in model.joint_names})
        got = np.array([robot.get_transform(frame_to=f, frame_from="palm")[:3, 3]
                        for f in frames])  # fmt: skip
        assert np.abs(got - ref[t]).max() < 1e-6
    for xml, kind in ((model.urdf, "body"), (urdf_to_mjcf(model.urdf), "site")):
        mm = mujoco.MjModel.from_xml_string(xml)
        md = mujoco.MjData(mm)
        for t, q in enumerate(qs):
            for n in model.joint_names:
                md.qpos[mm.joint(n).qposadr[0]] = q[model.q_index(n)]
            mujoco.mj_kinematics(mm, md)
            palm = md.body("palm")
            R, o = palm.xmat.reshape(3, 3), palm.xpos
            got = np.array([R.T @ ((md.site(f) if kind == "site" else md.body(f)).xpos - o)
                            for f in frames])  # fmt: skip
            assert np.abs(got - ref[t]).max() < 1e-6, kind


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


@pytest.mark.parametrize("side", ["right", "left"])
def test_each_skin_term_alone_moves_the_marker_by_its_rate_times_the_bend(side):
    """A skin marker with only a depth term (or only an excursion term) at its middle joint
    moves, against the same marker without it, by rate x (bend - bend_ref): the depth term
    along the bisector of the two segments' dorsal normals, the excursion along the bisector
    of their directions (both from digit_fk, a separate implementation)."""
    hand = synth.sample_subject(np.random.default_rng(7), "S", side)
    plain = MarkerModel.from_parameters(hand)
    bend = np.linspace(0.2, 1.4, 5)
    ref = 0.3
    for d in DIGITS:
        n = len(DIGIT_JOINTS[d])
        q = np.zeros((5, n))
        q[:, 3 if d == "thumb" else 2] = bend  # thumb MCP flexion, finger PIP: alone
        c, fr = digit_fk(d, hand.digit(d), q, hand.mirror_sign)
        depth_dir = _unit(fr[:, 0, :, 2] + fr[:, 1, :, 2])
        along_dir = _unit(_unit(c[:, 1] - c[:, 0]) + _unit(c[:, 2] - c[:, 1]))
        before = MarkerKinematics(hand, plain).digit_positions(d, q)[:, 1]
        for term, rate, direction in (("compression_m_per_rad", -0.002, depth_dir),
                                      ("excursion_m_per_rad", 0.003, along_dir)):  # fmt: skip
            skin = {dd: {"compression_m_per_rad": [0.0] * 3, "excursion_m_per_rad": [0.0] * 3,
                         "bend_ref_rad": [0.0, ref, 0.0]} for dd in DIGITS}  # fmt: skip
            skin[d][term] = [0.0, rate, 0.0]
            after = MarkerKinematics(hand, plain.with_skin_terms(skin)).digit_positions(d, q)
            expect = rate * (bend - ref)[:, None] * direction
            np.testing.assert_allclose(after[:, 1] - before, expect, atol=1e-12, err_msg=(d, term))


def test_digit_placements_are_the_markers_on_that_digits_links(right_params):
    """Per digit the placements on its three segment links (URDF link names typed here), in
    the model's order; the palm's markers belong to no digit, not even to the name ''."""
    model = MarkerModel.from_parameters(right_params)
    links = {
        "thumb": ("thumb_metacarpal", "thumb_proximal", "thumb_distal"),
        **{f: (f"{f}_proximal", f"{f}_middle", f"{f}_distal") for f in FINGERS},
    }
    for d, own in links.items():
        expect = tuple(p for p in model.placements if p.link in own)
        assert model.digit_placements(d) == expect and len(expect) == 4
    assert [p.label for p in model.placements if p.link == "palm"] == [WRIST_MARKER]
    for not_a_digit in ("", "palm", "XXXX"):
        assert model.digit_placements(not_a_digit) == ()


@pytest.mark.parametrize("side", ["right", "left"])
def test_rigid_markers_sit_at_their_offset_in_their_links_frame(side):
    """A segment or centre marker with an offset along all three axes of its link: at random
    postures it sits at ``origin + R @ offset`` of that link's frame from Pinocchio (the
    URDF's link frames, not its marker frames, which come from the marker model itself)."""
    hand = synth.sample_subject(np.random.default_rng(8), "S", side)
    base = MarkerModel.from_parameters(hand)
    rng = np.random.default_rng(4)
    extra = []
    for d in DIGITS:
        for k, link in enumerate(("thumb_metacarpal", "thumb_proximal", "thumb_distal")
                                 if d == "thumb" else
                                 (f"{d}_proximal", f"{d}_middle", f"{d}_distal")):  # fmt: skip
            offset = tuple(rng.uniform(0.002, 0.008, 3) * rng.choice([-1, 1], 3))
            extra.append(MarkerPlacement(f"X_{link}", ("segment", "centre")[k % 2], link, offset))
    markers = MarkerModel((*base.placements, *extra), base.back_normal)
    model = HandModel.from_parameters(hand)
    kin = MarkerKinematics(hand, markers)
    qs = model.random_configuration(np.random.default_rng(5), 6)
    qs[:, [model.q_index(j) for j in WRIST_JOINTS]] = 0.0  # forearm = palm frame
    q = {d: qs[:, [model.q_index(j) for j in DIGIT_JOINTS[d]]] for d in DIGITS}
    labels, pos = kin.positions(q)
    for t, qt in enumerate(qs):
        for p in extra:
            link = model.frame_in_palm(qt, p.link)
            expect = link[:3, 3] + link[:3, :3] @ np.array(p.offset_m)
            np.testing.assert_allclose(pos[t, labels.index(p.label)], expect, atol=1e-12,
                                       err_msg=p.label)  # fmt: skip


@pytest.mark.parametrize("side", ["right", "left"])
def test_chain_fk_is_digit_fk_with_each_joints_axis(side):
    """chain_fk's joint centres and frames are digit_fk's (its last centre the distal
    segment's end), and its joint axes are the axes the distal segment turns about (central
    differences of digit_fk's distal frame); for a left hand the mirrored joints turn the
    other way."""
    from handmodel.hand.markermodel import chain_fk

    hand = synth.sample_subject(np.random.default_rng(6), "S", side)
    rng = np.random.default_rng(1)
    h = 1e-6
    for d in DIGITS:
        p = hand.digit(d)
        n = len(DIGIT_JOINTS[d])
        q = rng.uniform(-0.2, 0.8, (4, n))
        centres, frames, axes, _ = chain_fk(d, p, q, hand.mirror_sign)
        c_ref, f_ref = digit_fk(d, p, q, hand.mirror_sign)
        np.testing.assert_allclose(centres[:, :3], c_ref[:, :3], atol=1e-12)  # the joints
        end = c_ref[:, 2] + f_ref[:, 2, :, 0] * p.lengths_m[2]  # (digit_fk's 4th: the tip marker)
        np.testing.assert_allclose(centres[:, 3], end, atol=1e-12)
        np.testing.assert_allclose(frames, f_ref, atol=1e-12)
        for j in range(n):
            e = np.eye(n)[j] * h
            plus, minus = (digit_fk(d, p, q + s * e, hand.mirror_sign)[1][:, 2] for s in (1, -1))
            W = np.einsum("tij,tkj->tik", plus - minus, f_ref[:, 2]) / (2 * h)  # skew(axis)
            turn = np.stack([W[:, 2, 1], W[:, 0, 2], W[:, 1, 0]], axis=-1)
            np.testing.assert_allclose(axes[:, j], turn, atol=1e-8, err_msg=f"{d} {j}")


@pytest.mark.parametrize("side", ["right", "left"])
@pytest.mark.parametrize("blend", [0.3, 0.5])
def test_a_skin_marker_turns_by_its_blend_of_the_joints_bend(side, blend):
    """A skin marker over a hinge (PIP, DIP; the thumb's MCP, IP) with an offset along all
    three axes: with only that joint bent by theta it sits at the joint centre plus the
    offset in the frame the distal segment would have at blend x theta (digit_fk)."""
    hand = synth.sample_subject(np.random.default_rng(7), "S", side)
    rng = np.random.default_rng(2)
    theta = np.linspace(0.1, 1.3, 4)
    for d in DIGITS:
        n = len(DIGIT_JOINTS[d])
        base = MarkerModel.from_parameters(hand)
        offsets = {}
        out = []
        for p in base.placements:
            ld = link_digit(p.link)
            if p.kind == "skin" and ld is not None and ld[0] == d and ld[1] > 0:
                offsets[p.label] = rng.uniform(0.002, 0.006, 3) * rng.choice([-1, 1], 3)
                p = MarkerPlacement(p.label, "skin", p.link, tuple(offsets[p.label]), blend)
            out.append(p)
        kin = MarkerKinematics(hand, MarkerModel(tuple(out), base.back_normal))
        labels = kin.labels(d)
        for k, j in ((1, 3 if d == "thumb" else 2), (2, n - 1)):  # segment k, its flexion
            q = np.zeros((len(theta), n))
            q[:, j] = theta
            pos = kin.digit_positions(d, q)
            part = q.copy()
            part[:, j] = blend * theta
            c, fr = digit_fk(d, hand.digit(d), part, hand.mirror_sign)
            lab = digit_markers(d)[k]
            expect = c[:, k] + fr[:, k] @ offsets[lab]
            np.testing.assert_allclose(pos[:, labels.index(lab)], expect, atol=1e-12,
                                       err_msg=lab)  # fmt: skip


def test_digits_that_pair_up_are_evaluated_together_as_each_alone():
    """Without the ring and little DIP markers the digits pair up (index-middle, ring-little)
    plus the thumb: the whole-hand path (the IK's) gives every digit's markers and Jacobians
    as the digit's own evaluation does."""
    hand = synth.sample_subject(np.random.default_rng(3), "S", "right")
    base = MarkerModel.from_parameters(hand)
    markers = MarkerModel(
        tuple(p for p in base.placements if p.label not in ("RING_DIP", "LITTLE_DIP")),
        base.back_normal,
    )
    kin = MarkerKinematics(hand, markers)
    assert sorted(len(g.digits) for g in kin._groups) == [1, 2, 2]
    rng = np.random.default_rng(0)
    q = {d: rng.uniform(-0.1, 0.9, (3, len(DIGIT_JOINTS[d]))) for d in DIGITS}
    together = kin.evaluate(q)
    assert set(together) == set(DIGITS)
    for d in DIGITS:
        pos, J = kin.digit_positions_and_jacobian(d, q[d])
        assert pos.shape[1] == (3 if d in ("ring", "little") else 4)
        np.testing.assert_allclose(together[d][0], pos, atol=1e-15, err_msg=d)
        np.testing.assert_allclose(together[d][1], J, atol=1e-15, err_msg=d)


def test_a_marker_model_without_back_normal_has_the_palms_z(right_params):
    """Protects ``MarkerModel.from_dict``'s default (a sampled survivor of ``make
    mutation``): a parameters file whose markers omit ``back_normal`` reads as the dorsal
    unit z of the palm frame, (0, 0, 1), the placements unchanged."""
    derived = MarkerModel.from_parameters(right_params)
    data = derived.to_dict()
    del data["back_normal"]
    back = MarkerModel.from_dict(data)
    assert back.back_normal == (0.0, 0.0, 1.0)
    assert back.placements == derived.placements


def test_every_refusal_of_a_marker_model_names_its_field(right_params):
    """Protects the refusals of ``MarkerModel`` (sampled survivors of ``make mutation``
    dropped the field's name or changed the words): no placements, and a back normal that
    is not three numbers, each one sentence naming the field."""
    placements = MarkerModel.from_parameters(right_params).placements
    with pytest.raises(ParameterError) as exc:
        MarkerModel(())
    assert str(exc.value) == "markers: expected a non-empty list of MarkerPlacement"
    with pytest.raises(ParameterError) as exc:
        MarkerModel(placements, "up")
    assert str(exc.value) == "markers.back_normal: expected 3 numbers, got 'up'"
