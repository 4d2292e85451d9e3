"""Tests of handmodel.simulate.myohand: the MyoHand trials obey MyoHand's own kinematics and meshes.

Every check recomputes the geometry here from a MyoHand built independently with myo-sim and
MuJoCo (``data.xanchor``, ``data.xaxis``, the meshes), never from the simulator's tables.
"""

from __future__ import annotations

import ast
import dataclasses
import inspect
from pathlib import Path

import mujoco  # mujoco and myo-sim are in the test extra: make test installs them
import numpy as np
import pytest
from helpers import assert_one_line
from myo_sim.build import compose

from handmodel.apps.cli import main
from handmodel.estimate.fit import fit_trial
from handmodel.estimate.result import FitOptions
from handmodel.names import DIGITS, FINGERS, REQUIRED_MARKERS, WRIST_MARKER, digit_markers
from handmodel.simulate import myohand, synth
from handmodel.simulate.synth import GraspSpec, SkinArtefacts
from handmodel.trials.markers import validate_trial

NONE = SkinArtefacts.none()
SPEC = GraspSpec(duration_s=3.0, cycles=1)
# MyoHand's bodies and joints per digit, written out here (not taken from the module)
BONES = {
    "thumb": ("trapezium_r", "firstmc_r", "proximal_thumb_r", "distal_thumb_r"),
    "index": ("secondmc_r", "2proxph_r", "midph2_r", "distph2_r"),
    "middle": ("thirdmc_r", "3proxph_r", "midph3_r", "distph3_r"),
    "ring": ("fourthmc_r", "4proxph_r", "midph4_r", "distph4_r"),
    "little": ("fifthmc_r", "5proxph_r", "midph5_r", "distph5_r"),
}
FLEX = {
    "thumb": ("cmc_flexion_r", "mp_flexion_r", "ip_flexion_r"),
    **{f: (f"mcp{k}_flexion_r", f"pm{k}_flexion_r", f"md{k}_flexion_r")
       for k, f in enumerate(FINGERS, start=2)},
}  # fmt: skip


class Myo:
    """MyoHand built here, with forward kinematics at given joint angles."""

    def __init__(self, model):
        self.model = model
        self.data = mujoco.MjData(model)

    def at(self, names, q) -> mujoco.MjData:
        self.data.qpos[:] = 0.0
        for n, v in zip(names, q):
            self.data.qpos[self.model.jnt_qposadr[self.model.joint(n).id]] = v
        mujoco.mj_kinematics(self.model, self.data)
        return self.data

    def anchor(self, joint: str) -> np.ndarray:
        return self.data.xanchor[self.model.joint(joint).id].copy()

    def axis(self, joint: str) -> np.ndarray:
        return self.data.xaxis[self.model.joint(joint).id].copy()

    def palm(self):
        """Palm frame of docs/method.md from the anchors: origin, axes (columns) in the world."""
        o = self.anchor("flexion_r")
        x = self.anchor("mcp3_flexion_r") - o
        x /= np.linalg.norm(x)
        y = self.anchor("mcp2_flexion_r") - self.anchor("mcp5_flexion_r")
        y -= (y @ x) * x
        y /= np.linalg.norm(y)
        return o, np.stack([x, y, np.cross(x, y)], axis=1)

    def vertices(self, bodies=None) -> np.ndarray:
        """World vertices of the bone meshes (of the given bodies, else of the whole hand)."""
        m, d = self.model, self.data
        out = []
        for g in range(m.ngeom):
            if m.geom_type[g] != mujoco.mjtGeom.mjGEOM_MESH:
                continue
            name = m.body(m.geom_bodyid[g]).name
            if bodies is not None and name not in bodies:
                continue
            if bodies is None and not _in_hand(m, m.geom_bodyid[g]):
                continue
            k = m.geom_dataid[g]
            v = m.mesh_vert[m.mesh_vertadr[k] : m.mesh_vertadr[k] + m.mesh_vertnum[k]]
            out.append(d.geom_xpos[g] + v @ d.geom_xmat[g].reshape(3, 3).T)
        return np.concatenate(out)


def _in_hand(m, b) -> bool:
    lunate = m.body("lunate_r").id
    while b > 0:
        if b == lunate:
            return True
        b = m.body_parentid[b]
    return False


