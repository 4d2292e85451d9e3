"""Link-length estimation checked against simulated subjects whose true hands are known."""

from __future__ import annotations

import dataclasses
import math
import re

import numpy as np
import pytest

from handmodel.errors import FitError
from handmodel.estimate.fit import fit_trial
from handmodel.estimate.markerfit import combine_trials, too_little_motion
from handmodel.estimate.result import FitOptions, infer_side
from handmodel.hand import anthropometry as anth
from handmodel.names import DIGITS, FINGERS, WRIST_MARKER, digit_markers
from handmodel.simulate.synth import (
    GraspSpec,
    SkinArtefacts,
    sample_subject,
    simulate_cohort,
    simulate_grasp,
    simulate_study,
)

SHORT = GraspSpec(duration_s=4.0)
pytestmark = pytest.mark.fit  # `make mutation` runs these for fit.py only (seconds each)


def phalanx_errors_mm(params, truth) -> np.ndarray:
    """(5, 3) fitted minus true phalanx lengths, in mm."""
    return np.array(
        [np.subtract(params.digit(d).lengths_m, truth.digit(d).lengths_m) * 1000 for d in DIGITS]
    )


@pytest.mark.parametrize("side", ["right", "left"])
def test_noise_free_trials_recover_every_phalanx(side):
    """No noise, sliding or gaps, and the two stated priors true (the nail markers' height and
    the wrist marker's depth): every phalanx of three subjects within 0.05 mm, both methods."""
    rng = np.random.default_rng(3)
    ratio = FitOptions().nail_height_ratio
    for i in range(3):
        truth = sample_subject(rng, f"S{i + 1:02d}", side)
        truth = truth.replace(wrist_depth_m=FitOptions().wrist_depth_m)
        for d in DIGITS:
            truth = truth.with_digit(d, tip_height_m=ratio * truth.digit(d).marker_depths_m[2])
        sim = simulate_grasp(truth, rng, spec=SHORT, skin=SkinArtefacts.none())
        result = fit_trial(sim.trial)
        assert result.params.side == side
        for fit in (result, result.esm):
            err = phalanx_errors_mm(fit.params, sim.truth)
            assert np.abs(err).max() < 0.05, (sim.truth.subject, fit.method, err)


def test_noise_free_depths_and_mcp_centres_match_the_truth():
    sim = simulate_cohort(1, seed=5, spec=SHORT, skin=SkinArtefacts.none())[0]
    result = fit_trial(sim.trial, options=FitOptions(method="esm"))
    for d in FINGERS:
        fit, true = result.params.digit(d), sim.truth.digit(d)
        np.testing.assert_allclose(fit.marker_depths_m, true.marker_depths_m, atol=2e-4)
    # the MCP row in the palm frame: only the wrist depth prior may shift it, and rigidly
    rel_fit = np.subtract(result.params.index.base_in_palm_m, result.params.little.base_in_palm_m)
    rel_true = np.subtract(sim.truth.index.base_in_palm_m, sim.truth.little.base_in_palm_m)
    assert np.linalg.norm(rel_fit) == pytest.approx(np.linalg.norm(rel_true), abs=2e-4)


def test_grasp_and_calibration_with_artefacts_meet_half_a_millimetre():
    """Two subjects with noise 0.3 mm, skin sliding, compression and gaps."""
    errs, esm_errs = [], []
    for grasp, cal in simulate_study(2, seed=11, spec=SHORT):
        result = fit_trial([grasp.trial, cal.trial])
        errs.append(phalanx_errors_mm(result.params, grasp.truth))
        esm_errs.append(phalanx_errors_mm(result.esm.params, grasp.truth))
    rms = float(np.sqrt(np.mean(np.square(errs))))
    rms_esm = float(np.sqrt(np.mean(np.square(esm_errs))))
    assert rms < 0.5, rms
    assert rms < rms_esm  # the refined skin model must beat the paper's cost on sliding skin


