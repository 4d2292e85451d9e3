"""Tests of the keypoint fit: joint-centre points from simulated hands of known geometry."""

from __future__ import annotations

import json

import numpy as np
import pytest

from handmodel.apps.cli import main
from handmodel.errors import FitError
from handmodel.estimate.fit import fit_trial
from handmodel.estimate.keypointfit import huber_location
from handmodel.estimate.result import FitOptions
from handmodel.hand.kinematics import rpy_matrix
from handmodel.names import DIGITS, digit_markers
from handmodel.simulate import synth
from handmodel.trials.formats import write_trial

SPEC = synth.GraspSpec(duration_s=4.0, rate_hz=30.0)


def _sim(side: str = "right", seed: int = 4) -> synth.SimulatedTrial:
    rng = np.random.default_rng(seed)
    truth = synth.sample_subject(rng, "K01", side)
    return synth.simulate_grasp(truth, rng, spec=SPEC, skin=synth.SkinArtefacts.none())


def _true_links(truth) -> np.ndarray:
    return np.array([truth.digit(d).links_m for d in DIGITS])


def _fitted_links(params) -> np.ndarray:
    return np.array([params.digit(d).links_m for d in DIGITS])


@pytest.mark.parametrize("side", ["right", "left"])
def test_rigid_bones_noise_free_give_their_lengths(side):
    sim = _sim(side)
    result = fit_trial(synth.keypoint_trial(sim), options=FitOptions(points="centres"))
    p = result.params
    assert result.method == "keypoints" and p.side == side
    # every link, the base joints' positions in the palm frame, to 0.01 mm
    np.testing.assert_allclose(_fitted_links(p), _true_links(sim.truth), atol=1e-5)
    for d in DIGITS:
        np.testing.assert_allclose(
            p.digit(d).base_in_palm_m, sim.truth.digit(d).base_in_palm_m, atol=1e-5
        )
        assert p.digit(d).marker_depths_m == (0.0, 0.0, 0.0)
    assert p.wrist_depth_m == 0.0


def test_thumb_rest_orientation_is_its_mean_metacarpal_frame():
    """The thumb's q = 0 frame is the mean of its true metacarpal frames over the trial."""
    sim = _sim()
    p = fit_trial(synth.keypoint_trial(sim), options=FitOptions(points="centres")).params
    c = sim.centres_in_palm_m[:, 0]  # the true thumb chain, palm frame
    x = c[:, 1] - c[:, 0]
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    r = rpy_matrix(p.thumb.rest_rpy_rad)
    # the fitted frame's x axis is the mean metacarpal direction (within a few degrees)
    mean_x = x.mean(axis=0) / np.linalg.norm(x.mean(axis=0))
    assert np.degrees(np.arccos(np.clip(r[:, 0] @ mean_x, -1, 1))) < 2.0
    # and its y axis is normal to the thumb's flexion plane in every frame (up to a few deg)
    normal = np.cross(c[:, 1] - c[:, 0], c[:, 2] - c[:, 1])
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    assert np.median(np.abs(normal @ r[:, 1])) > 0.95


def test_noise_and_outlier_frames_are_down_weighted():
    """1 mm keypoint noise, and in 15 % of the frames every fingertip thrown 12 mm away."""
    sim = _sim(seed=6)
    trial = synth.keypoint_trial(sim, noise_m=0.001, seed=1)
    pos = trial.positions_m.copy()
    rng = np.random.default_rng(2)
    bad = rng.choice(trial.n_frames, size=int(0.15 * trial.n_frames), replace=False)
    tips = [trial.index(digit_markers(d)[3]) for d in DIGITS]
    throw = rng.normal(size=(bad.size, 5, 3))
    pos[bad[:, None], tips] += 0.012 * throw / np.linalg.norm(throw, axis=-1, keepdims=True)
    pos[5:9, trial.index("RING_DIP")] = np.nan  # a gap: those ring frames are dropped
    trial = trial.with_positions(pos)
    result = fit_trial(trial, options=FitOptions(points="centres"))
    err = _fitted_links(result.params)[:, 1:] - _true_links(sim.truth)[:, 1:]
    plain = (
        np.nanmean(
            np.linalg.norm(np.diff(pos[:, 1:].reshape(-1, 5, 4, 3), axis=2), axis=-1), axis=0
        )
        - _true_links(sim.truth)[:, 1:]
    )
    # robust: well under the 1 mm point noise; on the distal links (the thrown tips) better
    # than the plain mean of the distances
    assert np.sqrt(np.mean(err**2)) < 0.25e-3
    assert np.sqrt(np.mean(err[:, 2] ** 2)) < 0.5 * np.sqrt(np.mean(plain[:, 2] ** 2))
    assert result.digits["ring"].n_frames <= trial.n_frames - 4


