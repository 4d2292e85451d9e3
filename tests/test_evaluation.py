"""Tests of handmodel.evaluation: the JSON shape, exact cases, and the ranking of hands."""

from __future__ import annotations

import json

import numpy as np
import pytest

from handmodel import anthropometry as anth
from handmodel import synth
from handmodel.evaluation import evaluate, format_table, oracle_markers
from handmodel.fit import fit_trial
from handmodel.synth import GraspSpec, SkinArtefacts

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
        assert set(anth.DIGITS) == set(block["digits"])
        for d in anth.DIGITS:
            cell = block["digits"][d]
            assert {"mean_mm", "sd_mm", "n", "median_mm", "p95_mm"} <= set(cell)
            assert isinstance(cell["n"], int) and not isinstance(cell["n"], bool)
        assert isinstance(block["grand_mean_mm"], float)
    assert set(summary["tip_left_out"]["coupling"]) == set(anth.DIGITS)
    assert set(anth.REQUIRED_MARKERS) <= set(summary["marker_residual_median_mm"])


def test_json_shape(noisy_eval):
    sim, ev = noisy_eval
    data = ev.to_dict()
    assert data["subject"] == sim.truth.subject and data["trial"] == "S01.trc"
    for row in ROWS:
        _check_summary(data[row])
    assert json.loads(ev.to_json()) == json.loads(json.dumps(data))
    no_truth = evaluate(sim.trial, sim.truth).to_dict()
    assert no_truth["oracle"] is None


@pytest.mark.parametrize("side", ["right", "left"])
def test_oracle_on_artefact_free_data_is_exact(side):
    """Artefact-free: the oracle's fingertip error (all markers) is below 0.1 mm, and the
    per-frame error is the distance between the IK's tip marker and the measured one."""
    sim = synth.simulate_cohort(1, 5, side, SPEC, SkinArtefacts.none())[0]
    ev = evaluate(sim.trial, sim.truth, truth=sim.truth)
    for d in anth.DIGITS:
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
    for d in anth.DIGITS:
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
    assert len(lines) == 8
    assert all(d in lines[0] for d in anth.DIGITS)
    for k, row in enumerate(ROWS * 2):
        fields = lines[1 + k].split()
        block = data[row] if k < 3 else data[row]["tip_left_out"]
        assert fields[0] == row + ("*" if k >= 3 else "")
        assert float(fields[-1]) == pytest.approx(block["grand_mean_mm"], abs=0.005)
        means = [float(f) for f in fields[1:-1:2]]
        assert means == pytest.approx([block["digits"][d]["mean_mm"] for d in anth.DIGITS],
                                      abs=0.005)  # fmt: skip
    assert len(format_table({**data, "oracle": None}).splitlines()) == 6
