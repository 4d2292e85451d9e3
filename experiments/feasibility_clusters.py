#!/usr/bin/env python
"""Would rigid marker clusters identify the lengths where skin markers over the joints do not?
A feasibility study, not a protocol of the package.

Result: docs/results/clusters.md and docs/results/clusters.json.

Usage: python experiments/feasibility_clusters.py [--subjects 6] [--seed 0]
       [--out docs/results/clusters.md] [--force]

Issue 23 names small rigid clusters as one way to a marker set the motion identifies. This
simulates a three-marker cluster on the dorsal shaft of every phalanx and of the thumb's
metacarpal, on both simulators, where each simulator puts its shaft marker (the ``shaft``
marker set: ours at mid-shaft, MyoHand on its bone meshes), the cluster's markers ``spread``
to either side of it across the bone and one ``spread`` along it, rigid on the bone but for the
simulators' shaft slide (the whole cluster slides), with the simulators' 0.3 mm of noise and no
gaps. The palm's cluster is the four finger metacarpals' shaft markers and the WRIST marker.
Each bone's pose per frame is the least-squares rigid fit of its cluster (Kabsch, to the
cluster's mean shape); each joint's centre the point fixed in both bones (SCoRE, Ehrig et al.
2006, J Biomech 39:2798: linear least squares over the frames), a hinge's along its axis (where
the bones' motion leaves it free) the point nearest the joint's skin marker; a phalanx's
length the distance between its two centres in its own frame (the distal phalanx: its proximal
centre to the fingertip marker). The markers are smoothed like the shaft protocol's (0.1 s
moving average). No skin marker model, no prior: only the geometry the motion tells. Then the
same with each cluster's slide fitted with the centres (:func:`digit_with_slides`), with
more of the weakly determined directions left to the skin markers, and with the bias the
clusters' noise puts into their fitted rotations undone (:func:`digit_corrected`), the palm's
cluster of skin markers or a rigid plate. It reads the simulators'
bone poses to place the clusters, which only a diagnostic may.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import dataclasses  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

import numpy as np  # noqa: E402
from bench_coverage import MARKER_SPEC  # noqa: E402
from benchrun import cohort_study, signed, write_results  # noqa: E402
from benchrun import machine as benchrun_machine  # noqa: E402
from scipy.ndimage import uniform_filter1d  # noqa: E402

from handmodel.estimate import clusterfit  # noqa: E402
from handmodel.estimate.clusterfit import cluster_poses  # noqa: E402
from handmodel.estimate.uncertainty import PriorWidths  # noqa: E402
from handmodel.hand.kinematics import digit_fk  # noqa: E402
from handmodel.names import DIGIT_JOINTS, DIGITS, SHAFT_CHAIN_POSITION, digit_markers  # noqa: E402
from handmodel.simulate import shaft, studies  # noqa: E402
from handmodel.simulate.cluster import triad  # noqa: E402
from handmodel.simulate.synth import SkinArtefacts  # noqa: E402

SMOOTH_FRAMES = 7
"""The shaft protocol's moving average at 60 Hz (``shaftfit.SMOOTH_WINDOW_S``, 0.1 s)."""
RANK_TOLERANCE = 1e-3
"""Directions of a joint's centre the motion leaves free: singular values below this fraction
of the largest (a hinge's axis). At 1e-2 a direction of the thumb's CMC centre that the
noise-free motions do determine is dropped (its metacarpal then 4 mm off, two subjects)."""


def _cluster(centre, along, lateral, dorsal, spread):
    """Three markers (..., 3, 3) around ``centre`` (..., 3): ``spread`` to either side across
    the bone, one along it (the package's :func:`handmodel.simulate.cluster.triad`)."""
    return triad(centre, along, lateral, dorsal, spread)


