#!/usr/bin/env python
"""Coverage of the 95 % bootstrap intervals on simulated cohorts (keypoints and markers).

Result: docs/results/coverage.md and docs/results/coverage.json (the README's interval coverage).

Usage: python benchmarks/bench_coverage.py [--subjects 8] [--replicates 200]
       [--marker-subjects 7] [--marker-replicates 30] [--out docs/results/coverage.md]
       [--force]

For every (subject, link) pair: does the interval the fit reports contain the true length?
Nominal 95 %; the target is 90-98 % over at least 100 pairs.

* Keypoint fit: the simulator's true joint centres (synth.keypoint_trial) with white
  Gaussian noise per coordinate, at two noise levels; all 20 links per subject (the base
  link included).
* Marker fit (refined method, default skin artefacts): the 15 phalanges per subject; each
  replicate is warm-started from the full solution with the local least-squares stage only
  (handmodel.estimate.bootstrap). The cost of a replicate is measured against a full fit.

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

from handmodel.estimate.fit import fit_trial  # noqa: E402
from handmodel.estimate.result import FitOptions  # noqa: E402
from handmodel.names import DIGITS  # noqa: E402
from handmodel.output import check_writable, write_atomic  # noqa: E402
from handmodel.simulate import synth  # noqa: E402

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


def keypoint_coverage(n_subjects: int, replicates: int, noise_m: float, seed: int) -> dict:
    sims = synth.simulate_cohort(
        n_subjects, seed=seed, spec=KEYPOINT_SPEC, skin=synth.SkinArtefacts.none()
    )
    true, est, ci = [], [], []
    t0 = time.perf_counter()
    for k, sim in enumerate(sims):
        trial = synth.keypoint_trial(sim, noise_m=noise_m, seed=seed + k)
        opts = FitOptions(points="centres", bootstrap=replicates, seed=seed + k)
        p = fit_trial(trial, options=opts).params
        for d in DIGITS:
            true.extend(sim.truth.digit(d).links_m)
            est.extend(p.digit(d).links_m)
            ci.extend(p.digit(d).links_ci95_m)
    out = _summary(np.array(true), np.array(est), np.array(ci))
    out["seconds_per_subject"] = (time.perf_counter() - t0) / n_subjects
    out["noise_mm"] = noise_m * 1e3
    return out


def marker_coverage(n_subjects: int, replicates: int, seed: int) -> dict:
    sims = synth.simulate_cohort(n_subjects, seed=seed, spec=MARKER_SPEC)
    true, est, ci = [], [], []
    fit_s, boot_s = [], []
    for k, sim in enumerate(sims):
        opts = FitOptions(seed=seed + k)
        t0 = time.perf_counter()
        fit_trial(sim.trial, options=opts)
        t1 = time.perf_counter()
        p = fit_trial(sim.trial, options=dataclasses.replace(opts, bootstrap=replicates)).params
        t2 = time.perf_counter()
        fit_s.append(t1 - t0)
        boot_s.append((t2 - t1) - (t1 - t0))
        for d in DIGITS:
            true.extend(sim.truth.digit(d).lengths_m)
            est.extend(p.digit(d).lengths_m)
            ci.extend(p.digit(d).links_ci95_m[1:])
        print(f"  marker fit {sim.truth.subject}: fit {t1 - t0:.1f} s, "
              f"bootstrap {t2 - t1 - (t1 - t0):.1f} s", file=sys.stderr)  # fmt: skip
    out = _summary(np.array(true), np.array(est), np.array(ci))
    out["fit_seconds"] = float(np.median(fit_s))
    out["seconds_per_replicate"] = float(np.median(boot_s) / replicates)
    out["replicates"] = replicates
    return out


def _row(name: str, s: dict) -> str:
    return (
        f"| {name} | {s['pairs']} | {100 * s['coverage']:.1f} % | {s['mean_error_mm']:+.3f} | "
        f"{s['rms_error_mm']:.3f} | {s['median_half_width_mm']:.3f} |"
    )


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--subjects", type=int, default=8)
    ap.add_argument("--replicates", type=int, default=200, help="keypoint fit replicates")
    ap.add_argument("--marker-subjects", type=int, default=7, help="7 x 15 phalanges = 105")
    ap.add_argument("--marker-replicates", type=int, default=30)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=Path("docs/results/coverage.md"))
    ap.add_argument("--force", action="store_true")
    args = ap.parse_args(argv)
    json_path = args.out.with_suffix(".json")
    for p in (args.out, json_path):
        check_writable(p, args.force)
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    results = {"keypoints": [], "markers": None}
    for noise in NOISE_LEVELS_M:
        r = keypoint_coverage(args.subjects, args.replicates, noise, args.seed)
        results["keypoints"].append(r)
        print(f"keypoints {noise * 1e3:.0f} mm: coverage {100 * r['coverage']:.1f} % "
              f"of {r['pairs']}", file=sys.stderr)  # fmt: skip
    m = marker_coverage(args.marker_subjects, args.marker_replicates, args.seed)
    results["markers"] = m
    print(f"markers: coverage {100 * m['coverage']:.1f} % of {m['pairs']}", file=sys.stderr)
    machine = f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}"
    results["machine"] = machine
    results["args"] = {k: str(v) for k, v in vars(args).items()}
    lines = [
        "# Coverage of the 95 % length intervals on simulated cohorts",
        "",
        f"`python benchmarks/bench_coverage.py --subjects {args.subjects} --replicates "
        f"{args.replicates} --marker-subjects {args.marker_subjects} --marker-replicates "
        f"{args.marker_replicates} --seed {args.seed}` ({machine}, one core). Circular block "
        "bootstrap over frames, blocks of 1 s, interval = estimate -/+ Student t (k - 1 "
        "degrees of freedom, k blocks) x replicate SD (`handmodel/estimate/bootstrap.py`). "
        "Keypoint "
        "trials: simulated grasps of 20 s at 30 Hz (6 grasps), the true joint centres plus "
        "white noise; marker trials: 10 s at 60 Hz, default skin artefacts (0.3 mm noise, "
        "sliding, compression, gaps). Target: the nominal 95 % interval covers the true "
        "length in 90-98 % of (subject, link) pairs, over at least 100 pairs.",
        "",
        "| fit, data | pairs | coverage | mean error mm | RMS error mm | median half-width mm |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for r in results["keypoints"]:
        lines.append(_row(f"keypoints, {r['noise_mm']:.0f} mm white noise, 20 links", r))
    lines.append(_row("markers (refined), default artefacts, 15 phalanges", m))
    lines += [
        "",
        f"Marker fit cost: a full fit takes {m['fit_seconds']:.2f} s (median), one warm-started "
        f"replicate {m['seconds_per_replicate']:.3f} s ({m['replicates']} replicates: "
        f"{m['seconds_per_replicate'] * m['replicates']:.1f} s per subject), measured on this "
        "shared machine.",
        "",
    ]
    kp_ok = all(0.90 <= r["coverage"] <= 0.98 for r in results["keypoints"])
    mk_ok = 0.90 <= m["coverage"] <= 0.98
    lines.append(
        f"Keypoint fit: {'within' if kp_ok else 'outside'} the 90-98 % target. Marker fit: "
        f"{'within' if mk_ok else 'outside'} the target"
        + (
            ""
            if mk_ok
            else (
                f": its intervals (median half-width {m['median_half_width_mm']:.2f} mm) are "
                f"narrower than its errors (median |error| {m['median_abs_error_mm']:.2f} mm, "
                f"mean {m['mean_error_mm']:+.2f} mm). A bootstrap measures the variability of "
                "the estimate over the frames, not the bias of the skin model (depth, "
                "sliding and length trade off on one grasp), and the warm-started replicates "
                "do not repeat the global search"
            )
        )
        + "."
    )
    write_atomic(args.out, "\n".join(lines) + "\n", force=args.force)
    write_atomic(json_path, json.dumps(results, indent=2) + "\n", force=args.force)
    print(args.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
