"""Bone meshes in every export, measured where their users load them.

Each bone must span its segment of the subject as MyoHand's own bone spans MyoHand's segment.
The reference is computed here from MyoHand itself (myo-sim's model compiled by MuJoCo, its
joint anchors and its own bone meshes), never from :mod:`handmodel.export.bones`' table: along the
joint-to-joint axis the bone's near and far ends sit at fixed fractions of the segment's
length, and across the axis its reach scales with the hand's breadth. The written mesh files
are placed by the loaded model's own frames (yourdfpy's forward kinematics and URDF parsing,
MuJoCo's compiled MJCF, Pinocchio's geometry placements) at random postures.
"""

from __future__ import annotations

import functools
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from handmodel import names as anth
from handmodel.export import bones
from handmodel.export.bones import mesh_folder_of
from handmodel.export.mjcf import export_mjcf
from handmodel.export.ros import export_ros_package
from handmodel.export.urdf import export_urdf
from handmodel.hand import anthropometry
from handmodel.hand.markermodel import SEGMENT_LINKS
from handmodel.hand.model import HandModel
from handmodel.hand.parameters import HandParameters

mujoco = pytest.importorskip("mujoco")
trimesh = pytest.importorskip("trimesh")
yourdfpy = pytest.importorskip("yourdfpy")

TOL_M = 0.0005  # the bar: each bone's joint-to-joint extent to 0.5 mm
N_POSTURES = 3
FINGER_NUMBER = {f: k for k, f in enumerate(anth.FINGERS, start=2)}


# ------------------------------------------------------------------ MyoHand's own figures
@functools.lru_cache(maxsize=1)
def myohand_reference() -> tuple[dict[str, tuple[float, float, float]], float]:
    """Per bone (lo, hi, reach): its vertices' extent along MyoHand's joint-to-joint axis
    (lo, hi as fractions of the joint-to-joint length from the proximal point) and their
    largest distance from that axis (metres); and MyoHand's hand breadth (MCP II-V span over
    Buchholz's coefficient, as our hand breadth is defined)."""
    from handmodel.simulate import myohand
    from handmodel.simulate.myohand import model as myohand_model
    from handmodel.simulate.myohand.placement import _palm_frame

    model = myohand.nominal_model()
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)

    def anchor(j):
        return data.xanchor[model.joint(j).id].copy()

    def world_vertices(body):
        b = model.body(body).id
        return data.xpos[b] + myohand.body_vertices(model, body) @ data.xmat[b].reshape(3, 3).T

    def span(v, p, d):
        u = (d - p) / np.linalg.norm(d - p)
        along = (v - p) @ u
        reach = np.linalg.norm((v - p) - np.outer(along, u), axis=1).max()
        return along, float(reach)

    out = {}
    wrist = anchor("flexion_r")
    flex = {
        "thumb": ("cmc_flexion_r", "mp_flexion_r", "ip_flexion_r"),
        **{f: (f"mcp{k}_flexion_r", f"pm{k}_flexion_r", f"md{k}_flexion_r")
           for f, k in FINGER_NUMBER.items()},
    }  # fmt: skip
    bodies = {
        "thumb": ("firstmc_r", "proximal_thumb_r", "distal_thumb_r"),
        **{f: (f"{k}proxph_r", f"midph{k}_r", f"distph{k}_r") for f, k in FINGER_NUMBER.items()},
    }
    for d in anth.DIGITS:
        for k, link in enumerate(SEGMENT_LINKS[d]):
            v = world_vertices(bodies[d][k])
            p = anchor(flex[d][k])
            if k < 2:
                dist = anchor(flex[d][k + 1])
            else:  # the distal phalanx: along its shaft (its body's -y) to the bone's tip
                shaft = -data.xmat[model.body(bodies[d][k]).id].reshape(3, 3)[:, 1]
                dist = p + shaft * float(np.max((v - p) @ shaft))
            along, reach = span(v, p, dist)
            length = float(np.linalg.norm(dist - p))
            out[link] = (along.min() / length, along.max() / length, reach)
    for f in anth.FINGERS:
        mcp = anchor(flex[f][0])
        along, reach = span(world_vertices(myohand_model._CHAINS[f][0]), wrist, mcp)
        length = float(np.linalg.norm(mcp - wrist))
        out[f"{f}_metacarpal"] = (along.min() / length, along.max() / length, reach)
    mcp3 = anchor(flex["middle"][0])
    for name in ("capitate", "hamate", "lunate", "pisiform", "scaphoid", "trapezium",
                 "trapezoid", "triquetrum"):  # fmt: skip
        along, reach = span(world_vertices(f"{name}_r"), wrist, mcp3)
        length = float(np.linalg.norm(mcp3 - wrist))
        out[name] = (along.min() / length, along.max() / length, reach)
    _, palm = _palm_frame(model, data.xanchor)
    span_y = abs((anchor("mcp2_flexion_r") - anchor("mcp5_flexion_r")) @ palm[:, 1])
    breadth = span_y / (anthropometry.BUCHHOLZ_JOINT_COEFFS["index"][1]
                        - anthropometry.BUCHHOLZ_JOINT_COEFFS["little"][1])  # fmt: skip
    return out, float(breadth)


