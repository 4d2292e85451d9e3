"""Tests of handmodel.evaluation.accuracy: the JSON shape, exact cases, and the ranking of hands."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from handmodel.estimate.fit import fit_trial
from handmodel.evaluation.accuracy import DEFINITION_TEXT, evaluate, format_table, oracle_markers
from handmodel.hand import anthropometry as anth
from handmodel.hand.parameters import HandParameters
from handmodel.names import DIGITS, JOINT_NAMES, REQUIRED_MARKERS
from handmodel.simulate import synth
from handmodel.simulate.synth import GraspSpec, SkinArtefacts

SPEC = GraspSpec(duration_s=3.0)
ROWS = ("model", "baseline", "oracle")


@pytest.fixture(scope="module")
def clean():
    """A noise-free simulated right hand."""
    return synth.simulate_cohort(1, 5, "right", SPEC, SkinArtefacts.none())[0]


@pytest.fixture(scope="module")
def noisy_eval():
    """The default artefacts; the truth evaluated as the model, the oracle with its skin."""
    sim = synth.simulate_cohort(1, 5, "right", SPEC, SkinArtefacts())[0]
    return sim, evaluate(sim.trial, sim.truth, truth=sim.truth, trial_name="S01.trc",
                         truth_markers=oracle_markers(sim))  # fmt: skip


def _check_summary(summary: dict) -> None:
    for block in (summary, summary["tip_left_out"]):
        assert set(DIGITS) == set(block["digits"])
        for d in DIGITS:
            cell = block["digits"][d]
            assert {"mean_mm", "sd_mm", "n", "median_mm", "p95_mm"} <= set(cell)
            assert isinstance(cell["n"], int) and not isinstance(cell["n"], bool)
        assert isinstance(block["grand_mean_mm"], float)
    assert set(summary["tip_left_out"]["coupling"]) == set(DIGITS)
    assert set(REQUIRED_MARKERS) <= set(summary["marker_residual_median_mm"])


def test_json_shape(noisy_eval):
    sim, ev = noisy_eval
    data = ev.to_dict()
    assert data["subject"] == sim.truth.subject and data["trial"] == "S01.trc"
    for row in ROWS:
        _check_summary(data[row])
    assert json.loads(ev.to_json()) == json.loads(json.dumps(data))
    # each definition is stated under the key of the block that holds it in every row
    assert set(data["definitions"]) == {"digits", "tip_left_out"}
    for row in ROWS:
        assert set(data["definitions"]) <= set(data[row])
    no_truth = evaluate(sim.trial, sim.truth).to_dict()
    assert no_truth["oracle"] is None


@pytest.mark.parametrize("side", ["right", "left"])
def test_oracle_on_artefact_free_data_is_exact(side):
    """Artefact-free: the oracle's fingertip error (all markers) is below 0.1 mm, and the
    per-frame error is the distance between the IK's tip marker and the measured one."""
    sim = synth.simulate_cohort(1, 5, side, SPEC, SkinArtefacts.none())[0]
    ev = evaluate(sim.trial, sim.truth, truth=sim.truth)
    for d in DIGITS:
        assert ev.oracle.digits[d].mean_mm <= 0.1
        assert ev.oracle.digits[d].n == sim.trial.n_frames
    tips = ev.oracle.posture.tips_in_palm_m
    np.testing.assert_allclose(ev.oracle.predicted_tips_m, tips, atol=1e-7)
    err = np.linalg.norm(ev.baseline.predicted_tips_m - ev.baseline.posture.tips_in_palm_m,
                         axis=-1) * 1000  # fmt: skip
    np.testing.assert_allclose(ev.baseline.error_mm, err, atol=1e-9)


