"""The calibration's spread segment (each base joint about its other axis) and the cluster
protocol's reference below the base joints' markers, checked against the simulators' truth."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from handmodel.estimate import clusterfit
from handmodel.estimate.markerfit import combine_trials
from handmodel.names import DIGITS, cluster_markers
from handmodel.simulate import studies, synth
from handmodel.simulate.synth import SkinArtefacts

CLEAN = dataclasses.replace(SkinArtefacts.none(), gaps=False)


def _second_axis_deg(trial) -> float:
    """The second principal SD (degrees) of the thumb metacarpal's rotation relative to the
    palm's cluster: how much it turns about a second axis."""
    palm = clusterfit._points(trial, clusterfit.PALM_LABELS)
    mc = clusterfit._points(trial, cluster_markers("thumb")[0])
    return float(clusterfit.rotation_sd_deg(palm, mc)[1])


@pytest.mark.parametrize("simulator", ["ours", "myohand"])
def test_spread_turns_the_thumb_cmc_about_a_second_axis(simulator):
    if simulator == "myohand":
        pytest.importorskip("mujoco")
    plain, spread = (studies.simulate_study(1, 3, "right", None, CLEAN, True, simulator, "cluster",
                                            s)[0] for s in (False, True))  # fmt: skip
    assert np.array_equal(plain[0].trial.marker("WRIST"), spread[0].trial.marker("WRIST"))
    assert spread[1].trial.n_frames - plain[1].trial.n_frames == round(1.2 * 60)
    before, after = _second_axis_deg(plain[1].trial), _second_axis_deg(spread[1].trial)
    assert before < 1.0 < 4.0 < after


def test_the_thumb_metacarpal_is_the_clusters_where_the_cmc_turns_about_two_axes():
    """Our simulator's CMC is one point. With the levels calibration its metacarpal turns about
    one axis, and with the default skin artefacts the clusters put it millimetres off even with
    the true depths as reference (the artefacts' systematic part over a small second angle):
    the fit keeps the marker fit's (links 2 and 3). With the spread segment's circumduction
    and 0.3 mm of marker noise the clusters take it (links 1-3), within 1 mm of its true
    length with the nominal depth below the CMC marker as reference."""
    noisy = dataclasses.replace(CLEAN, noise_m=3e-4)
    for spread, skin in ((False, SkinArtefacts()), (True, noisy)):
        grasp, cal = studies.simulate_study(2, 1, "right", None, skin, True, "ours", "cluster",
                                            spread)[1]  # fmt: skip
        trial = combine_trials([grasp.trial, cal.trial])
        frames = (grasp.trial.n_frames, cal.trial.n_frames)
        true = grasp.truth.digit("thumb").lengths_m[0]
        fit = clusterfit.cluster_fit(trial, 0.0015, frames)["thumb"]
        if spread:
            assert fit.links == (1, 2, 3)
            assert abs(fit.lengths_m[0] - true) < 1e-3
        else:
            depths = {d: grasp.truth.digit(d).marker_depths_m for d in DIGITS}
            below = clusterfit.cluster_fit(trial, 0.0015, frames, depths)["thumb"]
            assert fit.links == below.links == (2, 3)
            assert abs(below.lengths_m[0] - true) > 3e-3


def test_rotation_span_is_the_range_about_each_principal_axis():
    """A bone turning against a fixed one by +-25 degrees about z and 0-30 degrees about x
    (one after the other) spans about 50 and 30 degrees, also when frames that hold it still
    are four times as many (the axes' order, by variance, may change); the SD of the same
    motion is diluted by them."""
    from scipy.spatial.transform import Rotation

    t = np.linspace(0, 1, 400)
    angles = np.zeros((t.size * 2, 3))
    angles[: t.size, 2] = np.radians(25) * np.sin(2 * np.pi * t)
    angles[t.size :, 0] = np.radians(30) * np.sin(np.pi * t) ** 2
    rot = Rotation.from_rotvec(angles).as_matrix()
    shape = np.array([[0.0, 0.0, 0.0], [0.02, 0.0, 0.0], [0.0, 0.015, 0.005]])
    still = np.broadcast_to(shape, (rot.shape[0], 3, 3))
    moving = np.einsum("tij,kj->tki", rot, shape)
    span = clusterfit.rotation_span_deg(still, moving)
    assert 47 < span[0] < 51 and 27 < span[1] < 31 and span[2] < 1
    held = np.concatenate([moving, np.broadcast_to(shape, (3200, 3, 3))])
    still = np.broadcast_to(shape, held.shape)
    np.testing.assert_allclose(
        np.sort(clusterfit.rotation_span_deg(still, held)), np.sort(span), rtol=0.06, atol=0.1
    )
    diluted = np.sort(clusterfit.rotation_sd_deg(still, held))[1:]
    whole = np.sort(clusterfit.rotation_sd_deg(np.broadcast_to(shape, moving.shape), moving))[1:]
    assert np.all(diluted < 0.6 * whole)


