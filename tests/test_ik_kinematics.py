"""Tests of the IK's kinematics path: every digit's markers and Jacobians for many frames at
once (:meth:`handmodel.hand.markermodel.MarkerKinematics.evaluate`, digits of one structure
evaluated together) against central differences and Pinocchio's frame Jacobians."""

from __future__ import annotations

import numpy as np
import pytest

from handmodel.hand.markermodel import MarkerKinematics, MarkerModel, MarkerPlacement
from handmodel.hand.model import HandModel
from handmodel.names import DIGIT_JOINTS, DIGITS, WRIST_JOINTS
from handmodel.simulate import synth

SKIN = {d: {"compression_m_per_rad": [-0.001, -0.0005, 0.0003],
            "excursion_m_per_rad": [0.003, 0.002, 0.001],
            "bend_ref_rad": [0.1, 0.2, 0.05]} for d in DIGITS}  # fmt: skip


def _mixed(params) -> MarkerModel:
    """A marker set of every kind whose digits differ in structure: keypoint-like centre
    markers on the index, no DIP marker on the ring, a segment marker on the little finger's
    middle phalanx, skin terms on the others."""
    base = MarkerModel.from_parameters(params).with_skin_terms(SKIN)
    out = []
    for p in base.placements:
        if p.label == "RING_DIP":
            continue
        if p.label.startswith("INDEX_") and p.kind == "skin":
            p = MarkerPlacement(p.label, "centre", p.link, (0.0, 0.0, 0.0))
        out.append(p)
    out.append(MarkerPlacement("LITTLE_MID", "segment", "little_middle", (0.01, 0.002, 0.006)))
    out.append(MarkerPlacement("THUMB_MID", "centre", "thumb_proximal", (0.015, 0.0, 0.0)))
    return MarkerModel(tuple(out), base.back_normal)


def _models(params):
    return {
        "derived": None,
        "skin terms": MarkerModel.from_parameters(params).with_skin_terms(SKIN),
        "mixed": _mixed(params),
    }


@pytest.mark.parametrize("side", ["right", "left"])
@pytest.mark.parametrize("kind", ["derived", "skin terms", "mixed"])
def test_whole_hand_jacobians_match_finite_differences(side, kind):
    params = synth.sample_subject(np.random.default_rng(11), "S", side)
    kin = MarkerKinematics(params, _models(params)[kind])
    if kind == "mixed":  # the digits do not all share one structure
        assert len(kin._groups) > 2
    rng = np.random.default_rng(2)
    q = {d: rng.uniform(-0.1, 0.9, (5, len(DIGIT_JOINTS[d]))) for d in DIGITS}
    ev = kin.evaluate(q)
    h = 1e-6
    for d in DIGITS:
        pos, J = ev[d]
        n = q[d].shape[1]
        assert J.shape == (5, len(kin.labels(d)), 3, n)
        fd = []
        for e in np.eye(n):
            plus = kin.evaluate({**q, d: q[d] + h * e}, jacobian=False)[d][0]
            minus = kin.evaluate({**q, d: q[d] - h * e}, jacobian=False)[d][0]
            fd.append((plus - minus) / (2 * h))
        np.testing.assert_allclose(J, np.stack(fd, axis=-1), atol=1e-8, err_msg=(kind, d))
        assert np.abs(J).max() > 0.03
        # a digit's markers do not depend on the other digits' angles
        other = next(x for x in DIGITS if x != d)
        moved = kin.evaluate({**q, other: q[other] + 0.1}, jacobian=False)[d][0]
        np.testing.assert_array_equal(moved, pos)


@pytest.mark.parametrize("side", ["right", "left"])
def test_rigid_markers_of_every_kind_match_pinocchio(side):
    """Every rigid marker of the mixed set (tips, centre markers on three links, a segment
    marker): position and Jacobian through the whole-hand path equal Pinocchio's frames."""
    import pinocchio as pin

    params = synth.sample_subject(np.random.default_rng(12), "S", side)
    markers = _mixed(params)
    hand = params.replace(markers=markers)
    model = HandModel.from_parameters(hand)
    kin = MarkerKinematics(hand)
    rng = np.random.default_rng(6)
    qs = model.random_configuration(rng, 8)
    qs[:, [model.q_index(j) for j in WRIST_JOINTS]] = 0.0  # forearm = palm frame
    q = {d: qs[:, [model.q_index(j) for j in DIGIT_JOINTS[d]]] for d in DIGITS}
    ev = kin.evaluate(q)
    checked = 0
    for t in range(len(qs)):
        pin.computeJointJacobians(model.model, model.data, qs[t])
        pin.framesForwardKinematics(model.model, model.data, qs[t])
        for d in DIGITS:
            cols = [model.model.joints[model.model.getJointId(j)].idx_v
                    for j in DIGIT_JOINTS[d]]  # fmt: skip
            for k, lab in enumerate(kin.labels(d)):
                if not markers[lab].rigid:
                    continue
                fid = model.model.getFrameId(f"marker_{lab}")
                np.testing.assert_allclose(ev[d][0][t, k], model.data.oMf[fid].translation,
                                           atol=1e-9)  # fmt: skip
                Jp = pin.getFrameJacobian(model.model, model.data, fid,
                                          pin.LOCAL_WORLD_ALIGNED)[:3]  # fmt: skip
                np.testing.assert_allclose(ev[d][1][t, k], Jp[:, cols], atol=1e-9, err_msg=lab)
                checked += 1
    assert checked == len(qs) * (5 + 3 + 1 + 1)  # tips, index centres, LITTLE_MID, THUMB_MID
