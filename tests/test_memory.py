"""Long trials in bounded memory (issue 14, item 10): no second copy of the positions, the
outlier tests in blocks with the same result as one pass, the fit's frame budget, the
evaluation's IK in blocks. The 200k-frame figures are measured by benchmarks/bench_memory.py."""

from __future__ import annotations

import tracemalloc

import numpy as np
import pytest

from handmodel.names import DIGITS
from handmodel.trials.formats import load_trial, write_trc
from handmodel.trials.labels import DEFAULT_LABELS
from handmodel.trials.markers import MarkerTrial


def _moving_hand(n_frames: int, seed: int = 0) -> MarkerTrial:
    """A rigid hand-sized marker cloud (default labels) moving smoothly, with noise."""
    rng = np.random.default_rng(seed)
    labels = DEFAULT_LABELS
    shape = rng.uniform(-0.08, 0.08, (len(labels), 3))
    t = np.arange(n_frames) / 100.0
    path = 0.05 * np.stack([np.sin(0.7 * t), np.cos(0.4 * t), np.sin(0.3 * t + 1)], axis=1)
    x = path[:, None, :] + shape[None] + rng.normal(0.0, 2e-4, (n_frames, len(labels), 3))
    return MarkerTrial(x, labels, 100.0, "right")


def _spoiled(trial: MarkerTrial, seed: int) -> MarkerTrial:
    """The trial with spikes, runs of wild frames, gaps, far points and half-NaN cells."""
    rng = np.random.default_rng(seed)
    x = np.array(trial.positions_m)
    n, m = x.shape[:2]
    for _ in range(n // 40):
        f, k, run = int(rng.integers(0, n)), int(rng.integers(0, m)), int(rng.integers(1, 4))
        kind = int(rng.integers(0, 4))
        if kind == 0:
            x[f : f + run, k] += rng.normal(0.0, 0.05, 3)
        elif kind == 1:
            x[f : f + 10 * run, k] = np.nan
        elif kind == 2:
            x[f, k] += 1.0
        else:
            x[f, k, int(rng.integers(0, 3))] = np.nan
    for f in (0, 1, 2, n - 3, n - 2, n - 1):  # wild frames at both ends (the padding)
        x[f, f % m] += 0.04
    return trial.with_positions(x)


def _running_median_departures(x: np.ndarray) -> np.ndarray:
    """Independent: frame by frame, the distance from the NaN-median of the 7 frames around
    it (the ends repeated), zero where undefined."""
    n, m = x.shape[:2]
    out = np.zeros((n, m))
    for t in range(n):
        rows = np.clip(np.arange(t - 3, t + 4), 0, n - 1)
        for k in range(m):
            window = x[rows, k]
            ok = np.isfinite(window).all(axis=1)
            if np.isfinite(x[t, k]).all() and ok.any():
                med = np.array([np.median(window[ok, i]) for i in range(3)])
                out[t, k] = np.linalg.norm(x[t, k] - med)
    return out


def test_running_median_in_blocks_equals_the_whole_and_a_direct_computation():
    from handmodel.trials.outliers import _departures

    rng = np.random.default_rng(1)
    x = rng.normal(0.0, 0.01, (60, 4, 3))
    x[rng.random((60, 4)) < 0.2] = np.nan  # gaps, some windows all gaps
    whole = _departures(x)
    np.testing.assert_allclose(whole, _running_median_departures(x), rtol=0, atol=1e-15)
    for start, stop in ((0, 5), (5, 17), (17, 60), (30, 31)):
        lo, hi = max(0, start - 3), min(60, stop + 3)
        block = _departures(x[lo:hi], start - lo, stop - lo, 60)
        assert np.array_equal(block, whole[start:stop])


@pytest.mark.parametrize("chunk", [7, 50, 333, 2048])
def test_outliers_in_blocks_are_those_of_one_pass(chunk):
    from handmodel.trials.outliers import find_outliers

    trial = _spoiled(_moving_hand(3001, seed=2), seed=3)
    whole = find_outliers(trial, chunk_frames=10**9)
    assert whole.count > 50  # the spoiling is found at all
    assert find_outliers(trial, chunk_frames=chunk).frames == whole.frames


def _traced_peak(fn):
    tracemalloc.start()
    try:
        tracemalloc.reset_peak()
        base = tracemalloc.get_traced_memory()[0]
        out = fn()
        return out, tracemalloc.get_traced_memory()[1] - base
    finally:
        tracemalloc.stop()


def test_reading_a_trc_keeps_one_copy_of_the_positions(tmp_path):
    trial = _moving_hand(20000)
    path = write_trc(trial, tmp_path / "long.trc")
    read, peak = _traced_peak(lambda: load_trial(path))
    size = read.positions_m.nbytes
    np.testing.assert_allclose(read.positions_m, trial.positions_m, atol=1e-9)
    # the reader's array is the trial's: reading and validating cost well under two copies
    assert peak < 1.6 * size, peak / size


def test_dropping_outliers_of_a_long_trial_makes_one_copy():
    from handmodel.trials.outliers import drop_outliers

    trial = _moving_hand(20000, seed=4)
    x = np.array(trial.positions_m)
    x[1234, 3] += 0.2  # one wild frame: the trial is copied once, with it masked
    trial = trial.with_positions(x, copy=False)
    del x
    (cleaned, warns), peak = _traced_peak(lambda: drop_outliers(trial))
    assert warns and np.isnan(cleaned.positions_m[1234, 3]).all()
    size = trial.positions_m.nbytes
    # one pass over the whole trial would need 7 copies for the running median alone
    assert peak < 3.0 * size, peak / size


def test_a_trial_handed_over_is_not_copied_and_becomes_read_only():
    x = np.zeros((10, len(DEFAULT_LABELS), 3))
    kept = MarkerTrial(x, DEFAULT_LABELS, 100.0, copy=False)
    assert kept.positions_m is x and not x.flags.writeable
    y = np.zeros((10, len(DEFAULT_LABELS), 3))
    copied = MarkerTrial(y, DEFAULT_LABELS, 100.0)
    assert copied.positions_m is not y and y.flags.writeable
    strided = np.zeros((20, len(DEFAULT_LABELS), 3))[::2]  # not contiguous: copied anyway
    assert MarkerTrial(strided, DEFAULT_LABELS, 100.0, copy=False).positions_m is not strided


def test_thin_frames_keeps_every_kth_frame_at_its_time():
    from handmodel.estimate.markerfit import thin_frames

    trial = _moving_hand(1001)
    same, note = thin_frames(trial, 1001)
    assert same is trial and note == ""
    thinned, note = thin_frames(trial, 300)
    k = 4  # the smallest k with ceil(1001 / k) <= 300
    assert thinned.n_frames == 251 and thinned.rate_hz == pytest.approx(100.0 / k)
    np.testing.assert_array_equal(thinned.positions_m, trial.positions_m[::k])
    np.testing.assert_allclose(thinned.times_s, trial.times_s[::k])
    assert "1001 frames" in note and "300" in note and "one frame in 4" in note


def test_a_fit_over_the_frame_budget_fits_the_thinned_trial_and_says_so():
    from handmodel.estimate.fit import fit_trial
    from handmodel.estimate.markerfit import thin_frames
    from handmodel.estimate.result import FitOptions
    from handmodel.simulate.synth import GraspSpec, simulate_study

    sim = simulate_study(1, seed=3, spec=GraspSpec(duration_s=8.0, rate_hz=100.0))[0][0]
    options = FitOptions(method="esm", restarts=0, passes=1, frame_budget=400)
    result = fit_trial(sim.trial, options=options)
    thinned, note = thin_frames(sim.trial, 400)
    direct = fit_trial(thinned, options=options)
    assert note in result.warnings and note not in direct.warnings
    for d in DIGITS:
        assert result.params.digit(d).lengths_m == direct.params.digit(d).lengths_m
    # and it is the truth's hand to within what 2 s of a grasp allow
    for d in DIGITS:
        np.testing.assert_allclose(
            result.params.digit(d).lengths_m, sim.truth.digit(d).lengths_m, atol=0.004
        )


def test_the_evaluation_in_blocks_is_that_of_the_whole_trial(monkeypatch):
    from handmodel.evaluation import accuracy as E
    from handmodel.motion.ik import IKOptions
    from handmodel.simulate.synth import GraspSpec, simulate_cohort

    sim = simulate_cohort(1, seed=5, spec=GraspSpec(duration_s=11.0, rate_hz=100.0))[0]
    options = IKOptions(stream_frames=8)  # streams of 8 frames in the whole and in a block
    whole = E.evaluate_hand(sim.trial, sim.truth, "oracle", options=options)
    same = E.evaluate_hand(sim.trial, sim.truth, "oracle", options=options, keep_postures=False)
    assert same.to_dict() == whole.to_dict()  # one block: the very same computation
    assert same.posture is None and same.clipped_frames == whole.posture.clipped
    monkeypatch.setattr(E, "CHUNK_FRAMES", 512)
    monkeypatch.setattr(E, "WHOLE_FRAMES", 512)
    assert E._frame_chunks(sim.trial.n_frames, False) == [(0, 512), (512, 1100)]
    blocks = E.evaluate_hand(sim.trial, sim.truth, "oracle", options=options, keep_postures=False)
    assert blocks.error_mm is None and blocks.posture is None  # nothing per frame kept
    assert blocks.frames_not_converged == whole.frames_not_converged
    for d in DIGITS:
        assert blocks.coupling[d] == pytest.approx(whole.coupling[d], abs=1e-6)
    # within the IK's own convergence tolerance (IKOptions.tolerance, 1 um): the IK's
    # closed-form starts of frames with gaps and of its retried frames look back to earlier
    # frames of the same run, which a block cuts short
    tol = options.tolerance * 1e3
    for which in ("digits", "tip_left_out"):
        for d in DIGITS:
            a, b = getattr(whole, which)[d], getattr(blocks, which)[d]
            assert a.n == b.n
            for f in ("mean_mm", "sd_mm", "median_mm", "p95_mm"):
                assert getattr(b, f) == pytest.approx(getattr(a, f), abs=tol)
    for label, value in whole.marker_residual_mm.items():
        assert blocks.marker_residual_mm[label] == pytest.approx(value, abs=tol, nan_ok=True)
