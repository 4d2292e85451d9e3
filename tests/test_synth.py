"""Tests of handmodel.simulate.synth: the simulated markers obey their stated geometry, seeds, the
CLI."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from handmodel.apps.cli import main
from handmodel.errors import HandModelError
from handmodel.hand import anthropometry as anth
from handmodel.hand.kinematics import digit_fk
from handmodel.hand.model import HandModel
from handmodel.hand.parameters import HandParameters
from handmodel.names import DIGIT_JOINTS, DIGITS, JOINT_NAMES, WRIST_MARKER, digit_markers
from handmodel.simulate import synth
from handmodel.simulate.synth import GraspSpec, SkinArtefacts
from handmodel.trials.formats import load_trial

SPEC = GraspSpec(duration_s=3.0)
NONE = SkinArtefacts.none()
NOISE_ONLY = dataclasses.replace(NONE, noise_m=0.0003)
GAPS_ONLY = dataclasses.replace(NONE, gaps=True)


def _cohort(side: str = "right", skin: SkinArtefacts = NONE, n: int = 2, seed: int = 0):
    return synth.simulate_cohort(n, seed, side, SPEC, skin)


@pytest.fixture(scope="module")
def clean() -> list[synth.SimulatedTrial]:
    """Two right-hand subjects without any skin artefact."""
    return _cohort()


@pytest.fixture(scope="module")
def clean_left() -> list[synth.SimulatedTrial]:
    """The same two subjects (same seed) as left hands."""
    return _cohort("left")


def _in_palm(sim: synth.SimulatedTrial) -> np.ndarray:
    """Every marker in the true palm frame (T, M, 3), computed here with numpy."""
    d = sim.trial.positions_m - sim.palm_origin_m[:, None, :]
    return np.einsum("tji,tmj->tmi", sim.palm_rotation, d)


def _q_by_name(sim: synth.SimulatedTrial, names) -> np.ndarray:
    cols = [sim.joint_names.index(n) for n in names]
    return sim.q[:, cols]


# ------------------------------------------------------------------ geometry without artefacts
def test_palm_rotation_is_a_rotation(clean):
    for sim in clean:
        R = sim.palm_rotation
        np.testing.assert_allclose(
            R @ np.swapaxes(R, 1, 2), np.broadcast_to(np.eye(3), R.shape), atol=1e-12
        )
        np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)


@pytest.mark.parametrize("which", ["clean", "clean_left"])
def test_markers_sit_at_their_depths(which, request):
    for sim in request.getfixturevalue(which):
        palm = _in_palm(sim)
        for k, d in enumerate(DIGITS):
            for j, label in enumerate(digit_markers(d)[:3]):
                dist = np.linalg.norm(
                    palm[:, sim.trial.index(label)] - sim.centres_in_palm_m[:, k, j], axis=-1
                )
                np.testing.assert_allclose(
                    dist, sim.truth.digit(d).marker_depths_m[j], atol=1e-9, err_msg=label
                )
            tip = palm[:, sim.trial.index(digit_markers(d)[3])]
            np.testing.assert_allclose(tip, sim.centres_in_palm_m[:, k, 3], atol=1e-9)
        wrist = np.linalg.norm(palm[:, sim.trial.index(WRIST_MARKER)], axis=-1)
        np.testing.assert_allclose(wrist, sim.truth.wrist_depth_m, atol=1e-9)


def test_markers_lie_on_the_joint_bisectors(clean):
    """Each digit is a planar chain; its markers lie in that plane, dorsal, on the bisectors."""
    for sim in clean:
        palm = _in_palm(sim)
        for k, d in enumerate(DIGITS):
            c = sim.centres_in_palm_m[:, k]
            qd = np.stack([sim.q[:, sim.joint_names.index(j)] for j in DIGIT_JOINTS[d]], 1)
            bones = digit_fk(d, sim.truth.digit(d), qd, sim.truth.mirror_sign)[1][..., :, 0]
            u = np.diff(c, axis=1)
            u /= np.linalg.norm(u, axis=-1, keepdims=True)
            normal = np.cross(u[:, 0], u[:, 1])
            normal /= np.linalg.norm(normal, axis=-1, keepdims=True)
            np.testing.assert_allclose(np.einsum("ti,ti->t", normal, u[:, 2]), 0.0, atol=1e-9)
            for j, label in enumerate(digit_markers(d)[:3]):
                off = palm[:, sim.trial.index(label)] - c[:, j]
                np.testing.assert_allclose(
                    np.einsum("ti,ti->t", off, normal),
                    0.0,
                    atol=1e-9,
                    err_msg=f"{label} is out of the digit's plane",
                )
                if j > 0:  # the bisector makes equal angles with both segments (the distal
                    # one is the bone, below the line to the nail marker: from the true FK)
                    distal = bones[:, j] if j == 2 else u[:, j]
                    np.testing.assert_allclose(
                        np.einsum("ti,ti->t", off, u[:, j - 1]),
                        -np.einsum("ti,ti->t", off, distal),
                        atol=1e-9,
                        err_msg=label,
                    )
            if d != "thumb":  # a finger's markers are on the back of the hand
                off = palm[:, sim.trial.index(digit_markers(d)[1])] - c[:, 1]
                assert (off[:, 2] > 0).all(), f"{d}: the marker is not on the back of the hand"


def test_fingertips_touch_the_ball_at_the_grip(clean, clean_left):
    for sim in clean + clean_left:
        assert sim.grip_frames.size > 0
        radius = SPEC.ball_diameter_m / 2 + SPEC.pad_offset_m
        tips = sim.centres_in_palm_m[sim.grip_frames, :, 3]
        dist = np.linalg.norm(tips - sim.ball_centre_in_palm_m, axis=-1)
        np.testing.assert_allclose(dist, radius, atol=1e-6)
        # and the hand starts open, the tips far outside the contact sphere
        first = np.linalg.norm(sim.centres_in_palm_m[0, :, 3] - sim.ball_centre_in_palm_m, axis=-1)
        assert (first > radius + 0.003).all()


@pytest.mark.parametrize("side", ["right", "left"])
def test_true_angles_within_joint_limits(side):
    for sim in _cohort(side, SkinArtefacts(), n=4, seed=7):
        assert sorted(sim.joint_names) == sorted(JOINT_NAMES)
        for i, name in enumerate(sim.joint_names):
            lo, hi = anth.JOINT_LIMITS_RAD[name]
            assert lo <= sim.q[:, i].min() and sim.q[:, i].max() <= hi, name
        assert np.ptp(_q_by_name(sim, ["index_pip_flex"])) > 0.3  # the hand does grasp


def test_true_centres_match_pinocchio(clean, clean_left):
    for sim in clean + clean_left:
        model = HandModel.from_parameters(sim.truth)
        tips = model.fingertips(_q_by_name(sim, model.joint_names))
        np.testing.assert_allclose(tips, sim.centres_in_palm_m[:, :, 3], atol=1e-9)
        for t in (0, sim.trial.n_frames // 2):
            origins = model.joint_origins_in_palm(_q_by_name(sim, model.joint_names)[t])
            for k, d in enumerate(DIGITS):
                base = "thumb_cmc_flex" if d == "thumb" else f"{d}_mcp_abd"
                second = "thumb_mcp_flex" if d == "thumb" else f"{d}_pip_flex"
                third = "thumb_ip_flex" if d == "thumb" else f"{d}_dip_flex"
                for j, joint in enumerate((base, second, third)):
                    np.testing.assert_allclose(
                        origins[joint], sim.centres_in_palm_m[t, k, j], atol=1e-9, err_msg=joint
                    )


def test_left_hand_is_the_mirror_image(clean, clean_left):
    for right, left in zip(clean, clean_left):
        assert left.truth.side == "left" and left.trial.side == "left"
        assert left.truth == right.truth.mirrored()
        np.testing.assert_array_equal(left.q, right.q)
        mirror = np.array([1.0, -1.0, 1.0])
        np.testing.assert_allclose(_in_palm(left), _in_palm(right) * mirror, atol=1e-12)
        np.testing.assert_allclose(
            left.centres_in_palm_m, right.centres_in_palm_m * mirror, atol=1e-12
        )
        np.testing.assert_allclose(
            left.ball_centre_in_palm_m, right.ball_centre_in_palm_m * mirror, atol=1e-12
        )


def test_subjects_vary_and_stay_plausible():
    sims = _cohort(n=6, seed=11)
    lengths = np.array([s.truth.hand_length_m for s in sims])
    assert len(set(lengths)) == 6
    assert ((lengths > 0.15) & (lengths < 0.22)).all()
    for s in sims:
        assert s.truth.source == "synth" and s.truth.side == "right"
        buch = HandParameters.from_buchholz(s.truth.hand_length_m, s.truth.hand_breadth_m)
        for d in DIGITS:
            ratio = np.array(s.truth.digit(d).lengths_m) / np.array(buch.digit(d).lengths_m)
            assert ((ratio > 0.8) & (ratio < 1.2)).all(), (s.truth.subject, d, ratio)
    assert [s.truth.subject for s in sims] == [f"S{i:02d}" for i in range(1, 7)]


# ------------------------------------------------------------------ artefacts
def test_noise_has_the_stated_sd(clean):
    noisy = _cohort(skin=NOISE_ONLY)
    res = np.concatenate(
        [(n.trial.positions_m - c.trial.positions_m).ravel() for n, c in zip(noisy, clean)]
    )
    assert np.isfinite(res).all()
    assert abs(res.std() - 0.0003) < 0.1 * 0.0003, res.std()
    assert abs(res.mean()) < 0.00003
    for n, c in zip(noisy, clean):  # noise only on the markers, never on the truth
        np.testing.assert_array_equal(n.q, c.q)
        np.testing.assert_array_equal(n.centres_in_palm_m, c.centres_in_palm_m)


def test_gaps_are_nan_runs_only_with_gaps_on(clean):
    gappy = _cohort(skin=GAPS_ONLY)
    no_gaps = _cohort(skin=dataclasses.replace(SkinArtefacts(), gaps=False))
    assert all(np.isfinite(s.trial.positions_m).all() for s in clean + no_gaps)
    for g, c in zip(gappy, clean):
        pos = g.trial.positions_m
        nan = np.isnan(pos)
        assert nan.any()
        np.testing.assert_array_equal(nan.any(axis=2), nan.all(axis=2))  # whole samples
        np.testing.assert_array_equal(pos[~nan], c.trial.positions_m[~nan])
        for m, label in enumerate(g.trial.labels):
            gap = nan[:, m, 0].astype(int)
            if not gap.any():
                continue
            edges = np.diff(np.concatenate([[0], gap, [0]]))
            runs = np.nonzero(edges == -1)[0] - np.nonzero(edges == 1)[0]
            assert runs.min() >= 5, (label, runs)
            assert gap.mean() < 0.5, label


def test_same_seed_same_cohort_other_seed_other_cohort():
    a, b, c = (_cohort(skin=SkinArtefacts(), seed=s) for s in (5, 5, 6))
    for x, y in zip(a, b):
        assert x.truth == y.truth
        np.testing.assert_array_equal(x.trial.positions_m, y.trial.positions_m)
    assert all(x.truth != z.truth for x, z in zip(a, c))


def test_no_artefacts_is_every_artefact_off():
    """Protects ``SkinArtefacts.none`` (a sampled survivor of ``make mutation`` made its gaps
    None): no noise, no sliding, no compression and no gaps, the booleans booleans, equal to
    the artefacts spelled out field by field."""
    none = SkinArtefacts.none()
    assert none == SkinArtefacts(noise_m=0.0, sliding_m_per_rad=0.0, sliding_sd_m_per_rad=0.0,
                                 compression=0.0, gaps=False, shaft_sliding_m_per_rad=0.0,
                                 shaft_sliding_sd_m_per_rad=0.0)  # fmt: skip
    assert none.gaps is False


def test_artefacts_are_validated():
    with pytest.raises(HandModelError, match="noise_m"):
        SkinArtefacts(noise_m=-1.0)
    with pytest.raises(HandModelError):
        GraspSpec(duration_s=0.0)
    with pytest.raises(HandModelError):
        synth.simulate_cohort(0)


# ------------------------------------------------------------------ files and the CLI
def _synth(out: Path, *extra: str) -> int:
    return main(["synth", "--out", str(out), "--subjects", "2", "--duration-s", "2", *extra])


def test_cli_same_seed_gives_identical_files(tmp_path, capsys):
    assert _synth(tmp_path / "a", "--seed", "0") == 0
    printed = capsys.readouterr().out.split()
    assert _synth(tmp_path / "b", "--seed", "0") == 0
    assert _synth(tmp_path / "c", "--seed", "1") == 0
    names = sorted(p.name for p in (tmp_path / "a").iterdir())
    assert names == [f"S0{i}.{ext}" for i in (1, 2) for ext in ("trc", "truth.json", "truth.npz")]
    assert sorted(Path(p).name for p in printed) == names
    for name in names:
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes(), name
    for name in ("S01.truth.json", "S02.truth.json", "S01.trc"):
        assert (tmp_path / "a" / name).read_bytes() != (tmp_path / "c" / name).read_bytes(), name
    ta, _ = synth.load_truth(tmp_path / "a" / "S01.trc")
    tc, _ = synth.load_truth(tmp_path / "c" / "S01.trc")
    assert ta.hand_length_m != tc.hand_length_m


def test_cli_files_hold_the_simulation(tmp_path):
    """The TRC and the truth files hold what simulate_cohort produces with the CLI defaults."""
    assert _synth(tmp_path, "--seed", "3") == 0
    spec = GraspSpec(duration_s=2.0)
    sims = synth.simulate_cohort(2, 3, "right", spec, SkinArtefacts(noise_m=0.3 / 1000.0))
    for sim in sims:
        path = tmp_path / f"{sim.truth.subject}.trc"
        trial = load_trial(path)
        assert trial.labels == sim.trial.labels and trial.rate_hz == 60.0
        np.testing.assert_array_equal(np.isnan(trial.positions_m), np.isnan(sim.trial.positions_m))
        np.testing.assert_allclose(trial.positions_m, sim.trial.positions_m, atol=1e-8)
        truth, arrays = synth.load_truth(path)
        assert truth == sim.oracle_hand()  # the whole true hand, marker model included
        keys = ("q", "centres_in_palm_m", "palm_rotation", "palm_origin_m")
        for key in (*keys, "ball_centre_in_palm_m", "grip_frames"):  # every truth array
            np.testing.assert_array_equal(arrays[key], getattr(sim, key), err_msg=key)
        assert tuple(arrays["joint_names"]) == sim.joint_names


def test_cli_placement_scatter_moves_the_joint_markers_along_their_digits(tmp_path, capsys):
    """``--placement-sd-mm``: each subject's joint markers sit off the point over their
    joints by draws of that SD along the digit (in the truth's marker model, the offsets'
    x), the same subject otherwise; 0 is the default's files; MyoHand is refused."""
    assert _synth(tmp_path / "a", "--seed", "3") == 0
    assert _synth(tmp_path / "b", "--seed", "3", "--placement-sd-mm", "0") == 0
    assert _synth(tmp_path / "c", "--seed", "3", "--placement-sd-mm", "1.5") == 0
    for name in ("S01.trc", "S01.truth.json"):
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes()
    plain, _ = synth.load_truth(tmp_path / "a" / "S01.trc")
    placed, _ = synth.load_truth(tmp_path / "c" / "S01.trc")
    assert placed.digits == plain.digits  # the same hand
    along = np.array([[placed.markers[lab].offset_m[0] - plain.markers[lab].offset_m[0]
                       for lab in digit_markers(d)[:3]] for d in DIGITS])  # fmt: skip
    assert 0.0007 < np.sqrt(np.mean(along**2)) < 0.0025, along  # 15 draws of SD 1.5 mm
    across = [placed.markers[lab].offset_m[1:] == plain.markers[lab].offset_m[1:]
              for d in DIGITS for lab in digit_markers(d)]  # fmt: skip
    assert all(across)
    capsys.readouterr()
    assert _synth(tmp_path / "d", "--simulator", "myohand", "--placement-sd-mm", "1") == 2
    assert "--placement-sd-mm" in capsys.readouterr().err
    assert not (tmp_path / "d").exists() or not any((tmp_path / "d").iterdir())