def ours_clusters(sim, placement, spread: float, slide: float, palm_slide: float):
    """Our simulator: per digit its bones' clusters (T, 3, 3) in the palm frame (chain order),
    and the finger metacarpals' shaft markers (T, 4, 3): each cluster around the simulator's
    own shaft marker (:func:`handmodel.simulate.shaft.shaft_in_palm`, its slide ``slide``
    times the subject's; a metacarpal marker's ``palm_slide`` times), across and along its
    bone."""
    truth, names = sim.truth, list(sim.joint_names)
    q = {d: sim.q[:, [names.index(j) for j in DIGIT_JOINTS[d]]] for d in DIGITS}
    rates = {d: np.where(np.array(SHAFT_CHAIN_POSITION[d]) == 0, palm_slide, slide)
             * np.asarray(v) for d, v in placement.sliding_m_per_rad.items()}  # fmt: skip
    points = shaft.shaft_in_palm(truth, q, dataclasses.replace(placement, sliding_m_per_rad=rates))
    bones, palm, k = {}, [], 0
    for d in DIGITS:
        _, frames = digit_fk(d, truth.digit(d), q[d], truth.mirror_sign)
        bones[d] = []
        for i in SHAFT_CHAIN_POSITION[d]:
            if i == 0:  # a finger metacarpal: rigid with the palm
                palm.append(points[:, k])
            else:
                x, y = frames[:, i - 1, :, 0], frames[:, i - 1, :, 1]
                bones[d].append(_cluster(points[:, k], x, y, np.cross(x, y), spread))
            k += 1
    return bones, np.stack(palm, axis=1)


def myohand_clusters(sim, placed, spread: float, slide: float, palm_slide: float):
    """MyoHand: the same, on its bones (``placed``: its shaft markers and scaled model)."""
    from handmodel.simulate.myohand import shaft as myoshaft
    from handmodel.simulate.myohand.placement import _palm_frame, _poses

    model, markers = placed
    groups = []
    positions = [i for d in DIGITS for i in SHAFT_CHAIN_POSITION[d]]  # the markers' order
    for sm, i in zip(markers, positions, strict=True):
        along = sm.slide_in_body / np.linalg.norm(sm.slide_in_body)
        off = sm.offset_in_body_m
        dorsal = off - (off @ along) * along  # the bone's origin lies on its axis
        dorsal /= np.linalg.norm(dorsal)
        lateral = np.cross(along, dorsal)
        pts = _cluster(off, along, lateral, dorsal, spread)
        rate = (palm_slide if i == 0 else slide) * sm.sliding_m_per_rad
        groups.append([dataclasses.replace(sm, offset_in_body_m=p, sliding_m_per_rad=rate)
                       for p in pts])  # fmt: skip
    world = myoshaft.shaft_world(model, [m for g in groups for m in g], sim.q)
    _, _, anchors, _ = _poses(model, sim.q)
    origin, rot = _palm_frame(model, anchors)
    in_palm = np.einsum("tji,tmj->tmi", rot, world - origin[:, None, :])
    in_palm = in_palm.reshape(in_palm.shape[0], len(groups), 3, 3)
    bones, palm, k = {}, [], 0
    for d in DIGITS:
        bones[d] = []
        for i in SHAFT_CHAIN_POSITION[d]:
            if i == 0:
                palm.append(in_palm[:, k, 0])
            else:
                bones[d].append(in_palm[:, k])
            k += 1
    return bones, np.stack(palm, axis=1)


def to_lab(sim, points):
    """Palm-frame points (T, ..., 3) in the lab, with the trial's palm pose."""
    lead = (points.shape[0],) + (1,) * (points.ndim - 2) + (3,)
    return np.einsum("tij,t...j->t...i", sim.palm_rotation, points) + sim.palm_origin_m.reshape(
        lead
    )


def poses(pts):
    """A cluster's pose per frame (rotations (T, 3, 3), translations (T, 3), ``pts ~ R ref +
    t``), against its mean shape over the frames centred on its centroid: the package's
    :func:`handmodel.estimate.clusterfit.cluster_poses`."""
    rot, t, _ = cluster_poses(pts)
    return rot, t


def attenuation(pts, pose) -> np.ndarray:
    """How much a cluster's estimated rotation is shrunk by its markers' noise (``K`` with
    ``E[R_est] = R (I - K)``): the package's :func:`handmodel.estimate.clusterfit.attenuation`
    against the cluster's mean shape in the frame of ``pose``."""
    rot, t = pose
    ref = np.einsum("tji,tkj->tki", rot, pts - t[:, None]).mean(axis=0)
    return clusterfit.attenuation(pts, rot, t, ref)