@pytest.fixture(scope="session")
def nominal() -> Myo:
    """MyoHand as myo-sim builds it, compiled once."""
    return Myo(compose.build_right_hand_from_arm_spec().compile())


@pytest.fixture(scope="session")
def clean_study():
    """One nominal (unscaled) subject without artefacts: a grasp and a calibration trial."""
    subject = myohand.MyoHandSubject.nominal("N01")
    grasp = myohand.simulate_grasp(subject, np.random.default_rng(1), SPEC, NONE)
    cal = myohand.simulate_calibration(subject, np.random.default_rng(2), skin=NONE)
    return grasp, cal


@pytest.fixture(scope="session")
def right_left():
    """The same two subjects (one seed) as right and as left hands, with every artefact but the
    noise (which is drawn in the lab, so it is not mirrored)."""
    skin = dataclasses.replace(SkinArtefacts(), noise_m=0.0)
    right = myohand.simulate_study(2, 7, "right", SPEC, skin, calibration=False)
    left = myohand.simulate_study(2, 7, "left", SPEC, skin, calibration=False)
    return [g for g, _ in right], [g for g, _ in left]


def _to_world(sim, myo: Myo, t: int) -> np.ndarray:
    """The trial's markers at frame t in MyoHand's world (via the true palm, which myo sets)."""
    palm = sim.palm_rotation[t].T @ (sim.trial.positions_m[t] - sim.palm_origin_m[t]).T
    o, r = myo.palm()
    return (r @ palm).T + o


def _marker(sim, label: str) -> int:
    return sim.trial.labels.index(label)


# ------------------------------------------------------------------ truth = MyoHand's anchors
def test_truth_lengths_are_distances_of_myohand_anchors(nominal, clean_study):
    grasp, _ = clean_study
    truth = grasp.truth
    for t in (0, 60, 120):
        nominal.at(grasp.joint_names, grasp.q[t])
        o, r = nominal.palm()
        world = _to_world(grasp, nominal, t)
        for d in DIGITS:
            a = [nominal.anchor(j) for j in FLEX[d]]
            tip = world[_marker(grasp, digit_markers(d)[3])]
            expected = [np.linalg.norm(a[1] - a[0]), np.linalg.norm(a[2] - a[1]),
                        np.linalg.norm(tip - a[2])]  # fmt: skip
            np.testing.assert_allclose(truth.digit(d).lengths_m, expected, atol=1e-9, err_msg=d)
            np.testing.assert_allclose(truth.digit(d).base_in_palm_m, r.T @ (a[0] - o), atol=1e-9)
            np.testing.assert_allclose(
                grasp.centres_in_palm_m[t, DIGITS.index(d)],
                np.stack([*(r.T @ (x - o) for x in a), r.T @ (tip - o)]),
                atol=1e-9,
            )


def test_scaled_subject_scales_myohand_bones(nominal):
    """A sampled subject's links are MyoHand's times the overall and the bone's own factor."""
    subject = myohand.sample_subject(np.random.default_rng(3), "S", "right")
    scaled = Myo(myohand.subject_model(subject))
    nominal.at([], [])
    scaled.at([], [])
    assert abs(subject.scale - 1.0) > 0.01
    for d in DIGITS:
        for k in (0, 1):  # link k runs inside bone k + 1 of the chain
            j0, j1 = FLEX[d][k], FLEX[d][k + 1]
            base = np.linalg.norm(nominal.anchor(j1) - nominal.anchor(j0))
            got = np.linalg.norm(scaled.anchor(j1) - scaled.anchor(j0))
            factor = subject.scale * subject.bone_scale[BONES[d][k + 1]]
            np.testing.assert_allclose(got, base * factor, rtol=1e-9, err_msg=f"{d} {k}")


def test_joint_angles_stay_in_myohand_ranges(nominal, clean_study, right_left):
    m = nominal.model
    for sim in (*clean_study, *right_left[0]):
        for c, name in enumerate(sim.joint_names):
            lo, hi = m.jnt_range[m.joint(name).id]
            assert np.all(sim.q[:, c] >= lo - 1e-12) and np.all(sim.q[:, c] <= hi + 1e-12), name
        moved = np.ptp(sim.q, axis=0)
        assert moved.max() > 0.3  # the digits do move


