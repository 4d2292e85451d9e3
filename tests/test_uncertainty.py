"""Intervals with every source (handmodel.uncertainty) and measured placements.

The linear sensitivities are checked against real refits of the fitter (a placement moved by
a millimetre through a placements file), the placements file against its bad inputs.
"""

import dataclasses

import numpy as np
import pytest

from handmodel.errors import FitError, PlacementError
from handmodel.estimate.fit import fit_trial
from handmodel.estimate.result import FitOptions
from handmodel.estimate.shaftfit import N_TILT
from handmodel.estimate.uncertainty import (
    PriorWidths,
    digit_model,
    drift_variance,
    final_prep,
    prior_variances,
)
from handmodel.hand.placements import load_placements, placements_toml, with_marker_offsets
from handmodel.names import digit_markers
from handmodel.simulate import synth


@pytest.fixture(scope="module")
def fitted():
    rng = np.random.default_rng(5)
    truth = synth.sample_subject(rng, "U01")
    spec = synth.GraspSpec(duration_s=6.0, rate_hz=30.0)
    sim = synth.simulate_grasp(truth, rng, spec=spec, skin=synth.SkinArtefacts(gaps=False))
    cal = synth.simulate_calibration(truth, rng, 30.0, skin=synth.SkinArtefacts(gaps=False))
    from handmodel.estimate.markerfit import combine_trials

    both = combine_trials([sim.trial, cal.trial])
    opts = FitOptions(restarts=0)
    return both, opts, fit_trial(both, options=opts)


def test_placement_sensitivity_matches_a_refit(fitted):
    """Moving the INDEX_PIP marker 1 mm distally in a placements file moves the lengths as
    the linear model of the estimator predicts (sign and size), not by an unrelated amount."""
    trial, opts, result = fitted
    prep = final_prep(trial, result, opts)
    m = digit_model("index", prep, result.digits["index"], opts, _widths(1e-3))
    # the linear model's response to the PIP placement alone (column 10 of theta)
    var = prior_variances(_only(m, 10))
    predicted = np.sqrt(var["placement"][1:])  # |change| per mm of the three phalanges
    moved = fit_trial(
        trial, options=FitOptions(restarts=0, placements=(("INDEX_PIP", 1e-3, 1e-3),))
    )
    change = np.abs(np.subtract(moved.params.index.lengths_m, result.params.index.lengths_m))
    # proximal gains ~1 mm, middle loses ~1 mm, the distal barely moves
    assert change[0] > 0.5e-3 and change[1] > 0.5e-3 and change[2] < 0.3e-3
    np.testing.assert_allclose(predicted[:2], change[:2], rtol=0.25)


def test_thumb_base_sensitivity_matches_a_refit(fitted):
    """The thumb's base term (its CMC centre along the metacarpal, 1 mm) moves the thumb's
    lengths as a refit with the CMC centre moved does (the CMC marker's offset 1 mm the
    other way): the metacarpal by about 1 mm, the phalanges barely; no finger has it."""
    trial, opts, result = fitted
    prep = final_prep(trial, result, opts)
    m = digit_model("thumb", prep, result.digits["thumb"], opts, _widths(1e-3, base=1e-3))
    assert m.groups[-1] == "base" and m.prior_sd[-1] == 1e-3
    predicted = np.sqrt(prior_variances(_only(m, m.prior_sd.size - 1))["base"][1:])
    moved = fit_trial(
        trial, options=FitOptions(restarts=0, placements=(("THUMB_CMC", -1e-3, 1e-3),))
    )
    change = np.abs(np.subtract(moved.params.thumb.lengths_m, result.params.thumb.lengths_m))
    assert change[0] > 0.5e-3 and np.all(change[1:] < 0.3e-3)
    np.testing.assert_allclose(predicted[0], change[0], rtol=0.25)
    index = digit_model("index", prep, result.digits["index"], opts, _widths(1e-3, base=1e-3))
    assert "base" not in index.groups and not prior_variances(index)["base"].any()