# ------------------------------------------------------------------ the subject's segments
def segment_ends(params: HandParameters, link_pose) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Per bone the subject's joint-to-joint segment (proximal, distal point) in the world,
    from the loaded model's frames (``link_pose(link)`` -> 4x4 world pose of a link)."""
    out = {}
    palm = link_pose("palm")[:3, 3]
    for d in anth.DIGITS:
        links = SEGMENT_LINKS[d]
        for k, link in enumerate(links):
            pose = link_pose(link)
            p = pose[:3, 3]
            if k < 2:
                dist = link_pose(links[k + 1])[:3, 3]
            else:
                dist = p + pose[:3, 0] * params.digit(d).lengths_m[2]
            out[link] = (p, dist)
        if d != "thumb":
            out[f"{d}_metacarpal"] = (palm, link_pose(links[0])[:3, 3])
    mcp3 = link_pose(SEGMENT_LINKS["middle"][0])[:3, 3]
    for name in ("capitate", "hamate", "lunate", "pisiform", "scaphoid", "trapezium",
                 "trapezoid", "triquetrum"):  # fmt: skip
        out[name] = (palm, mcp3)
    return out


def segment_length(params: HandParameters, bone: str) -> float:
    """The subject's length of a bone's segment, from its parameters."""
    for d in anth.DIGITS:
        if bone in SEGMENT_LINKS[d]:
            return params.digit(d).lengths_m[SEGMENT_LINKS[d].index(bone)]
    if bone.endswith("_metacarpal"):
        return params.digit(bone.split("_")[0]).base_length_m
    return params.middle.base_length_m


def extent_errors(params, placed, link_pose) -> dict[str, float]:
    """Per bone the worst error (m) of its near end, far end and reach against MyoHand's."""
    ref, breadth = myohand_reference()
    ends = segment_ends(params, link_pose)
    b = params.hand_breadth_m / breadth
    out = {}
    for name, v in placed.items():
        p, dist = ends[name]
        length = float(np.linalg.norm(dist - p))
        assert length == pytest.approx(segment_length(params, name), abs=1e-9), name
        u = (dist - p) / length
        along = (v - p) @ u
        reach = np.linalg.norm((v - p) - np.outer(along, u), axis=1).max()
        lo, hi, reach_ref = ref[name]
        out[name] = max(abs(along.min() - lo * length), abs(along.max() - hi * length),
                        abs(reach - b * reach_ref))  # fmt: skip
    return out


# ------------------------------------------------------------------ loading the exports
def yourdfpy_placed(urdf: Path, q: dict[str, float], handler=None):
    """(bone -> world vertices of its written mesh, link_pose) as yourdfpy loads the URDF."""
    kwargs = {} if handler is None else {"filename_handler": handler}
    u = yourdfpy.URDF.load(str(urdf), load_meshes=True, build_scene_graph=True, **kwargs)
    u.update_cfg(q)
    placed = {}
    for link in u.robot.links:
        for vis in link.visuals:
            mesh = vis.geometry.mesh
            assert mesh is not None, f"{link.name} has a visual that is not a mesh"
            path = Path(u._filename_handler(mesh.filename))
            assert path.is_file(), f"{mesh.filename} does not resolve"
            v = np.asarray(trimesh.load_mesh(str(path), file_type="stl").vertices)
            t = u.get_transform(link.name) @ vis.origin
            placed[path.stem] = (v * np.asarray(mesh.scale)) @ t[:3, :3].T + t[:3, 3]
            assert link.name == bones.template_table()["bones"][path.stem]["link"]
    return placed, lambda link: u.get_transform(link)


def random_postures(params: HandParameters, seed: int) -> list[dict[str, float]]:
    model = HandModel.from_parameters(params)
    qs = model.random_configuration(np.random.default_rng(seed), N_POSTURES)
    return [dict(zip(model.joint_names, qi)) for qi in np.atleast_2d(qs)]


