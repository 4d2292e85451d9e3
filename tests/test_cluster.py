"""The cluster protocol (docs/method.md, "The cluster protocol"): its marker set, both
simulators' clusters, the estimator of the phalanges' lengths from the clusters' joint
centres, its intervals, and the fit that carries them."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from helpers import assert_evaluated_on_the_paper_markers, marker_in_palm

from handmodel.estimate import clusterbootstrap, clusterfit
from handmodel.estimate.fit import fit_trial
from handmodel.estimate.markerfit import combine_trials
from handmodel.estimate.result import FitOptions
from handmodel.names import (
    CLUSTER_MARKERS,
    DIGITS,
    PALM_CLUSTER_MARKERS,
    cluster_markers,
)
from handmodel.simulate import studies, synth
from handmodel.trials.formats import load_trial, write_trial
from handmodel.trials.markerset import MarkerSet

SPEC = synth.GraspSpec(duration_s=4.0, rate_hz=60.0, cycles=2)
CLEAN = synth.SkinArtefacts.none()
EXTRA = PALM_CLUSTER_MARKERS + CLUSTER_MARKERS


def test_the_cluster_marker_set_names_a_triad_on_every_phalanx():
    ms = MarkerSet.from_name("cluster")
    assert len(CLUSTER_MARKERS) == 45 and len(ms.required) == 70
    assert cluster_markers("index")[0] == ("INDEX_PP_C1", "INDEX_PP_C2", "INDEX_PP_C3")
    assert ms.segment("INDEX_MC_SHAFT") == "palm"
    assert ms.segment("INDEX_MP_C2") == "index_middle"
    assert ms.segment("THUMB_MC_C3") == "thumb_metacarpal"
    assert ms.segment("LITTLE_DP_C1") == "little_distal"
    assert ms.kind("THUMB_PP_C1") == "segment" and ms.kind("INDEX_PIP") == "skin"


def test_the_paper_markers_do_not_change_with_the_cluster_set(tmp_path):
    paper = studies.simulate_study(1, 4, "right", SPEC, None, True, "ours", "paper")[0]
    clus = studies.simulate_study(1, 4, "right", SPEC, None, True, "ours", "cluster")[0]
    for a, b in zip(paper, clus):
        np.testing.assert_array_equal(b.trial.positions_m[:, :21], a.trial.positions_m)
        assert b.trial.labels[21:] == EXTRA
    path = tmp_path / "s.trc"
    write_trial(clus[0].trial, path)
    back = load_trial(path, markerset="cluster")
    assert clusterfit.has_clusters(back) and back.kind("RING_DP_C3") == "segment"
    np.testing.assert_allclose(back.marker("RING_DP_C3"), clus[0].trial.marker("RING_DP_C3"),
                               atol=1e-6, equal_nan=True)  # fmt: skip


def _rigid_in(points: np.ndarray, ends) -> None:
    """Every distance among the points and to the bone's ends is constant over the frames."""
    pts = [points[:, k] for k in range(points.shape[1])] + list(ends)
    for i in range(len(pts)):
        for j in range(i + 1, len(pts)):
            assert np.ptp(np.linalg.norm(pts[i] - pts[j], axis=-1)) < 1e-9


def test_our_clusters_are_rigid_on_the_bone_they_name():
    sim = studies.simulate_study(1, 5, "right", SPEC, CLEAN, False, "ours", "cluster")[0][0]
    for d in DIGITS:
        c = sim.centres_in_palm_m[:, DIGITS.index(d)]
        for k, bone in enumerate(cluster_markers(d)):
            pts = np.stack([marker_in_palm(sim, lab) for lab in bone], axis=1)
            _rigid_in(pts, (c[:, k], c[:, k + 1]))
            spread = np.linalg.norm(pts[0, 0] - pts[0, 1])
            assert 0.011 < spread < 0.013  # 6 mm to either side of the bone


def test_myohand_clusters_are_rigid_on_the_bone_they_name():
    pytest.importorskip("mujoco")
    pytest.importorskip("myo_sim")
    from handmodel.simulate.myohand.cluster import cluster_markers_on_bones
    from handmodel.simulate.myohand.placement import _poses
    from handmodel.simulate.myohand.shaft import place_shaft_markers, shaft_world
    from handmodel.simulate.myohand.subject import subject_model

    sim = studies.simulate_study(1, 2, "right", SPEC, CLEAN, False, "myohand", "cluster")[0][0]
    model = subject_model(sim.subject_info)
    markers = cluster_markers_on_bones(place_shaft_markers(model, np.random.default_rng(0),
                                                           CLEAN))  # fmt: skip
    assert tuple(m.label for m in markers) == EXTRA
    world = shaft_world(model, markers, sim.q[::10])
    xpos, xmat, _, _ = _poses(model, sim.q[::10])
    names = {m.body for m in markers}
    assert len(names) == 19  # a body per triad and per finger metacarpal
    for k, m in enumerate(markers):
        b = model.body(m.body).id
        in_body = np.einsum("tji,tj->ti", xmat[:, b], world[:, k] - xpos[:, b])
        assert np.ptp(in_body, axis=0).max() < 1e-9, m.label