def test_huber_location_resists_outliers_and_ignores_nan():
    x = np.r_[np.full(90, 1.0), np.full(10, 100.0), np.nan][:, None]
    loc, scale = huber_location(x + np.linspace(-0.01, 0.01, 101)[:, None])
    assert abs(loc[0] - 1.0) < 0.1 and scale[0] < 0.05
    assert np.isnan(huber_location(np.full((5, 1), np.nan))[0][0])


def test_too_few_plausible_frames_is_one_clear_error():
    trial = synth.keypoint_trial(_sim())
    pos = trial.positions_m.copy()
    pos[5:, trial.index("INDEX_TIP")] = np.nan
    with pytest.raises(FitError, match="the index has only 5 frames"):
        fit_trial(trial.with_positions(pos), options=FitOptions(points="centres"))


def test_cli_fit_markerset_keypoints_writes_intervals(tmp_path, capsys):
    sim = _sim()
    path = write_trial(synth.keypoint_trial(sim, noise_m=0.0005, seed=3), tmp_path / "k.trc")
    out = tmp_path / "out"
    rc = main(["fit", str(path), "--markerset", "keypoints", "--out", str(out),
               "--subject", "K01", "--quiet", "--bootstrap", "100"])  # fmt: skip
    assert rc == 0
    printed = capsys.readouterr().out
    assert "method keypoints" in printed and "95% CI mm" in printed
    data = json.loads((out / "K01.params.json").read_text())
    for d in DIGITS:
        digit = data["digits"][d]
        assert digit["marker_depths_m"] == [0.0, 0.0, 0.0]
        assert digit["links_estimated_by"] == ["keypoints"] * 4
        ci = np.array(digit["links_ci95_m"])
        assert ci.shape == (4, 2) and np.all(ci[:, 0] < ci[:, 1])
        true = np.array(sim.truth.digit(d).links_m)
        assert np.all(np.abs(np.array(digit["lengths_m"]) - true[1:]) < 0.5e-3)
    assert sorted(p.name for p in out.iterdir()) == ["K01.params.json", "K01.urdf"]


def test_cli_repeated_trials_put_their_spread_in_the_json(tmp_path, capsys):
    """``fit --repeated-trials`` with two trials that disagree on the index's proximal
    phalanx by 3 mm: the JSON's "trials" SD of that link is about 3 mm / sqrt 2, and the
    table's legend names the source."""
    import dataclasses

    sim = _sim()
    index = sim.truth.index
    longer = sim.truth.replace(index=dataclasses.replace(
        index, lengths_m=(index.lengths_m[0] + 3e-3, *index.lengths_m[1:])
    ))  # fmt: skip
    other = synth.simulate_grasp(longer, np.random.default_rng(5), spec=SPEC,
                                 skin=synth.SkinArtefacts.none())  # fmt: skip
    paths = [write_trial(synth.keypoint_trial(s, noise_m=0.0005, seed=k), tmp_path / f"k{k}.trc")
             for k, s in enumerate((sim, other))]  # fmt: skip
    out = tmp_path / "out"
    rc = main(["fit", *map(str, paths), "--markerset", "keypoints", "--out", str(out), "--subject",
               "K01", "--quiet", "--bootstrap", "50", "--repeated-trials"])  # fmt: skip
    assert rc == 0
    assert "trials = spread between repeated trials" in capsys.readouterr().out
    data = json.loads((out / "K01.params.json").read_text())
    trials = data["digits"]["index"]["links_sd_by_source_m"]["trials"]
    assert 1.8e-3 < trials[1] < 2.5e-3
