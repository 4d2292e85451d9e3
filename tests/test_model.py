"""HandModel (Pinocchio) against closed-form kinematics, the parameters and digit_fk."""

from __future__ import annotations

import itertools
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from handmodel.errors import ModelError
from handmodel.hand import anthropometry as anth
from handmodel.hand.kinematics import digit_fk
from handmodel.hand.model import HandModel
from handmodel.hand.parameters import HandParameters
from handmodel.names import DIGIT_JOINTS, DIGITS, FINGERS, JOINT_NAMES, WRIST_JOINTS

CHAIN_ORIGINS = {
    "thumb": ("thumb_cmc_flex", "thumb_mcp_flex", "thumb_ip_flex", "thumb_tip"),
    **{f: (f"{f}_mcp_abd", f"{f}_pip_flex", f"{f}_dip_flex", f"{f}_tip") for f in FINGERS},
}


def _irregular(side: str) -> HandParameters:
    """A hand whose numbers are not the Buchholz ratios (every digit perturbed)."""
    rng = np.random.default_rng(42)
    p = HandParameters.from_buchholz(0.1873, 0.0838, side="right", subject="irregular")
    for d in DIGITS:
        dp = p.digit(d)
        lengths = tuple(v * (1 + rng.uniform(-0.08, 0.08)) for v in dp.lengths_m)
        base = tuple(v + rng.uniform(-0.002, 0.002) for v in dp.base_in_palm_m)
        p = p.with_digit(d, lengths_m=lengths, base_in_palm_m=base)
    return p if side == "right" else p.mirrored()


@pytest.fixture(scope="module")
def models() -> dict[str, HandModel]:
    return {
        "right": HandModel.from_parameters(HandParameters.from_buchholz(0.19, 0.085)),
        "left": HandModel.from_parameters(HandParameters.from_buchholz(0.19, 0.085, "left")),
        "irregular_right": HandModel.from_parameters(_irregular("right")),
        "irregular_left": HandModel.from_parameters(_irregular("left")),
    }


ALL = ["right", "left", "irregular_right", "irregular_left"]


@pytest.mark.parametrize("which", ALL)
def test_nq_and_joint_names(models, which):
    m = models[which]
    assert m.nq == 25 and m.model.nq == 25 and m.model.nv == 25
    assert len(m.joint_names) == 25
    assert set(m.joint_names) == set(JOINT_NAMES)
    assert sorted(m.q_index(n) for n in m.joint_names) == list(range(25))
    with pytest.raises(ModelError):
        m.q_index("index_mcp_rot")


@pytest.mark.parametrize("which", ALL)
def test_link_lengths_at_zero(models, which):
    m = models[which]
    p = m.params
    origins = m.joint_origins_in_palm()
    for w in WRIST_JOINTS:
        assert np.linalg.norm(origins[w]) == pytest.approx(0.0, abs=1e-12)
    for d in DIGITS:
        dp = p.digit(d)
        points = [np.zeros(3)] + [origins[n] for n in CHAIN_ORIGINS[d]]
        dist = [np.linalg.norm(b - a) for a, b in itertools.pairwise(points)]
        np.testing.assert_allclose(dist, dp.links_m, rtol=0, atol=1e-9, err_msg=d)
        np.testing.assert_allclose(origins[CHAIN_ORIGINS[d][0]], dp.base_in_palm_m, atol=1e-9)
    # the joints stacked at one point (multi-DOF joints) coincide
    for a, b in (("thumb_cmc_flex", "thumb_cmc_rot"), ("thumb_mcp_flex", "thumb_mcp_abd")):
        np.testing.assert_allclose(origins[a], origins[b], atol=1e-12)
    for f in FINGERS:
        np.testing.assert_allclose(origins[f"{f}_mcp_abd"], origins[f"{f}_mcp_flex"], atol=1e-12)


def _planar_tip(base, lengths, a1, a2, a3) -> np.ndarray:
    """Closed form of a finger with zero abduction and rest yaw 0: flexion toward -z."""
    l1, l2, l3 = lengths
    c = np.cumsum([a1, a2, a3])
    x = l1 * np.cos(c[0]) + l2 * np.cos(c[1]) + l3 * np.cos(c[2])
    z = -(l1 * np.sin(c[0]) + l2 * np.sin(c[1]) + l3 * np.sin(c[2]))
    return np.asarray(base) + np.array([x, 0.0, z])


@pytest.mark.parametrize("which", ALL)
def test_planar_finger_closed_form(models, which, rng):
    m = models[which]
    for f in FINGERS:
        dp = m.params.digit(f)
        assert dp.rest_rpy_rad == (0.0, 0.0, 0.0)
        for _ in range(10):
            a = [
                rng.uniform(*anth.JOINT_LIMITS_RAD[f"{f}_{j}_flex"]) for j in ("mcp", "pip", "dip")
            ]
            q = {f"{f}_mcp_flex": a[0], f"{f}_pip_flex": a[1], f"{f}_dip_flex": a[2]}
            # the wrist does not move anything in the palm frame
            q.update({w: rng.uniform(*anth.JOINT_LIMITS_RAD[w]) for w in WRIST_JOINTS})
            tip = m.fingertips(q)[DIGITS.index(f)]
            np.testing.assert_allclose(
                tip, _planar_tip(dp.base_in_palm_m, dp.lengths_m, *a), atol=1e-9, err_msg=f
            )


def test_signs_of_flexion_and_abduction(models):
    for side in ("right", "left"):
        m = models[side]
        s = m.params.mirror_sign
        i = DIGITS.index("index")
        rest = m.fingertips({})[i]
        flexed = m.fingertips({"index_mcp_flex": 0.3})[i]
        assert flexed[2] < rest[2] - 0.01  # toward the palm (-z)
        abducted = m.fingertips({"index_mcp_abd": 0.3})[i]
        assert s * (abducted[1] - rest[1]) > 0.01  # toward the thumb (radial)
        assert s * m.fingertips({})[0][1] > 0  # the thumb is on the radial side