def test_the_clusters_give_the_true_lengths_without_artefacts():
    """Our simulator, no artefact: the phalanges the protocol estimates (every finger's three,
    the thumb's proximal and distal) come out at the true lengths (a hinge's centre is fixed
    in both bones whatever the skin markers say)."""
    grasp, cal = studies.simulate_study(1, 6, "right", SPEC, CLEAN, True, "ours", "cluster")[0]
    trial = combine_trials([grasp.trial, cal.trial])
    fits = clusterfit.cluster_fit(trial, 0.0015, (grasp.trial.n_frames, cal.trial.n_frames))
    assert set(fits) == set(DIGITS)
    for d in DIGITS:
        cols = np.array(clusterfit.CLUSTERED_LINKS[d]) - 1
        err = fits[d].lengths_m[cols] - np.array(grasp.truth.digit(d).lengths_m)[cols]
        assert np.max(np.abs(err)) < 1e-4, (d, err)


def _nearest_on_line(point, axis, a, b) -> float:
    """The signed distance along the line ``point + s axis`` of its point nearest the line
    through ``a`` and ``b`` (least squares on both lines' parameters)."""
    coef = np.linalg.lstsq(np.stack([axis, a - b], axis=1), a - point, rcond=None)[0]
    return float(coef[0])


def test_the_base_joints_reference_has_one_prior_in_both_passes(monkeypatch):
    """Where the thumb's CMC reference is its marker moved by the nominal depth (the spread
    calibration turns the metacarpal about two axes, so the clusters give it), that
    reference's SD includes the depth prior's, in the per-joint SCoRE of the first pass as in
    the digit's system; every other joint's reference has the placement prior alone."""
    from handmodel.estimate.markerfit import PRIOR_DEPTH_SD_M

    grasp, cal = studies.simulate_study(1, 6, "right", SPEC, CLEAN, True, "ours", "cluster",
                                        True)[0]  # fmt: skip
    trial = combine_trials([grasp.trial, cal.trial])
    priors, score = [], clusterfit.score
    monkeypatch.setattr(clusterfit, "score", lambda *a, **k: priors.append(a[6]) or score(*a, **k))
    fits = clusterfit.cluster_fit(trial, 0.0015, (grasp.trial.n_frames, cal.trial.n_frames))
    assert 1 in fits["thumb"].links  # the metacarpal is the clusters'
    assert len(priors) == 3 * len(DIGITS)
    assert priors[0] == pytest.approx(np.hypot(0.0015, PRIOR_DEPTH_SD_M))
    assert priors[1:] == [0.0015] * (3 * len(DIGITS) - 1)