def score(rot_a, t_a, rot_b, t_b, reference, tolerance=RANK_TOLERANCE, rows=None):
    """SCoRE: the point fixed in bones A and B, in A's and B's frames; along directions the
    motion leaves free, the point nearest ``reference`` (T, 3, lab); ``rows``: the frames to
    use (default all)."""
    if rows is not None:
        rot_a, t_a, rot_b, t_b, reference = (x[rows] for x in (rot_a, t_a, rot_b, t_b,
                                                                reference))  # fmt: skip
    n = rot_a.shape[0]
    a = np.concatenate([rot_a, -rot_b], axis=2).reshape(3 * n, 6)
    x0 = np.concatenate([np.einsum("tji,tj->ti", rot_a, reference - t_a).mean(axis=0),
                         np.einsum("tji,tj->ti", rot_b, reference - t_b).mean(axis=0)])  # fmt: skip
    b = (t_b - t_a).reshape(-1) - a @ x0
    u, sv, vt = np.linalg.svd(a, full_matrices=False)
    keep = sv > tolerance * sv[0]
    x = x0 + vt[keep].T @ ((u[:, keep].T @ b) / sv[keep])
    return x[:3], x[3:]


def _digit_system(frames, joint, centres, tip, undo=None):
    """The linear system of :func:`digit_with_slides` on the frames with a tip marker: the
    package's :func:`handmodel.estimate.clusterfit.digit_system` (A (E, 24), b (E,), the
    reference x0 (24,), and A with the rotations undone, None without ``undo``)."""
    ok = np.isfinite(joint[3]).all(axis=1)
    a, b, x0, de = clusterfit.digit_system([(r[ok], t[ok]) for r, t in frames], joint[3][ok],
                                           centres, tip, undo)  # fmt: skip
    return a.reshape(-1, 24), b.reshape(-1), x0, None if de is None else de.reshape(-1, 24)


def digit_with_slides(frames, joint, centres, tip, tolerance=RANK_TOLERANCE):
    """One digit's three centres, its tip point and each bone cluster's slide at once: SCoRE
    with every cluster's centres moving along its bone by a coefficient per radian of its
    distal joint's bend (the simulators' slide, the shaft fit's model), linear least squares
    over the frames; the first pass's ``centres`` and ``tip`` give the bones' directions and
    the reference the free directions keep. Returns the three phalanx lengths (m)."""
    big, b, x0, _ = _digit_system(frames, joint, centres, tip)
    uu, sv, vt = np.linalg.svd(big, full_matrices=False)
    if tolerance == "prior":  # keep a direction where the data pin it better than the prior
        full = vt.T @ ((uu.T @ (b - big @ x0)) / sv)
        sigma = np.sqrt(np.mean((b - big @ (x0 + full)) ** 2) * big.shape[0]
                        / max(big.shape[0] - big.shape[1], 1))  # fmt: skip
        keep = sigma / sv < PriorWidths().placement_m
    else:
        keep = sv > tolerance * sv[0]
    return clusterfit.lengths_of(x0 + vt[keep].T @ ((uu[:, keep].T @ (b - big @ x0)) / sv[keep]))


