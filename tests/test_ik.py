"""Tests of handmodel.motion.ik: exact recovery, robustness, bounds, simulators, output formats."""

from __future__ import annotations

import dataclasses
import io

import numpy as np
import pytest
from helpers import assert_one_line

from handmodel.apps.cli import main
from handmodel.evaluation.accuracy import oracle_markers
from handmodel.hand import anthropometry as anth
from handmodel.hand.markermodel import MarkerKinematics, MarkerModel
from handmodel.hand.model import HandModel
from handmodel.motion.ik import IKOptions, solve
from handmodel.motion.motionfile import mot_text, write_ik
from handmodel.names import DIGIT_JOINTS, DIGITS, digit_markers
from handmodel.simulate import synth
from handmodel.simulate.synth import GraspSpec, SkinArtefacts

SPEC = GraspSpec(duration_s=2.0)


def _true_q(sim, names):
    return sim.q[:, [sim.joint_names.index(n) for n in names]]


@pytest.fixture(scope="module", params=["right", "left"])
def clean(request):
    sim = synth.simulate_cohort(1, 5, request.param, SPEC, SkinArtefacts.none())[0]
    return sim, solve(sim.trial, sim.truth)


@pytest.fixture(scope="module")
def noisy():
    sim = synth.simulate_cohort(1, 6, "right", SPEC)[0]
    return sim, solve(sim.trial, sim.truth, markers=oracle_markers(sim))


def test_artefact_free_recovers_angles_and_palm_pose(clean):
    sim, post = clean
    err = np.degrees(np.abs(post.q - _true_q(sim, post.joint_names)))
    assert err.max() <= 0.5, dict(zip(post.joint_names, err.max(axis=0)))
    assert err.max() < 1e-4  # in fact to the solver's tolerance
    np.testing.assert_allclose(post.palm_origin_m, sim.palm_origin_m, atol=1e-7)
    np.testing.assert_allclose(post.palm_rotation, sim.palm_rotation, atol=1e-6)
    assert post.converged.all() and np.nanmax(post.residuals_m) < 1e-6


def test_noisy_oracle_stays_near_the_truth(noisy):
    """With noise, sliding and gaps but the true marker model, the joint angles stay within a
    few degrees in most frames and every present marker has a residual."""
    sim, post = noisy
    err = np.degrees(np.abs(post.q - _true_q(sim, post.joint_names)))
    assert np.median(err) < 0.5
    measured = np.isfinite(sim.trial.positions_m).all(axis=-1)
    cols = [sim.trial.labels.index(lab) for lab in post.model_labels]
    assert np.array_equal(np.isfinite(post.residuals_m), measured[:, cols])  # gaps: NaN
    assert np.nanmedian(post.residuals_m) < 0.001


def test_a_wild_marker_barely_moves_the_others(noisy):
    """One marker replaced by a wild value in 5 % of frames changes no other marker's
    median residual by more than 0.2 mm."""
    sim, post = noisy
    rng = np.random.default_rng(0)
    pos = sim.trial.positions_m.copy()
    m = sim.trial.labels.index("INDEX_PIP")
    frames = rng.choice(sim.trial.n_frames, size=int(0.05 * sim.trial.n_frames), replace=False)
    pos[frames, m] += rng.normal(0.0, 0.05, (frames.size, 3))  # ~9 cm off
    wild = solve(sim.trial.with_positions(pos), sim.truth, markers=oracle_markers(sim))
    for k, lab in enumerate(post.model_labels):
        if lab == "INDEX_PIP":
            continue
        change = abs(np.nanmedian(wild.residuals_m[:, k]) - np.nanmedian(post.residuals_m[:, k]))
        assert change <= 0.0002, (lab, change)
    # and the wild marker's own residual shows it in those frames
    k = post.model_labels.index("INDEX_PIP")
    assert np.nanmin(wild.residuals_m[frames, k]) > 0.01