def test_a_hinge_centre_lies_where_the_midline_placements_put_it_on_myohands_axes():
    """MyoHand, no artefact: a hinge's centre may lie anywhere on its axis, and the protocol
    takes the digit's dorsal midline's place on it (``clusterfit.midline_place``: halfway
    between the joint marker's place and that of the line through the adjacent triads'
    straddling pairs). Each finger's middle and distal phalanx then equals the distance
    between those places on MyoHand's own PIP and DIP axes (its joint anchors and axes, at
    rest), within 0.05 mm; the joint marker's places alone differ from that by up to 0.4 mm
    on this subject. No clustered length is far from MyoHand's truth (its middle finger's
    MCP turns about one axis only: that axis is not the data's)."""
    pytest.importorskip("mujoco")
    pytest.importorskip("myo_sim")
    from handmodel.names import FINGERS, SHAFT_CHAIN_POSITION, digit_markers
    from handmodel.simulate.myohand import model as mm
    from handmodel.simulate.myohand import placement as mp
    from handmodel.simulate.myohand import truth as mt
    from handmodel.simulate.myohand.shaft import place_shaft_markers, shaft_world
    from handmodel.simulate.myohand.subject import subject_model

    seed = 3
    grasp, cal = studies.simulate_study(1, seed, "right", SPEC, CLEAN, True, "myohand",
                                        "cluster")[0]  # fmt: skip
    fits = clusterfit.cluster_fit(combine_trials([grasp.trial, cal.trial]), 0.0015,
                                  (grasp.trial.n_frames, cal.trial.n_frames))  # fmt: skip
    model = subject_model(grasp.subject_info)
    q0 = mp.rest_qpos(model)
    _, _, anchor, axis = (a[0] for a in mp._poses(model, q0))
    rest = mt._rest_markers(model, list(grasp.placements), q0)
    marker = {p.label: rest[i] for i, p in enumerate(grasp.placements)}
    # the study's shaft placement (a triad's C1 and C2 straddle its shaft marker's place)
    shaft = place_shaft_markers(model, studies._shaft_generators(seed, 1)[0][0], CLEAN)
    where = [(d, i) for d in DIGITS for i in SHAFT_CHAIN_POSITION[d]]
    shaft_at = dict(zip(where, shaft_world(model, shaft, q0[None])[0], strict=True))
    apart = []
    for d in FINGERS:
        feet = {"midline": [], "marker": []}
        for lv in (1, 2):  # the PIP, the DIP
            j = mm._joint_id(model, mm._JOINTS[d][lv][0])
            a, u = anchor[j], axis[j]
            on_marker = (marker[digit_markers(d)[lv]] - a) @ u
            on_line = _nearest_on_line(a, u, shaft_at[(d, lv)], shaft_at[(d, lv + 1)])
            feet["midline"].append(a + 0.5 * (on_marker + on_line) * u)
            feet["marker"].append(a + on_marker * u)
        tip = marker[digit_markers(d)[3]]

        def lengths(f, tip=tip):
            return np.array([np.linalg.norm(f[1] - f[0]), np.linalg.norm(tip - f[1])])

        np.testing.assert_allclose(fits[d].lengths_m[1:], lengths(feet["midline"]), atol=5e-5,
                                   err_msg=d)  # fmt: skip
        apart.append(np.abs(lengths(feet["marker"]) - lengths(feet["midline"])).max())
    assert max(apart) > 2e-4  # the test tells the two places apart
    for d in DIGITS:
        cols = np.array(clusterfit.CLUSTERED_LINKS[d]) - 1
        err = fits[d].lengths_m[cols] - np.array(grasp.truth.digit(d).lengths_m)[cols]
        assert np.max(np.abs(err)) < 5e-4, (d, err)


def test_the_rotation_shrinkage_matches_its_first_order_value_for_a_large_cluster():
    """``attenuation`` (Monte Carlo) against the closed form ``K = (tr C I - C) / 2`` with the
    rotation noise's covariance ``C = s^2 (sum |r|^2 I - r r^T)^-1``, for a cluster large
    against its noise (where the first order holds)."""
    ref = np.array([[0.02, 0.0, 0.0], [-0.01, 0.015, 0.0], [-0.01, -0.015, 0.0],
                    [0.0, 0.0, 0.01]])  # fmt: skip
    ref -= ref.mean(axis=0)
    s = 0.0004
    rng = np.random.default_rng(3)
    pts = ref[None] + rng.normal(0.0, s, (400, *ref.shape))
    k_mc = clusterfit.attenuation(pts, *clusterfit.cluster_poses(pts))
    inertia = sum(r @ r * np.eye(3) - np.outer(r, r) for r in ref)
    c = s**2 * np.linalg.inv(inertia)
    k_first = 0.5 * (np.trace(c) * np.eye(3) - c)
    np.testing.assert_allclose(k_mc, k_first, rtol=0.15, atol=2e-5)


def test_the_reweighted_estimate_with_every_frame_once_is_the_estimate():
    grasp, cal = studies.simulate_study(1, 7, "right", SPEC, None, True, "ours", "cluster")[0]
    trial = combine_trials([grasp.trial, cal.trial])
    fit = clusterfit.cluster_fit(trial, 0.0015)["middle"]
    again = fit.weighted_lengths(np.ones((1, fit.rows.size)))[0]
    np.testing.assert_allclose(again, fit.lengths_m, atol=1e-12)