# ------------------------------------------------------------------ markers on the skin
def test_markers_at_rest_lie_their_lift_above_the_bones(nominal, clean_study):
    """At rest (frame 0 of the calibration) each marker is ``lift_m`` from the nearest bone
    vertex, that vertex is the stated surface point, and the markers sit dorsally."""
    _, cal = clean_study
    arrays = cal.truth_arrays()
    nominal.at(cal.joint_names, cal.q[0])
    np.testing.assert_allclose(cal.q[0], arrays["rest_q"], atol=0)
    o, r = nominal.palm()
    world = _to_world(cal, nominal, 0)
    verts = nominal.vertices()
    for i, label in enumerate(arrays["marker_labels"]):
        m = world[_marker(cal, label)]
        dist = np.linalg.norm(verts - m, axis=1)
        lift = arrays["marker_lift_m"][i]
        assert 0.002 < lift < 0.02, label
        np.testing.assert_allclose(dist.min(), lift, atol=1e-9, err_msg=label)
        b = nominal.model.body(str(arrays["marker_body"][i])).id
        surface = (
            nominal.data.xpos[b]
            + nominal.data.xmat[b].reshape(3, 3) @ (arrays["marker_surface_in_body_m"][i])
        )
        np.testing.assert_allclose(surface, verts[np.argmin(dist)], atol=1e-9, err_msg=label)
        if not label.startswith("THUMB"):
            assert (r.T @ (m - surface))[2] > 0.6 * lift, f"{label} is not on the back"
        depth = arrays["marker_depth_m"][i]
        if label == WRIST_MARKER:
            assert 0.015 <= depth <= 0.025
            np.testing.assert_allclose(np.linalg.norm(m - o), depth, atol=1e-9)
            np.testing.assert_allclose(cal.truth.wrist_depth_m, depth, atol=1e-12)


def test_marker_depths_are_distances_to_the_anchors(nominal, clean_study):
    _, cal = clean_study
    nominal.at(cal.joint_names, cal.q[0])
    world = _to_world(cal, nominal, 0)
    for d in DIGITS:
        for k, label in enumerate(digit_markers(d)[:3]):
            depth = np.linalg.norm(world[_marker(cal, label)] - nominal.anchor(FLEX[d][k]))
            np.testing.assert_allclose(cal.truth.digit(d).marker_depths_m[k], depth, atol=1e-9)
            assert 0.004 < depth < 0.016, label


def test_without_artefacts_a_marker_turns_by_half_its_joint(nominal, clean_study):
    """In the calibration only one joint of each marker moves (the MCP: its flexion); its
    marker turns about that joint's MyoHand axis, through its anchor, by half the angle."""
    _, cal = clean_study
    names = list(cal.joint_names)
    nominal.at(names, cal.q[0])
    world0 = _to_world(cal, nominal, 0)
    rest = {}
    for d in DIGITS:
        for k in range(3):
            b = nominal.model.body(BONES[d][k]).id
            rest[d, k] = (nominal.data.xmat[b].reshape(3, 3).copy(), nominal.anchor(FLEX[d][k]))
    checked = 0
    for t in range(0, cal.q.shape[0], 7):
        nominal.at(names, cal.q[t])
        world = _to_world(cal, nominal, t)
        for d in DIGITS:
            for k, label in enumerate(digit_markers(d)[:3]):
                if d == "thumb" and k == 0:
                    continue  # the CMC's two joints move together
                joint = FLEX[d][k]
                angle = cal.q[t, names.index(joint)] - cal.q[0, names.index(joint)]
                b = nominal.model.body(BONES[d][k]).id  # the proximal bone
                rp0, a0 = rest[d, k]
                rp = nominal.data.xmat[b].reshape(3, 3)
                a = nominal.anchor(joint)
                on_parent = rp @ rp0.T @ (world0[_marker(cal, label)] - a0)  # w = 0
                u = nominal.axis(joint)
                half = _rotate(on_parent, u, 0.5 * angle)
                np.testing.assert_allclose(
                    world[_marker(cal, label)] - a, half, atol=1e-9, err_msg=f"{label} t={t}"
                )
                checked += abs(angle) > 0.3
    assert checked > 20  # the joints did bend