def test_a_longer_phalanx_misses_the_tip(clean):
    """Tip left out of the IK: a distal phalanx 3 mm too long shows in that digit's error."""
    p = clean.truth.index
    wrong = clean.truth.with_digit("index", lengths_m=(*p.lengths_m[:2], p.lengths_m[2] + 0.003))
    ev = evaluate(clean.trial, wrong, truth=clean.truth)
    assert ev.model.tip_left_out["index"].mean_mm > ev.oracle.tip_left_out["index"].mean_mm + 1.0
    assert ev.model.digits["index"].mean_mm > ev.oracle.digits["index"].mean_mm + 0.3
    for d in ("middle", "ring", "little"):  # the other digits are unaffected
        assert ev.model.tip_left_out[d].mean_mm == pytest.approx(
            ev.oracle.tip_left_out[d].mean_mm, abs=0.05
        )


def test_fixed_coupling_is_stated(clean):
    ev = evaluate(clean.trial, clean.truth, coupling=2 / 3)
    data = ev.to_dict()
    for d in DIGITS:
        assert data["model"]["tip_left_out"]["coupling"][d] == [0.0, pytest.approx(2 / 3)]
    q = ev.model.strict_posture.q
    pip = q[:, ev.model.strict_posture.joint_names.index("middle_pip_flex")]
    dip = q[:, ev.model.strict_posture.joint_names.index("middle_dip_flex")]
    lo, hi = anth.JOINT_LIMITS_RAD["middle_dip_flex"]
    np.testing.assert_allclose(dip, np.clip(2 / 3 * pip, lo, hi), atol=1e-12)


def test_truth_wins_with_artefacts():
    """Default artefacts, two subjects, fitted on a grasp and a calibration motion: the oracle
    is at least as good as the fitted hand (+0.05 mm) and the fitted hand beats SANTOS, with
    both error definitions."""
    for sim, cal in synth.simulate_study(2, 11, "right", SPEC):
        fit = fit_trial([sim.trial, cal.trial], subject=sim.truth.subject)
        ev = evaluate(sim.trial, fit.params, sim.truth.hand_length_m, sim.truth.hand_breadth_m,
                      truth=sim.truth, truth_markers=oracle_markers(sim))  # fmt: skip
        o, m, b = ev.oracle, ev.model, ev.baseline
        assert o.grand_mean_mm <= m.grand_mean_mm + 0.05 < b.grand_mean_mm + 0.05
        assert o.tip_left_out_grand_mean_mm <= m.tip_left_out_grand_mean_mm + 0.05
        assert m.tip_left_out_grand_mean_mm < b.tip_left_out_grand_mean_mm


def test_format_table_shows_the_numbers(noisy_eval):
    _, ev = noisy_eval
    data = ev.to_dict()
    lines = format_table(data).splitlines()
    assert len(lines) == 9  # header, 6 rows, the two definitions
    assert lines[-2:] == [f"rows without *: {DEFINITION_TEXT['all_markers']}",
                          f"rows with *: {DEFINITION_TEXT['tip_left_out']}"]  # fmt: skip
    assert all(d in lines[0] for d in DIGITS)
    for k, row in enumerate(ROWS * 2):
        fields = lines[1 + k].split()
        block = data[row] if k < 3 else data[row]["tip_left_out"]
        assert fields[0] == row + ("*" if k >= 3 else "")
        assert float(fields[-1]) == pytest.approx(block["grand_mean_mm"], abs=0.005)
        means = [float(f) for f in fields[1:-1:2]]
        assert means == pytest.approx([block["digits"][d]["mean_mm"] for d in DIGITS],
                                      abs=0.005)  # fmt: skip
    assert len(format_table({**data, "oracle": None}).splitlines()) == 7


# ------------------------------------------------------------------ statistics and JSON
def test_digit_error_statistics_are_the_closed_form():
    """Protects ``DigitError.of``: NaN frames dropped; mean, population SD, median and the
    95th percentile (linear interpolation) of 1, 2, ..., 20 mm in closed form."""
    from handmodel.evaluation.accuracy import DigitError

    e = np.concatenate([[np.nan], np.arange(1.0, 21.0), [np.nan, np.inf]])
    got = DigitError.of(e)
    n = 20
    assert got.n == n and isinstance(got.n, int)
    assert got.mean_mm == pytest.approx((n + 1) / 2)
    assert got.sd_mm == pytest.approx(np.sqrt((n * n - 1) / 12))  # discrete uniform
    assert got.median_mm == pytest.approx(10.5)
    rank = 0.95 * (n - 1)  # 18.05: between the 19th and the 20th value
    assert got.p95_mm == pytest.approx(19 + (rank - 18))
    assert all(isinstance(v, float) for v in (got.mean_mm, got.sd_mm, got.median_mm,
                                               got.p95_mm))  # fmt: skip
    empty = DigitError.of(np.full(4, np.nan))
    assert empty.n == 0 and all(np.isnan(v) for v in (empty.mean_mm, empty.sd_mm,
                                                      empty.median_mm, empty.p95_mm))  # fmt: skip