def test_cli_five_subjects(tmp_path, capsys):
    assert main(["synth", "--out", str(tmp_path), "--subjects", "5", "--seed", "2"]) == 0
    out = capsys.readouterr().out.split()
    assert len(out) == 15 and all(Path(p).exists() for p in out)
    assert load_trial(tmp_path / "S05.trc").n_frames == 360


def test_cli_c3d_reads_back(tmp_path):
    assert _synth(tmp_path / "c3d", "--format", "c3d", "--seed", "4") == 0
    assert _synth(tmp_path / "trc", "--seed", "4") == 0
    for sid in ("S01", "S02"):
        c3d = load_trial(tmp_path / "c3d" / f"{sid}.c3d")
        trc = load_trial(tmp_path / "trc" / f"{sid}.trc")
        assert c3d.labels == trc.labels and c3d.rate_hz == trc.rate_hz
        assert c3d.side == "right"
        np.testing.assert_array_equal(np.isnan(c3d.positions_m), np.isnan(trc.positions_m))
        np.testing.assert_allclose(c3d.positions_m, trc.positions_m, atol=1e-6)
        assert (
            synth.load_truth(tmp_path / "c3d" / f"{sid}.c3d")[0]
            == synth.load_truth(tmp_path / "trc" / f"{sid}.trc")[0]
        )