def test_joint_limits_are_bounds(clean):
    """Markers posed beyond a joint's limit: the IK holds that joint at the limit."""
    sim, _ = clean
    q = {d: _true_q(sim, DIGIT_JOINTS[d]) for d in DIGITS}
    _, hi = anth.JOINT_LIMITS_RAD["index_dip_flex"]
    q["index"] = q["index"].copy()
    q["index"][:, 3] = hi + 0.3
    kin = MarkerKinematics(sim.truth)
    labels, pos = kin.positions(q)
    lab = np.einsum("tij,tmj->tmi", sim.palm_rotation, pos) + sim.palm_origin_m[:, None]
    cols = [labels.index(x) for x in sim.trial.labels]
    trial = sim.trial.with_positions(lab[:, cols])
    post = solve(trial, sim.truth, options=IKOptions(loss="l2"))
    dip = post.q[:, post.joint_names.index("index_dip_flex")]
    assert np.all(dip <= hi + 1e-12) and np.allclose(dip, hi)
    assert post.clipped.get("index_dip_flex") == trial.n_frames
    # a constrained optimum: no worse than the true posture with the DIP put at its limit
    q["index"][:, 3] = hi
    _, clipped = kin.positions(q)
    clipped = np.einsum("tij,tmj->tmi", sim.palm_rotation, clipped) + sim.palm_origin_m[:, None]
    sq_clipped = np.sum((clipped - lab) ** 2, axis=(1, 2))
    sq_ik = np.nansum(post.residuals_m**2, axis=1)
    assert np.all(sq_ik <= sq_clipped * (1 + 1e-6)) and np.all(sq_clipped > 1e-8)


def test_coupling_ties_the_distal_joint(noisy):
    sim, _ = noisy
    opt = IKOptions(exclude=("INDEX_TIP",), coupling={"index": (0.05, 0.7)})
    post = solve(sim.trial, sim.truth, options=opt, markers=oracle_markers(sim))
    pip = post.q[:, post.joint_names.index("index_pip_flex")]
    dip = post.q[:, post.joint_names.index("index_dip_flex")]
    lo, hi = anth.JOINT_LIMITS_RAD["index_dip_flex"]
    np.testing.assert_allclose(dip, np.clip(0.05 + 0.7 * pip, lo, hi), atol=1e-12)
    # the left-out tip still has a residual: its prediction error
    assert np.isfinite(post.residual("INDEX_TIP")).any()