def _rotate(v: np.ndarray, axis: np.ndarray, angle: float) -> np.ndarray:
    """Rodrigues' rotation of v about the unit axis."""
    axis = axis / np.linalg.norm(axis)
    c, s = np.cos(angle), np.sin(angle)
    return v * c + np.cross(axis, v) * s + axis * (axis @ v) * (1 - c)


def test_artefacts_change_the_markers_but_not_the_truth():
    clean = myohand.simulate_study(1, 5, "right", SPEC, NONE, calibration=False)[0][0]
    noisy = myohand.simulate_study(1, 5, "right", SPEC, SkinArtefacts(), calibration=False)[0][0]
    assert clean.truth.digits == noisy.truth.digits
    np.testing.assert_array_equal(clean.q, noisy.q)
    weights = noisy.truth_arrays()["marker_blend_weight"]
    skinned = weights[weights < 1]
    assert np.all(clean.truth_arrays()["marker_blend_weight"][weights < 1] == 0.5)
    assert skinned.std() > 0.02 and np.all((skinned > 0.2) & (skinned < 0.8))
    diff = np.nanmax(np.linalg.norm(noisy.trial.positions_m - clean.trial.positions_m, axis=-1))
    assert diff > 0.001
    assert np.isnan(noisy.trial.positions_m).any() and not np.isnan(clean.trial.positions_m).any()


# ------------------------------------------------------------------ sides, seeds, files
def test_left_is_the_mirror_image_of_right(right_left):
    mirror = np.diag([1.0, -1.0, 1.0])
    for right, left in zip(*right_left):
        assert left.trial.side == "left" and right.trial.side == "right"
        assert left.trial.labels == right.trial.labels
        assert left.truth == right.truth.mirrored()
        palm_r, palm_l = (
            np.einsum(
                "tji,tmj->tmi", s.palm_rotation, s.trial.positions_m - s.palm_origin_m[:, None]
            )
            for s in (right, left)
        )
        np.testing.assert_allclose(palm_l, palm_r @ mirror, atol=1e-12)
        np.testing.assert_allclose(left.centres_in_palm_m, right.centres_in_palm_m @ mirror)
        np.testing.assert_allclose(left.ball_centre_in_palm_m, right.ball_centre_in_palm_m @ mirror)


def test_same_seed_same_files(tmp_path):
    def write(folder: Path, seed: int) -> list[bytes]:
        study = myohand.simulate_study(1, seed, "right", SPEC, SkinArtefacts(), calibration=True)
        paths = []
        for sim, name in ((study[0][0], "S01.trc"), (study[0][1], "S01_cal.trc")):
            paths += synth.write_simulated(sim, folder / name)
        return [p.read_bytes() for p in paths]

    a, b, c = write(tmp_path / "a", 11), write(tmp_path / "b", 11), write(tmp_path / "c", 12)
    assert a == b
    assert a[0] != c[0]


def test_truth_files_hold_the_marker_placement(tmp_path, clean_study):
    grasp, _ = clean_study
    synth.write_simulated(grasp, tmp_path / "N01.trc")
    truth, arrays = synth.load_truth(tmp_path / "N01.trc")
    assert truth == grasp.oracle_hand()  # the whole true hand, marker model included
    assert str(arrays["simulator"]) == "myohand"
    assert list(arrays["joint_names"]) == list(grasp.joint_names)
    np.testing.assert_array_equal(arrays["q"], grasp.q)
    labels = list(arrays["marker_labels"])
    assert sorted(labels) == sorted(REQUIRED_MARKERS)
    assert str(arrays["marker_joints"][labels.index("INDEX_MCP")]).split(",") == [
        "mcp2_flexion_r",
        "mcp2_abduction_r",
    ]
    assert str(arrays["marker_body"][labels.index("RING_TIP")]) == "distph4_r"
    assert arrays["marker_offset_in_body_m"].shape == (21, 3)


def test_cli_synth_myohand(tmp_path, capsys):
    out = tmp_path / "m"
    rc = main(["synth", "--simulator", "myohand", "--out", str(out), "--subjects", "1",
               "--duration-s", "2", "--side", "left", "--calibration"])  # fmt: skip
    assert rc == 0
    names = sorted(p.name for p in out.iterdir())
    assert names == ["S01.trc", "S01.truth.json", "S01.truth.npz", "S01_cal.trc",
                     "S01_cal.truth.json", "S01_cal.truth.npz"]  # fmt: skip
    truth, arrays = synth.load_truth(out / "S01.trc")
    assert truth.side == "left" and str(arrays["simulator"]) == "myohand"
    assert main(["synth", "--simulator", "myohand", "--out", str(out), "--subjects", "1"]) == 2
    assert "exists" in capsys.readouterr().err


