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


def test_spread_and_the_reference_below_locate_the_thumb_cmc():
    """Our simulator's CMC is one point. With the spread segment, 0.3 mm of marker noise and
    the reference below the base markers (the true depths), the clusters' thumb metacarpal is
    within 1 mm of its true length; the skin marker as reference puts it millimetres long
    (the direction the noise leaves open has a part along the marker's depth)."""
    noisy = dataclasses.replace(CLEAN, noise_m=3e-4)
    grasp, cal = studies.simulate_study(2, 1, "right", None, noisy, True, "ours", "cluster",
                                        True)[1]  # fmt: skip
    trial = combine_trials([grasp.trial, cal.trial])
    frames = (grasp.trial.n_frames, cal.trial.n_frames)
    depths = {d: grasp.truth.digit(d).marker_depths_m for d in DIGITS}
    true = grasp.truth.digit("thumb").lengths_m[0]
    below = clusterfit.cluster_fit(trial, 0.0015, frames, depths)["thumb"].lengths_m[0]
    skin = clusterfit.cluster_fit(trial, 0.0015, frames)["thumb"].lengths_m[0]
    assert abs(below - true) < 1e-3
    assert skin - true > 3e-3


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