def test_left_is_mirror_of_right_at_same_q(models, rng):
    for pair in (("right", "left"), ("irregular_right", "irregular_left")):
        r, left = models[pair[0]], models[pair[1]]
        assert r.joint_names == left.joint_names
        mirror = np.array([1.0, -1.0, 1.0])
        qs = r.random_configuration(rng, 50)
        for q in qs:
            np.testing.assert_allclose(left.fingertips(q), r.fingertips(q) * mirror, atol=1e-12)
            np.testing.assert_allclose(
                left.fingertips_in_root(q), r.fingertips_in_root(q) * mirror, atol=1e-12
            )
        o_r, o_l = r.joint_origins_in_palm(qs[0]), left.joint_origins_in_palm(qs[0])
        for name in o_r:
            np.testing.assert_allclose(o_l[name], o_r[name] * mirror, atol=1e-12, err_msg=name)


def test_fingertips_batch_equals_single(models, rng):
    m = models["irregular_right"]
    qs = m.random_configuration(rng, 12)
    batch = m.fingertips(qs)
    assert batch.shape == (12, 5, 3)
    for q, tips in zip(qs, batch):
        single = m.fingertips(q)
        assert single.shape == (5, 3)
        np.testing.assert_array_equal(tips, single)
    nested = m.fingertips(qs.reshape(3, 4, 25))
    assert nested.shape == (3, 4, 5, 3)
    np.testing.assert_array_equal(nested.reshape(12, 5, 3), batch)
    with pytest.raises(ModelError):
        m.fingertips(np.zeros(24))


def test_q_as_mapping(models, rng):
    m = models["right"]
    q = m.random_configuration(rng)
    mapping = {n: q[m.q_index(n)] for n in reversed(m.joint_names)}
    np.testing.assert_array_equal(m.as_q(mapping), q)
    np.testing.assert_array_equal(m.fingertips(mapping), m.fingertips(q))
    partial = {"middle_pip_flex": 0.7}
    expected = np.zeros(25)
    expected[m.q_index("middle_pip_flex")] = 0.7
    np.testing.assert_array_equal(m.fingertips(partial), m.fingertips(expected))
    with pytest.raises(ModelError):
        m.as_q({"middle_pip": 0.7})


@pytest.mark.parametrize("which", ALL)
def test_digit_fk_agrees_with_pinocchio(models, which, rng):
    m = models[which]
    p = m.params
    qs = m.random_configuration(rng, 30)
    tips = m.fingertips(qs)
    for k, d in enumerate(DIGITS):
        cols = [m.q_index(j) for j in DIGIT_JOINTS[d]]
        centres, frames = digit_fk(d, p.digit(d), qs[:, cols], side_sign=p.mirror_sign)
        assert centres.shape == (30, 4, 3) and frames.shape == (30, 3, 3, 3)
        np.testing.assert_allclose(centres[:, -1], tips[:, k], rtol=0, atol=1e-9, err_msg=d)
        for t in (0, 17):
            origins = m.joint_origins_in_palm(qs[t])
            for c, name in enumerate(CHAIN_ORIGINS[d]):
                np.testing.assert_allclose(centres[t, c], origins[name], atol=1e-9)
            # segment frames are rotations; x runs along the segment
            for s in range(3):
                R = frames[t, s]
                np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
                seg = centres[t, s + 1] - centres[t, s]
                np.testing.assert_allclose(seg, R[:, 0] * p.digit(d).lengths_m[s], atol=1e-12)


@pytest.mark.parametrize("which", ["right", "left"])
def test_random_configurations_within_limits(models, which, rng):
    m = models[which]
    # Pinocchio's bounds are the URDF's <limit> elements (the published values themselves are
    # pinned in tests/test_published.py)
    for joint in ET.fromstring(m.urdf).findall("joint"):
        if joint.get("type") != "revolute":
            continue
        i = m.q_index(joint.get("name"))
        limit = joint.find("limit")
        assert m.lower[i] == float(limit.get("lower")), joint.get("name")
        assert m.upper[i] == float(limit.get("upper")), joint.get("name")
    qs = m.random_configuration(rng, 2000)
    assert qs.shape == (2000, 25)
    assert np.all(qs >= m.lower) and np.all(qs <= m.upper)
    span = m.upper - m.lower
    assert np.all(qs.min(axis=0) < m.lower + 0.01 * span)  # covers the whole range
    assert np.all(qs.max(axis=0) > m.upper - 0.01 * span)
    assert m.random_configuration(rng).shape == (25,)
    # within the limits every fingertip stays within reach of its digit's base
    tips = m.fingertips(qs[:200])
    for k, d in enumerate(DIGITS):
        dp = m.params.digit(d)
        reach = np.linalg.norm(tips[:, k] - np.asarray(dp.base_in_palm_m), axis=-1)
        assert np.all(reach <= sum(dp.lengths_m) + 1e-12)
        assert np.all(reach > 0.2 * sum(dp.lengths_m))


def test_from_urdf_recovers_parameters(models, tmp_path):
    m = models["irregular_left"]
    path = tmp_path / "hand.urdf"
    path.write_text(m.urdf, encoding="utf-8")
    again = HandModel.from_urdf(path)
    assert again.params == m.params
    q = np.linspace(-0.2, 0.3, 25)
    np.testing.assert_array_equal(again.fingertips(q), m.fingertips(q))
    with pytest.raises(ModelError):
        HandModel("<robot name='x'><link name='a'/></robot>")