def test_cli_refuses_to_overwrite(tmp_path, capsys):
    assert _synth(tmp_path) == 0
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    capsys.readouterr()
    assert _synth(tmp_path, "--seed", "9") == 2
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1, err
    assert str(tmp_path / "S01.trc") in err and "--force" in err and "Traceback" not in err
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == before
    assert _synth(tmp_path, "--seed", "9", "--force") == 0
    assert (tmp_path / "S01.truth.json").read_bytes() != before["S01.truth.json"]


# ------------------------------------------------------------------ the marker model, one hinge
@pytest.mark.parametrize(("k", "c"), [(0.0, 0.0), (0.003, 0.0), (0.0, 0.05)])
def test_one_hinge_marker_in_closed_form(k, c):
    """Protects synth's marker model on one joint, one artefact at a time: a finger flexed by
    f about the palm's y at the MCP has its marker at depth d (1 - c (f - f0)) along
    (sin f/2, 0, cos f/2) and slid k (f - f0) along (cos f/2, 0, -sin f/2) (hand-derived)."""
    p = HandParameters.from_buchholz(0.19, 0.085).index
    p = dataclasses.replace(p, base_in_palm_m=(0.08, 0.0, 0.0))
    f = np.linspace(-0.3, 1.4, 9)
    q = np.stack([np.zeros_like(f), f, np.zeros_like(f), np.zeros_like(f)], axis=1)
    centres, frames = digit_fk("index", p, q)
    depths, f0 = np.array([0.01, 0.009, 0.008]), np.array([0.08, 0.0, 0.0])
    m = synth.joint_markers(centres, frames, depths, f0, np.full(3, k), c)[:, 0]
    h = f / 2
    depth = 0.01 * (1 - c * (f - 0.08))
    slide = k * (f - 0.08)
    want = (
        np.array([0.08, 0.0, 0.0])
        + depth[:, None] * np.stack([np.sin(h), 0 * h, np.cos(h)], axis=1)
        + slide[:, None] * np.stack([np.cos(h), 0 * h, -np.sin(h)], axis=1)
    )
    np.testing.assert_allclose(m, want, atol=1e-12)
    flexion = synth.joint_frames(frames)[2]
    np.testing.assert_allclose(flexion, np.stack([f, 0 * f, 0 * f], axis=1), atol=1e-12)