def _summary(frames_not_converged):
    from handmodel.evaluation.accuracy import DigitError, ErrorSummary

    cells = {d: DigitError(m, 0.5, 10, m, m + 1) for d, m in zip(DIGITS, (9, 1, 2, 3, 4))}
    strict = {d: DigitError(m, 0.5, 10, m, m + 1) for d, m in zip(DIGITS, (10, 2, 4, 6, 8))}
    return ErrorSummary(
        name="model", source="fit:refined", digits=cells, grand_mean_mm=3.8,
        grand_mean_fingers_mm=2.5, error_mm=None, predicted_tips_m=None, tip_left_out=strict,
        coupling={d: (0.0, 0.5) for d in DIGITS}, marker_residual_mm={"WRIST": 1.0},
        frames_not_converged=frames_not_converged,
    )  # fmt: skip


def test_tip_left_out_grand_means_in_the_json():
    """Protects the tip-left-out grand means of the JSON: of the five digit means (10, 2, 4,
    6, 8 mm: 6 mm) and of the fingers II-V only (5 mm), and the count of frames that did not
    converge, written when known (0 included) and left out when not."""
    data = _summary(0).to_dict()
    assert data["tip_left_out"]["grand_mean_mm"] == pytest.approx(6.0)
    assert data["tip_left_out"]["grand_mean_fingers_mm"] == pytest.approx(5.0)
    assert data["tip_left_out"]["coupling"]["ring"] == [0.0, 0.5]
    assert data["frames_not_converged"] == 0
    assert _summary(3).to_dict()["frames_not_converged"] == 3
    assert "frames_not_converged" not in _summary(None).to_dict()


# ------------------------------------------------------------------ the measured coupling
def _posture(converged):
    """A posture whose distal joints follow known lines of their proximal ones (radians)."""
    from handmodel.motion.posture import Posture

    rng = np.random.default_rng(7)
    T = 40
    names = tuple(reversed(JOINT_NAMES))  # the order of q is the posture's own
    q = rng.uniform(-0.3, 0.3, (T, len(names)))
    col = {n: k for k, n in enumerate(names)}
    valid = np.ones((T, 5), dtype=bool)
    prox = np.linspace(-0.2, 0.8, T)
    lines = {"middle": (0.1, 0.5), "ring": (-0.05, 0.8), "little": (0.0, 0.6)}
    for f, (a, b) in lines.items():
        q[:, col[f"{f}_pip_flex"]] = prox
        q[:, col[f"{f}_dip_flex"]] = a + b * prox
    q[:, col["thumb_mcp_flex"]] = np.linspace(0.0, np.radians(9.0), T)  # barely moves
    valid[2:, 1] = False  # the index measured in two frames only
    valid[10:14, 2] = False  # the middle finger not measured in four frames ...
    q[10:14, col["middle_dip_flex"]] = 1.5  # ... where its angles are off the line
    if converged is not None:
        q[20:23, col["ring_dip_flex"]] = -0.4  # the IK did not converge in frames 20-22
    return Posture(names, q, valid, {}, None, None, None, None, None, converged=converged), lines