@pytest.fixture(scope="module")
def myohand_left() -> HandParameters:
    """A MyoHand oracle (its own per-joint axes and rotations) of a left hand."""
    from handmodel.simulate import myohand
    from handmodel.simulate.synth import GraspSpec, SkinArtefacts

    subject = myohand.sample_subject(np.random.default_rng(5), "M1", "left")
    sim = myohand.simulate_grasp(subject, np.random.default_rng(1), GraspSpec(duration_s=0.5),
                                 SkinArtefacts.none())  # fmt: skip
    return myohand.oracle_parameters(sim)


HANDS = {
    "right": lambda: HandParameters.from_buchholz(0.19, 0.085, subject="R1"),
    "left": lambda: HandParameters.from_buchholz(0.175, 0.078, side="left", subject="L1"),
}


@pytest.mark.parametrize("side", ["right", "left", "myohand_left"])
def test_urdf_bones_span_their_segments(side, tmp_path, request):
    params = request.getfixturevalue("myohand_left") if side == "myohand_left" else HANDS[side]()
    urdf = export_urdf(params, tmp_path / "hand.urdf")
    for q in random_postures(params, seed=len(side)):
        placed, pose = yourdfpy_placed(urdf, q)
        # a bone on every segment, and the palm's metacarpals and carpals
        assert set(placed) == set(bones.bone_names())
        errors = extent_errors(params, placed, pose)
        bad = {k: round(v * 1e3, 3) for k, v in errors.items() if v > TOL_M}
        assert not bad, f"{side}: bones off their segments (mm): {bad}"


def test_mjcf_bones_span_their_segments(tmp_path):
    params = HANDS["left"]()
    xml = export_mjcf(params, tmp_path / "out" / "hand.xml")
    model = mujoco.MjModel.from_xml_path(str(xml))  # meshes resolved from the file's folder
    data = mujoco.MjData(model)
    for q in random_postures(params, seed=7):
        for name, value in q.items():
            data.qpos[model.jnt_qposadr[model.joint(name).id]] = value
        mujoco.mj_kinematics(model, data)
        placed = {}
        for g in range(model.ngeom):
            if model.geom_type[g] != mujoco.mjtGeom.mjGEOM_MESH:
                continue
            m = model.geom_dataid[g]
            v = model.mesh_vert[
                model.mesh_vertadr[m] : model.mesh_vertadr[m] + model.mesh_vertnum[m]
            ]
            placed[model.mesh(m).name] = data.geom_xpos[g] + v @ data.geom_xmat[g].reshape(3, 3).T

        def pose(link, data=data):
            t = np.eye(4)
            b = model.body(link).id
            t[:3, :3], t[:3, 3] = data.xmat[b].reshape(3, 3), data.xpos[b]
            return t

        assert set(placed) == set(bones.bone_names())
        errors = extent_errors(params, placed, pose)
        bad = {k: round(v * 1e3, 3) for k, v in errors.items() if v > TOL_M}
        assert not bad, f"MuJoCo: bones off their segments (mm): {bad}"
    # each mesh asset carries the subject's own scale
    scales = {model.mesh(m).name: model.mesh_scale[m] for m in range(model.nmesh)}
    for v in bones.bone_visuals(params):
        assert np.allclose(scales[v.name], v.scale, rtol=1e-9)


def test_left_hand_is_the_mirror_image_with_outward_winding(tmp_path):
    right = HANDS["right"]()
    left = right.mirrored()
    q0 = {n: 0.0 for n in anth.JOINT_NAMES}
    placed = {}
    for p in (right, left):
        urdf = export_urdf(p, tmp_path / p.side / "hand.urdf")
        placed[p.side], _ = yourdfpy_placed(urdf, q0)
        for path in mesh_folder_of(urdf).glob("*.stl"):
            mesh = trimesh.load_mesh(str(path), file_type="stl")
            assert mesh.is_winding_consistent and mesh.volume > 0, f"{p.side} {path.name}"
    for name, v in placed["right"].items():
        mirrored = v * np.array([1.0, -1.0, 1.0])
        assert np.allclose(np.sort(mirrored, axis=0), np.sort(placed["left"][name], axis=0),
                           atol=1e-9), name  # fmt: skip
    # the left files are mirrored meshes, not the right ones under a negative scale
    u = yourdfpy.URDF.load(str(tmp_path / "left" / "hand.urdf"), load_meshes=False)
    assert all(min(vis.geometry.mesh.scale) > 0 for lk in u.robot.links for vis in lk.visuals)