@pytest.mark.parametrize("seed", [0, 1, 4])
def test_every_digit_can_reach_the_ball(seed):
    """Protects ``synth.ball_centre`` (its closest approach, a survivor of ``make mutation``):
    along its grasp path every digit's fingertip comes at least 0.9 mm inside the contact
    sphere (the placement aims 1 mm inside), computed here along a finer path."""
    spec = GraspSpec()
    radius = spec.ball_diameter_m / 2 + spec.pad_offset_m
    truth = synth.sample_subject(np.random.default_rng(seed), "S", ("right", "left")[seed % 2])
    ball = synth.ball_centre(truth, radius)
    s = np.linspace(0.0, 1.0, 2001)[:, None]
    for d in DIGITS:
        q = np.array(synth._EXTENSION[d]) + s * np.array(synth._SYNERGY[d])
        tips = digit_fk(d, truth.digit(d), q, truth.mirror_sign)[0][:, -1]
        assert np.linalg.norm(tips - ball, axis=1).min() < radius - 0.0009, d


def test_same_seed_same_calibration_trials():
    """Protects the seeding of the calibration trials (``simulate_study``, a survivor of
    ``make mutation``): the same seed gives the same calibration markers, another seed others."""
    spec = GraspSpec(duration_s=0.5)
    a, b, c = (synth.simulate_study(1, s, "right", spec)[0][1] for s in (4, 4, 5))
    np.testing.assert_array_equal(a.trial.positions_m, b.trial.positions_m)
    assert a.trial.positions_m.shape == c.trial.positions_m.shape
    assert not np.array_equal(a.trial.positions_m, c.trial.positions_m, equal_nan=True)


