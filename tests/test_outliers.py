"""Outlier frames (issue 14, item 3): one wild frame must not bend a hand, and is reported."""

from __future__ import annotations

import numpy as np
import pytest

from handmodel.estimate.fit import fit_trial
from handmodel.estimate.result import FitOptions
from handmodel.simulate.synth import GraspSpec, SkinArtefacts, simulate_study

SPEC = GraspSpec(duration_s=3.0)
FAST = FitOptions(method="esm", restarts=0)  # the screen is the same for every method


def fit(trial):
    return fit_trial(trial, options=FAST)


@pytest.fixture(scope="module")
def sims():
    grasp, cal = simulate_study(1, seed=1, spec=SPEC)[0]
    return grasp, cal


@pytest.fixture(scope="module")
def clean(sims):
    return fit(sims[0].trial)


def _lengths(result, digit="index"):
    return np.array(result.params.digit(digit).lengths_m)


def _corrupt(trial, label, frames, axis, value=None, shift=None):
    x = np.array(trial.positions_m)
    k = trial.labels.index(label)
    if value is not None and np.isnan(value):
        x[frames, k] = np.nan
    elif value is not None:
        x[frames, k, axis] = value
    else:
        x[frames, k, axis] += shift
    return trial.with_positions(x)


CASES = {
    # the issue's two examples, and a one-frame spike of a fingertip
    "cell-10000mm-frame-107": ("INDEX_DIP", [106], dict(axis=0, value=10.0)),
    "shift-100mm-3-frames": ("INDEX_DIP", [60, 61, 62], dict(axis=1, shift=0.1)),
    "spike-30mm-tip": ("INDEX_TIP", [150], dict(axis=2, shift=0.03)),
    "thumb-shift-60mm": ("THUMB_IP", [10, 11], dict(axis=0, shift=-0.06)),
}


ISSUE_EXAMPLES = ("cell-10000mm-frame-107", "shift-100mm-3-frames")


@pytest.mark.parametrize("case", list(CASES))
def test_a_wild_frame_is_dropped_and_reported(case, sims, clean):
    label, frames, how = CASES[case]
    trial = sims[0].trial
    result = fit(_corrupt(trial, label, frames, **how))
    digit = label.split("_")[0].lower()
    # an ideal detector: exactly the corrupted cells as gaps, and nothing else
    gaps = _corrupt(trial, label, frames, axis=slice(None), value=np.nan)
    np.testing.assert_allclose(_lengths(result, digit), _lengths(fit(gaps), digit),
                               atol=1e-9)  # fmt: skip
    if case in ISSUE_EXAMPLES:  # the issue's bar: within 0.3 mm of the clean trial's fit
        np.testing.assert_allclose(_lengths(result, digit), _lengths(clean, digit), atol=3e-4)
    reported = [w for w in result.warnings if f"marker {label}:" in w]
    assert len(reported) == 1, result.warnings
    assert f"{len(frames)} outlier frame(s)" in reported[0]
    assert "frame " + ", ".join(str(f + 1) for f in frames) in reported[0]


def test_the_refined_fit_and_its_esm_carry_the_report(sims):
    wild = _corrupt(sims[0].trial, "INDEX_DIP", [106], axis=0, value=10.0)
    result = fit_trial(wild)  # default options: the refined method, with its ESM inside
    line = "marker INDEX_DIP: 1 outlier frame(s) dropped (frame 107)"
    assert any(line in w for w in result.warnings)
    assert result.esm is not None and any(line in w for w in result.esm.warnings)


@pytest.mark.parametrize("which", ["grasp", "calibration", "left", "noisy"])
def test_clean_trials_lose_no_frame(which, sims):
    from handmodel.trials.outliers import find_outliers

    if which == "grasp":
        trial = sims[0].trial
    elif which == "calibration":
        trial = sims[1].trial
    elif which == "left":
        trial = simulate_study(1, seed=4, side="left", spec=SPEC)[0][0].trial
    else:
        skin = SkinArtefacts(noise_m=0.001)
        trial = simulate_study(1, seed=5, spec=SPEC, skin=skin)[0][0].trial
    report = find_outliers(trial)
    assert report.frames == {}, report.warnings()


def test_an_absurd_link_sd_warns_and_names_the_frames(sims):
    """Without the outlier screen the wild frame inflates the link SD: say so, and where."""
    from handmodel.trials.outliers import absurd_links

    wild = _corrupt(sims[0].trial, "INDEX_DIP", [106], axis=0, value=0.3)
    raw = fit_trial.__wrapped__(wild, options=FAST)  # the fit alone, no screen
    warns = absurd_links(raw, [wild])
    index = [w for w in warns if w.startswith("index ")]
    assert index and all("frame 107" in w for w in index), warns
    assert not absurd_links(fit_trial.__wrapped__(sims[0].trial, options=FAST), [sims[0].trial])


def test_several_trials_are_screened_each(sims, clean):
    grasp, cal = sims
    wild_cal = _corrupt(cal.trial, "RING_PIP", [5], axis=0, value=-3.0)
    result = fit([grasp.trial, wild_cal])
    good = fit([grasp.trial, cal.trial])
    np.testing.assert_allclose(_lengths(result, "ring"), _lengths(good, "ring"), atol=3e-4)
    assert any("marker RING_PIP: 1 outlier frame(s) dropped (frame 6)" in w
               for w in result.warnings)  # fmt: skip
