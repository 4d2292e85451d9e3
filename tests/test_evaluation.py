"""Tests of handmodel.evaluation: the JSON shape, exact errors in known cases, the baseline."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from handmodel import anthropometry as anth
from handmodel import synth
from handmodel.evaluation import evaluate, format_table
from handmodel.model import HandModel
from handmodel.parameters import HandParameters
from handmodel.posture import estimate_posture
from handmodel.synth import GraspSpec, SkinArtefacts

SPEC = GraspSpec(duration_s=3.0)
ROWS = ("model", "baseline", "oracle")


@pytest.fixture(scope="module")
def clean():
    """A noise-free simulated right hand."""
    return synth.simulate_cohort(1, 5, "right", SPEC, SkinArtefacts.none())[0]


@pytest.fixture(scope="module")
def noisy():
    """The default artefacts (noise, sliding, gaps)."""
    return synth.simulate_cohort(1, 5, "right", SPEC, SkinArtefacts())[0]


def _check_summary(summary: dict) -> None:
    assert set(anth.DIGITS) == set(summary["digits"])
    for d in anth.DIGITS:
        cell = summary["digits"][d]
        assert {"mean_mm", "sd_mm", "n"} <= set(cell)
        assert isinstance(cell["mean_mm"], float) and isinstance(cell["sd_mm"], float)
        assert isinstance(cell["n"], int) and not isinstance(cell["n"], bool)
    assert isinstance(summary["grand_mean_mm"], float)


def test_json_shape(noisy):
    ev = evaluate(noisy.trial, noisy.truth, truth=noisy.truth, trial_name="S01.trc")
    data = ev.to_dict()
    assert data["subject"] == noisy.truth.subject and data["trial"] == "S01.trc"
    for row in ROWS:
        _check_summary(data[row])
    again = json.loads(ev.to_json())
    assert again == json.loads(json.dumps(data))
    no_truth = evaluate(noisy.trial, noisy.truth).to_dict()
    assert no_truth["oracle"] is None
    _check_summary(no_truth["model"])
    _check_summary(no_truth["baseline"])


def test_truth_as_model_on_clean_data_is_exact(clean):
    ev = evaluate(clean.trial, clean.truth, truth=clean.truth)
    n = clean.trial.n_frames
    for row in ("model", "oracle"):
        summary = getattr(ev, row)
        for d in anth.DIGITS:
            assert summary.digits[d].mean_mm < 1e-3, (row, d)
            assert summary.digits[d].n == n
        assert summary.grand_mean_mm < 1e-3
    assert ev.baseline.grand_mean_mm > 1.0  # Buchholz is not this subject's hand


def test_known_length_errors_give_known_tip_errors(clean):
    """Postures use directions only, so a phalanx 3 mm too long misses the tip by 3 mm. Every
    digit gets its own error, so that a grand mean over the wrong digits cannot agree."""
    p = clean.truth
    wrong = p
    for d, (segment, mm) in {"thumb": (2, 1.0), "index": (2, 3.0), "middle": (0, 2.0),
                             "ring": (1, 4.0), "little": (2, 7.0)}.items():  # fmt: skip
        lengths = list(p.digit(d).lengths_m)
        lengths[segment] += mm / 1000
        wrong = wrong.with_digit(d, lengths_m=tuple(lengths))
    ev = evaluate(clean.trial, wrong, truth=clean.truth)
    expected = {"thumb": 1.0, "index": 3.0, "middle": 2.0, "ring": 4.0, "little": 7.0}
    for d, mm in expected.items():
        assert ev.model.digits[d].mean_mm == pytest.approx(mm, abs=1e-6), d
        assert ev.model.digits[d].sd_mm == pytest.approx(0.0, abs=1e-6), d
    assert ev.model.grand_mean_mm == pytest.approx(17.0 / 5, abs=1e-6)
    assert ev.model.grand_mean_fingers_mm == pytest.approx(16.0 / 4, abs=1e-6)  # II-V
    assert ev.oracle.grand_mean_mm < 1e-3


def test_digit_means_match_a_recomputation(noisy):
    """Mean, SD, n and the grand mean, recomputed from the trial and the model's FK."""
    params = HandParameters.from_buchholz(0.185, 0.084, subject="S01").replace(
        wrist_depth_m=noisy.truth.wrist_depth_m
    )
    ev = evaluate(noisy.trial, params, truth=noisy.truth)
    model = HandModel.from_parameters(params)
    post = ev.posture
    predicted = model.fingertips(post.q)
    np.testing.assert_allclose(ev.model.predicted_tips_m, predicted, atol=1e-12)
    # measured tips: the tip markers taken into the estimated palm frame, here with numpy
    tips = np.stack([noisy.trial.marker(anth.digit_markers(d)[3]) for d in anth.DIGITS], axis=1)
    local = np.einsum("tji,tkj->tki", post.palm_rotation, tips - post.palm_origin_m[:, None])
    seen = np.isfinite(noisy.trial.positions_m).all(axis=2).all(axis=1)
    np.testing.assert_allclose(local[seen], post.tips_in_palm_m[seen], atol=1e-12)
    means = []
    for k, d in enumerate(anth.DIGITS):
        cols = [noisy.trial.index(m) for m in anth.digit_markers(d)]
        ok = post.valid[:, k]
        assert not ok[~np.isfinite(noisy.trial.positions_m[:, cols]).all(axis=(1, 2))].any()
        e = [1000 * math.dist(a, b) for a, b, v in zip(predicted[:, k], local[:, k], ok) if v]
        cell = ev.model.digits[d]
        assert cell.n == len(e) > 0
        assert cell.mean_mm == pytest.approx(sum(e) / len(e), rel=1e-9)
        assert cell.sd_mm == pytest.approx(float(np.std(e)), rel=1e-6)
        means.append(cell.mean_mm)
    assert ev.model.grand_mean_mm == pytest.approx(sum(means) / 5, rel=1e-12)
    assert ev.model.grand_mean_fingers_mm == pytest.approx(sum(means[1:]) / 4, rel=1e-12)
    # the other rows' grand means, from FK of their own hands (baseline: Buchholz hand on the
    # model's postures; oracle: the truth on its own postures), never from the rows' digits
    truth_model = HandModel.from_parameters(noisy.truth)
    truth_post = estimate_posture(noisy.trial, noisy.truth, truth_model.joint_names)
    rows = {
        "baseline": (HandModel.from_parameters(ev.baseline_params).fingertips(post.q), post),
        "oracle": (truth_model.fingertips(truth_post.q), truth_post),
    }
    for row, (tips, p) in rows.items():
        err = np.linalg.norm(tips - p.tips_in_palm_m, axis=-1) * 1000
        digit_means = [err[p.valid[:, k], k].mean() for k in range(5)]
        s = getattr(ev, row)
        assert s.grand_mean_mm == pytest.approx(np.mean(digit_means), rel=1e-9), row
        assert s.grand_mean_fingers_mm == pytest.approx(np.mean(digit_means[1:]), rel=1e-9), row