def digit_corrected(frames, shrink, joint, centres, tip, window: int, corrected: bool = True):
    """:func:`digit_with_slides` with the clusters' rotation noise undone and a direction kept
    where the data pin it better than the placement prior. ``shrink``: per bone its
    :func:`attenuation` ``K``.

    The noise shrinks each estimated rotation (``E[R_est] = R (I - K)``), so the products of
    two bones' rotations in the normal equations come out shrunk, which pulls each centre
    toward its cluster: a proximal phalanx comes out short, by the noise's variance over the
    motion's (the study's noise table). With ``corrected`` every column (a point's, a
    slide's) is de-attenuated (``R (I - K)^-1``) wherever it meets another bone's; a product
    within one bone's rotation is exact (a rotation keeps inner products) and stays. A
    direction is kept where the SD the residuals give it, counting the moving average's
    ``window`` frames as one, is below the placement prior's (``PriorWidths.placement_m``);
    the others keep the reference (the skin markers)."""
    undo = [np.linalg.inv(np.eye(3) - k) for k in shrink] if corrected else None
    big, b, x0, de = _digit_system(frames, joint, centres, tip, undo)
    gram = big.T @ big
    rhs = big.T @ b
    if corrected:
        bone = np.array([k for k in clusterfit.POINT_BONES for _ in range(3)] + [1, 2, 3])
        gram = np.where(bone[:, None] == bone[None, :], gram, de.T @ de)
        rhs = de.T @ b
    g = rhs - gram @ x0
    lam, vec = np.linalg.eigh(gram)
    pos = lam > 1e-9 * lam.max()
    full = vec[:, pos] @ ((vec[:, pos].T @ g) / lam[pos])
    sigma2 = np.sum((b - big @ (x0 + full)) ** 2) / max(big.shape[0] - big.shape[1], 1)
    sd = np.sqrt(sigma2 * window / np.where(pos, lam, np.inf))
    keep = pos & (sd < PriorWidths().placement_m)
    return clusterfit.lengths_of(x0 + vec[:, keep] @ ((vec[:, keep].T @ g) / lam[keep]))


METHODS = (("SCoRE", False, RANK_TOLERANCE), ("slides fitted", True, RANK_TOLERANCE),
           ("slides fitted", True, "prior"), ("slides fitted", True, 3e-2))  # fmt: skip
"""The methods compared on the full artefacts: (name, slides fitted, tolerance); ``"prior"``:
keep a direction where the data give it a smaller SD than the placement prior's
(``PriorWidths.placement_m``), the residuals' SD over its singular value."""

CASES = {"noise, slide": (True, True), "noise": (True, False), "slide": (False, True),
         "none": (False, False), "cluster noise": (False, False)}  # fmt: skip
"""Artefacts per case: (the simulators' skin artefacts on the paper's markers, with their 0.3
mm of noise on the clusters too; the clusters' shaft slide). ``"cluster noise"``: the paper's
markers exact, the clusters with the simulators' 0.3 mm of noise and nothing else."""

ROW_CASES = ("noise, slide", "noise", "slide", "none")
"""The cases of the first table (cluster spreads 4 and 6 mm, plain SCoRE)."""
NOISE_WINDOWS = (1, SMOOTH_FRAMES)
"""Moving averages (frames at 60 Hz) the clusters' noise alone is studied with: none, and the
shaft protocol's 0.1 s."""

CORRECTED = (("slides fitted, data SD < placement prior", False),
             ("slides fitted, rotation noise undone", True))  # fmt: skip
"""The estimators of :func:`digit_corrected` compared: (name, ``corrected``)."""