def test_occluding_one_marker_in_a_fifth_of_the_frames_barely_moves_the_lengths():
    skin = SkinArtefacts(gaps=False)
    grasp, cal = simulate_study(1, seed=2, spec=SHORT, skin=skin)[0]
    full = fit_trial([grasp.trial, cal.trial])
    rng = np.random.default_rng(0)
    pos = grasp.trial.positions_m.copy()
    k = grasp.trial.index("INDEX_PIP")
    n = grasp.trial.n_frames
    start = int(rng.integers(0, n - n // 5))
    pos[start : start + n // 5, k] = np.nan  # one contiguous 20 % gap
    occluded = dataclasses.replace(grasp.trial, positions_m=pos)
    gapped = fit_trial([occluded, cal.trial])
    diff = np.abs(
        [
            np.subtract(gapped.params.digit(d).lengths_m, full.params.digit(d).lengths_m)
            for d in DIGITS
        ]
    )
    assert diff.max() < 2e-4, diff * 1000
    assert gapped.digits["index"].n_frames < full.digits["index"].n_frames


def test_still_hand_is_reported_not_silently_fitted():
    sim = simulate_cohort(1, seed=1, spec=SHORT, skin=SkinArtefacts(gaps=False))[0]
    still = sim.trial.slice_frames(0, 1).positions_m
    trial = dataclasses.replace(sim.trial, positions_m=np.repeat(still, 60, axis=0))
    result = fit_trial(trial)
    assert any("moves too little" in w for w in result.warnings)
    for d in DIGITS:
        assert not result.digits[d].identifiable
        assert all(not link.constrained for link in result.digits[d].links)
        np.testing.assert_allclose(
            result.params.digit(d).marker_depths_m, anth.NOMINAL_MARKER_DEPTH_M[d]
        )
        # the flagged links still report what was fitted: the lengths the hand carries
        links = result.digits[d].links
        np.testing.assert_allclose(
            [lk.length_m for lk in links[1:]], result.params.digit(d).lengths_m, rtol=1e-12
        )
        assert all("too little motion" in lk.note for lk in links)


def test_wrist_links_are_flagged_as_weakly_constrained():
    sim = simulate_cohort(1, seed=4, spec=SHORT)[0]
    result = fit_trial(sim.trial)
    for fit in result.digits.values():
        assert not fit.links[0].constrained and "wrist depth" in fit.links[0].note
        assert all(link.constrained for link in fit.links[1:])
    table = result.table()
    assert "weak:" in table
    header = table.splitlines()[0].split()
    assert header == ["digit", "link", "length", "mm", "95%", "CI", "mm", "frame", "SD", "mm",
                      "frames", "from", "interval", "rests", "on;", "note"]  # fmt: skip
    # one row per link: its length in mm, a note only on a weak link (sampled survivors of
    # ``make mutation`` printed metres / 1000 and flagged every constrained link)
    assert table.splitlines()[-1].startswith("from: markers = the marker fit")
    rows = [line.split() for line in table.splitlines()[1:-1] if line.split()[0] != "depths"]
    links = [(d, link) for d, fit in result.digits.items() for link in fit.links]
    assert len(rows) == len(links) == 20
    for fields, (d, link) in zip(rows, links):
        assert fields[:2] == [d, link.name]
        assert float(fields[2]) == pytest.approx(link.length_m * 1000.0, abs=0.005)
        assert float(fields[4]) == pytest.approx(link.sd_m * 1000.0, abs=0.005)
        assert fields[6] == "markers"
        assert len(fields) == (7 if link.constrained else 7 + len(f"weak: {link.note}".split()))


def test_same_seed_same_parameters_and_side_inference():
    sim = simulate_cohort(1, seed=8, spec=SHORT)[0]
    a = fit_trial(sim.trial, options=FitOptions(seed=4))
    b = fit_trial(sim.trial, options=FitOptions(seed=4))
    assert a.params.to_json() == b.params.to_json()
    left = simulate_cohort(1, seed=8, side="left", spec=SHORT)[0]
    assert infer_side(sim.trial) == "right" and infer_side(left.trial) == "left"
    nameless = dataclasses.replace(left.trial, side=None)
    assert fit_trial(nameless, options=FitOptions(method="esm")).params.side == "left"


def test_wrong_side_is_warned():
    sim = simulate_cohort(1, seed=8, spec=SHORT)[0]
    result = fit_trial(sim.trial, side="left", options=FitOptions(method="esm"))
    assert any("look like a right hand" in w for w in result.warnings)


def test_too_few_complete_frames_is_a_fit_error():
    sim = simulate_cohort(1, seed=8, spec=SHORT)[0]
    pos = sim.trial.positions_m.copy()
    pos[5:, sim.trial.index("RING_TIP")] = np.nan
    with pytest.raises(FitError, match="ring has only 5 frames"):
        fit_trial(dataclasses.replace(sim.trial, positions_m=pos))


def test_combined_trials_keep_every_frame_in_label_order():
    grasp, cal = simulate_study(1, seed=0, spec=SHORT)[0]
    reordered = cal.trial.select(tuple(reversed(cal.trial.labels)))
    both = combine_trials([grasp.trial, reordered])
    assert both.n_frames == grasp.trial.n_frames + cal.trial.n_frames
    np.testing.assert_array_equal(both.marker("INDEX_TIP")[grasp.trial.n_frames :],
                                  cal.trial.marker("INDEX_TIP"))  # fmt: skip


def test_options_are_validated():
    with pytest.raises(FitError, match="unknown fit method"):
        FitOptions(method="magic")
    with pytest.raises(FitError, match="depth bounds"):
        FitOptions(depth_bounds_m=(0.02, 0.01))
    with pytest.raises(FitError, match="along_prior_sd_m"):
        FitOptions(along_prior_sd_m=-0.001)
    for bad in ({"points": "keypoints"}, {"bootstrap": -1}):
        with pytest.raises(FitError) as exc:
            FitOptions(**bad)
        assert str(exc.value) == "points must be one of markers, centres and bootstrap >= 0"


def test_skin_model_is_kept_only_where_the_skin_slides():
    quiet = SkinArtefacts(sliding_m_per_rad=0.0, sliding_sd_m_per_rad=0.0, compression=0.0)
    sim = simulate_cohort(1, seed=6, spec=SHORT, skin=quiet)[0]
    result = fit_trial(sim.trial)
    assert not any(fit.skin_model for fit in result.digits.values())
    for d in DIGITS:  # the ESM solution, in the palm frame of one more pass
        fit, esm = result.params.digit(d), result.esm.params.digit(d)
        assert fit.lengths_m == esm.lengths_m and fit.marker_depths_m == esm.marker_depths_m
        np.testing.assert_allclose(fit.base_in_palm_m, esm.base_in_palm_m, atol=1e-5)
    grasp, cal = simulate_study(1, seed=6, spec=SHORT)[0]  # default skin: it slides
    sliding = fit_trial([grasp.trial, cal.trial])
    assert sum(fit.skin_model for fit in sliding.digits.values()) >= 3
    assert "(skin model)" in sliding.table()


def test_marker_offsets_along_the_digit_are_estimated_with_the_along_option():
    """Markers placed 1 mm proximal of the MCP bisector and 1 mm distal of the PIP's
    (noise-free grasp + calibration of our simulator): the default, which puts every marker
    on its bisector, makes the proximal phalanges 2 mm long; estimating the offsets
    (``along_prior_sd_m``) brings every finger phalanx within 0.8 mm."""
    from handmodel.hand.landmarks import flexion_axis, joint_tangents

    ((grasp, cal),) = simulate_study(1, 4, "right", SHORT, SkinArtefacts.none(), True)
    shift = np.array([-0.001, 0.001, 0.0])

    def moved(sim):
        pos, labels = sim.trial.positions_m.copy(), list(sim.trial.labels)
        z = np.broadcast_to([0.0, 0.0, 1.0], (pos.shape[0], 3))
        for k, d in enumerate(FINGERS, start=1):
            c = sim.centres_in_palm_m[:, k]
            t = joint_tangents(c, flexion_axis(d, c, z), z, sim.truth.digit(d).tip_height_m)
            t_lab = np.einsum("tij,tkj->tki", sim.palm_rotation, t * shift[None, :, None])
            for j, label in enumerate(digit_markers(d)[:3]):
                pos[:, labels.index(label)] += t_lab[:, j]
        return sim.trial.with_positions(pos)

    trials = [moved(grasp), moved(cal)]
    fingers = [d for d in DIGITS if d != "thumb"]
    errors = {}
    for sd in (0.0, 0.002):
        params = fit_trial(trials, options=FitOptions(along_prior_sd_m=sd)).params
        errors[sd] = phalanx_errors_mm(params, grasp.truth)[[DIGITS.index(d) for d in fingers]]
    assert errors[0.0][:, 0].min() > 1.5, errors[0.0]
    assert np.abs(errors[0.002]).max() < 0.8, errors[0.002]


def test_the_reported_cost_is_cost_1_of_the_reported_link_spread():
    """The paper's cost (1) for the ESM is the sum over frames and links of the squared
    deviation of each link's length from its mean: the frames times the sum of the reported
    per-link variances (population SD over the same frames)."""
    sim = simulate_cohort(1, seed=6, spec=SHORT)[0]
    esm = fit_trial(sim.trial, options=FitOptions(method="esm"))
    for d, fit in esm.digits.items():
        spread = fit.n_frames * sum(lk.sd_m**2 for lk in fit.links)
        assert fit.cost_m2 > 0
        np.testing.assert_allclose(fit.cost_m2, spread, rtol=1e-9, err_msg=d)


def test_the_per_frame_geometry_is_computed_in_bounded_chunks_of_frames(monkeypatch):
    """Chunked over frames, the centres of every frame are those of one pass over the whole
    trial, and no call sees more frames than the chunk allows (the memory bound)."""
    import handmodel.estimate.markerfit as fit_mod

    sim = simulate_cohort(1, seed=2, spec=SHORT, skin=SkinArtefacts(gaps=False))[0]
    whole = fit_trial(sim.trial, options=FitOptions(method="esm", max_frames=10_000))
    seen = []
    real = fit_mod.centres_from_markers

    def spy(digit, markers, *args, **kwargs):
        seen.append(markers.shape[-3])  # frames of this call
        return real(digit, markers, *args, **kwargs)

    monkeypatch.setattr(fit_mod, "CHUNK_FRAMES", 37)
    monkeypatch.setattr(fit_mod, "centres_from_markers", spy)
    chunked = fit_trial(sim.trial, options=FitOptions(method="esm", max_frames=10_000))
    assert sim.trial.n_frames > 37 and max(seen) <= 37
    assert chunked.params.to_json() == whole.params.to_json()


def test_a_least_squares_pass_evaluates_the_cost_at_most_its_cap():
    """Each refined digit is one least-squares pass: at most POLISH_MAX_EVALUATIONS residual
    evaluations, each with at most one forward-difference Jacobian (one row per parameter and
    one at the point), counted by the cost itself. Subject 3's little finger needs more than
    the cap when uncapped (490 rows measured), so the bound is reached, not idle."""
    from handmodel.estimate.markerfit import POLISH_MAX_EVALUATIONS

    sim = simulate_cohort(1, seed=3, spec=SHORT)[0]
    result = fit_trial(sim.trial)
    for d, fit in result.digits.items():
        rows_per_evaluation = 1 + (1 + fit.x.size)  # the residual, the Jacobian's rows
        assert fit.evaluations <= POLISH_MAX_EVALUATIONS * rows_per_evaluation, d


def test_the_palm_from_markers_is_not_filled_but_from_centres_it_is():
    """Protects ``fit._prepare``'s gap filling (a sampled survivor of ``make mutation``
    filled the markers' gaps too): from the MCP markers, a frame missing one has no palm frame
    (its digits wait for the centres); from the MCP centres, the rigid palm fills it."""
    from handmodel.estimate.markerfit import _prepare

    sim = simulate_cohort(1, seed=4, spec=GraspSpec(duration_s=0.5), skin=SkinArtefacts.none())[0]
    trial = sim.trial
    wrist = trial.marker(WRIST_MARKER)
    chains = {d: np.stack([trial.marker(m) for m in digit_markers(d)], axis=1)
              for d in DIGITS}  # fmt: skip
    chains["index"][5, 0] = np.nan  # INDEX_MCP occluded in frame 5
    s = sim.truth.mirror_sign
    from_markers = _prepare(wrist, chains, s, 0.02)
    assert np.isnan(from_markers.wrist_centre[5]).all()
    assert np.isfinite(np.delete(from_markers.wrist_centre, 5, axis=0)).all()
    mcp = {f: chains[f][:, 0] for f in ("index", "middle", "little")}
    from_centres = _prepare(wrist, chains, s, 0.02, mcp)
    assert np.isfinite(from_centres.wrist_centre).all()
    assert np.isfinite(from_centres.rotation).all()


def test_too_little_motion_never_reads_as_enough():
    # A 24.97 deg bend against 25 needed was printed "25 deg of bend, 25 needed".
    w = too_little_motion("ring", math.radians(24.97), math.radians(25.0))
    have, need = (float(x) for x in re.findall(r"([\d.]+) (?:deg of bend|needed)", w))
    assert have < need, w
    assert "ring" in w