# ------------------------------------------------------------------ the fitter can use it
def test_trial_validates_and_fits(right_left):
    sim = right_left[1][0]  # a left hand with artefacts and gaps
    validate_trial(sim.trial)
    result = fit_trial(sim.trial, options=FitOptions(method="esm", restarts=0, max_iterations=15))
    assert result.params.side == "left"
    for d in DIGITS:
        assert np.all(np.isfinite(result.params.digit(d).lengths_m))


def test_independent_of_the_fitter():
    """The simulator imports nothing from the fitter's geometry (no bisector, no skin model)."""
    tree = ast.parse(inspect.getsource(myohand))
    imported = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            imported.add(node.module or "")
        elif isinstance(node, ast.Import):
            imported.update(a.name for a in node.names)
    assert not {m for m in imported if m.split(".")[-1] in ("landmarks", "fit")}
    used = {n.id for n in ast.walk(tree) if isinstance(n, ast.Name)}
    assert not used & {"joint_normals", "joint_tangents", "back_normal", "centres_from_markers"}
    assert dataclasses.is_dataclass(myohand.MyoHandTrial)


def test_bad_requests_are_one_sentence():
    from handmodel.errors import HandModelError

    with pytest.raises(HandModelError, match="at least one subject"):
        myohand.simulate_study(0)
    with pytest.raises(HandModelError, match="side"):
        myohand.simulate_study(1, side="both")
    with pytest.raises(HandModelError, match="scale factors"):
        dataclasses.replace(myohand.MyoHandSubject.nominal(), scale=3.0)


# ------------------------------------------------------------------ the motions (mutation tests)
ABDUCTION = {f: f"mcp{k}_abduction_r" for k, f in enumerate(FINGERS, start=2)}


def test_the_grasp_synergy_stays_inside_myohands_joint_ranges(nominal):
    """From natural extension (the rest posture) to full grip (rest + synergy) every joint the
    motions drive lies strictly inside its range in myo-sim's MyoHand, so the clip to the
    ranges never shapes a grasp or a calibration (both run between the two)."""
    rest, synergy = myohand.model._motion_tables()
    m = nominal.model
    driven = {j for d in DIGITS for j in FLEX[d]} | set(ABDUCTION.values())
    assert set(rest) == set(synergy) and driven <= set(rest)
    for j in rest:
        lo, hi = m.jnt_range[m.joint(j).id]
        for q in (rest[j], rest[j] + synergy[j]):
            assert lo < q < hi, (j, q, (lo, hi))


def test_calibration_flexes_each_joint_level_alone():
    """The calibration trial: each joint level (MCP and thumb CMC, then PIP and MP, then DIP and
    IP) flexes and extends alone. Where a joint is furthest from the first frame (the rest
    posture) it has moved by over 0.3 rad and every joint of the other levels is at rest; the
    fingers' MCP abduction never moves."""
    subject = myohand.MyoHandSubject.nominal("N01")
    sim = myohand.simulate_calibration(subject, np.random.default_rng(2), 30.0, 0.8, NONE)
    names = list(sim.joint_names)
    q, rest = sim.q, sim.q[0]
    for level in range(3):
        others = [names.index(FLEX[d][k]) for d in DIGITS for k in range(3) if k != level]
        for d in DIGITS:
            c = names.index(FLEX[d][level])
            t = int(np.argmax(np.abs(q[:, c] - rest[c])))
            assert abs(q[t, c] - rest[c]) > 0.3, (d, level)
            np.testing.assert_array_equal(q[t, others], rest[others], err_msg=f"{d} {level}")
    abd = [names.index(j) for j in ABDUCTION.values()]
    np.testing.assert_array_equal(q[:, abd], np.broadcast_to(rest[abd], (len(q), len(abd))))
    np.testing.assert_array_equal(q[-1], rest)  # back at rest at the end