def _refit_with_tilt(trial, result, opts, digit, k, tilt_rad):
    """The lengths (4,) of a refit of one digit's refined estimator with joint axis tilt
    ``k`` (of :data:`N_TILT`) pinned at ``tilt_rad``: every fitted parameter free, from the
    fit's solution, on the estimator's own frames, priors and weights."""
    from scipy.optimize import least_squares

    from handmodel.estimate import markerfit as F

    prep = final_prep(trial, result, opts)
    fit = result.digits[digit]
    full = F._DigitCost(digit, prep, "refined", opts.slide_penalty, opts.nail_height_ratio)
    full.n_tilt = N_TILT
    noise = max(full.length_noise(fit.x[None]), opts.min_length_noise_m)
    cost = full.subset(opts.max_frames)
    cost.noise_m, cost.iterations = noise, 3
    held = np.zeros(3 + N_TILT)  # no offsets along the digit; the tilts
    held[3 + k] = tilt_rad
    cost.prior_mean = np.r_[full.prior_mean[:9], held]  # the held ones add no residual
    cost.prior_sd = np.r_[full.prior_sd[:9], np.ones(held.size)]
    lo = np.r_[np.full(3, opts.depth_bounds_m[0]), np.full(6, -opts.skin_bound_m_per_rad)]
    hi = np.r_[np.full(3, opts.depth_bounds_m[1]), np.full(6, opts.skin_bound_m_per_rad)]
    res = least_squares(lambda v: cost.residuals(np.r_[v, held][None])[0], fit.x[:9],
                        bounds=(lo, hi), x_scale=1e-3, xtol=1e-10, ftol=1e-12)  # fmt: skip
    full.iterations = 6
    return full.lengths(np.r_[res.x, held][None])[0].mean(axis=0)


def test_axis_tilt_sensitivity_matches_a_refit(fitted):
    """Each joint's axis, held at the digit's one axis by the paper's markers, moves the
    lengths as refits with the tilt pinned at +-10 degrees do: on the index the MCP's roll
    moves the wrist-MCP link by about a third of a millimetre (within 25 %); on the thumb the
    CMC's tilts move the metacarpal by a millimetre, where the linear model errs wide (1.3 to
    2.5 x the refits', the refit's depths moving less than linearly). A zero width removes
    the source; a negative one is refused."""
    trial, opts, result = fitted
    prep = final_prep(trial, result, opts)
    sd = np.radians(10.0)
    for digit, k, link, bounds in (("index", 1, 0, (0.75, 1.25)), ("thumb", 0, 1, (1.0, 3.0)),
                                   ("thumb", 1, 1, (1.0, 3.0))):  # fmt: skip
        m = digit_model(digit, prep, result.digits[digit], opts, PriorWidths(axis_tilt_rad=sd))
        cols = [j for j, g in enumerate(m.groups) if g == "axis"]
        assert len(cols) == N_TILT and m.fitted.size == 9
        only = np.zeros_like(m.prior_sd)
        only[cols[k]] = sd
        weight = np.where(np.arange(only.size) < 9, m.prior_weight, 0.0)  # the cost's priors
        one = dataclasses.replace(m, prior_sd=only, prior_weight=weight)
        predicted = np.sqrt(prior_variances(one)["axis"][link])
        lengths = [_refit_with_tilt(trial, result, opts, digit, k, s * sd) for s in (-1, 1)]
        change = abs(lengths[1][link] - lengths[0][link]) / 2
        assert change > 0.2e-3, (digit, k, change)
        assert bounds[0] < predicted / change < bounds[1], (digit, k, predicted, change)
    index = digit_model("index", prep, result.digits["index"], opts, PriorWidths(axis_tilt_rad=0))
    assert "axis" not in index.groups and not prior_variances(index)["axis"].any()
    with pytest.raises(FitError, match="axis_tilt_rad"):
        PriorWidths(axis_tilt_rad=-0.1)


def _widths(sd, base=2e-3):
    from handmodel.estimate.uncertainty import PriorWidths

    return PriorWidths(placement_m=sd, thumb_base_m=base)