def test_measured_coupling_fits_the_line_over_measured_converged_frames():
    """Protects ``measured_coupling``: per digit the line ``distal = a + b * proximal`` (DIP
    from PIP, the thumb's IP from its MCP flexion) over the frames where the digit was
    measured and the IK converged; the published 2/3 through the origin for a digit with
    fewer than 3 such frames or a proximal range below 10 degrees; every digit present."""
    from handmodel.evaluation.accuracy import measured_coupling

    converged = np.ones(40, dtype=bool)
    converged[20:23] = False
    posture, lines = _posture(converged)
    got = measured_coupling(posture)
    assert list(got) == list(DIGITS)
    assert got["thumb"] == (0.0, pytest.approx(2 / 3))
    assert got["index"] == (0.0, pytest.approx(2 / 3))
    for f, ab in lines.items():
        assert got[f] == pytest.approx(ab, abs=1e-12), f
    # without convergence flags every measured frame counts: frames 20-22 pull the ring's line
    posture, _ = _posture(None)
    q = posture.q.copy()
    q[20:23, posture.joint_names.index("ring_dip_flex")] = -0.4
    posture = dataclasses.replace(posture, q=q)
    pip = q[:, posture.joint_names.index("ring_pip_flex")]
    dip = q[:, posture.joint_names.index("ring_dip_flex")]
    b, a = np.polyfit(pip, dip, 1)
    assert measured_coupling(posture)["ring"] == pytest.approx((a, b), abs=1e-12)
    assert measured_coupling(posture)["middle"] == pytest.approx(lines["middle"], abs=1e-12)


# ------------------------------------------------------------------ long trials, IK options
def test_frame_blocks_of_a_long_trial():
    """Protects the blocks of an evaluation without postures: the whole trial up to
    ``WHOLE_FRAMES`` frames (or with postures), else blocks of ``CHUNK_FRAMES`` whose short
    last one (under half a block) joins its neighbour."""
    from handmodel.evaluation.accuracy import CHUNK_FRAMES, WHOLE_FRAMES, _frame_chunks

    assert (CHUNK_FRAMES, WHOLE_FRAMES) == (2048, 8192)
    for n in (1, 500, 8192):
        assert _frame_chunks(n, False) == [(0, n)]
    assert _frame_chunks(50_000, True) == [(0, 50_000)]
    assert _frame_chunks(8193, False) == [(0, 2048), (2048, 4096), (4096, 6144), (6144, 8193)]
    assert _frame_chunks(9216, False) == [(0, 2048), (2048, 4096), (4096, 6144), (6144, 8192),
                                          (8192, 9216)]  # fmt: skip


def test_the_tip_left_out_ik_runs_with_the_callers_options(clean):
    """Protects the options of the tip-left-out IK: the caller's (every field), its fingertip
    markers excluded and the measured coupling, as when the IK is run directly with them."""
    from handmodel.evaluation.accuracy import evaluate_hand
    from handmodel.motion.ik import IKOptions, estimate_posture

    trial = clean.trial  # 180 frames: streams of one frame differ from the default's three
    hand = HandParameters.from_buchholz(clean.truth.hand_length_m, clean.truth.hand_breadth_m)
    base = {"loss": "huber", "scale_m": 0.001, "max_iterations": 8, "tolerance": 3e-3,
            "cost_tolerance": 1e-4, "weights": {"INDEX_PIP": 2.0}, "exclude": ("RING_DIP",),
            "stream_frames": 1, "stream_iterations": 1}  # fmt: skip
    summary = evaluate_hand(trial, hand, "model", options=IKOptions(**base))
    tips = tuple(f"{d.upper()}_TIP" for d in DIGITS)
    direct = estimate_posture(trial, hand, JOINT_NAMES, IKOptions(
        **{**base, "exclude": ("RING_DIP", *tips)}, coupling=summary.coupling))  # fmt: skip
    np.testing.assert_array_equal(summary.strict_posture.q, direct.q)
    np.testing.assert_array_equal(summary.strict_posture.converged, direct.converged)


