"""The exported hand agrees across Pinocchio, yourdfpy, MuJoCo (URDF and MJCF) and PyBullet."""

from __future__ import annotations

import io
import os
import sys
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from handmodel.errors import DependencyError, OutputExistsError
from handmodel.export.mjcf import export_mjcf, urdf_to_mjcf
from handmodel.export.urdf import export_urdf, render_export_urdf
from handmodel.hand.model import HandModel
from handmodel.hand.parameters import HandParameters
from handmodel.hand.template import render_urdf
from handmodel.names import DIGITS, JOINT_NAMES, REQUIRED_MARKERS

N_CONFIGS = 50
TOL_M = 1e-6
TIPS = tuple(f"{d}_tip" for d in DIGITS)


def _hand(side: str) -> HandParameters:
    """A hand with irregular numbers (not the Buchholz ratios), so rounding would show."""
    p = HandParameters.from_buchholz(0.18734567, 0.0851234567, side="right", subject="sim")
    p = p.with_digit("index", lengths_m=(0.0471234567, 0.0273456789, 0.0187654321))
    p = p.with_digit("thumb", rest_rpy_rad=(-1.2345678901, 0.3456789012, 0.7123456789))
    return p if side == "right" else p.mirrored()


@pytest.fixture(scope="module", params=["right", "left"])
def hand(request, tmp_path_factory) -> dict:
    """Per side: parameters, Pinocchio model, URDF file, 50 configurations, reference tips."""
    side = request.param
    params = _hand(side)
    folder = tmp_path_factory.mktemp(f"sim_{side}")
    path = export_urdf(params, folder / f"{side}.urdf")
    model = HandModel.from_urdf(path)
    rng = np.random.default_rng(2024 if side == "right" else 2025)
    qs = model.random_configuration(rng, N_CONFIGS)
    ref = np.stack([model.fingertips_in_root(q) for q in qs])
    return {"side": side, "params": params, "path": path, "model": model, "qs": qs, "ref": ref}


def _configs(hand: dict):
    """(index, {joint name: angle}) for every test configuration."""
    m = hand["model"]
    for t, q in enumerate(hand["qs"]):
        yield t, {n: float(q[m.q_index(n)]) for n in m.joint_names}


def _assert_agree(got: np.ndarray, hand: dict, what: str) -> None:
    err = np.linalg.norm(got - hand["ref"], axis=-1)
    worst = np.unravel_index(np.argmax(err), err.shape)
    assert err.max() < TOL_M, (
        f"{what} ({hand['side']}): fingertip {TIPS[worst[1]]} differs from Pinocchio by "
        f"{err.max() * 1e3:.6f} mm at configuration {worst[0]}"
    )


def test_configurations_are_informative(hand):
    """The postures move every fingertip by centimetres: agreement is not trivial."""
    m, qs, ref = hand["model"], hand["qs"], hand["ref"]
    assert np.all(qs >= m.lower) and np.all(qs <= m.upper)
    spread = ref.std(axis=0)  # (5, 3)
    assert np.all(np.linalg.norm(spread, axis=-1) > 0.01)
    assert len({tuple(np.round(q, 6)) for q in qs}) == N_CONFIGS


def test_pinocchio_root_frame_is_consistent(hand):
    """fingertips_in_root equals the wrist transform applied to fingertips (palm frame)."""
    m = hand["model"]
    for q in hand["qs"][:10]:
        palm = m.frame_in_palm(q, "forearm")  # forearm in palm; invert for palm in forearm
        palm_in_root = np.linalg.inv(palm)
        tips = m.fingertips(q)
        in_root = tips @ palm_in_root[:3, :3].T + palm_in_root[:3, 3]
        np.testing.assert_allclose(in_root, m.fingertips_in_root(q), atol=1e-12)


def test_yourdfpy(hand):
    yourdfpy = pytest.importorskip("yourdfpy")
    robot = yourdfpy.URDF.load(str(hand["path"]), load_meshes=False)
    assert sorted(robot.actuated_joint_names) == sorted(JOINT_NAMES)
    got = np.zeros_like(hand["ref"])
    for t, cfg in _configs(hand):
        robot.update_cfg(cfg)
        for k, tip in enumerate(TIPS):
            got[t, k] = robot.get_transform(frame_to=tip, frame_from="forearm")[:3, 3]
    _assert_agree(got, hand, "yourdfpy")
    # also from the URDF text (a file object), without a file name
    robot2 = yourdfpy.URDF.load(io.StringIO(hand["path"].read_text(encoding="utf-8")))
    robot2.update_cfg(next(_configs(hand))[1])
    tip = robot2.get_transform(frame_to="index_tip", frame_from="forearm")[:3, 3]
    np.testing.assert_allclose(tip, hand["ref"][0, 1], rtol=0, atol=TOL_M)


def _mujoco_tips(model, data, hand: dict, kind: str) -> np.ndarray:
    import mujoco

    names = {model.joint(i).name for i in range(model.njnt)}
    assert names == set(JOINT_NAMES)
    assert all(model.jnt_type[i] == mujoco.mjtJoint.mjJNT_HINGE for i in range(model.njnt))
    assert model.nq == 25
    got = np.zeros_like(hand["ref"])
    for t, cfg in _configs(hand):
        for name, angle in cfg.items():
            data.qpos[model.joint(name).qposadr[0]] = angle
        mujoco.mj_kinematics(model, data)
        forearm = data.body("forearm")
        R, o = forearm.xmat.reshape(3, 3), forearm.xpos
        for k, tip in enumerate(TIPS):
            pos = data.site(tip).xpos if kind == "site" else data.body(tip).xpos
            got[t, k] = R.T @ (pos - o)
    return got