def test_baseline_is_the_buchholz_hand_of_the_given_size(noisy):
    ev = evaluate(noisy.trial, noisy.truth, 0.19, 0.086, truth=noisy.truth)
    assert ev.baseline_size == {"how": "given", "hand_length_m": 0.19, "hand_breadth_m": 0.086}
    buch = HandModel.from_parameters(HandParameters.from_buchholz(0.19, 0.086, side="right"))
    predicted = buch.fingertips(ev.posture.q)
    np.testing.assert_allclose(ev.baseline.predicted_tips_m, predicted, atol=1e-12)
    err = np.linalg.norm(predicted - ev.posture.tips_in_palm_m, axis=-1) * 1000
    for k, d in enumerate(anth.DIGITS):
        e = err[ev.posture.valid[:, k], k]
        assert ev.baseline.digits[d].mean_mm == pytest.approx(e.mean(), rel=1e-9), d
        assert ev.baseline.digits[d].n == e.size
    # the baseline's size changes the baseline, never the model
    other = evaluate(noisy.trial, noisy.truth, 0.17, 0.078)
    assert other.model.to_dict() == ev.model.to_dict()
    assert other.baseline.grand_mean_mm != ev.baseline.grand_mean_mm


def test_baseline_size_defaults_to_the_models(noisy):
    ev = evaluate(noisy.trial, noisy.truth)
    size = ev.baseline_size
    assert size["how"] == "measured from the markers"
    assert size["hand_length_m"] == noisy.truth.hand_length_m
    given = evaluate(
        noisy.trial, noisy.truth, noisy.truth.hand_length_m, noisy.truth.hand_breadth_m
    )
    assert given.baseline.to_dict() == ev.baseline.to_dict()


def test_baseline_size_reports_what_the_baseline_used(noisy):
    ev = evaluate(noisy.trial, noisy.truth, hand_length_m=0.20)
    size = ev.baseline_size
    buch = HandModel.from_parameters(
        HandParameters.from_buchholz(size["hand_length_m"], size["hand_breadth_m"])
    )
    np.testing.assert_allclose(
        ev.baseline.predicted_tips_m, buch.fingertips(ev.posture.q), atol=1e-12
    )


def test_left_hand_evaluates_like_the_right(clean):
    left = synth.simulate_cohort(1, 5, "left", SPEC, SkinArtefacts.none())[0]
    ev_r = evaluate(clean.trial, clean.truth, 0.19, 0.086, truth=clean.truth)
    ev_l = evaluate(left.trial, left.truth, 0.19, 0.086, truth=left.truth)
    for d in anth.DIGITS:
        assert ev_l.model.digits[d].mean_mm < 1e-3
        assert ev_l.baseline.digits[d].mean_mm == pytest.approx(
            ev_r.baseline.digits[d].mean_mm, abs=1e-6
        )


def test_format_table_shows_the_numbers(noisy):
    data = evaluate(noisy.trial, noisy.truth, truth=noisy.truth).to_dict()
    lines = format_table(data).splitlines()
    assert len(lines) == 4
    assert all(d in lines[0] for d in anth.DIGITS)
    for row, line in zip(ROWS, lines[1:]):
        fields = line.split()
        assert fields[0] == row
        assert float(fields[-1]) == pytest.approx(data[row]["grand_mean_mm"], abs=0.005)
        means = [float(f) for f in fields[1:-1:2]]
        assert means == pytest.approx(
            [data[row]["digits"][d]["mean_mm"] for d in anth.DIGITS], abs=0.005
        )
    assert len(format_table({**data, "oracle": None}).splitlines()) == 3