def test_only_index_and_little_mcps_share_their_height():
    """Protects ``synth.sample_subject``'s MCP heights (a survivor of ``make mutation``): the
    index and little MCPs share z (the palm frame's definition), the middle's is 0, and the
    ring's is its own (about -2 mm), in every subject."""
    for seed in range(8):
        p = synth.sample_subject(np.random.default_rng(seed), "S")
        z = {d: p.digit(d).base_in_palm_m[2] for d in DIGITS}
        assert z["index"] == z["little"] and z["middle"] == 0.0
        assert z["ring"] != z["index"] and -0.006 < z["ring"] < 0.002


@pytest.mark.parametrize("side", ["right", "left"])
def test_contact_scale_is_the_first_touch_of_the_contact_sphere(side):
    """Protects ``synth._contact_scale`` (sampled survivors of ``make mutation``: its bisection
    and its answer for a tip already inside): along each digit's grasp path the fingertip is
    outside the contact sphere before the returned scale and on it there, to a nanometre
    (forward kinematics here); a sphere around the open hand's fingertip is touched at 0."""
    spec = GraspSpec()
    radius = spec.ball_diameter_m / 2 + spec.pad_offset_m
    truth = synth.sample_subject(np.random.default_rng(2), "S", side)
    ball = synth.ball_centre(truth, radius)
    s = truth.mirror_sign

    def tip(d, scale):
        q = np.array(synth._EXTENSION[d]) + np.multiply.outer(scale, synth._SYNERGY[d])
        return digit_fk(d, truth.digit(d), q, s)[0][..., -1, :]

    for d in DIGITS:
        found = synth._contact_scale(d, truth.digit(d), s, ball, radius)
        assert 0.0 < found < 1.0, d
        assert np.linalg.norm(tip(d, found) - ball) == pytest.approx(radius, abs=1e-9), d
        before = np.linspace(0.0, found, 500, endpoint=False)
        assert (np.linalg.norm(tip(d, before) - ball, axis=-1) > radius).all(), d
        open_tip = tip(d, 0.0)
        assert synth._contact_scale(d, truth.digit(d), s, open_tip + 0.001, 0.01) == 0.0, d
        # a sphere out of reach: the scale of the closest approach (to the 1/400 grid)
        far = tip(d, 0.6) + np.array([0.0, 0.0, 0.03])
        fine = np.linspace(0.0, 1.0, 4001)
        best = fine[np.argmin(np.linalg.norm(tip(d, fine) - far, axis=-1))]
        assert np.linalg.norm(tip(d, fine) - far, axis=-1).min() > 0.005
        got = synth._contact_scale(d, truth.digit(d), s, far, 0.005)
        assert got == pytest.approx(best, abs=1 / 400), d