def test_a_left_subjects_trials_are_left_and_carry_the_subject():
    """A left subject's trials are marked left (the fitter and the files take the side from the
    trial), carry the left truth and the subject itself (the oracle is built from it)."""
    left = myohand.MyoHandSubject.nominal("L01", side="left")
    rng = np.random.default_rng(0)
    for sim in (
        myohand.simulate_calibration(left, rng, 30.0, 0.3, NONE),
        myohand.simulate_motion(left, {"pm3_flexion_r": np.zeros(3)}, rng, skin=NONE),
    ):
        assert sim.trial.side == "left" and sim.truth.side == "left"
        assert sim.subject_info == left and sim.trial.subject == "L01"


def test_the_truth_carries_the_subjects_wrist_marker_depth(nominal):
    """The WRIST marker lies the subject's depth (17 mm here, not the default) from MyoHand's
    wrist joint centre (its flexion anchor, from MuJoCo here), and the truth says so."""
    subject = dataclasses.replace(myohand.MyoHandSubject.nominal("N01"), wrist_depth_m=0.017)
    sim = myohand.simulate_motion(subject, {"pm3_flexion_r": np.zeros(2)},
                                  np.random.default_rng(0), skin=NONE)  # fmt: skip
    nominal.at(sim.joint_names, sim.q[0])
    world = _to_world(sim, nominal, 0)
    depth = np.linalg.norm(world[_marker(sim, WRIST_MARKER)] - nominal.anchor("flexion_r"))
    assert depth == pytest.approx(0.017, abs=1e-9)
    assert sim.truth.wrist_depth_m == pytest.approx(depth, abs=1e-12)


def test_a_wrist_marker_on_the_bones_is_refused_in_one_sentence():
    from handmodel.errors import HandModelError

    subject = dataclasses.replace(myohand.MyoHandSubject.nominal("N07"), wrist_depth_m=0.006)
    with pytest.raises(HandModelError) as exc:
        myohand.simulate_motion(subject, {"pm3_flexion_r": np.zeros(2)}, np.random.default_rng(0))
    assert_one_line(exc, "N07", "WRIST marker", "6.0 mm", "within 2 mm of the bones")


def test_without_skin_artefacts_no_marker_slides():
    """A sampled subject has its own skin sliding and blend weights; without artefacts
    (SkinArtefacts.none) every joint marker slides not at all and turns by half its joint."""
    subject = myohand.sample_subject(np.random.default_rng(5), "S05")
    assert max(abs(v) for v in subject.excursion_m_per_rad.values()) > 1e-4
    assert max(abs(v - 0.5) for v in subject.blend_weight.values()) > 0.01
    sim = myohand.simulate_motion(subject, {"pm3_flexion_r": np.zeros(2)},
                                  np.random.default_rng(0), skin=NONE)  # fmt: skip
    joint_markers = [p for p in sim.placements if p.joints]
    assert len(joint_markers) == 15
    assert all(p.excursion_m_per_rad == 0.0 and p.blend_weight == 0.5 for p in joint_markers)


def test_truth_files_hold_the_subjects_myohand_bodies(nominal, tmp_path):
    """The truth file records the subject's MyoHand bodies (names, positions, orientations in
    their parents): for the unscaled nominal subject those of myo-sim's own MyoHand."""
    subject = myohand.MyoHandSubject.nominal("N01")
    sim = myohand.simulate_motion(subject, {"pm3_flexion_r": np.zeros(3)},
                                  np.random.default_rng(0), skin=NONE)  # fmt: skip
    synth.write_simulated(sim, tmp_path / "N01.trc")
    _, arrays = synth.load_truth(tmp_path / "N01.trc")
    names = [str(n) for n in arrays["model_body_names"]]
    assert {b for bones in BONES.values() for b in bones} <= set(names)
    m = nominal.model
    for k, name in enumerate(names):
        np.testing.assert_allclose(arrays["model_body_pos_m"][k], m.body(name).pos, atol=1e-12)
        np.testing.assert_allclose(arrays["model_body_quat"][k], m.body(name).quat, atol=1e-12)


def test_the_oracle_of_a_trial_without_its_subject_is_one_sentence(clean_study):
    from handmodel.errors import HandModelError

    grasp, _ = clean_study
    for bare in (dataclasses.replace(grasp, subject_info=None),
                 dataclasses.replace(grasp, placements=())):  # fmt: skip
        for build in (myohand.oracle_parameters, myohand.true_joint_angles):
            with pytest.raises(HandModelError) as exc:
                build(bare)
            assert_one_line(exc, "MyoHand oracle", "MyoHand trial", "subject")