def test_score_weighs_the_data_against_the_reference_by_their_variances():
    """A joint turning mostly about one axis (bone A still, B about z by up to 1 rad and about
    x by 0.05 rad, 0.2 mm of noise): along each direction SCoRE's centre is the data's least
    squares and the reference's weighed by prior^2 / (prior^2 + sd^2), recomputed here from
    the least squares and the bootstrap SD. With the prior set to the weakest direction's own
    SD the centre sits halfway there between the data's and the reference's, 5 mm off; an
    all-or-nothing rule would give one or the other."""
    rng = np.random.default_rng(0)
    n = 600
    t = np.arange(n) / 60.0
    theta, phi = np.sin(2 * np.pi * t / 5), 0.05 * np.sin(2 * np.pi * t / 1.3)
    rz = np.array([[[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]]
                   for a in theta])  # fmt: skip
    rx = np.array([[[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]]
                   for a in phi])  # fmt: skip
    rot_b, rot_a = rz @ rx, np.repeat(np.eye(3)[None], n, axis=0)
    c_a, c_b = np.array([0.01, 0.02, 0.0]), np.array([0.03, 0.0, 0.0])
    t_a = np.zeros((n, 3))
    t_b = c_a - rot_b @ c_b + 2e-4 * rng.standard_normal((n, 3))
    lifted = c_a + np.array([0.0, 0.0, 0.005])  # the reference, 5 mm along the axis
    reference = np.repeat(lifted[None], n, axis=0)
    a = np.concatenate([rot_a, -rot_b], axis=2)
    _, _, vt = np.linalg.svd(a.reshape(3 * n, 6), full_matrices=False)
    gram, rhs = np.einsum("tri,trj->tij", a, a), np.einsum("tri,tr->ti", a, t_b - t_a)
    x0 = np.r_[lifted, np.einsum("tji,tj->ti", rot_b, reference - t_b).mean(0)]
    x_ls = np.linalg.solve(gram.sum(0), rhs.sum(0))
    sd = clusterbootstrap.direction_sd(gram, rhs, x0, vt.T, 60.0)
    assert sd[-1] > 10 * sd[0]  # the axis it turns about is the weak one
    for prior in (float(sd[-1]), 1.5e-3):
        w = prior**2 / (prior**2 + sd**2)
        expected = x0 + vt.T @ (w * (vt @ (x_ls - x0)))
        got = np.concatenate(clusterfit.score(rot_a, t_a, rot_b, t_b, reference, 60.0, prior)[:2])
        np.testing.assert_allclose(got, expected, atol=1e-9)
    half = np.concatenate(clusterfit.score(rot_a, t_a, rot_b, t_b, reference, 60.0, sd[-1])[:2])
    along = vt[-1] @ (half - x0), vt[-1] @ (x_ls - x0)
    assert along[0] == pytest.approx(along[1] / 2, rel=1e-6) and abs(along[1]) > 1e-3


def test_a_digits_frames_are_split_by_the_trial_they_come_from():
    rows = np.r_[np.arange(5, 590), np.arange(610, 900)]
    assert clusterbootstrap.part_sizes(rows, (600, 306)) == (585, 290)
    assert clusterbootstrap.part_sizes(rows, ()) == (875,)


def test_a_cluster_fit_carries_the_clusters_lengths_intervals_and_markers():
    """Default artefacts: the phalanges' lengths are the clusters', their intervals rest only
    on the frames, drift and the reference, the thumb's metacarpal keeps the marker fit's,
    the clusters join the marker model on their links and the IK explains them."""
    from handmodel.motion.ik import solve

    grasp, cal = studies.simulate_study(1, 8, "right", SPEC, None, True, "ours", "cluster")[0]
    r = fit_trial([grasp.trial, cal.trial], options=FitOptions(bootstrap=50))
    assert any(w.startswith("cluster protocol") for w in r.warnings)
    paper = fit_trial([t.select(t.labels[:21]) for t in (grasp.trial, cal.trial)],
                      options=FitOptions(bootstrap=50))  # fmt: skip
    trial = combine_trials([grasp.trial, cal.trial])
    fits = clusterfit.cluster_fit(trial, 0.0015, (grasp.trial.n_frames, cal.trial.n_frames))
    for d in DIGITS:
        p = r.params.digit(d)
        cols = list(clusterfit.CLUSTERED_LINKS[d])
        np.testing.assert_allclose(np.array(p.lengths_m)[np.array(cols) - 1],
                                   fits[d].lengths_m[np.array(cols) - 1], atol=1e-9)  # fmt: skip
        for source, sd in p.links_sd_by_source_m.items():
            if source not in ("frames", "drift", "reference"):
                assert all(sd[j] == 0.0 for j in cols), (d, source)
        assert all(p.links_sd_by_source_m["frames"][j] > 0 for j in cols)
        lo, hi = np.array(p.links_ci95_m).T
        if d != "thumb":  # narrower than the paper markers' (placement-bound) on these trials
            plo, phi = np.array(paper.params.digit(d).links_ci95_m).T
            assert np.all(hi[cols] - lo[cols] < phi[cols] - plo[cols]), d
    # the thumb's metacarpal is not the clusters': its interval rests on the priors
    assert r.params.digit("thumb").links_sd_by_source_m["base"][1] > 0
    # the JSON and the table say which estimator each length comes from
    for d in DIGITS:
        came = r.params.digit(d).links_estimated_by
        assert [j for j in range(4) if came[j] == "clusters"] == list(fits[d].links), d
        assert paper.params.digit(d).links_estimated_by == ("markers",) * 4
    rows = [ln.split() for ln in r.table().splitlines() if ln.split()[:2] == ["index", "middle"]]
    assert rows[0][7] == "clusters"
    assert "from: markers = the marker fit" in r.table() and "clusters = the clusters'" in r.table()
    kinds = {m.label: (m.kind, m.link) for m in r.params.markers.placements}
    assert kinds["INDEX_PP_C2"] == ("segment", "index_proximal")
    assert kinds["THUMB_MC_C1"] == ("segment", "thumb_metacarpal")
    assert kinds["LITTLE_MC_SHAFT"] == ("segment", "palm")
    post = solve(grasp.trial, r.params)
    clus = [i for i, lab in enumerate(post.model_labels) if lab in CLUSTER_MARKERS]
    assert len(clus) == 45
    assert np.nanmedian(post.residuals_m[:, clus]) < 0.001