def test_every_joint_of_a_digit_has_its_own_onset_within_a_tenth_of_a_second():
    """Protects the grasp's per-joint onsets (method.md: "every joint with its own onset
    (within 0.1 s)"; a sampled survivor of ``make mutation`` moved all joints in lockstep):
    each joint's synergy profile (its angle's way from extension over the synergy) starts to
    close at its own time, the joints of a digit within 0.2 s of each other."""
    sim = _cohort(n=1, seed=3)[0]
    t = np.arange(sim.trial.n_frames) / sim.trial.rate_hz
    for d in DIGITS:
        ext, syn = np.array(synth._EXTENSION[d]), np.array(synth._SYNERGY[d])
        moving = syn != 0
        prof = (_q_by_name(sim, DIGIT_JOINTS[d])[:, moving] - ext[moving]) / syn[moving]
        prof = prof / prof.max(axis=0)
        onset = np.array([t[np.argmax(p > 0.05)] for p in prof.T])
        assert np.abs(prof - prof[:, :1]).max() > 0.05, d  # not one profile
        assert 0 < onset.max() - onset.min() <= 0.2 + 2 / sim.trial.rate_hz, (d, onset)


@pytest.mark.parametrize("side", ["right", "left"])
def test_sampled_joint_positions_vary_by_a_few_percent_around_buchholz(side):
    """Protects ``sample_subject``'s joint positions (method.md: "joint positions by 3-8 %"; a
    sampled survivor doubled the index and little MCPs' offsets): every digit's base joint
    lies within 25 % of the Buchholz hand of the subject's length and breadth, along x and
    (but for the middle finger, on the palm's x axis) along y."""
    for seed in range(12):
        truth = synth.sample_subject(np.random.default_rng(seed), "S", side)
        buch = HandParameters.from_buchholz(truth.hand_length_m, truth.hand_breadth_m, side)
        for d in DIGITS:
            got, want = truth.digit(d).base_in_palm_m, buch.digit(d).base_in_palm_m
            axes = (0,) if d == "middle" else (0, 1)
            ratio = np.array([got[i] / want[i] for i in axes])
            assert ((ratio > 0.75) & (ratio < 1.25)).all(), (seed, d, ratio)