def errors_mm(simulator: str, n: int, seed: int, spread: float, case: str,
              methods=(("SCoRE", False, RANK_TOLERANCE),), window: int = SMOOTH_FRAMES,
              rigid_palm: bool = False) -> dict:  # fmt: skip
    """Per method the length errors (S, 5, 3) in mm, per subject, digit and segment.

    Args:
        methods: ``(name, slides fitted, tolerance)`` (:data:`METHODS`: plain SCoRE, or
            :func:`digit_with_slides` with that tolerance) or ``(name, corrected)``
            (:data:`CORRECTED`, :func:`digit_corrected`); the keys of the result.
        window: the moving average's frames.
        rigid_palm: the palm's cluster rigid (a plate on the back of the hand): its metacarpal
            markers without their slide and its WRIST marker at its median place in the palm
            (with the clusters' noise), instead of the trial's WRIST skin marker.
    """
    noisy, sliding = CASES[case]
    skin = SkinArtefacts(gaps=False) if noisy else SkinArtefacts.none()
    cluster_noise_m = SkinArtefacts().noise_m if case == "cluster noise" else skin.noise_m
    slide = 1.0 if sliding else 0.0
    study = studies.simulate_study(n, seed, "right", MARKER_SPEC, skin, True, simulator, "paper")
    out = {m: [] for m in methods}
    for i, (grasp, cal) in enumerate(study):
        rng_place = np.random.default_rng([seed, i, 5])
        noise = np.random.default_rng([seed, i, 6])
        plate_noise = np.random.default_rng([seed, i, 7])  # a rigid plate's wrist marker
        if simulator == "ours":
            placement = shaft.sample_shaft_placement(rng_place, grasp.truth, SkinArtefacts())
        else:
            from handmodel.simulate.myohand import shaft as myoshaft
            from handmodel.simulate.myohand.subject import subject_model

            model = subject_model(grasp.subject_info)
            placement = (model, myoshaft.place_shaft_markers(model, rng_place, SkinArtefacts()))
        per_trial = []
        for sim in (grasp, cal):
            make = ours_clusters if simulator == "ours" else myohand_clusters
            bones, palm = make(sim, placement, spread, slide, 0.0 if rigid_palm else slide)

            def measured(x, sim=sim, noise=noise):
                lab = to_lab(sim, x)
                lab = lab + noise.normal(0.0, cluster_noise_m, lab.shape)
                return uniform_filter1d(lab, window, axis=0, mode="nearest")

            wrist = sim.trial.marker("WRIST")
            if rigid_palm:  # the WRIST marker rigid with the palm too, at its median place
                local = np.einsum("tji,tj->ti", sim.palm_rotation, wrist - sim.palm_origin_m)
                wrist = to_lab(sim, np.broadcast_to(np.nanmedian(local, axis=0), local.shape))
                wrist = wrist + plate_noise.normal(0.0, cluster_noise_m, wrist.shape)
            wrist = uniform_filter1d(wrist, window, axis=0, mode="nearest")  # like the others
            palm_lab = np.concatenate([measured(palm), wrist[:, None]], axis=1)
            joints = {d: [uniform_filter1d(sim.trial.marker(m), window, axis=0,
                                           mode="nearest") for m in digit_markers(d)]
                      for d in DIGITS}  # fmt: skip
            per_trial.append(({d: [measured(b) for b in bones[d]] for d in DIGITS}, palm_lab,
                              joints))  # fmt: skip
        palm_pts = np.concatenate([p[1] for p in per_trial])
        palm_pose = poses(palm_pts)
        subject = {m: [] for m in methods}
        for d in DIGITS:
            pts = [palm_pts] + [np.concatenate([p[0][d][j] for p in per_trial]) for j in range(3)]
            frames = [palm_pose] + [poses(x) for x in pts[1:]]
            shrink = None
            joint = [np.concatenate([p[2][d][j] for p in per_trial]) for j in range(4)]
            truth = np.array(grasp.truth.digit(d).lengths_m)
            rd, td = frames[3]
            tip = np.nanmedian(np.einsum("tji,tj->ti", rd, joint[3] - td), axis=0)
            first_pass = {}  # SCoRE's centres per tolerance, shared by the methods
            for m in methods:
                first = m[2] if len(m) == 3 and m[2] != "prior" else RANK_TOLERANCE
                if first not in first_pass:
                    first_pass[first] = [score(*frames[j], *frames[j + 1], joint[j], first,
                                               np.isfinite(joint[j]).all(axis=1))
                                         for j in range(3)]  # fmt: skip
                centres = first_pass[first]
                if len(m) == 2:  # digit_corrected
                    if shrink is None:
                        shrink = [attenuation(x, f) for x, f in zip(pts, frames)]
                    lengths = digit_corrected(frames, shrink, joint, centres, tip, window, m[1])
                elif m[1]:
                    lengths = digit_with_slides(frames, joint, centres, tip, m[2])
                else:
                    lengths = [np.linalg.norm(centres[0][1] - centres[1][0]),
                               np.linalg.norm(centres[1][1] - centres[2][0]),
                               np.linalg.norm(centres[2][1] - tip)]  # fmt: skip
                subject[m].append(1e3 * (np.array(lengths) - truth))
        for m in methods:
            out[m].append(subject[m])
        print(simulator, spread, case, i,
              {m[0]: round(float(np.sqrt(np.mean(np.square(subject[m])))), 2) for m in methods},
              file=sys.stderr)  # fmt: skip
    return {m: np.array(v) for m, v in out.items()}