def test_ik_postures_agree_in_pinocchio_mujoco_and_yourdfpy(noisy, tmp_path):
    """The IK's angles posed in three simulators give the same marker frames (1e-6 m)."""
    mujoco = pytest.importorskip("mujoco")
    yourdfpy = pytest.importorskip("yourdfpy")
    from handmodel.export.mjcf import urdf_to_mjcf

    sim, post = noisy
    model = HandModel.from_parameters(sim.truth)
    frames = [f"marker_{lab}" for lab in post.model_labels]
    qs = post.q[:: max(1, len(post.q) // 15)]
    q_pin = qs[:, [post.joint_names.index(n) for n in model.joint_names]]
    ref = np.array([[model.frame_in_palm(q, f)[:3, 3] for f in frames] for q in q_pin])
    robot = yourdfpy.URDF.load(io.StringIO(model.urdf))
    for kind in ("urdf", "mjcf"):
        xml = model.urdf if kind == "urdf" else urdf_to_mjcf(model.urdf)
        mm = mujoco.MjModel.from_xml_string(xml)
        md = mujoco.MjData(mm)
        for t, q in enumerate(qs):
            for name, v in zip(post.joint_names, q):
                md.qpos[mm.joint(name).qposadr[0]] = v
            mujoco.mj_kinematics(mm, md)
            palm = md.body("palm")
            Rp, op = palm.xmat.reshape(3, 3), palm.xpos
            for k, f in enumerate(frames):
                x = md.site(f).xpos if kind == "mjcf" else md.body(f).xpos
                assert np.linalg.norm(Rp.T @ (x - op) - ref[t, k]) < 1e-6, (kind, f, t)
    for t, q in enumerate(qs):
        robot.update_cfg(dict(zip(post.joint_names, q)))
        for k, f in enumerate(frames):
            x = robot.get_transform(frame_to=f, frame_from="palm")[:3, 3]
            assert np.linalg.norm(x - ref[t, k]) < 1e-6, ("yourdfpy", f, t)
    # rigid markers (the tips): the URDF frames are the IK's exact marker positions
    tips = [post.model_labels.index(digit_markers(d)[3]) for d in DIGITS]
    step = max(1, len(post.q) // 15)
    np.testing.assert_allclose(ref[:, tips], post.model_markers_in_palm_m[::step][:, tips],
                               atol=1e-6)  # fmt: skip


def test_mot_is_read_by_an_independent_parser(noisy, tmp_path):
    pd = pytest.importorskip("pandas")
    sim, post = noisy
    path = write_ik(post, sim.trial.rate_hz, tmp_path / "S.mot")
    lines = path.read_text().splitlines()
    end = lines.index("endheader")
    header = dict(line.split("=", 1) for line in lines[1:end] if "=" in line)
    assert header["inDegrees"] == "yes" and int(header["nRows"]) == len(post.q)
    table = pd.read_csv(path, sep="\t", skiprows=end + 1)
    from scipy.spatial.transform import Rotation

    from handmodel.names import PALM_COORDINATES

    assert list(table.columns) == ["time", *post.joint_names, *PALM_COORDINATES]
    assert int(header["nColumns"]) == table.shape[1]
    # the palm pose in the lab: body-fixed X-Y-Z degrees, then the origin in metres
    rot = Rotation.from_euler("XYZ", table[list(PALM_COORDINATES[:3])].to_numpy(), degrees=True)
    np.testing.assert_allclose(rot.as_matrix(), post.palm_rotation, atol=1e-7)
    np.testing.assert_allclose(table[list(PALM_COORDINATES[3:])].to_numpy(), post.palm_origin_m,
                               atol=1e-8)  # fmt: skip
    np.testing.assert_allclose(table["time"], np.arange(len(post.q)) / sim.trial.rate_hz,
                               atol=1e-6)  # fmt: skip
    np.testing.assert_allclose(table[list(post.joint_names)].to_numpy(), np.degrees(post.q),
                               atol=1e-7)  # fmt: skip
    assert mot_text(post, sim.trial.rate_hz) == mot_text(post, sim.trial.rate_hz)
    # CSV and npz in SI units
    csv = pd.read_csv(write_ik(post, sim.trial.rate_hz, tmp_path / "S.csv"))
    np.testing.assert_allclose(csv["index_pip_flex_rad"], post.q[:, post.joint_names.index(
        "index_pip_flex")], atol=1e-9)  # fmt: skip
    with np.load(write_ik(post, sim.trial.rate_hz, tmp_path / "S.npz")) as z:
        np.testing.assert_array_equal(z["q_rad"], post.q)
        assert list(z["marker_labels"]) == list(post.model_labels)


def test_cli_ik(tmp_path, capsys):
    sim = synth.simulate_cohort(1, 8, "right", GraspSpec(duration_s=1.0))[0]
    trial = tmp_path / "S01.trc"
    synth.write_simulated(sim, trial)
    hand = tmp_path / "S01.params.json"
    sim.truth.save(hand)
    out = tmp_path / "S01.mot"
    assert main(["ik", str(trial), "--model", str(hand), "-o", str(out)]) == 0
    assert out.read_text().count("\n") == sim.trial.n_frames + 7
    capsys.readouterr()
    assert main(["ik", str(trial), "--model", str(hand), "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert str(out) in err and "--force" in err and err.count("\n") == 1
    assert main(["ik", str(trial), "--model", str(hand), "-o", str(tmp_path / "x.txt")]) == 2
    err = capsys.readouterr().err
    assert "x.txt" in err and ".mot" in err and err.count("\n") == 1
    assert not (tmp_path / "x.txt").exists()
    urdf = tmp_path / "S01.urdf"
    urdf.write_text(HandModel.from_parameters(sim.truth).urdf)
    out2 = tmp_path / "S01.npz"
    assert main(["ik", str(trial), "--model", str(urdf), "-o", str(out2)]) == 0
    with np.load(out2) as z:
        assert z["q_rad"].shape == (sim.trial.n_frames, 25)


def test_options_are_validated():
    from handmodel.errors import HandModelError

    with pytest.raises(HandModelError) as exc:
        IKOptions(loss="bisquare")
    assert_one_line(exc, "loss")


def test_chunks_of_whole_streams_give_the_same_solution(monkeypatch):
    """A long trial is solved in chunks of whole streams (bounded memory): one stream per
    chunk gives every frame the same solution as one chunk for the whole trial."""
    import handmodel.motion.ik

    sim = synth.simulate_cohort(1, 6, "right", GraspSpec(duration_s=1.5))[0]
    whole = solve(sim.trial, sim.truth)
    monkeypatch.setattr(handmodel.motion.ik, "IK_CHUNK_FRAMES", 1)  # chunk = one stream
    chunked = solve(sim.trial, sim.truth)
    assert sim.trial.n_frames > 64  # several frames per stream
    for name in ("q", "palm_rotation", "palm_origin_m", "residuals_m", "converged"):
        np.testing.assert_array_equal(getattr(chunked, name), getattr(whole, name), name)


def test_an_existing_ik_output_is_replaced_only_with_force(noisy, tmp_path):
    """Every output format: an existing file is refused (one sentence naming it and
    --force) and kept unchanged; with force it is replaced by the new result."""
    from handmodel.errors import OutputExistsError

    sim, post = noisy
    for suffix in (".mot", ".csv", ".npz"):
        path = tmp_path / f"S{suffix}"
        path.write_text("an earlier result\n")
        with pytest.raises(OutputExistsError) as exc:
            write_ik(post, sim.trial.rate_hz, path)
        assert_one_line(exc, str(path), "--force")
        assert path.read_text() == "an earlier result\n"
        assert write_ik(post, sim.trial.rate_hz, path, force=True) == path
        fresh = tmp_path / "fresh" / path.name  # the .mot header carries the file's stem
        write_ik(post, sim.trial.rate_hz, fresh)
        assert path.read_bytes() == fresh.read_bytes()


def test_the_mot_header_names_the_motion(noisy, tmp_path):
    """The .mot header's first line is the motion's name: the file's stem from write_ik, the
    given name from mot_text, and ``handmodel_ik`` (its documented default) without one."""
    sim, post = noisy
    rate = sim.trial.rate_hz
    assert mot_text(post, rate).splitlines()[0] == "handmodel_ik"
    assert mot_text(post, rate, "grasp 2").splitlines()[0] == "grasp 2"
    assert write_ik(post, rate, tmp_path / "S07.mot").read_text().splitlines()[0] == "S07"


def test_a_heavily_damped_step_turns_the_palm_down_the_gradient_in_the_lab_frame():
    """Levenberg-Marquardt's damping is lam times the Hessian's diagonal, the palm rotation's
    in the lab's coordinates: as lam grows the palm's rotation step (taken from the new
    palm rotation here) tends to -(R g) / (lam diag(R H R^T)) in the lab frame, a descent
    step; at lam = 1e6 the rest of the Hessian changes it by O(1 / lam) (measured 2e-6
    relative). Real keypoints (the caliscope frames of tests/data, BSD 2-Clause)."""
    import dataclasses
    from pathlib import Path

    from scipy.spatial.transform import Rotation

    import handmodel.motion.ik as ikm
    from handmodel.estimate.scaling import keypoint_hand
    from handmodel.motion.posture import closed_form_posture
    from handmodel.trials.formats import load_trial
    from handmodel.trials.markerset import builtin_markerset

    data = Path(__file__).parent / "data" / "caliscope_left_frames" / "xyz_frames_10_29_left.csv"
    trial = load_trial(data, markerset=builtin_markerset("mediapipe"), side="left", rate_hz=15.0)
    hand = keypoint_hand(trial, side="left", subject="fixture")
    full = np.nonzero(np.isfinite(trial.positions_m).all(axis=(1, 2)))[0]
    trial = dataclasses.replace(trial, positions_m=trial.positions_m[full])
    prob = ikm._Problem(trial, MarkerKinematics(hand), IKOptions())
    R, o, q0 = closed_form_posture(trial, hand)
    q = {d: prob.full_q(d, np.clip(v, prob.lo[d], prob.hi[d])) for d, v in q0.items()}
    idx = np.arange(trial.n_frames)
    P, jac = prob.palm_frame_markers(q, idx)
    r, _, w, _ = prob.cost_terms(P, R, o, idx)
    H, g = ikm._normal_equations(prob, P, jac, r, w)
    lam = 1e6
    _, R_new, _, _, _ = ikm._step(prob, q, R, o, idx, P, jac, r, w, np.full(len(idx), lam))
    turn = Rotation.from_matrix(np.einsum("tji,tjk->tik", R, R_new)).as_rotvec()  # palm frame
    turn_lab = np.einsum("tij,tj->ti", R, turn)
    g_lab = np.einsum("tij,tj->ti", R, g[:, 3:6])
    diag_lab = np.einsum("tij,tjk,tik->ti", R, H[:, 3:6, 3:6], R)
    limit = -g_lab / (lam * diag_lab)
    assert np.abs(turn_lab - limit).max() <= 1e-4 * np.abs(limit).max()
    assert np.all(np.einsum("ti,ti->t", g[:, 3:6], turn) < 0)


def test_solve_poses_the_marker_model_it_is_given(clean):
    """``markers=`` wins over the hand's own model: a hand carrying a wrong model (its index
    tip marker 4 mm off) but given the true one poses like the true hand (1e-6 rad), and
    given nothing it does not."""
    sim, post = clean
    true = MarkerModel.from_parameters(sim.truth)
    wrong = MarkerModel(tuple(
        dataclasses.replace(p, offset_m=tuple(np.add(p.offset_m, (0.0, 0.0, 0.004))))
        if p.label == "INDEX_TIP" else p for p in true.placements), true.back_normal)  # fmt: skip
    hand = sim.truth.replace(markers=wrong)
    given = solve(sim.trial, hand, markers=true)
    np.testing.assert_allclose(given.q, post.q, atol=1e-6)
    own = solve(sim.trial, hand)
    assert np.abs(own.q - post.q).max() > 0.01