def test_each_joint_level_of_a_calibration_moves_alone():
    """Protects ``simulate_calibration``'s order (its docstring: "each joint level flexes and
    extends alone", MCPs, then PIPs, then DIPs; a sampled survivor of ``make mutation`` let
    the onsets wander by a whole level): while one level of a digit is more than half-way
    through its bend, the digit's other levels are at extension, and the levels peak in order."""
    for seed in range(4):
        truth = synth.sample_subject(np.random.default_rng(seed), "S")
        sim = synth.simulate_calibration(truth, np.random.default_rng(seed + 10), skin=NONE)
        for d in DIGITS:
            # one moving joint per level: thumb CMC (its rotation), MCP, IP; finger MCP, PIP, DIP
            levels = (2, 3, 5) if d == "thumb" else (1, 2, 3)
            ext = np.array(synth._EXTENSION[d])[list(levels)]
            bend = np.abs(_q_by_name(sim, DIGIT_JOINTS[d])[:, list(levels)] - ext)
            bend = bend / bend.max(axis=0)
            for k in range(3):
                others = np.delete(bend, k, axis=1)[bend[:, k] > 0.5]
                assert others.size and np.all(others < 1e-12), (seed, d, k)
            assert list(np.argsort(np.argmax(bend, axis=0))) == [0, 1, 2], (seed, d)