def test_the_summary_holds_the_measured_coupling_and_the_tip_left_out_errors(noisy_eval):
    """Protects what ``evaluate_hand`` keeps with its postures (sampled survivors of ``make
    mutation`` dropped the usable frames of the coupling and the per-frame tip-left-out
    errors): the coupling fitted to its own all-marker posture (``measured_coupling``), and
    per frame the distance (mm) of each predicted fingertip marker of the tip-left-out IK
    from the measured one, NaN where the digit was not measured."""
    from handmodel.evaluation.accuracy import measured_coupling

    _, ev = noisy_eval
    for summary in (ev.model, ev.baseline, ev.oracle):
        want = measured_coupling(summary.posture)
        assert list(summary.coupling) == list(DIGITS)
        for d in DIGITS:
            assert summary.coupling[d] == pytest.approx(want[d], abs=1e-12), d
        strict = summary.strict_posture
        cols = [strict.model_labels.index(f"{d.upper()}_TIP") for d in DIGITS]
        dist = np.linalg.norm(strict.model_markers_in_palm_m[:, cols] - strict.tips_in_palm_m,
                              axis=-1) * 1000.0  # fmt: skip
        got = summary.tip_left_out_error_mm
        assert got.shape == (ev.model.posture.q.shape[0], 5)
        np.testing.assert_array_equal(np.isnan(got), ~strict.valid)
        np.testing.assert_allclose(got[strict.valid], dist[strict.valid], atol=1e-9)
    # the measured lines are not the published 2/3 through the origin
    assert any(abs(ev.model.coupling[d][1] - 2 / 3) > 0.01 for d in DIGITS)


def test_an_evaluation_without_postures_runs_the_ik_on_each_block(clean, monkeypatch):
    """Protects the blocks of a long trial (a sampled survivor of ``make mutation`` cut the
    trial into blocks even when the postures are kept): without postures, each IK (all
    markers, tip left out) runs on each block of ``CHUNK_FRAMES`` frames, and the statistics
    are those of the errors of the IK run here on each block alone, pooled over the blocks;
    with them, on the whole trial, whose postures the summary keeps."""
    from handmodel.evaluation import accuracy as E
    from handmodel.motion.ik import IKOptions, estimate_posture

    monkeypatch.setattr(E, "CHUNK_FRAMES", 64)
    monkeypatch.setattr(E, "WHOLE_FRAMES", 64)
    trial = clean.trial
    assert trial.n_frames == 180  # blocks 0-64, 64-128, 128-180
    hand = HandParameters.from_buchholz(clean.truth.hand_length_m, clean.truth.hand_breadth_m)
    calls = []

    def spy(part, *args, **kwargs):
        calls.append(part.n_frames)
        return estimate_posture(part, *args, **kwargs)

    monkeypatch.setattr(E, "estimate_posture", spy)
    kept = E.evaluate_hand(trial, hand, "model")
    assert calls == [180, 180]
    assert kept.posture.q.shape[0] == kept.strict_posture.q.shape[0] == 180
    assert kept.predicted_tips_m.shape == (180, 5, 3)
    calls.clear()
    got = E.evaluate_hand(trial, hand, "model", keep_postures=False)
    assert calls == [64, 64, 52] * 2
    tips = tuple(f"{d.upper()}_TIP" for d in DIGITS)
    strict_options = IKOptions(exclude=tips, coupling=got.coupling)
    err, serr, not_converged = [], [], 0
    for a, b in ((0, 64), (64, 128), (128, 180)):
        block = trial.slice_frames(a, b)
        for options, out in ((None, err), (strict_options, serr)):
            post = estimate_posture(block, hand, JOINT_NAMES, options)
            cols = [post.model_labels.index(t) for t in tips]
            out.append(np.where(post.valid, post.residuals_m[:, cols] * 1000.0, np.nan))
            if options is None:
                not_converged += int((~post.converged).sum())
    assert got.frames_not_converged == not_converged
    for which, e in (("digits", np.concatenate(err)), ("tip_left_out", np.concatenate(serr))):
        for k, d in enumerate(DIGITS):
            x = e[:, k][np.isfinite(e[:, k])]
            cell = getattr(got, which)[d]
            assert cell.n == x.size == trial.n_frames
            assert cell.mean_mm == pytest.approx(x.mean(), abs=1e-9), (which, d)
            assert cell.sd_mm == pytest.approx(x.std(), abs=1e-9), (which, d)
            assert cell.p95_mm == pytest.approx(np.percentile(x, 95), abs=1e-9), (which, d)