def _only(m, j):
    """The model with every prior SD zero but parameter j's."""
    sd = np.zeros_like(m.prior_sd)
    sd[j] = m.prior_sd[j]
    return dataclasses.replace(m, prior_sd=sd, prior_weight=np.zeros_like(m.prior_weight),
                               fitted=m.fitted[m.fitted < 9])  # fmt: skip


def test_drift_is_zero_when_blocks_agree_and_positive_when_they_do_not():
    frame_var = np.array([1e-8])
    same = [np.array([[1.0], [1.0 + 1e-5]])]
    assert drift_variance(same, [[100, 100]], 200, frame_var)[0] == 0.0
    apart = [np.array([[1.0], [1.002]])]
    v = drift_variance(apart, [[100, 100]], 200, frame_var)[0]
    assert 1e-6 < v < 2.1e-6  # (0.002^2 / 2) less the noise a block of half the frames has
    assert np.isnan(drift_variance([np.zeros((1, 1))], [[100]], 100, frame_var)[0])


def test_placements_file_round_trip_and_bad_input(tmp_path):
    rows = (("INDEX_MCP", -0.001, 0.0005), ("thumb_ip", 0.0012, 0.0004))
    path = tmp_path / "p.toml"
    path.write_text(placements_toml(rows))
    back = load_placements(path)
    assert back == (("INDEX_MCP", -0.001, 0.0005), ("THUMB_IP", 0.0012, 0.0004))
    bad = tmp_path / "bad.toml"
    bad.write_text("[markers.INDEX_PIP]\noffset_m = 1.5\nsd_m = 0.0005\n")
    with pytest.raises(PlacementError, match=r"bad\.toml.*INDEX_PIP.*metres"):
        load_placements(bad)
    bad.write_text("[markers.INDEX_TIP]\noffset_m = 0.001\nsd_m = 0.0005\n")
    with pytest.raises(PlacementError, match=r"INDEX_TIP.*not a joint marker"):
        load_placements(bad)
    bad.write_text("[markers.INDEX_PIP]\noffset_m = 0.001\n")
    with pytest.raises(PlacementError, match="INDEX_PIP: needs offset_m and sd_m"):
        load_placements(bad)


def test_marker_model_carries_the_offsets():
    from handmodel.hand.markermodel import MarkerModel
    from handmodel.hand.parameters import HandParameters

    p = HandParameters.from_buchholz(0.19, 0.085)
    moved = with_marker_offsets(p, (("MIDDLE_PIP", 0.002, 0.0005),))
    before = {m.label: m for m in MarkerModel.from_parameters(p).placements}
    after = {m.label: m for m in MarkerModel.from_parameters(moved).placements}
    assert after["MIDDLE_PIP"].offset_m[0] == pytest.approx(
        before["MIDDLE_PIP"].offset_m[0] + 0.002
    )
    assert all(after[k] == before[k] for k in before if k != "MIDDLE_PIP")
    assert digit_markers("middle")[1] == "MIDDLE_PIP"


def test_plan_shows_what_a_placements_file_buys():
    """The paper's markers leave the placement open (phalanx half-widths of millimetres,
    resting on it); measuring every placement to 0.3 mm must narrow them more than twofold."""
    from handmodel.apps.planning import plan
    from handmodel.hand.placements import JOINT_MARKERS

    paper = plan("paper", "grasp", (), 1, ("ours",))
    measured = plan("paper", "grasp", tuple((m, 0.0, 3e-4) for m in JOINT_MARKERS), 1, ("ours",))
    hw_paper = paper.half_width_m["ours"][:, 1:]
    hw_measured = measured.half_width_m["ours"][:, 1:]
    assert np.all(hw_paper > 1.5e-3)
    assert np.median(hw_measured) < 0.5 * np.median(hw_paper)
    assert np.median(paper.shares["ours"]["placement"][:, 1:]) > 0.5
    rows = [line for line in paper.table().splitlines() if not line.startswith("(")]
    assert len(rows) == 22  # the protocol, the header, 20 links (then notes in brackets)
    assert "(sources: " in paper.table() and "placement = marker-placement prior" in paper.table()
    assert '"half_width_m"' in measured.to_json()