# ------------------------------------------------------------------ placement details
def test_a_body_without_a_bone_mesh_is_named():
    """Protects ``body_vertices``'s refusal (a sampled survivor of ``make mutation`` dropped
    its message): a body with only a capsule is named, with what it lacks."""
    from handmodel.errors import HandModelError

    model = mujoco.MjModel.from_xml_string(
        '<mujoco><worldbody><body name="stub_r"><geom type="capsule" size="0.01 0.02"/>'
        "</body></worldbody></mujoco>"
    )
    with pytest.raises(HandModelError) as exc:
        myohand.body_vertices(model, "stub_r")
    assert_one_line(exc, "MyoHand's stub_r has no bone mesh")


def test_only_the_joint_markers_carry_the_skin_compression():
    """Protects the compression of the placements (a sampled survivor of ``make mutation``
    gave it to the rigid markers too): with the default artefacts (compression 0.04 per
    radian) the 15 markers over joints carry it, WRIST and the fingertip markers, rigid on
    their bone, carry none, in the placements and in the truth file's arrays."""
    skin = SkinArtefacts()
    assert skin.compression == 0.04
    sim = myohand.simulate_motion(myohand.MyoHandSubject.nominal("N01"),
                                  {"pm3_flexion_r": np.zeros(2)}, np.random.default_rng(0),
                                  skin=skin)  # fmt: skip
    rigid = {WRIST_MARKER, *(digit_markers(d)[3] for d in DIGITS)}
    arrays = sim.truth_arrays()
    for p, c in zip(sim.placements, arrays["marker_compression_per_rad"]):
        assert (not p.joints) == (p.label in rigid), p.label
        assert p.compression == c == (0.0 if p.label in rigid else 0.04), p.label


def test_a_refused_wrist_depth_is_shown_in_millimetres():
    """Protects the WRIST refusal's number (a sampled survivor of ``make mutation`` scaled it
    by 1001): a depth of 6.048 mm is shown to a tenth of a millimetre, 6.0 mm."""
    from handmodel.errors import HandModelError

    subject = dataclasses.replace(myohand.MyoHandSubject.nominal("N07"), wrist_depth_m=0.006048)
    with pytest.raises(HandModelError) as exc:
        myohand.simulate_motion(subject, {"pm3_flexion_r": np.zeros(2)}, np.random.default_rng(0))
    assert_one_line(exc, "N07: a WRIST marker 6.0 mm from the wrist joint centre")


def test_joint_markers_lift_perpendicular_to_their_flexion_axis(nominal, clean_study):
    """Protects the lift directions of the joint markers (a sampled survivor of ``make
    mutation`` took the thumb's IP axis for its CMC marker): at rest each marker over a joint
    is lifted perpendicular to that joint's MyoHand flexion axis and to the bone that follows
    it (anchor to next anchor); the thumb's CMC marker perpendicular to the thumb's MCP
    flexion axis (the CMC's saddle axes lie off the thumb's flexion plane), computed here
    with MuJoCo."""
    _, cal = clean_study
    arrays = cal.truth_arrays()
    labels = list(arrays["marker_labels"])
    nominal.at(cal.joint_names, cal.q[0])
    mp, ip = nominal.axis("mp_flexion_r"), nominal.axis("ip_flexion_r")
    assert abs(mp @ ip) < 0.99  # the thumb's MCP and IP axes are not parallel
    for d in DIGITS:
        for k, label in enumerate(digit_markers(d)[:3]):
            i = labels.index(label)
            b = nominal.model.body(str(arrays["marker_body"][i])).id
            lift = nominal.data.xmat[b].reshape(3, 3) @ arrays["marker_lift_in_body"][i]
            axis = nominal.axis(FLEX[d][1] if (d, k) == ("thumb", 0) else FLEX[d][k])
            assert abs(lift @ axis) < 1e-9, label
            if k < 2:
                bone = nominal.anchor(FLEX[d][k + 1]) - nominal.anchor(FLEX[d][k])
                assert abs(lift @ bone) < 1e-9 * np.linalg.norm(bone), label


