#!/usr/bin/env python
"""Coverage of the 95 % bootstrap intervals on simulated cohorts (keypoints and markers).

Usage: python benchmarks/bench_coverage.py [--subjects 8] [--replicates 200]
       [--marker-subjects 20] [--marker-replicates 200] [--out docs/results/coverage.md]
       [--protocols paper,placements] [--force]
       python benchmarks/bench_coverage.py --protocols shaft --no-keypoints
       --out docs/results/coverage_shaft.md (the shaft protocol's rows)
       python benchmarks/bench_coverage.py --protocols cluster --no-keypoints
       --out docs/results/coverage_cluster.md (the cluster protocol's rows)
       python benchmarks/bench_coverage.py --protocols cluster --no-keypoints
       --motions grasp+spread --out docs/results/coverage_cluster_spread.md (the same with
       the calibration's spread segment, the thumb circling its CMC)
       python benchmarks/bench_coverage.py --protocols cluster --no-keypoints
       --motions grasp+spread --artefact-scale 2
       --out docs/results/coverage_cluster_spread_harsh.md (the same with every skin
       artefact twice the default's)
       python benchmarks/bench_coverage.py --no-markers --keypoint-bias-sd 0.04
       --out docs/results/coverage_detector_bias.md (the keypoint rows with a stated
       detector bias: what it does to trials whose keypoints have none)
       python benchmarks/bench_coverage.py --no-keypoints --simulators ours
       --protocols paper,cluster --placement-sd-mm 1.5
       --out docs/results/coverage_scattered.md (our simulator with every joint marker
       stuck off the point over its joint as the fit's placement prior states), and
       --protocols cluster --motions grasp+spread --out
       docs/results/coverage_scattered_spread.md (the same for the identifying protocol)

For every (subject, link) pair: does the interval the fit reports contain the true length?
Nominal 95 %; the target is 90-98 % over at least 100 pairs.

* Keypoint fit: the simulator's true joint centres (synth.keypoint_trial) with white
  Gaussian noise per coordinate, at two noise levels; all 20 links per subject (the base
  link included).
* Marker fit (default options, default skin artefacts or ``--artefact-scale`` times them):
  the 15 phalanges per subject, per
  simulator (ours, MyoHand), motion (grasp, grasp + calibration, ``--motions``: with the
  calibration's spread segment too) and protocol (the paper's
  markers; the same with a placements file; the shaft marker set, one more marker rigid on
  the dorsal shaft of every metacarpal and phalanx; the cluster marker set, a rigid triad on
  every phalanx; each written to its own result).

Runs on one core (BLAS threads pinned) and writes a Markdown report and its JSON beside it.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
from benchrun import pin_to_one_core, result_json  # noqa: E402

from handmodel.estimate.clusterfit import CMC_SPAN_DEG  # noqa: E402
from handmodel.estimate.fit import fit_trial  # noqa: E402
from handmodel.estimate.result import (  # noqa: E402
    SOURCES,
    FitOptions,
)
from handmodel.estimate.uncertainty import PriorWidths  # noqa: E402
from handmodel.names import DIGITS  # noqa: E402
from handmodel.output import write_atomic  # noqa: E402
from handmodel.simulate import studies, synth  # noqa: E402

NOISE_LEVELS_M = (0.001, 0.003)
KEYPOINT_SPEC = synth.GraspSpec(duration_s=20.0, rate_hz=30.0, cycles=6)  # 20 blocks of 1 s
MARKER_SPEC = synth.GraspSpec(duration_s=10.0, rate_hz=60.0, cycles=3)  # as bench_fit.py


def _truth_links(truth) -> np.ndarray:
    return np.array([truth.digit(d).links_m for d in DIGITS])  # (5, 4)


def _summary(true: np.ndarray, est: np.ndarray, ci: np.ndarray) -> dict:
    """Coverage, bias and interval width over pairs (arrays (N,), (N,), (N, 2))."""
    inside = (ci[:, 0] <= true) & (true <= ci[:, 1])
    err = est - true
    return {
        "pairs": int(true.size),
        "coverage": float(inside.mean()),
        "rms_error_mm": float(np.sqrt(np.mean(err**2)) * 1e3),
        "mean_error_mm": float(err.mean() * 1e3),
        "median_abs_error_mm": float(np.median(np.abs(err)) * 1e3),
        "median_half_width_mm": float(np.median(ci[:, 1] - ci[:, 0]) / 2 * 1e3),
    }


def keypoint_coverage(
    n_subjects: int, replicates: int, noise_m: float, seed: int, bias_sd: float = 0.0
) -> dict:
    sims = synth.simulate_cohort(
        n_subjects, seed=seed, spec=KEYPOINT_SPEC, skin=synth.SkinArtefacts.none()
    )
    true, est, ci = [], [], []
    t0 = time.perf_counter()
    for k, sim in enumerate(sims):
        trial = synth.keypoint_trial(sim, noise_m=noise_m, seed=seed + k)
        opts = FitOptions(points="centres", bootstrap=replicates, seed=seed + k,
                          keypoint_bias_sd=bias_sd)  # fmt: skip
        p = fit_trial(trial, options=opts).params
        for d in DIGITS:
            true.extend(sim.truth.digit(d).links_m)
            est.extend(p.digit(d).links_m)
            ci.extend(p.digit(d).links_ci95_m)
    out = _summary(np.array(true), np.array(est), np.array(ci))
    out["seconds_per_subject"] = (time.perf_counter() - t0) / n_subjects
    out["noise_mm"] = noise_m * 1e3
    out["keypoint_bias_sd"] = bias_sd
    return out


MOTIONS = ("grasp", "grasp+calibration", "grasp+spread")
"""The motions: a grasp; with the levels calibration; with the calibration and its spread
segment (the fingers spread, the thumb circles its CMC: ``synth --calibration spread``)."""
CALIBRATED = MOTIONS[1:]
PROTOCOLS = ("paper", "paper + placements file", "shaft markers", "clusters")
PROTOCOL_KEYS = {"paper": PROTOCOLS[0], "placements": PROTOCOLS[1], "shaft": PROTOCOLS[2],
                 "cluster": PROTOCOLS[3]}  # fmt: skip
IDENTIFYING = ("shaft markers", "clusters")
"""The protocols issue 23's identifying-protocol bars apply to (grasp + calibration)."""
MARKERSETS = {"shaft markers": "shaft", "clusters": "cluster"}
PLACEMENT_SD_M = 0.0005  # the measurement SD of a lab's placements file in the benchmark