def test_plan_median_weighs_the_skin_model_modes():
    """Five subjects; a digit's links are 1.5 mm with its skin model and 3 mm without it.
    One digit lost its skin model in three of the five subjects, the others in none: 3 of
    20 finger fits (15 %) are wide, so that digit's median is in the narrow mode (the plain
    median of its five, 3 mm, is not); a cohort with no switch gets the plain median."""
    from handmodel.apps.planning import mixture_median

    rng = np.random.default_rng(2)
    without = np.zeros((5, 5), dtype=bool)
    without[:3, 4] = True  # the little finger of subjects 0-2
    hw = np.where(without[..., None], 3e-3, 1.5e-3) * (1 + 0.02 * rng.standard_normal((5, 5, 4)))
    plain = np.median(hw, axis=0)
    mixed = mixture_median(hw, without)
    assert plain[4, 1] > 2.8e-3
    assert 1.4e-3 < mixed[4, 1] < 1.8e-3
    np.testing.assert_allclose(mixed[:4], plain[:4], rtol=0.1)  # the others barely move
    same = mixture_median(hw, np.zeros((5, 5), dtype=bool))
    np.testing.assert_array_equal(same, plain)


def test_time_blocks_stay_within_each_trial():
    """A grasp of 10 s and a calibration of 3.9 s at 60 Hz: two 5 s blocks in the grasp, none
    across the boundary and none in the calibration (too short for two)."""
    from handmodel.estimate.uncertainty import time_blocks

    assert time_blocks([600, 234], 60.0) == [[(0, 300), (300, 600)], []]
    assert time_blocks([900], 60.0) == [[(0, 300), (300, 600), (600, 900)]]
    assert time_blocks([200], 60.0) == [[]]


def test_intervals_in_chunks_are_the_whole_computation(fitted, monkeypatch):
    """The memory-bounded paths (the Jacobian's population in chunks of frames, the
    replicates and time blocks a few at a time) give what one pass over everything gives:
    the replicates from their frame counts built at once, the blocks from one weight matrix,
    the model with chunks of 7 frames against one chunk."""
    from handmodel.estimate import markerfit
    from handmodel.estimate import uncertainty as U
    from handmodel.estimate.bootstrap import block_rows, draw_blocks

    trial, opts, result = fitted
    prep = final_prep(trial, result, opts)
    m = digit_model("middle", prep, result.digits["middle"], opts, _widths(1e-3))
    monkeypatch.setattr(markerfit, "CHUNK_FRAMES", 7 * 14)  # 7 frames a chunk
    small = digit_model("middle", prep, result.digits["middle"], opts, _widths(1e-3))
    np.testing.assert_allclose(small.jac, m.jac, rtol=0, atol=1e-9)
    np.testing.assert_allclose(small.obs, m.obs, rtol=0, atol=1e-15)
    n = trial.n_frames
    full = U.full_step_lengths(m, n)
    rows = block_rows(n, trial.rate_hz, 60, 3)
    counts = np.zeros((60, n))
    np.add.at(counts, (np.repeat(np.arange(60), n), rows.ravel()), 1.0)
    whole = U.resampled_lengths(m, counts[:, m.rows], U.optimizer_weights(m, n, rows), full)
    chunked = U.replicate_lengths(m, draw_blocks((n,), trial.rate_hz, 60, 3), full)
    assert np.std(whole, axis=0).min() > 1e-7  # replicates that differ
    np.testing.assert_allclose(chunked, whole, rtol=0, atol=1e-12)
    ranges = [(a, a + 10) for a in range(0, n - 10, 10)]
    assert len(ranges) > U.REPLICATE_CHUNK  # more than one chunk of blocks
    w = np.array([(m.rows >= a) & (m.rows < b) for a, b in ranges], dtype=float)
    keep = w.sum(axis=1) >= 10
    sel = [np.arange(a, b) for (a, b), k in zip(ranges, keep) if k]
    one = U.resampled_lengths(m, w[keep], U.optimizer_weights(m, n, sel), full)
    est, frames = U.block_lengths(m, n, ranges, full)
    np.testing.assert_allclose(est, one, rtol=0, atol=1e-12)
    assert frames == [int(c) for c in w[keep].sum(axis=1)]
    # the steps on the fitted parameters alone are the whole model's (the held ones,
    # placements, axes, nail, wrist, never step), with a smaller system
    part = U.fitted_part(m)
    assert part.jac.shape[-1] == m.fitted.size < m.jac.shape[-1]
    np.testing.assert_allclose(U.full_step_lengths(part, n), full, rtol=0, atol=1e-12)
    part_reps = U.replicate_lengths(part, draw_blocks((n,), trial.rate_hz, 60, 3), full)
    np.testing.assert_allclose(part_reps, chunked, rtol=0, atol=1e-12)
    np.testing.assert_allclose(U.block_lengths(part, n, ranges, full)[0], est, rtol=0, atol=1e-12)