def summary(e: np.ndarray) -> dict:
    fingers, thumb = e[:, 1:], e[:, 0]
    return {
        "fingers_rms_mm": float(np.sqrt(np.mean(fingers**2))),
        "fingers_bias_per_segment_mm": fingers.mean(axis=(0, 1)).round(4).tolist(),
        "thumb_rms_mm": float(np.sqrt(np.mean(thumb**2))),
        "thumb_bias_per_segment_mm": thumb.mean(axis=0).round(4).tolist(),
        "all_rms_mm": float(np.sqrt(np.mean(e**2))),
        "errors_mm": e.round(4).tolist(),
    }


def main(argv: list[str] | None = None) -> int:
    args, json_path, t0, load = cohort_study(__doc__, 6, "docs/results/clusters.md", argv)
    rows = []
    for simulator in ("ours", "myohand"):
        for case in ROW_CASES:
            for spread in (0.004, 0.006):
                e = errors_mm(simulator, args.subjects, args.seed, spread, case)[METHODS[0]]
                rows.append({"simulator": simulator, "spread_m": spread, "artefacts": case,
                             **summary(e)})  # fmt: skip
    methods, corrected, windows = [], [], []
    for simulator in ("ours", "myohand"):
        e = errors_mm(simulator, args.subjects, args.seed, 0.006, "noise, slide",
                      METHODS + CORRECTED)  # fmt: skip
        for m in METHODS:
            methods.append({"simulator": simulator, "method": m[0], "tolerance": m[2],
                            **summary(e[m])})  # fmt: skip
        rigid = errors_mm(simulator, args.subjects, args.seed, 0.006, "noise, slide",
                          CORRECTED, rigid_palm=True)  # fmt: skip
        for palm, res in (("metacarpal markers", e), ("rigid plate", rigid)):
            for m in CORRECTED:
                corrected.append({"simulator": simulator, "method": m[0], "palm": palm,
                                  **summary(res[m])})  # fmt: skip
        for window in NOISE_WINDOWS:
            res = errors_mm(simulator, args.subjects, args.seed, 0.006, "cluster noise",
                            CORRECTED, window)  # fmt: skip
            for m in CORRECTED:
                windows.append({"simulator": simulator, "method": m[0], "window_frames": window,
                                **summary(res[m])})  # fmt: skip
    machine = benchrun_machine()
    seg = signed

    lines = [
        "# Rigid marker clusters: a feasibility study",
        "",
        f"Produced by `python experiments/feasibility_clusters.py --subjects {args.subjects} "
        f"--seed {args.seed}` ({machine}, one core, load average {load:.1f}; "
        f"{time.perf_counter() - t0:.0f} s). Right hands, the coverage benchmark's grasp + "
        "calibration motions, a three-marker cluster on every phalanx and on the thumb's "
        "metacarpal (markers `spread` to either side of the shaft marker's place and one along "
        "the bone), joint centres by SCoRE, lengths between them (the script's doc). "
        "Artefacts: the simulators' 0.3 mm of noise and their shaft slide (the whole cluster "
        "slides), each alone, or neither; no gaps. "
        "The shaft protocol on the same simulators (docs/results/coverage_shaft.md, 20 "
        "subjects, with gaps and the joint markers' own skin model): fingers 0.53 mm (ours), "
        "0.71 mm (MyoHand). The thumb's CMC centre is weakly determined by these motions (one "
        "direction's singular value is 1e-3 to 1e-2 of the largest): exact without noise, "
        "millimetres off with it; a cluster protocol would need a prior there (the CMC "
        "marker's, as today).",
        "",
        "| simulator | cluster spread mm | artefacts | fingers RMS mm | fingers bias prox / mid / "
        "dist mm | thumb RMS mm | thumb bias mc / prox / dist mm |",
        "|---|---:|---|---:|---|---:|---|",
    ]
    for r in rows:
        lines.append(f"| {r['simulator']} | {r['spread_m'] * 1e3:.0f} | "
                     f"{r['artefacts']} | {r['fingers_rms_mm']:.2f} "
                     f"| {seg(r['fingers_bias_per_segment_mm'])} | {r['thumb_rms_mm']:.2f} | "
                     f"{seg(r['thumb_bias_per_segment_mm'])} |")  # fmt: skip
    lines += [
        "",
        "## Fitting the clusters' slide, and what is left to the skin markers",
        "",
        "Clusters 6 mm, noise and slide. *Slides fitted*: each digit's centres, tip point and "
        "three cluster slides (one per bone, per radian of its distal joint's bend) in one "
        "linear least squares (`digit_with_slides`). *Tolerance*: the directions of the "
        "unknowns whose singular values fall below this fraction of the largest are taken from "
        "the skin markers (a hinge's axis, and what these motions barely move). The tolerance "
        "3e-2 was chosen after trying 1e-3, 1e-2 and 3e-2 on these very simulators: a tuned "
        "choice. The rule a product would take instead, each direction kept where the data "
        "give it a smaller SD than the placement prior's 1.5 mm, keeps nearly every direction "
        "(the frames are many) and is no better than 1e-3: what the 3e-2 removes is bias, not "
        "noise.",
        "",
        "| simulator | method | tolerance | fingers RMS mm | fingers bias prox / mid / dist mm "
        "| thumb RMS mm | thumb bias mc / prox / dist mm |",
        "|---|---|---:|---:|---|---:|---|",
    ]
    for r in methods:
        fb, tb = seg(r["fingers_bias_per_segment_mm"]), seg(r["thumb_bias_per_segment_mm"])
        tol = r["tolerance"]
        tol = f"{tol:g}" if tol != "prior" else "data SD < placement prior"
        cells = (r["simulator"], r["method"], tol,
                 f"{r['fingers_rms_mm']:.2f}", fb, f"{r['thumb_rms_mm']:.2f}", tb)  # fmt: skip
        lines.append("| " + " | ".join(cells) + " |")
    lines += [
        "",
        "## The clusters' rotation noise, undone",
        "",
        "Each cluster's rotation is estimated from noisy markers, and the estimate is shrunk "
        "toward no rotation (`E[R_est] = R (I - K)`, `K` from the cluster's shape and the "
        "noise its rigid fit leaves, by Monte Carlo: `attenuation`). In the normal equations "
        "of the digit's system the products of two bones' rotations then come out shrunk, and "
        "the centres are pulled toward the clusters. First the clusters' noise alone (the "
        "paper's markers exact, no slide), without filtering and with the 0.1 s moving "
        "average; then the full artefacts. *Data SD < placement prior*: a direction of the "
        "unknowns is kept where the SD the residuals give it (the moving average's frames "
        "counted as one) is below the placement prior's 1.5 mm, the rule a package could "
        "state in advance; *rotation noise undone*: the same, the products of different "
        "bones' rotations de-attenuated (`digit_corrected`). *Rigid plate*: the palm's "
        "cluster rigid with the palm, a plate on the back of the hand (its metacarpal markers "
        "without their slide, its wrist marker without the WRIST skin marker's artefacts), "
        "instead of the metacarpal and WRIST skin markers.",
        "",
        "| simulator | moving average frames | estimator | fingers RMS mm | fingers bias prox "
        "/ mid / dist mm |",
        "|---|---:|---|---:|---|",
    ]
    for r in windows:
        rms, fb = f"{r['fingers_rms_mm']:.2f}", seg(r["fingers_bias_per_segment_mm"])
        lines.append(f"| {r['simulator']} | {r['window_frames']} | {r['method']} | {rms} | {fb} |")
    lines += [
        "",
        "| simulator | palm cluster | estimator | fingers RMS mm | fingers bias prox / mid / "
        "dist mm | thumb RMS mm | thumb bias mc / prox / dist mm |",
        "|---|---|---|---:|---|---:|---|",
    ]
    for r in corrected:
        cells = (r["simulator"], r["palm"], r["method"], f"{r['fingers_rms_mm']:.2f}",
                 seg(r["fingers_bias_per_segment_mm"]), f"{r['thumb_rms_mm']:.2f}",
                 seg(r["thumb_bias_per_segment_mm"]))  # fmt: skip
        lines.append("| " + " | ".join(cells) + " |")
    lines.append("")
    data = {"machine": machine, "subjects": args.subjects, "seed": args.seed, "rows": rows,
            "methods": methods, "corrected": corrected, "noise_windows": windows}  # fmt: skip
    return write_results(args.out, json_path, "\n".join(lines), data, args.force)


if __name__ == "__main__":
    raise SystemExit(main())
