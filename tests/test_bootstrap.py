"""Tests of the block bootstrap behind the 95 % intervals of the fitted lengths.

The coverage of the intervals on simulated cohorts is measured by benchmarks/bench_coverage.py
(docs/results/coverage.md); here only the mechanism, on series whose mean is known.
"""

from __future__ import annotations

import re

import numpy as np

from handmodel.estimate.bootstrap import BlockDraw, block_count, block_rows, draw_blocks, interval
from handmodel.estimate.fit import fit_trial
from handmodel.estimate.result import SOURCES, FitOptions
from handmodel.estimate.uncertainty import LEVEL_Z
from handmodel.hand.parameters import HandParameters
from handmodel.names import DIGITS
from handmodel.simulate import synth


def test_block_rows_are_seeded_blocks_of_about_a_second():
    rows = block_rows(100, rate_hz=15.0, replicates=7, seed=3)
    assert rows.shape == (7, 100) and rows.min() >= 0 and rows.max() < 100
    np.testing.assert_array_equal(rows, block_rows(100, 15.0, 7, 3))
    assert not np.array_equal(rows, block_rows(100, 15.0, 7, 4))
    steps = np.diff(rows, axis=1) % 100  # a block may wrap from the last frame to the first
    # consecutive frames inside each block of 15, a jump (new block) only at multiples of 15
    jumps = np.nonzero(steps != 1)
    assert set((jumps[1] + 1) % 15) <= {0}
    assert block_rows(5, 100.0, 2, 0).shape == (2, 5)  # a block longer than the trial


def test_trials_put_together_are_drawn_each_within_itself():
    """Two trials put together (600 and 306 frames at 60 Hz, a grasp and a calibration):
    every replicate holds each trial's frames exactly as often as the trial has frames, in
    blocks that wrap inside the trial, never across into the other; one trial is the plain
    circular block bootstrap; the same seed gives the same draw."""
    draw = draw_blocks((600, 306), 60.0, 40, 3)
    rows = draw.rows()
    assert rows.shape == (40, 906) and draw.replicates == 40 and draw.n_frames == 906
    counts = draw.counts()
    np.testing.assert_array_equal(counts[:, :600].sum(axis=1), 600)
    np.testing.assert_array_equal(counts[:, 600:].sum(axis=1), 306)
    assert np.all(counts[:, 600:].std(axis=0) > 0)  # resampled, not copied
    assert counts[:, 600:].sum(axis=0).min() > 0  # circular: the trial's last frames too
    second = rows[:, 600:] - 600
    steps = np.diff(second, axis=1) % 306  # wraps from frame 305 to 0 of the second trial
    assert set((np.nonzero(steps != 1)[1] + 1) % 60) <= {0}  # new blocks every 60 frames
    one = draw_blocks((906,), 60.0, 40, 3).rows()
    np.testing.assert_array_equal(one, block_rows(906, 60.0, 40, 3))
    np.testing.assert_array_equal(draw_blocks((600, 306), 60.0, 40, 3).rows(), rows)
    np.testing.assert_array_equal(draw.rows(10, 20), rows[10:20])  # a slice of the replicates
    np.testing.assert_array_equal(draw_blocks((600, 0, 306), 60.0, 40, 3).rows(), rows)


def test_a_block_draw_refuses_what_it_cannot_hold():
    import pytest

    with pytest.raises(ValueError):
        draw_blocks((0,), 60.0, 4, 0)
    with pytest.raises(ValueError):
        BlockDraw((10, 10), (5, 5), (np.zeros((3, 2), int), np.zeros((4, 2), int)))


def test_trials_of_different_means_do_not_widen_the_frame_noise():
    """A mean over two trials whose values differ (white noise of SD 1 about 0 in 600 frames
    and about 5 in 300): the draw within each trial gives the SD of the mean of 900 frames of
    noise, 1 / 30; one draw over both adds how many frames of the second trial a replicate
    happens to hold (a binomial share p = 1/3 of 900 frames): sqrt(1 + 25 p (1 - p)) / 30."""
    rng = np.random.default_rng(1)
    x = np.r_[rng.normal(0, 1, 600), rng.normal(5, 1, 300)]
    within = x[draw_blocks((600, 300), 60.0, 2000, 0, block_s=1 / 60).rows()].mean(axis=1)
    across = x[block_rows(900, 60.0, 2000, 0, block_s=1 / 60)].mean(axis=1)
    assert abs(within.std() * 30 - 1) < 0.08
    assert abs(across.std() * 30 - np.sqrt(1 + 25 / 3 * 2 / 3)) < 0.2


def _ar1(rng, n, phi):
    e = rng.normal(size=n)
    x = np.empty(n)
    x[0] = e[0] / np.sqrt(1 - phi**2)
    for i in range(1, n):
        x[i] = phi * x[i - 1] + e[i]
    return x