def test_mujoco_loads_the_urdf(hand):
    mujoco = pytest.importorskip("mujoco")
    model = mujoco.MjModel.from_xml_path(str(hand["path"]))
    data = mujoco.MjData(model)
    _assert_agree(_mujoco_tips(model, data, hand, "body"), hand, "MuJoCo (URDF)")


def test_mujoco_loads_the_mjcf_export(hand, tmp_path):
    mujoco = pytest.importorskip("mujoco")
    path = export_mjcf(hand["params"], tmp_path / "hand.xml")
    root = ET.parse(path).getroot()
    assert root.tag == "mujoco"
    for tip in TIPS:  # the site sits at the origin of its fingertip body
        body = root.find(f".//body[@name='{tip}']")
        assert body is not None and body.find(f"site[@name='{tip}']") is not None
    model = mujoco.MjModel.from_xml_path(str(path))
    assert model.nsite == 5 + len(REQUIRED_MARKERS)  # tips and marker frames
    data = mujoco.MjData(model)
    _assert_agree(_mujoco_tips(model, data, hand, "site"), hand, "MuJoCo (MJCF)")
    # the URDF's limits survive the conversion at full precision (the published values are
    # pinned in tests/test_published.py)
    for joint in ET.parse(hand["path"]).getroot().findall("joint"):
        if joint.get("type") == "revolute":
            limit = joint.find("limit")
            want = [float(limit.get("lower")), float(limit.get("upper"))]
            np.testing.assert_allclose(model.joint(joint.get("name")).range, want, atol=1e-9)


def _pose_in(pb, parent: tuple, child: tuple) -> tuple:
    inv = pb.invertTransform(*parent)
    return pb.multiplyTransforms(inv[0], inv[1], child[0], child[1])


def test_pybullet(hand):
    pb = pytest.importorskip("pybullet")
    client = pb.connect(pb.DIRECT)
    try:
        body = pb.loadURDF(str(hand["path"]), useFixedBase=True, physicsClientId=client)
        joints, links = {}, {}
        for i in range(pb.getNumJoints(body, physicsClientId=client)):
            info = pb.getJointInfo(body, i, physicsClientId=client)
            if info[2] == pb.JOINT_REVOLUTE:
                joints[info[1].decode()] = i
            links[info[12].decode()] = i
        assert set(joints) == set(JOINT_NAMES)
        # the base pose is that of the forearm's inertial frame; recover the link frame
        com = pb.getBasePositionAndOrientation(body, physicsClientId=client)
        local = pb.getDynamicsInfo(body, -1, physicsClientId=client)[3:5]
        inv_local = pb.invertTransform(*local)
        forearm = pb.multiplyTransforms(com[0], com[1], inv_local[0], inv_local[1])
        np.testing.assert_allclose(forearm[0], [0.0, 0.0, 0.0], atol=1e-12)
        got = np.zeros_like(hand["ref"])
        for t, cfg in _configs(hand):
            for name, angle in cfg.items():
                pb.resetJointState(body, joints[name], angle, physicsClientId=client)
            for k, tip in enumerate(TIPS):
                state = pb.getLinkState(
                    body, links[tip], computeForwardKinematics=True, physicsClientId=client
                )
                got[t, k] = _pose_in(pb, forearm, (state[4], state[5]))[0]
    finally:
        pb.disconnect(client)
    _assert_agree(got, hand, "PyBullet")


# ---------------------------------------------------------------------- export API
def test_export_refuses_to_overwrite(tmp_path, right_params):
    urdf = export_urdf(right_params, tmp_path / "out" / "hand.urdf")
    want = render_export_urdf(right_params, "bones", "hand_meshes/")
    assert urdf.read_text(encoding="utf-8") == want
    mjcf = export_mjcf(right_params, tmp_path / "out" / "hand.xml")
    for path, fn in ((urdf, export_urdf), (mjcf, export_mjcf)):
        path.write_text("keep", encoding="utf-8")
        with pytest.raises(OutputExistsError):
            fn(right_params, path)
        assert path.read_text(encoding="utf-8") == "keep"
        fn(right_params, path, force=True)
        assert path.read_text(encoding="utf-8") != "keep"
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == [
        "hand.urdf", "hand.xml", "hand_meshes"]  # fmt: skip


_MJCF_IN_A_NEW_PROCESS = """
import sys
from handmodel import HandParameters, render_urdf, urdf_to_mjcf
params = HandParameters.from_json(sys.stdin.read())
sys.stdout.write(urdf_to_mjcf(render_urdf(params)))
"""


def test_mjcf_is_deterministic(right_params):
    """The same hand gives the same MJCF bytes in another process (another hash seed, another
    MuJoCo instance), from parameters that only compare equal."""
    import subprocess

    pytest.importorskip("mujoco")
    here = urdf_to_mjcf(render_urdf(right_params))
    text = right_params.to_json()
    for seed in ("1", "2"):
        done = subprocess.run(
            [sys.executable, "-c", _MJCF_IN_A_NEW_PROCESS], input=text, capture_output=True,
            text=True, timeout=120, env={**os.environ, "PYTHONHASHSEED": seed}, check=True,
        )  # fmt: skip
        assert done.stdout == here
    root = ET.fromstring(here)
    assert root.tag == "mujoco" and len(root.findall(".//joint")) == 25


def test_mjcf_without_mujoco(monkeypatch, tmp_path, right_params):
    monkeypatch.setitem(sys.modules, "mujoco", None)  # makes `import mujoco` fail
    with pytest.raises(DependencyError) as info:
        export_mjcf(right_params, tmp_path / "hand.xml")
    assert info.value.package == "mujoco"
    assert "MJCF export" in str(info.value)
    assert not (tmp_path / "hand.xml").exists()