@pytest.mark.parametrize("how", ["gap", "absent"])
def test_a_digit_whose_clusters_are_missing_keeps_the_marker_fit(how):
    """A cluster marker never seen (a gap over the whole trial) or not in the file at all:
    that digit keeps the marker fit, the others the clusters', and the fit says which."""
    grasp, cal = studies.simulate_study(1, 9, "right", SPEC, None, True, "ours", "cluster")[0]
    trials = []
    for sim in (grasp, cal):
        if how == "absent":
            trials.append(sim.trial.select(tuple(x for x in sim.trial.labels if x != "RING_MP_C2")))
            continue
        x = np.array(sim.trial.positions_m)
        x[:, sim.trial.labels.index("RING_MP_C2")] = np.nan
        trials.append(dataclasses.replace(sim.trial, positions_m=x))
    plain = fit_trial([grasp.trial.select(grasp.trial.labels[:21]),
                       cal.trial.select(cal.trial.labels[:21])])  # fmt: skip
    r = fit_trial(trials)
    note = next(w for w in r.warnings if w.startswith("cluster protocol"))
    assert "for ring" in note
    assert r.params.digit("ring").lengths_m == plain.params.digit("ring").lengths_m
    assert r.params.digit("ring").links_estimated_by == ("markers",) * 4
    assert r.params.digit("index").links_estimated_by == ("markers",) + ("clusters",) * 3
    assert r.params.digit("index").lengths_m != plain.params.digit("index").lengths_m


def test_a_cluster_trial_is_evaluated_on_the_paper_markers_and_viewed_with_its_clusters():
    """The clusters sit on the fitted hand alone: the evaluation poses every hand (fitted,
    baseline, oracle) on the paper's markers. The viewer shows those and then the clusters,
    measured, in the posture's palm frame: where the fitted hand, posed on the paper's
    markers alone, puts its rigid cluster markers, so a user sees whether the clusters sit on
    the bones."""
    from handmodel.apps.study import viewer_data
    from handmodel.evaluation.accuracy import evaluate

    grasp, cal = studies.simulate_study(1, 10, "right", SPEC, None, True, "ours", "cluster")[0]
    p = fit_trial([grasp.trial, cal.trial], options=FitOptions()).params
    assert_evaluated_on_the_paper_markers(grasp, p)
    ev = evaluate(grasp.trial, p, truth=grasp.oracle_hand())
    data = viewer_data(grasp.trial, ev)
    assert data.marker_labels[:21] == tuple(grasp.trial.labels[:21])
    assert set(data.marker_labels) == set(grasp.trial.labels)
    post = ev.posture
    shown = np.stack([data.markers_m[:, data.marker_labels.index(lab)] for lab in CLUSTER_MARKERS])
    model = np.stack([post.model_markers_in_palm_m[:, post.model_labels.index(lab)]
                      for lab in CLUSTER_MARKERS])  # fmt: skip
    assert np.nanmedian(np.linalg.norm(shown - model, axis=-1)) < 1.5e-3
    # in the lab frame the same markers are centimetres from the model's palm-frame ones
    lab = np.stack([grasp.trial.marker(m) for m in CLUSTER_MARKERS])
    assert np.nanmedian(np.linalg.norm(lab - model, axis=-1)) > 0.02