def test_blocks_keep_correlated_frames_honest():
    """Correlated frames (AR(1), phi 0.8 at 30 Hz: correlation time 0.15 s, mean 0): blocks
    of a second cover the true mean about 95 % of the time (the block bootstrap's known
    variance deficit, about 2 sum(k rho^k) / (b sum(rho^k)) = 15 % here, costs a few
    points); resampling single frames covers it far less often."""
    rng = np.random.default_rng(0)
    rate, n, series = 30.0, 900, 120
    hit = {"block": 0, "frame": 0}
    for k in range(series):
        x = _ar1(rng, n, 0.8)
        for name, block_s in (("block", 1.0), ("frame", 1.0 / rate)):
            rows = block_rows(n, rate, 300, seed=k, block_s=block_s)
            lo, hi = interval(x.mean(), x[rows].mean(axis=1), block_count(n, rate, block_s))
            hit[name] += lo <= 0.0 <= hi
    assert 0.85 <= hit["block"] / series <= 1.0
    assert hit["frame"] / series < 0.7


def test_marker_fit_intervals_in_the_parameters_json():
    rng = np.random.default_rng(11)
    truth = synth.sample_subject(rng, "B01")
    spec = synth.GraspSpec(duration_s=6.0, rate_hz=20.0)
    sim = synth.simulate_grasp(truth, rng, spec=spec, skin=synth.SkinArtefacts(gaps=False))
    result = fit_trial(sim.trial, options=FitOptions(method="esm", bootstrap=6, restarts=0))
    p = result.params
    for d in DIGITS:
        ci = np.array(p.digit(d).links_ci95_m)
        assert ci.shape == (4, 2) and np.all(ci[:, 0] <= ci[:, 1])
        # millimetres, not centimetres: a placement prior of 1.5 mm per marker at each end
        # (2 x 1.96 x 2.1 mm = 8.3 mm), and at the thumb's CMC its 2 mm base prior too
        # (2 x 1.96 x 2.9 mm = 11.4 mm), plus the other priors and the frame noise
        assert np.all(ci[1:, 1] - ci[1:, 0] < (16e-3 if d == "thumb" else 12e-3))
        by = p.digit(d).links_sd_by_source_m
        assert set(by) == set(SOURCES)
        # the half-width is the per-source SDs combined (t on the frame noise, z on the rest)
        rest = sum(np.array(by[k]) ** 2 for k in SOURCES if k != "frames")
        half = (ci[:, 1] - ci[:, 0]) / 2
        t = half**2 - LEVEL_Z**2 * rest
        assert np.all(t >= -1e-15)
        frames = np.array(by["frames"])
        ok = frames > 1e-6
        assert np.all(np.sqrt(t[ok]) / frames[ok] > 1.96)  # Student t with few blocks
    back = HandParameters.from_json(p.to_json())
    assert back.index.links_ci95_m == p.index.links_ci95_m
    assert back.index.links_sd_by_source_m == p.index.links_sd_by_source_m
    table = result.table()
    assert "95% CI mm" in table and "placement" in table
    # a legend says what each source the table names is, and names no other
    legend = table.splitlines()[-1]
    assert legend.startswith("sources: ") and "placement = marker-placement prior" in legend
    named = {w.split(" = ")[0] for w in legend.removeprefix("sources: ").split("; ")}
    body = "\n".join(table.splitlines()[:-1])
    assert named <= set(SOURCES) and all(re.search(rf"\b{k} \d+ %", body) for k in named)
    plain = HandParameters.from_buchholz(0.19, 0.085)
    assert "links_ci95_m" not in plain.to_json()  # optional: absent unless bootstrapped


def test_the_fits_progress_covers_its_intervals():
    """A progress bar ends with the intervals, not at the end of the fit before them."""
    spec = synth.GraspSpec(duration_s=6.0, rate_hz=20.0)
    sim = synth.simulate_cohort(1, 3, "right", spec)[0]
    calls: list[tuple[int, int]] = []
    options = FitOptions(method="esm", bootstrap=6, restarts=0)
    fit_trial(sim.trial, options=options, progress=lambda s, t: calls.append((s, t)))
    point: list[tuple[int, int]] = []
    fit_trial(sim.trial, options=FitOptions(method="esm", restarts=0),
              progress=lambda s, t: point.append((s, t)))  # fmt: skip
    fit_steps = point[-1][1]
    assert point[-1] == (fit_steps, fit_steps)  # the point fit alone ends at its own total
    # with intervals: the same total plus one step per digit's intervals, reached last
    assert {t for _, t in calls} == {fit_steps + len(DIGITS)}
    assert [s for s, _ in calls[-len(DIGITS) :]] == list(range(fit_steps + 1, calls[-1][1] + 1))
    assert [s for s, _ in calls] == sorted(s for s, _ in calls)


def test_method_doc_names_every_interval_source():
    """docs/method.md lists the parameters JSON's per-source keys: every one of SOURCES."""
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / "docs" / "method.md").read_text()
    listed = text.split("the keys are", 1)[1].split("handmodel.estimate.result.SOURCES", 1)[0]
    assert set(re.findall(r"`(\w+)`", listed)) == set(SOURCES)