def test_reference_centres_are_the_true_base_centres():
    """Below each base marker by its true depth is the simulated joint centre (within the
    back-of-hand normal's tilt from the palm's)."""
    sim = synth.simulate_study(1, 4, calibration=False, skin=CLEAN)[0][0]
    depths = {d: sim.truth.digit(d).marker_depths_m for d in DIGITS}
    below = clusterfit.reference_centres(sim.trial, depths, 1)
    for k, d in enumerate(DIGITS):
        true = np.einsum("tij,tj->ti", sim.palm_rotation, sim.centres_in_palm_m[:, k, 0])
        true += sim.palm_origin_m
        err = np.linalg.norm(below[d][:, 0] - true, axis=1)
        skin = np.linalg.norm(sim.trial.marker(f"{d.upper()}_{'CMC' if d == 'thumb' else 'MCP'}")
                              - true, axis=1)  # fmt: skip
        assert np.median(err) < 0.25 * np.median(skin), d


def test_synth_calibration_spread(tmp_path, capsys):
    """``--calibration spread`` writes the calibration with its fourth segment (one more
    1.2 s at 60 Hz); an unknown calibration is one error line and no output folder."""
    from handmodel.apps.cli import main
    from handmodel.trials.formats import load_trial

    for kind in ("levels", "spread"):
        assert main(["synth", "--subjects", "1", "--out", str(tmp_path / kind), "--calibration",
                     kind]) == 0  # fmt: skip
    frames = [load_trial(tmp_path / k / "S01_cal.trc").n_frames for k in ("levels", "spread")]
    assert frames[1] - frames[0] == 72
    capsys.readouterr()
    with pytest.raises(SystemExit) as exit_:
        main(["synth", "--subjects", "1", "--out", str(tmp_path / "o"), "--calibration", "circle"])
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert "spread" in err and "Traceback" not in err
    assert not (tmp_path / "o").exists()


def test_with_the_spread_segment_the_fit_takes_the_clusters_thumb_metacarpal_and_its_interval():
    """Default artefacts, grasp + calibration with the spread segment: the fitted thumb's
    metacarpal is the clusters' (the same CMC reference below its marker), its interval rests
    on the frames, drift and the reference alone (no thumb-base prior), and the fit says so."""
    from handmodel.estimate.fit import fit_trial
    from handmodel.estimate.result import FitOptions

    grasp, cal = studies.simulate_study(1, 8, "right", None, None, True, "ours", "cluster",
                                        True)[0]  # fmt: skip
    r = fit_trial([grasp.trial, cal.trial], options=FitOptions(bootstrap=50))
    note = next(w for w in r.warnings if w.startswith("cluster protocol"))
    assert "the thumb's metacarpal the clusters'" in note
    trial = combine_trials([grasp.trial, cal.trial])
    fit = clusterfit.cluster_fit(trial, 0.0015, (grasp.trial.n_frames, cal.trial.n_frames))
    thumb = r.params.digit("thumb")
    np.testing.assert_allclose(thumb.lengths_m, fit["thumb"].lengths_m, atol=1e-9)
    for source, sd in thumb.links_sd_by_source_m.items():
        if source not in ("frames", "drift", "reference"):
            assert sd[1] == 0.0, source  # the thumb base's prior among them
    assert thumb.links_sd_by_source_m["frames"][1] > 0
    assert r.clusters.digits["thumb"].links == (1, 2, 3)
