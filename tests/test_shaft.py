"""The shaft protocol (docs/method.md, "The shaft protocol"): its marker set, both simulators'
shaft markers, and the fit that estimates each joint marker's offset along the digit."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from helpers import assert_evaluated_on_the_paper_markers, marker_in_palm

from handmodel.estimate.fit import fit_trial
from handmodel.estimate.result import FitOptions
from handmodel.estimate.shaftfit import pairs, shaft_chains
from handmodel.names import DIGITS, SHAFT_CHAIN_POSITION, SHAFT_MARKERS, shaft_markers
from handmodel.simulate import studies, synth
from handmodel.trials.formats import load_trial, write_trial
from handmodel.trials.markerset import MarkerSet

SPEC = synth.GraspSpec(duration_s=4.0, rate_hz=60.0, cycles=2)
CLEAN = synth.SkinArtefacts.none()


def test_the_shaft_marker_set_names_a_marker_on_every_bone():
    ms = MarkerSet.from_name("shaft")
    assert len(SHAFT_MARKERS) == 19 and len(ms.required) == 40
    assert ms.kind("INDEX_PIP") == "skin"
    assert ms.segment("INDEX_MC_SHAFT") == "palm"
    assert ms.segment("INDEX_MP_SHAFT") == "index_middle"
    assert ms.segment("THUMB_MC_SHAFT") == "thumb_metacarpal"
    assert ms.segment("THUMB_DP_SHAFT") == "thumb_distal"
    # the thumb's CMC is not paired (a saddle joint); every other bone end is
    assert (0, 0) not in pairs("thumb") and (0, 0) in pairs("index")


@pytest.mark.parametrize("fmt", ["trc", "c3d"])
def test_the_marker_set_reads_from_trc_and_c3d_by_its_labels(tmp_path, fmt):
    sim = studies.simulate_study(1, 3, "right", SPEC, None, False, "ours", "shaft")[0][0]
    path = tmp_path / f"s.{fmt}"
    write_trial(sim.trial, path)
    back = load_trial(path, markerset="shaft")
    assert back.kind("LITTLE_DP_SHAFT") == "segment"
    chains = shaft_chains(back, DIGITS)
    assert chains is not None and set(chains) == set(DIGITS)
    assert set(shaft_chains(back)) == set(DIGITS[1:])  # the fit uses the fingers' (shaftfit)
    for d in DIGITS:
        expect = np.stack([sim.trial.marker(m) for m in shaft_markers(d)], axis=1)
        np.testing.assert_allclose(chains[d], expect, atol=1e-6, equal_nan=True)


def test_the_paper_markers_do_not_change_with_the_shaft_set():
    paper = studies.simulate_study(1, 4, "right", SPEC, None, True, "ours", "paper")[0]
    shaft = studies.simulate_study(1, 4, "right", SPEC, None, True, "ours", "shaft")[0]
    for a, b in zip(paper, shaft):
        np.testing.assert_array_equal(b.trial.positions_m[:, :21], a.trial.positions_m)
        assert b.trial.labels[21:] == SHAFT_MARKERS


def _bone_ends(sim, d: str, i: int) -> tuple[np.ndarray, np.ndarray]:
    c = sim.centres_in_palm_m[:, DIGITS.index(d)]
    if i == 0:
        return np.zeros_like(c[:, 0]), c[:, 0]
    return c[:, i - 1], c[:, i]


def test_our_shaft_markers_sit_on_the_skin_over_the_bone_they_name():
    """Rigid on the bone without artefacts (constant distances to both of its ends), over its
    shaft (projection inside the bone), dorsal of it by about a marker depth."""
    sim = studies.simulate_study(1, 5, "right", SPEC, CLEAN, False, "ours", "shaft")[0][0]
    for d in DIGITS:
        depths = np.array(sim.truth.digit(d).marker_depths_m)
        for label, i in zip(shaft_markers(d), SHAFT_CHAIN_POSITION[d]):
            m = marker_in_palm(sim, label)
            a, b = _bone_ends(sim, d, i)
            for end in (a, b):
                assert np.ptp(np.linalg.norm(m - end, axis=-1)) < 1e-9, label
            u = b - a
            t = np.sum((m - a) * u, axis=-1) / np.sum(u * u, axis=-1)
            assert np.all((t > 0.15) & (t < 0.7)), label
            off = np.linalg.norm(m - (a + t[:, None] * u), axis=-1)
            # the distal bone's end here is the nail marker, above the bone's axis
            low = 0.5 * depths.min() - (sim.truth.digit(d).tip_height_m if i == 3 else 0.0)
            assert np.all((off > low) & (off < depths.max())), label


def test_myohand_shaft_markers_sit_on_the_skin_of_the_bone_they_name():
    """On MyoHand: a tissue thickness off the named bone's own mesh, nearer to it than to any
    other bone, and rigid on it without artefacts (constant distance to the bone's anchors)."""
    pytest.importorskip("mujoco")
    pytest.importorskip("myo_sim")
    from handmodel.simulate.myohand import body_vertices
    from handmodel.simulate.myohand.model import _CHAINS
    from handmodel.simulate.myohand.placement import _poses
    from handmodel.simulate.myohand.shaft import LIFT_MEAN_M, place_shaft_markers, shaft_world
    from handmodel.simulate.myohand.subject import subject_model

    sim = studies.simulate_study(1, 2, "right", SPEC, CLEAN, False, "myohand", "shaft")[0][0]
    model = subject_model(sim.subject_info)
    rng = np.random.default_rng(0)
    markers = place_shaft_markers(model, rng, CLEAN)
    world = shaft_world(model, markers, sim.q[::10])
    xpos, xmat, _, _ = _poses(model, sim.q[::10])
    bones = {b for chain in _CHAINS.values() for b in chain}
    body_ids = {b: model.body(b).id for b in bones}
    for k, sm in enumerate(markers):
        near = {}
        for b in bones:
            v = xpos[0, body_ids[b]] + body_vertices(model, b) @ xmat[0, body_ids[b]].T
            near[b] = np.min(np.linalg.norm(v - world[0, k], axis=1))
        assert min(near, key=near.get) == sm.body, sm.label
        assert 0.002 <= near[sm.body] <= LIFT_MEAN_M + 0.002, sm.label
        b = body_ids[sm.body]
        in_body = np.einsum("tji,tj->ti", xmat[:, b], world[:, k] - xpos[:, b])
        assert np.ptp(in_body, axis=0).max() < 1e-9, sm.label


def _misplaced(sim, digit: str, joint: int, s: float):
    """The simulated trial with one joint marker moved ``s`` along the digit (the true
    half-angle frame's direction: the mean of the true segment directions at that joint)."""
    k = DIGITS.index(digit)
    c = sim.centres_in_palm_m[:, k]
    prev = c[:, joint] - (c[:, joint - 1] if joint else np.zeros_like(c[:, 0]))
    if joint == 0:  # the base joint's proximal side: the palm's x-y plane toward the MCP
        prev = prev * np.array([1.0, 1.0, 0.0])
    nxt = c[:, joint + 1] - c[:, joint]
    t = prev / np.linalg.norm(prev, axis=-1, keepdims=True)
    t = t + nxt / np.linalg.norm(nxt, axis=-1, keepdims=True)
    t = t / np.linalg.norm(t, axis=-1, keepdims=True)
    lab = np.einsum("tij,tj->ti", sim.palm_rotation, t)
    x = sim.trial.positions_m.copy()
    label = f"{digit.upper()}_{('MCP', 'PIP', 'DIP')[joint]}"
    x[:, sim.trial.labels.index(label)] += s * lab
    return dataclasses.replace(sim.trial, positions_m=x)


def test_the_fit_recovers_a_known_misplacement_from_the_shaft_markers():
    """A PIP marker stuck 2 mm distal of its joint on an exact trial: the paper's markers take
    it for a longer proximal and a shorter middle phalanx; with the shaft markers the fit
    finds the offset and the lengths."""
    s = 0.002
    out = {}
    for markerset in ("paper", "shaft"):
        grasp, cal = studies.simulate_study(1, 6, "right", SPEC, CLEAN, True, "ours", markerset)[0]
        trials = [_misplaced(grasp, "index", 1, s), _misplaced(cal, "index", 1, s)]
        r = fit_trial(trials, options=FitOptions())
        err = np.array(r.params.digit("index").lengths_m) - grasp.truth.digit("index").lengths_m
        out[markerset] = (err, r.digits["index"].x)
    paper_err, _ = out["paper"]
    assert paper_err[0] > 0.0015 and paper_err[1] < -0.0015  # what the paper's set cannot see
    shaft_err, x = out["shaft"]
    assert abs(x[10] - s) < 0.0004  # the PIP marker's fitted offset along the digit
    assert np.max(np.abs(shaft_err)) < 0.0004


def test_the_intervals_of_a_shaft_fit_rest_on_the_data_not_on_the_placement_prior():
    grasp, cal = studies.simulate_study(1, 7, "right", SPEC, None, True, "ours", "shaft")[0]
    r = fit_trial([grasp.trial, cal.trial], options=FitOptions(bootstrap=50))
    by = r.params.digit("index").links_sd_by_source_m
    # with the paper's markers placement is ~1.5 mm of SD on a phalanx; here the data tell it
    assert max(by["placement"][1:]) < 0.0008
    ci = np.array(r.params.digit("index").links_ci95_m[1:])
    assert np.all(ci[:, 1] - ci[:, 0] < 0.006)


def test_the_fitted_hand_carries_its_shaft_markers_and_the_ik_poses_them():
    """The shaft markers join the fitted hand's marker model rigid on their links, the joint
    markers at their fitted offsets; the IK then explains the shaft markers as well as the
    paper's (our simulator, default artefacts)."""
    from handmodel.motion.ik import solve

    grasp, cal = studies.simulate_study(1, 8, "right", SPEC, None, True, "ours", "shaft")[0]
    p = fit_trial([grasp.trial, cal.trial], options=FitOptions()).params
    kinds = {m.label: (m.kind, m.link) for m in p.markers.placements}
    assert kinds["INDEX_PP_SHAFT"] == ("segment", "index_proximal")
    assert kinds["RING_MC_SHAFT"] == ("segment", "palm")
    assert all(label in kinds for label in SHAFT_MARKERS)
    post = solve(grasp.trial, p)
    shaft = [i for i, lab in enumerate(post.model_labels) if lab in SHAFT_MARKERS]
    paper = [i for i, lab in enumerate(post.model_labels) if lab not in SHAFT_MARKERS]
    assert len(shaft) == 19
    assert np.nanmedian(post.residuals_m[:, shaft]) < 0.001
    assert np.nanmedian(post.residuals_m[:, shaft]) < 1.5 * np.nanmedian(post.residuals_m[:, paper])


def test_the_evaluation_compares_every_hand_on_the_same_markers():
    """The shaft markers sit on the fitted hand alone: the evaluation leaves them out, so the
    fitted hand, the baseline and the oracle are posed on the same (the paper's) markers."""
    grasp, cal = studies.simulate_study(1, 9, "right", SPEC, None, True, "ours", "shaft")[0]
    p = fit_trial([grasp.trial, cal.trial], options=FitOptions()).params
    assert_evaluated_on_the_paper_markers(grasp, p)


def test_the_viewer_shows_a_shaft_trial_with_the_markers_it_was_posed_on():
    """``handmodel view`` of a shaft trial refused it ("40 marker labels for 21 markers"): the
    viewer took the trial's labels for the posture's markers, posed on the paper's 21. It shows
    those 21 first (the posture's own), then the shaft markers."""
    from handmodel.apps.study import viewer_data
    from handmodel.evaluation.accuracy import evaluate

    grasp, cal = studies.simulate_study(1, 9, "right", SPEC, None, True, "ours", "shaft")[0]
    p = fit_trial([grasp.trial, cal.trial], options=FitOptions()).params
    ev = evaluate(grasp.trial, p, truth=grasp.oracle_hand())
    data = viewer_data(grasp.trial, ev)
    assert data.marker_labels[:21] == tuple(grasp.trial.labels[:21])
    assert set(data.marker_labels[21:]) == set(grasp.trial.labels[21:])  # the shaft markers too
    index = grasp.trial.labels.index("INDEX_TIP")
    got = data.markers_m[:, data.marker_labels.index("INDEX_TIP")]
    want = ev.posture.markers_in_palm_m[:, index]
    np.testing.assert_array_equal(got, want)


def _true_along_offsets(sim) -> np.ndarray:
    """(4, 3) the finger joint markers' mean offsets along the digit from MyoHand's TRUE joint
    centres (its anchors), in the fit's half-angle frame built from those centres."""
    from handmodel.hand import landmarks as lm
    from handmodel.names import FINGERS, digit_markers

    out = []
    for f in FINGERS:
        c = sim.centres_in_palm_m[:, DIGITS.index(f)]
        m = np.stack([marker_in_palm(sim, lab) for lab in digit_markers(f)], axis=1)
        z = np.broadcast_to([0.0, 0.0, 1.0], (c.shape[0], 3))
        a = lm.flexion_axis(f, c, z)
        h = FitOptions().nail_height_ratio * float(np.linalg.norm(m[0, 2] - c[0, 2]))
        t = lm.joint_tangents(c, a, z, h)
        out.append(np.einsum("tji,tji->tj", m[:, :3] - c[:, :3], t).mean(axis=0))
    return np.array(out)


def test_each_joints_own_axis_lets_the_fit_find_myohands_marker_offsets(monkeypatch):
    """MyoHand's finger axes are 13-16 degrees from the fit's one axis per digit: held to that
    axis the fit takes the tilt for misplaced PIP markers; with each joint's axis fitted it
    finds MyoHand's true offsets (from its own anchors; artefact-free grasp + calibration)."""
    pytest.importorskip("mujoco")
    pytest.importorskip("myo_sim")
    from handmodel.estimate import markerfit
    from handmodel.names import FINGERS

    grasp, cal = studies.simulate_study(1, 0, "right", SPEC, CLEAN, True, "myohand", "shaft")[0]
    truth = _true_along_offsets(grasp)

    def pip_error(tilt_sd):
        monkeypatch.setattr(markerfit, "AXIS_TILT_PRIOR_SD_RAD", tilt_sd)
        r = fit_trial([grasp.trial, cal.trial], options=FitOptions())
        fitted = np.array([r.digits[f].x[9:12] for f in FINGERS])
        return np.sqrt(np.mean((fitted - truth)[:, 1] ** 2))

    tilted = pip_error(markerfit.AXIS_TILT_PRIOR_SD_RAD)
    one_axis = pip_error(1e-9)  # the tilts held at zero
    assert tilted < 0.00015 and one_axis > 2 * tilted  # 0.08 and 0.20 mm