@pytest.mark.parametrize("seed", [1, 2])
def test_every_myohand_digit_can_reach_the_ball(seed):
    """Protects ``myohand.trials._ball_centre`` (a sampled survivor of ``make mutation`` shortened
    its steps, so that the search stopped short): along its synergy path every digit's
    fingertip marker comes at least 0.9 mm inside the contact sphere (the search aims 1 mm
    inside), the path computed here with MuJoCo, at finer steps, in the palm frame of the
    anchors."""
    spec = GraspSpec()
    radius = spec.ball_diameter_m / 2 + spec.pad_offset_m
    hand = myohand.trials._Hand.build(
        myohand.sample_subject(np.random.default_rng(seed), "S"), NONE
    )
    coarse = myohand.trials._synergy_qpos(hand, myohand.trials._PATH_S)
    ball = myohand.trials._ball_centre(hand, radius, myohand.trials._tips_in_palm(hand, coarse))
    myo = Myo(hand.model)
    tips = {p.label: p for p in hand.placements}
    closest = dict.fromkeys(DIGITS, np.inf)
    for q in myohand.trials._synergy_qpos(hand, np.linspace(0.0, 1.0, 1201)):
        myo.data.qpos[:] = q
        mujoco.mj_kinematics(myo.model, myo.data)
        o, r = myo.palm()
        for d in DIGITS:
            p = tips[digit_markers(d)[3]]
            b = myo.model.body(p.body).id
            world = myo.data.xpos[b] + myo.data.xmat[b].reshape(3, 3) @ p.offset_in_body_m
            closest[d] = min(closest[d], float(np.linalg.norm(r.T @ (world - o) - ball)))
    for d in DIGITS:
        assert closest[d] < radius - 0.0009, d


def test_sampled_skin_sliding_has_the_stated_mean_and_spread():
    """A MyoHand subject's skin sliding per joint marker is drawn around our simulator's
    stated mean (2.5 mm/rad) with its SD: the mean over 8 subjects' 120 joint markers is
    within 4 standard errors of it, and the spread near the stated SD."""
    rng = np.random.default_rng(0)
    subjects = [myohand.sample_subject(rng, f"S{k}") for k in range(8)]
    values = np.array([v for s in subjects for v in s.excursion_m_per_rad.values()])
    assert values.size == 8 * 15
    mean, sd = SkinArtefacts.sliding_m_per_rad, SkinArtefacts.sliding_sd_m_per_rad
    assert abs(values.mean() - mean) < 4 * sd / np.sqrt(values.size)
    assert 0.6 * sd < values.std() < 1.4 * sd


def test_skin_slides_along_the_distal_bone():
    """Each joint marker's sliding direction is a unit vector in its bone's frame, square to
    its lift, and (MCP, PIP; thumb CMC, MP) along the line from its joint's anchor to the
    next one, computed here from MuJoCo."""
    subject = myohand.MyoHandSubject.nominal()
    model = myohand.subject_model(subject)
    data = mujoco.MjData(model)
    data.qpos[:] = myohand.rest_qpos(model)
    mujoco.mj_kinematics(model, data)
    placements = {p.label: p for p in myohand.place_markers(model, subject, SkinArtefacts())}
    firsts = {"thumb": ("cmc_flexion_r", "mp_flexion_r", "ip_flexion_r"),
              **{f: (f"mcp{k}_flexion_r", f"pm{k}_flexion_r", f"md{k}_flexion_r")
                 for k, f in enumerate(FINGERS, start=2)}}  # fmt: skip
    for d, joints in firsts.items():
        anchors = [data.xanchor[model.joint(j).id] for j in joints]
        for k, label in enumerate(digit_markers(d)[:3]):
            p = placements[label]
            slide = data.xmat[model.body(p.body).id].reshape(3, 3) @ np.asarray(p.slide_in_body)
            lift = data.xmat[model.body(p.body).id].reshape(3, 3) @ np.asarray(p.lift_in_body)
            assert abs(np.linalg.norm(slide) - 1.0) < 1e-9, label
            assert abs(slide @ lift) < 0.2, label  # lift: marker off the surface, near dorsal
            if k < 2:
                bone = anchors[k + 1] - anchors[k]
                assert slide @ bone / np.linalg.norm(bone) > 0.999, label