def scaled_artefacts(scale: float) -> synth.SkinArtefacts:
    """The default skin artefacts with every amplitude (noise, joint and shaft sliding and
    their spreads, compression) times ``scale``; gaps as by default."""
    d = synth.SkinArtefacts()
    amplitudes = (f.name for f in dataclasses.fields(d) if f.name != "gaps")
    return dataclasses.replace(d, **{k: getattr(d, k) * scale for k in amplitudes})


def marker_coverage(n_subjects: int, replicates: int, seed: int, simulator: str,
                    motion: str, protocol: str, artefact_scale: float = 1.0,
                    placement_sd_m: float = 0.0) -> dict:  # fmt: skip
    """One row: the marker fit (default options and intervals) on simulated subjects, their
    skin artefacts the defaults times ``artefact_scale``, their joint markers stuck off the
    point over the joint by draws of SD ``placement_sd_m`` along the digit (our simulator's
    ``SkinArtefacts.placement_sd_m``)."""
    from handmodel.hand.placements import simulated_placements

    markerset = MARKERSETS.get(protocol, "paper")
    name = "myohand" if simulator.lower() == "myohand" else "ours"
    skin = None if artefact_scale == 1.0 else scaled_artefacts(artefact_scale)
    if placement_sd_m:
        skin = dataclasses.replace(skin or synth.SkinArtefacts(), placement_sd_m=placement_sd_m)
    study = studies.simulate_study(n_subjects, seed, "right", MARKER_SPEC, skin, motion != "grasp",
                                   name, markerset, motion == "grasp+spread")  # fmt: skip
    true, est, ci, per_link, shares = [], [], [], [], []
    fit_s, without, thumb_mc = [], [], 0
    for k, (grasp, cal) in enumerate(study):
        trials = [grasp.trial] + ([cal.trial] if motion != "grasp" else [])
        placements = ()
        if protocol == "paper + placements file":
            placements = simulated_placements(
                grasp, PLACEMENT_SD_M, seed * 1000 + k, FitOptions().nail_height_ratio
            )
        opts = FitOptions(seed=seed + k, bootstrap=replicates, placements=placements)
        t0 = time.perf_counter()
        fit = fit_trial(trials, options=opts)
        p = fit.params
        fit_s.append(time.perf_counter() - t0)
        without.append([not fit.digits[d].skin_model for d in DIGITS])
        thumb_mc += fit.clusters is not None and 1 in fit.clusters.links("thumb")
        for d in DIGITS:
            true.extend(grasp.truth.digit(d).lengths_m)
            est.extend(p.digit(d).lengths_m)
            ci.extend(p.digit(d).links_ci95_m[1:])
            lo_hi = np.array(p.digit(d).links_ci95_m[1:])
            per_link.append((lo_hi[:, 1] - lo_hi[:, 0]) / 2)
            by = p.digit(d).links_sd_by_source_m
            shares.append({s: np.array(v[1:]) ** 2 for s, v in by.items()})
        print(f"  {simulator} {motion} {protocol} {grasp.truth.subject}: "
              f"{fit_s[-1]:.1f} s", file=sys.stderr)  # fmt: skip
    true_a, est_a, ci_a = np.array(true), np.array(est), np.array(ci)
    out = _summary(true_a, est_a, ci_a)
    err = (est_a - true_a).reshape(n_subjects, 5, 3) * 1e3
    out["bias_per_segment_mm"] = err.mean(axis=(0, 1)).tolist()
    fingers = (slice(None), slice(1, None))  # the 12 finger phalanges of each subject
    ci_r = ci_a.reshape(n_subjects, 5, 3, 2)
    inside = (ci_r[..., 0] <= true_a.reshape(n_subjects, 5, 3)) & (
        true_a.reshape(n_subjects, 5, 3) <= ci_r[..., 1]
    )
    half = (ci_r[..., 1] - ci_r[..., 0]) / 2 * 1e3
    thumb = (slice(None), slice(0, 1))  # the thumb's 3 phalanges of each subject
    for name, part in (("fingers", fingers), ("thumb", thumb)):
        out[name] = {
            "pairs": int(inside[part].size),
            "coverage": float(inside[part].mean()),
            "rms_error_mm": float(np.sqrt(np.mean(err[part] ** 2))),
            "bias_per_segment_mm": err[part].mean(axis=(0, 1)).tolist(),
            "median_half_width_mm": float(np.median(half[part])),
        }
    per_subject = np.array(per_link).reshape(n_subjects, 5, 3) * 1e3
    out["half_width_per_link_mm"] = np.median(per_subject, axis=0).tolist()
    # every subject's own, so that the reference's sampling spread can be measured (bench_plan)
    out["half_width_per_subject_mm"] = per_subject.tolist()
    out["error_per_subject_mm"] = err.tolist()  # estimate - truth, per subject, digit, phalanx
    out["without_skin_model_per_subject"] = without  # per subject and digit
    out["thumb_metacarpal_from_clusters"] = int(thumb_mc)  # subjects
    total = sum(sum(v.sum() for v in sh.values()) for sh in shares)
    out["variance_share"] = {s: float(sum(sh[s].sum() for sh in shares) / total) for s in shares[0]}
    out["fit_seconds_median"] = float(np.median(fit_s))
    out["simulator"], out["motion"], out["protocol"] = simulator, motion, protocol
    out["replicates"], out["artefact_scale"] = replicates, artefact_scale
    out["placement_sd_m"] = placement_sd_m
    return out