def test_urdf_loads_with_meshes_in_pinocchio_mujoco_and_pybullet(tmp_path):
    import pinocchio as pin

    params = HANDS["left"]()
    urdf = export_urdf(params, tmp_path / "hand.urdf")
    n = len(bones.bone_names())
    model = pin.buildModelFromUrdf(str(urdf))
    # Pinocchio resolves a relative mesh path against its package_dirs: the URDF's folder
    geom = pin.buildGeomFromUrdf(model, str(urdf), pin.GeometryType.VISUAL,
                                 package_dirs=[str(urdf.parent)])  # fmt: skip
    assert len(geom.geometryObjects) == n
    q = {k: 0.3 for k in anth.JOINT_NAMES}
    placed, _ = yourdfpy_placed(urdf, q)
    data, gdata = model.createData(), pin.GeometryData(geom)
    qv = pin.neutral(model)
    for name, value in q.items():
        qv[model.joints[model.getJointId(name)].idx_q] = value
    pin.updateGeometryPlacements(model, data, geom, gdata, qv)
    for obj, placement in zip(geom.geometryObjects, gdata.oMg):
        path = Path(obj.meshPath)
        assert path.is_file() and obj.geometry.num_vertices > 0, obj.name
        v = np.asarray(trimesh.load_mesh(str(path), file_type="stl").vertices) * obj.meshScale
        got = v @ placement.rotation.T + placement.translation
        assert np.allclose(got, placed[path.stem], atol=1e-9), obj.name  # agrees with yourdfpy
    mj = mujoco.MjModel.from_xml_path(str(urdf))
    assert mj.nmesh == n
    pybullet = pytest.importorskip("pybullet")
    client = pybullet.connect(pybullet.DIRECT)
    try:
        body = pybullet.loadURDF(str(urdf), physicsClientId=client)
        shapes = pybullet.getVisualShapeData(body, physicsClientId=client)
        meshes = [s for s in shapes if s[2] == pybullet.GEOM_MESH]
        assert len(meshes) == n
        by_file = {Path(s[4].decode()).stem: s[3] for s in meshes}
        for v in bones.bone_visuals(params):
            assert np.allclose(by_file[v.name], v.scale), v.name
    finally:
        pybullet.disconnect(client)


def test_ros_package(tmp_path):
    import pinocchio as pin

    params = HANDS["right"]()
    pkg = export_ros_package(params, tmp_path / "R1_description")
    urdf = pkg / "urdf" / "R1.urdf"
    text = urdf.read_text(encoding="utf-8")
    assert text.count("package://R1_description/meshes/") == len(bones.bone_names())
    root = ET.parse(pkg / "package.xml").getroot()
    assert root.get("format") == "3" and root.findtext("name") == "R1_description"
    assert root.findtext("buildtool_depend") == "ament_cmake"
    deps = {e.text for e in root.findall("exec_depend")}
    assert {"robot_state_publisher", "joint_state_publisher_gui", "rviz2"} <= deps
    cmake = (pkg / "CMakeLists.txt").read_text(encoding="utf-8")
    assert "project(R1_description)" in cmake and "find_package(ament_cmake REQUIRED)" in cmake
    for folder in ("launch", "meshes", "rviz", "urdf"):
        assert folder in cmake.split("install(DIRECTORY")[1].split("DESTINATION")[0]
        assert (pkg / folder).is_dir()
    launch = (pkg / "launch" / "display.launch.py").read_text(encoding="utf-8")
    compile(launch, "display.launch.py", "exec")
    for needle in ("robot_state_publisher", "joint_state_publisher_gui", "rviz2", "urdf/R1.urdf",
                   '"R1_description"'):  # fmt: skip
        assert needle in launch
    assert (pkg / "NOTICE").is_file() and (pkg / "README.md").is_file()

    # the package's URDF with a package map: yourdfpy and Pinocchio
    def handler(fname):
        prefix = "package://R1_description/"
        assert fname.startswith(prefix), fname
        return str(pkg / fname[len(prefix) :])

    for q in random_postures(params, seed=3)[:1]:
        placed, pose = yourdfpy_placed(urdf, q, handler)
        assert set(placed) == set(bones.bone_names())
        errors = extent_errors(params, placed, pose)
        assert max(errors.values()) <= TOL_M, errors
    model = pin.buildModelFromUrdf(str(urdf))
    geom = pin.buildGeomFromUrdf(model, str(urdf), pin.GeometryType.VISUAL,
                                 package_dirs=[str(tmp_path)])  # fmt: skip
    assert len(geom.geometryObjects) == len(bones.bone_names())
    assert all(Path(o.meshPath).is_file() for o in geom.geometryObjects)


