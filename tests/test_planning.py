"""`handmodel plan`: the sampling spread of a median of few subjects, and that the plan and the
coverage benchmark measure the same per-subject half-widths."""

import importlib
import json
import sys
from pathlib import Path

import numpy as np
import pytest

from handmodel.apps.planning import plan, subject_spread

ROOT = Path(__file__).resolve().parents[1]


def test_subject_spread_is_the_median_s_asymptotic_spread():
    """40 cohorts of 401 subjects from N(10, 1) mm: the sample median's SD is
    sigma sqrt(pi / 2n) (its asymptotic law), so its 95 % range is about +-1.96 x 0.0626 mm,
    relative to 10 mm; one cohort's bootstrap is that good only to O(n^-1/4), their mean to a
    few %. A cohort of equal subjects has no spread; the same seed gives the same range."""
    x = np.random.default_rng(3).normal(10.0, 1.0, (401, 40))
    lo, hi = subject_spread(x, seed=4)
    expected = 1.959964 * np.sqrt(np.pi / (2 * 401)) / 10.0
    assert np.mean(-lo) == pytest.approx(expected, rel=0.1)
    assert np.mean(hi) == pytest.approx(expected, rel=0.1)
    np.testing.assert_array_equal(lo, subject_spread(x, seed=4)[0])
    lo, hi = subject_spread(np.full((7, 3), 2.0), seed=4)
    assert np.all(lo == 0) and np.all(hi == 0)


@pytest.fixture
def bench_coverage(monkeypatch):
    monkeypatch.syspath_prepend(str(ROOT / "benchmarks"))
    sys.modules.pop("bench_coverage", None)
    return importlib.import_module("bench_coverage")


@pytest.mark.parametrize(("markerset", "motion"), [("paper", "grasp"), ("cluster", "grasp+spread")])
def test_the_plan_and_the_coverage_benchmark_measure_the_same_half_widths(
    bench_coverage, markerset, motion
):
    """The plan's cohort of seed 0 is the benchmark's: the same trials, the same fit options,
    so every subject's half-widths agree (the plan's and the benchmark's loops are separate
    code; a change of one's trial or options shows here), also for the calibration's spread
    segment, where the clusters give the thumb's metacarpal."""
    protocol = {"paper": "paper", "cluster": "clusters"}[markerset]
    row = bench_coverage.marker_coverage(1, 200, 0, "ours", motion, protocol)
    pl = plan(markerset, motion, (), 1, ("ours",), seed=0)
    np.testing.assert_allclose(pl.per_subject_m["ours"][:, :, 1:] * 1e3,
                               row["half_width_per_subject_mm"], rtol=1e-9)  # fmt: skip
    assert pl.without_per_subject["ours"].tolist() == row["without_skin_model_per_subject"]
    data = json.loads(pl.to_json())
    assert np.shape(data["half_width_per_subject_m"]["ours"]) == (1, 5, 4)
    assert "subjects" in pl.table().splitlines()[1]


def _cohort(rng, finger_medians_mm, spread, subjects=10):
    """(S, 5, 4) half-widths: per digit and segment a population median times a lognormal
    subject factor of SD ``spread`` (log), no skin-model switches."""
    med = np.ones((5, 4))
    med[1:, 1:] = np.asarray(finger_medians_mm, dtype=float)[:, None]
    return med * np.exp(spread * rng.standard_normal((subjects, 5, 4))), np.zeros(
        (subjects, 5), dtype=bool
    )


def test_pooling_over_fingers_leaves_resolved_differences_and_the_thumb():
    """Fingers whose medians differ eightfold with 5 % subject spread: the subjects resolve
    the difference, every finger keeps its own median (weight ~1); the thumb and the
    wrist-MCP links are never pooled."""
    from handmodel.apps.planning import mixture_median, pooled_over_fingers

    hw, without = _cohort(np.random.default_rng(1), [1.0, 2.0, 4.0, 8.0], 0.05)
    out, weight = pooled_over_fingers(hw, without, seed=0)
    own = mixture_median(hw, without)
    np.testing.assert_allclose(out, own, rtol=0.01)
    assert np.all(weight[1:, 1:] > 0.95)
    np.testing.assert_array_equal(out[0], own[0])
    np.testing.assert_array_equal(out[:, 0], own[:, 0])


def test_pooling_over_fingers_predicts_equal_fingers_better():
    """Four fingers of one population median (2 mm) with 40 % subject spread, 10 subjects:
    over 30 cohorts the pooled plan misses the population median by less (RMS of the log
    error) than each finger's own median, as the sample median's sampling law says it must
    (four fingers' worth of subjects instead of one)."""
    from handmodel.apps.planning import mixture_median, pooled_over_fingers

    rng = np.random.default_rng(2)
    own_err, pooled_err = [], []
    for k in range(30):
        hw, without = _cohort(rng, [2.0] * 4, 0.4)
        own_err.append(np.log(mixture_median(hw, without)[1:, 1:] / 2.0))
        pooled_err.append(np.log(pooled_over_fingers(hw, without, seed=k)[0][1:, 1:] / 2.0))
    rms_own = np.sqrt(np.mean(np.square(own_err)))
    rms_pooled = np.sqrt(np.mean(np.square(pooled_err)))
    assert rms_pooled < 0.75 * rms_own


def test_the_plan_simulates_the_lab_s_marker_noise():
    """A lab's camera noise is part of its protocol: with 4 x the noise SD the frame part of
    the finger phalanges' intervals grows (by 1.2 x here, one subject, one grasp with the
    paper's markers: that part also holds the skin artefacts' misfit, which the noise does
    not change; the same trials without the noise's change give exactly 1), and the plan at
    the default noise is the default plan; the table and the JSON say which noise was
    simulated. Bad noise is one HandModelError."""
    low = plan("paper", "grasp", (), 1, ("ours",), seed=0, noise_m=0.0002)
    high = plan("paper", "grasp", (), 1, ("ours",), seed=0, noise_m=0.0008)
    var_low = low.per_subject_m["ours"][0] ** 2 * low.shares["ours"]["frames"]
    var_high = high.per_subject_m["ours"][0] ** 2 * high.shares["ours"]["frames"]
    ratio = np.sqrt(np.median(var_high[1:, 1:] / var_low[1:, 1:]))  # finger phalanges
    assert ratio > 1.1, ratio
    assert "0.80 mm of marker noise" in high.table().splitlines()[0]
    assert json.loads(high.to_json())["noise_m"] == 0.0008
    default = plan("paper", "grasp", (), 1, ("ours",), seed=0)
    explicit = plan("paper", "grasp", (), 1, ("ours",), seed=0, noise_m=0.0003)
    assert default.noise_m == 0.0003
    np.testing.assert_array_equal(default.per_subject_m["ours"], explicit.per_subject_m["ours"])
    from handmodel.errors import HandModelError

    with pytest.raises(HandModelError, match="noise"):
        plan("paper", "grasp", (), 1, ("ours",), seed=0, noise_m=-1e-4)