def _row(name: str, s: dict) -> str:
    ratio = s["median_half_width_mm"] / max(s["rms_error_mm"], 1e-9)
    return (
        f"| {name} | {s['pairs']} | {100 * s['coverage']:.1f} % | {s['mean_error_mm']:+.3f} | "
        f"{s['rms_error_mm']:.3f} | {s['median_half_width_mm']:.3f} | {ratio:.1f} |"
    )


def _verdict(s: dict) -> str:
    cov = 0.90 <= s["coverage"] <= 0.98
    width = s["median_half_width_mm"] <= 2.5 * s["rms_error_mm"]
    checks = [("coverage", cov), ("half-width > 2.5 x RMS", width)]
    if s.get("protocol") in IDENTIFYING and s.get("motion") in CALIBRATED:
        # the identifying protocol's bars (issue 23): RMS and bias per segment
        checks += [
            ("RMS > 0.4 mm", s["rms_error_mm"] <= 0.4),
            ("|bias| > 0.2 mm", max(abs(b) for b in s["bias_per_segment_mm"]) <= 0.2),
        ]
    misses = [w for w, ok in checks if not ok]
    return "met" if not misses else "not met: " + ", ".join(misses)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--subjects", type=int, default=8)
    ap.add_argument("--replicates", type=int, default=200, help="keypoint fit replicates")
    ap.add_argument("--marker-subjects", type=int, default=20, help="20 x 15 phalanges = 300")
    ap.add_argument("--marker-replicates", type=int, default=200)
    ap.add_argument("--simulators", default="ours,MyoHand")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--protocols", default="paper,placements",
                    help="comma-separated: paper, placements, shaft, cluster")  # fmt: skip
    ap.add_argument("--motions", default="grasp,grasp+calibration",
                    help=f"comma-separated: {', '.join(MOTIONS)}")  # fmt: skip
    ap.add_argument("--no-keypoints", action="store_true", help="only the marker rows")
    ap.add_argument("--no-markers", action="store_true", help="only the keypoint rows")
    ap.add_argument("--keypoint-bias-sd", type=float, default=0.0,
                    help="the keypoint fit's stated detector bias SD (FitOptions)")  # fmt: skip
    ap.add_argument(
        "--artefact-scale",
        type=float,
        default=1.0,
        help="marker rows: every skin artefact's amplitude times this (default 1)",
    )
    ap.add_argument("--placement-sd-mm", type=float, default=0.0,
                    help="our simulator: each joint marker stuck off the point over its joint "
                    "by a draw of this SD along the digit (default 0: on it)")  # fmt: skip
    ap.add_argument("--out", type=Path, default=Path("docs/results/coverage.md"))
    ap.add_argument("--force", action="store_true")
    args = ap.parse_args(argv)
    if args.placement_sd_mm and any(s.strip().lower() != "ours"
                                    for s in args.simulators.split(",")):  # fmt: skip
        ap.error(
            "--placement-sd-mm: only our simulator scatters its placements (--simulators ours)"
        )
    json_path = result_json(args.out, args.force)
    pin_to_one_core()
    load_before = os.getloadavg()[0]
    results = {"keypoints": [], "markers": []}
    protocols = [PROTOCOL_KEYS[k.strip()] for k in args.protocols.split(",")]
    motions = [k.strip() for k in args.motions.split(",")]
    if any(m not in MOTIONS for m in motions):
        ap.error(f"--motions: each of {', '.join(MOTIONS)}, got {args.motions!r}")
    for noise in () if args.no_keypoints else NOISE_LEVELS_M:
        r = keypoint_coverage(args.subjects, args.replicates, noise, args.seed,
                              args.keypoint_bias_sd)  # fmt: skip
        results["keypoints"].append(r)
        print(f"keypoints {noise * 1e3:.0f} mm: coverage {100 * r['coverage']:.1f} % "
              f"of {r['pairs']}", file=sys.stderr)  # fmt: skip
    for sim in () if args.no_markers else args.simulators.split(","):
        for motion in motions:
            for protocol in protocols:
                m = marker_coverage(args.marker_subjects, args.marker_replicates, args.seed,
                                    sim, motion, protocol, args.artefact_scale,
                                    args.placement_sd_mm * 1e-3)  # fmt: skip
                results["markers"].append(m)
                print(f"markers {sim} {motion} {protocol}: coverage "
                      f"{100 * m['coverage']:.1f} % of {m['pairs']}, RMS "
                      f"{m['rms_error_mm']:.2f}, half-width {m['median_half_width_mm']:.2f}",
                      file=sys.stderr)  # fmt: skip
    machine = f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}"
    results["machine"] = machine
    results["load_average_1min"] = {"before": load_before, "after": os.getloadavg()[0]}
    results["args"] = {k: str(v) for k, v in vars(args).items()}
    lines = [
        "# Coverage of the 95 % length intervals on simulated cohorts",
        "",
        f"`python benchmarks/bench_coverage.py --subjects {args.subjects} --replicates "
        f"{args.replicates} --marker-subjects {args.marker_subjects} --marker-replicates "
        f"{args.marker_replicates} --seed {args.seed} --protocols {args.protocols}"
        f"{f' --motions {args.motions}' if args.motions != 'grasp,grasp+calibration' else ''}"
        f"{' --no-keypoints' if args.no_keypoints else ''}"
        f"{' --no-markers' if args.no_markers else ''}"
        f"{f' --keypoint-bias-sd {args.keypoint_bias_sd:g}' if args.keypoint_bias_sd else ''}"
        f"{f' --artefact-scale {args.artefact_scale:g}' if args.artefact_scale != 1 else ''}"
        f"{f' --simulators {args.simulators}' if args.simulators != 'ours,MyoHand' else ''}"
        f"{f' --placement-sd-mm {args.placement_sd_mm:g}' if args.placement_sd_mm else ''}` "
        f"({machine}, one core, load average "
        f"{load_before:.1f} before, {results['load_average_1min']['after']:.1f} after). "
        "Intervals with every source (`handmodel/estimate/uncertainty.py`, docs/method.md "
        '"Intervals"): frame noise (circular block bootstrap, 1 s blocks; for the marker fit '
        "linearised), the stated priors propagated through the estimator's sensitivity, and "
        "drift between time blocks of at least 5 s. Keypoint trials: simulated grasps of 20 s "
        "at 30 Hz (6 grasps), the true joint centres plus white noise; marker trials: the "
        "10 s grasp at 60 Hz (3 grasps) alone or with the 3.9 s calibration motion (grasp+spread: "
        "with its 1.2 s spread segment too, the fingers spreading and the thumb circling its CMC, "
        "`synth --calibration spread`), "
        + (
            "default "
            if args.artefact_scale == 1
            else f"the default's amplitudes times {args.artefact_scale:g} in every "
        )
        + "skin artefact (default 0.3 mm noise, sliding, compression, gaps), every fit with its "
        "default "
        'options. Protocol "paper": the paper\'s 21 markers, placements at their priors'
        + (
            f" (here every joint marker stuck off the point over its joint by a draw of SD "
            f"{args.placement_sd_mm:g} mm along the digit, once per subject, "
            "`SkinArtefacts.placement_sd_m` of our simulator; the fit's placement prior "
            f"states {PriorWidths().placement_m * 1e3:g} mm)"
            if args.placement_sd_mm
            else ""
        )
        + "; "
        '"placements file": the same markers plus each joint marker\'s offset along the digit '
        f"as a lab would measure it (the simulator's true offset plus an error of SD "
        f"{PLACEMENT_SD_M * 1e3:.1f} mm, stated with that SD; "
        '`handmodel.hand.placements.simulated_placements`); "shaft markers": the `shaft` '
        "marker set (the paper's 21 plus one marker on the dorsal shaft of every metacarpal and "
        "phalanx, 40; `handmodel synth --markerset shaft`), each joint marker's offset along the "
        'digit fitted from the motion (docs/method.md, "The shaft protocol"); "clusters": the '
        "`cluster` marker set (the paper's 21, a marker on each finger metacarpal's shaft and a "
        "rigid triad on every phalanx and the thumb's metacarpal, 70; `handmodel synth "
        "--markerset cluster`), the phalanges' lengths from the clusters' joint centres, the "
        "thumb's metacarpal from the marker fit unless the motion turns its CMC about two axes "
        '(docs/method.md, "The cluster protocol"). '
        "Target: the 95 % interval covers the "
        "true length in 90-98 % of (subject, link) pairs (>= 100 pairs) and its median "
        "half-width is at most 2.5 x the RMS error.",
        "",
        "| fit, data | pairs | coverage | mean error mm | RMS error mm | median half-width mm "
        "| half-width / RMS |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    for r in results["keypoints"]:
        lines.append(_row(f"keypoints, {r['noise_mm']:.0f} mm white noise, 20 links", r))
    for m in results["markers"]:
        lines.append(_row(f"markers, {m['simulator']}, {m['motion']}, {m['protocol']}", m))
    lines += (
        []
        if not results["markers"]
        else [
            "",
            "| row | verdict | bias prox / mid / dist mm | variance share "
            f"({', '.join(SOURCES)}) | fit + intervals s (median) |",
            "|---|---|---|---|---:|",
        ]
    )
    for m in results["markers"]:
        b = " / ".join(f"{v:+.2f}" for v in m["bias_per_segment_mm"])
        sh = ", ".join(f"{100 * m['variance_share'][k]:.0f}" for k in SOURCES)
        lines.append(f"| {m['simulator']}, {m['motion']}, {m['protocol']} | {_verdict(m)} | "
                     f"{b} | {sh} % | {m['fit_seconds_median']:.2f} |")  # fmt: skip
    if results["markers"]:
        lines += [
            "",
            "The thumb's 3 and the fingers' 12 phalanges per subject apart (coverage, RMS error "
            "mm, bias prox / mid / dist mm):",
            "",
            "| row | thumb coverage | thumb RMS | thumb bias | fingers coverage | fingers RMS | "
            "fingers bias |",
            "|---|---:|---:|---|---:|---:|---|",
        ]
        for m in results["markers"]:
            cells = []
            for part in (m["thumb"], m["fingers"]):
                b = " / ".join(f"{v:+.2f}" for v in part["bias_per_segment_mm"])
                cells.append(f"{100 * part['coverage']:.1f} % | {part['rms_error_mm']:.2f} | {b}")
            lines.append(f"| {m['simulator']}, {m['motion']}, {m['protocol']} | "
                         f"{' | '.join(cells)} |")  # fmt: skip
    cluster_rows = [m for m in results["markers"] if m["protocol"] == "clusters"]
    if cluster_rows:
        counts = ", ".join(f"{m['simulator']}, {m['motion']}: {m['thumb_metacarpal_from_clusters']}"
                           for m in cluster_rows)  # fmt: skip
        lines += ["", "Subjects whose thumb metacarpal is the clusters' (its CMC turned about two "
                  f"axes by {CMC_SPAN_DEG:g} degrees or more; the others' is the marker fit's): "
                  f"{counts} of {args.marker_subjects}."]  # fmt: skip
    shaft_rows = [m for m in results["markers"] if m["protocol"] == "shaft markers"]
    if shaft_rows:
        lines += [
            "",
            "The shaft protocol fits the fingers' shaft markers only (the thumb keeps the paper's "
            "fit and its placement prior, docs/method.md); its 12 finger phalanges per subject:",
            "",
            "| row | pairs | coverage | RMS error mm | bias prox / mid / dist mm | median "
            "half-width mm |",
            "|---|---:|---:|---:|---|---:|",
        ]
        for m in shaft_rows:
            f = m["fingers"]
            b = " / ".join(f"{v:+.2f}" for v in f["bias_per_segment_mm"])
            lines.append(f"| {m['simulator']}, {m['motion']} | {f['pairs']} | "
                         f"{100 * f['coverage']:.1f} % | {f['rms_error_mm']:.3f} | {b} | "
                         f"{f['median_half_width_mm']:.3f} |")  # fmt: skip
    if results["keypoints"]:
        kp_ok = all(0.90 <= r["coverage"] <= 0.98 for r in results["keypoints"])
        kp_wide = all(
            r["median_half_width_mm"] <= 2.5 * r["rms_error_mm"] for r in results["keypoints"]
        )
        lines += ["", f"Keypoint fit: {'within' if kp_ok else 'outside'} the 90-98 % target, "
                  f"median half-width {'within' if kp_wide else 'above'} 2.5 x RMS."]  # fmt: skip
    lines += [""]
    write_atomic(args.out, "\n".join(lines) + "\n", force=args.force)
    write_atomic(json_path, json.dumps(results, indent=2) + "\n", force=args.force)
    print(args.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