def test_sampled_subjects_follow_the_papers_population():
    """Protects ``sample_subject``'s population (method.md: hand length N(186, 8.2) mm clipped
    at 2.5 SD, breadth 0.455 x length with 3 % SD; a sampled survivor of ``make mutation``
    widened the breadth's SD): 400 seeded subjects have those means and SDs, within their
    sampling error, and no length beyond the clip."""
    rng = np.random.default_rng(0)
    subjects = [synth.sample_subject(rng, "S") for _ in range(400)]
    length = np.array([s.hand_length_m for s in subjects])
    ratio = np.array([s.hand_breadth_m for s in subjects]) / length
    assert abs(length.mean() - 0.186) < 3 * 0.0082 / np.sqrt(400)
    assert 0.85 * 0.0082 < length.std(ddof=1) < 1.05 * 0.0082  # 0.96 SD after the clip
    assert np.all(np.abs(length - 0.186) <= 2.5 * 0.0082 + 1e-12)
    assert abs(ratio.mean() - 0.455) < 3 * 0.455 * 0.03 / np.sqrt(400)
    assert 0.85 * 0.03 < ratio.std(ddof=1) / 0.455 < 1.05 * 0.03


def test_a_joints_proximal_side_lies_in_its_hinge_plane():
    """Protects ``synth.joint_frames``'s projection (a sampled survivor of ``make mutation``
    added the axis component instead of removing it): with the thumb's MCP abducted the
    metacarpal is not perpendicular to the MCP's flexion axis, and every proximal side
    returned is a unit vector perpendicular to its joint's axis, in the plane of the
    metacarpal and that axis."""
    truth = synth.sample_subject(np.random.default_rng(1), "S")
    rng = np.random.default_rng(2)
    n = len(DIGIT_JOINTS["thumb"])
    q = rng.uniform(-0.3, 0.6, (20, n))
    q[:, DIGIT_JOINTS["thumb"].index("thumb_mcp_abd")] = 0.4
    frames = digit_fk("thumb", truth.thumb, q, 1)[1]
    axes, proximal, _ = synth.joint_frames(frames)
    meta = frames[..., 0, :, 0]  # the metacarpal's direction: the MCP's proximal segment
    assert np.abs(np.sum(meta * axes[..., 1, :], axis=-1)).min() > 0.05  # not a no-op here
    np.testing.assert_allclose(np.linalg.norm(proximal, axis=-1), 1.0, atol=1e-12)
    np.testing.assert_allclose(np.sum(proximal * axes, axis=-1), 0.0, atol=1e-12)
    # the MCP's proximal side: the metacarpal with its axis component removed
    want = meta - np.sum(meta * axes[..., 1, :], axis=-1, keepdims=True) * axes[..., 1, :]
    want /= np.linalg.norm(want, axis=-1, keepdims=True)
    np.testing.assert_allclose(proximal[..., 1, :], want, atol=1e-12)


def test_a_side_other_than_right_or_left_is_refused_not_taken_for_left():
    """``sample_subject`` mirrors every side but "right": "RIGHT" gave a left hand."""
    from handmodel.errors import ParameterError
    from handmodel.simulate.synth import sample_subject, simulate_cohort

    for bad in ("RIGHT", "Left", "r", ""):
        with pytest.raises(ParameterError, match="side: must be 'right' or 'left'"):
            sample_subject(np.random.default_rng(0), "S01", bad)
    with pytest.raises(ParameterError, match="'RIGHT'"):
        simulate_cohort(1, seed=1, side="RIGHT")
    assert simulate_cohort(1, seed=1, spec=GraspSpec(duration_s=1.0))[0].truth.side == "right"