def test_capsules_on_request_and_collision_stays_capsules(tmp_path):
    params = HANDS["right"]()
    caps = export_urdf(params, tmp_path / "caps.urdf", visuals="capsules")
    assert "<mesh" not in caps.read_text(encoding="utf-8")
    assert not mesh_folder_of(caps).exists()
    boned = ET.parse(export_urdf(params, tmp_path / "bones.urdf")).getroot()
    plain = ET.parse(caps).getroot()
    for tag in ("collision", "inertial", "joint"):
        assert [ET.tostring(e) for e in boned.iter(tag)] == [
            ET.tostring(e) for e in plain.iter(tag)
        ]


def test_export_writes_nothing_over_an_existing_file(tmp_path):
    from handmodel.errors import OutputExistsError

    params = HANDS["right"]()
    urdf = export_urdf(params, tmp_path / "hand.urdf")
    export_mjcf(params, tmp_path / "hand.xml")  # the same meshes beside: left as they are
    keep = mesh_folder_of(urdf) / "capitate.stl"
    keep.write_bytes(b"keep")
    with pytest.raises(OutputExistsError):
        export_mjcf(params, tmp_path / "hand.xml", force=False)
    (tmp_path / "hand.xml").unlink()
    with pytest.raises(OutputExistsError):  # a mesh with other bytes is not overwritten
        export_mjcf(params, tmp_path / "hand.xml")
    assert keep.read_bytes() == b"keep" and not (tmp_path / "hand.xml").exists()
    export_mjcf(params, tmp_path / "hand.xml", force=True)
    assert keep.read_bytes() != b"keep"


@pytest.mark.browser
@pytest.mark.slow
def test_viewer_shows_bones_and_capsules_on_the_b_key(tmp_path):
    from test_viewer import VIEWPORT, colour_counts, launch_chromium, make_data

    from handmodel.apps import viewer

    hand = HandModel.from_parameters(HANDS["left"]())
    page_path = viewer.write_html(hand, make_data(hand), tmp_path / "view.html")
    with launch_chromium() as browser:
        page = browser.new_page(viewport=VIEWPORT)
        page.goto(page_path.resolve().as_uri())
        page.wait_for_function(
            "typeof viewer !== 'undefined' && viewer.animator.duration > 0", timeout=20_000
        )
        page.wait_for_timeout(800)
        page.evaluate("viewer.animator.pause(); viewer.animator.seek(0)")
        page.wait_for_timeout(300)
        shots = [page.screenshot()]
        page.keyboard.press("b")
        page.wait_for_timeout(300)
        shots.append(page.screenshot())
        page.close()
    bones_shown, capsules_shown = (colour_counts(png) for png in shots)
    assert bones_shown["bone"] > 2000 and bones_shown["skin"] < 0.05 * bones_shown["bone"]
    assert capsules_shown["skin"] > 2000 and capsules_shown["bone"] < 0.05 * capsules_shown["skin"]


def test_the_same_hand_gives_the_same_files(tmp_path):
    params = HANDS["left"]()
    folders = []
    for k in range(2):
        pkg = export_ros_package(params, tmp_path / str(k) / "l1_description")
        folders.append({p.relative_to(pkg): p.read_bytes() for p in pkg.rglob("*") if p.is_file()})
    assert folders[0] == folders[1]


def test_ros_export_refuses_a_bad_package_name_and_an_existing_package(tmp_path, capsys):
    from test_cli import assert_one_line_error, run

    argv = ["export", "--hand-length", "0.19", "--hand-breadth", "0.085", "--format", "ros"]
    rc, _, err = run(capsys, *argv, "-o", tmp_path / "1-bad")
    assert_one_line_error(rc, err, "export", "1-bad", "ROS package")
    assert not (tmp_path / "1-bad").exists()
    rc, _, _ = run(capsys, *argv, "-o", tmp_path / "s01_description")
    assert rc == 0 and (tmp_path / "s01_description" / "urdf" / "buchholz.urdf").is_file()
    before = sorted((tmp_path / "s01_description").rglob("*"))
    rc, _, err = run(capsys, *argv, "--side", "left", "-o", tmp_path / "s01_description")
    assert_one_line_error(rc, err, "export", "--force")
    assert sorted((tmp_path / "s01_description").rglob("*")) == before