def test_repeated_trials_add_their_spread_only_when_they_disagree():
    """With ``trials_repeat`` a second grasp whose index proximal phalanx is 3 mm longer
    gives that link a "trials" SD near 3 mm / sqrt 2, far above what two grasps of one hand
    give and what the other fingers get; without the option there is no such source."""

    rng = np.random.default_rng(8)
    truth = synth.sample_subject(rng, "R01")
    spec = synth.GraspSpec(duration_s=6.0, rate_hz=30.0)
    skin = synth.SkinArtefacts(gaps=False)
    index = truth.index
    longer = truth.replace(index=dataclasses.replace(
        index, lengths_m=(index.lengths_m[0] + 3e-3, *index.lengths_m[1:])
    ))  # fmt: skip
    first = synth.simulate_grasp(truth, rng, spec=spec, skin=skin).trial
    same = synth.simulate_grasp(truth, rng, spec=spec, skin=skin).trial
    other = synth.simulate_grasp(longer, rng, spec=spec, skin=skin).trial
    opts = FitOptions(restarts=0, bootstrap=30, trials_repeat=True)
    sd = {}
    for name, second in (("same", same), ("other", other)):
        fit = fit_trial([first, second], options=opts)
        sd[name] = {d: np.array(fit.params.digit(d).links_sd_by_source_m["trials"])
                    for d in ("index", "middle")}  # fmt: skip
    # 3 mm between two trials is an SD of 3 / sqrt 2 = 2.1 mm (one linearised step per
    # trial, so not exactly); two grasps of one hand differ by their own skin artefacts
    proximal = sd["other"]["index"][1]
    assert 1.5e-3 < proximal < 4e-3
    assert sd["same"]["index"].max() < 0.25 * proximal
    assert sd["other"]["middle"].max() < 0.25 * proximal
    plain = fit_trial([first, other], options=dataclasses.replace(opts, trials_repeat=False))
    assert not any(plain.params.index.links_sd_by_source_m["trials"])
    alone = fit_trial(first, options=opts)
    assert any("one trial has no spread between trials" in w for w in alone.warnings)


def test_repeated_keypoint_trials_add_their_spread():
    """The keypoint fit's "trials" source: two trials of one hand's joint centres, the second
    with the index proximal phalanx 3 mm longer, give that link about 3 mm / sqrt 2."""

    rng = np.random.default_rng(9)
    truth = synth.sample_subject(rng, "K01")
    index = truth.index
    longer = truth.replace(index=dataclasses.replace(
        index, lengths_m=(index.lengths_m[0] + 3e-3, *index.lengths_m[1:])
    ))  # fmt: skip
    spec = synth.GraspSpec(duration_s=6.0, rate_hz=30.0)
    trials = [synth.keypoint_trial(synth.simulate_grasp(h, rng, spec=spec), 1e-3, seed=k)
              for k, h in enumerate((truth, longer))]  # fmt: skip
    fit = fit_trial(trials, options=FitOptions(bootstrap=30, trials_repeat=True))
    by = fit.params.index.links_sd_by_source_m["trials"]
    assert 1.8e-3 < by[1] < 2.5e-3 and max(by[2:]) < 0.3e-3
    assert max(fit.params.middle.links_sd_by_source_m["trials"]) < 0.3e-3
