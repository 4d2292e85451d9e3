#!/usr/bin/env python
"""Where the cluster protocol's "drift" comes from on simulated trials that have none.

Result: docs/results/cluster_drift.md and docs/results/cluster_drift.json.

Usage: python experiments/cluster_drift.py [--subjects 6] [--seed 0]
       [--out docs/results/cluster_drift.md] [--force]

The drift term (``clusterfit.cluster_variances``) is the spread between the time blocks of at
least 5 s within each trial beyond what each block's own block bootstrap expects, set to zero
where it is negative. A 10 s grasp holds two such blocks and a 3.9-5 s calibration none, so
each link's drift rests on one degree of freedom: where a block estimates a direction poorly,
its own bootstrap expects a large spread, and the positive part of a one-degree estimate is
biased upward (for a chi-square of one degree ``E[(X/1 - 1)+] = 0.48`` of the expected
variance, and it is zero in 68 % of cases). A second explanation was written at the stop that
introduced the weighing: the blocks weigh data and reference differently, so an error of the
one reference moves them differently, the reference's error counted a second time. This
script measures both on the `cluster` marker set, grasp + calibration (levels and spread),
default artefacts, the marker fit's and the clusters' lengths as the fit makes them:

* per finger phalanx, the blocks' spread ``ss``, their bootstraps' expectation and the drift
  variance, summed over subjects;
* the spread the reference's error alone gives (``J (R_b - mean R) P (R_b - mean R)' J'``,
  ``R_b`` how block ``b``'s estimate follows its reference, ``P`` the prior), checked on the
  first subject against 200 draws of the reference from its prior.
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
from benchrun import cohort_study, write_cohort  # noqa: E402
from benchrun import machine as benchrun_machine  # noqa: E402

from handmodel.estimate import clusterfit  # noqa: E402
from handmodel.estimate.markerfit import combine_trials  # noqa: E402
from handmodel.estimate.uncertainty import PriorWidths  # noqa: E402
from handmodel.names import FINGERS  # noqa: E402
from handmodel.simulate import studies  # noqa: E402

PER_BLOCK = 50  # each block's own bootstrap replicates (cluster_variances: replicates // 4)


def reference_spread(dc, weights: np.ndarray, prior: np.ndarray) -> np.ndarray:
    """The lengths' spread (3,) between estimates on frames reweighted by ``weights`` (W, n)
    that an error of the reference (covariance ``diag(prior)``) alone gives (module doc)."""
    n, size = dc.gram.shape[0], dc.gram.shape[1]
    g = (weights @ dc.gram.reshape(n, size * size)).reshape(-1, size, size)
    pen = 0.0 if dc.penalty is None else dc.penalty * (weights.sum(axis=1, keepdims=True)
                                                      / weights.shape[1])  # fmt: skip
    b = dc.basis
    small = b.T @ g @ b + np.asarray(pen)[..., None] * np.eye(b.shape[1])
    resp = np.eye(size) - b @ np.linalg.solve(small, b.T @ g)
    dev = clusterfit._length_jacobian(dc.x) @ (resp - resp.mean(axis=0))
    return np.einsum("wki,i,wki->k", dev, prior, dev)


def _spread(dc, weights):
    est = dc.weighted_lengths(weights)
    return np.sum((est - est.mean(axis=0)) ** 2, axis=0)


def _monte_carlo(dc, weights, prior, rng, draws=200):
    """The mean excess of the blocks' spread with the reference drawn from its prior."""
    base = _spread(dc, weights)
    s = [_spread(dataclasses.replace(dc, x0=dc.x0 + rng.normal(size=24) * np.sqrt(prior)), weights)
         for _ in range(draws)]  # fmt: skip
    return np.mean(s, axis=0) - base


def main(argv=None) -> int:
    args, json_path, t0, load = cohort_study(__doc__, 6, "docs/results/cluster_drift.md", argv)
    placement = PriorWidths().placement_m
    rng = np.random.default_rng(args.seed)
    rows = []
    for simulator in ("ours", "myohand"):
        for spread in (False, True):
            study = studies.simulate_study(args.subjects, args.seed, "right", MARKER_SPEC, None,
                                           True, simulator, "cluster", spread)  # fmt: skip
            tot = {k: np.zeros(3) for k in ("ss", "expected", "drift", "reference")}
            zero, links, blocks, check = 0, 0, [], None
            for k, (grasp, cal) in enumerate(study):
                trial = combine_trials([grasp.trial, cal.trial])
                sizes = (grasp.trial.n_frames, cal.trial.n_frames)
                fits = clusterfit.cluster_fit(trial, placement, sizes)
                fit = clusterfit.ClusterFit(fits, trial.n_frames, trial.rate_hz, sizes)
                within = clusterfit.block_bootstraps(fit, args.seed + k, PER_BLOCK)
                blocks.append([len(p) for p in within])
                prior = clusterfit.reference_prior_var_m2(placement)  # a finger's
                for d in FINGERS:
                    dc = fits[d]
                    ss, expected, dof = clusterfit.drift_terms(dc, within, trial.rate_hz)
                    if not dof:
                        continue
                    # the blocks drift_terms compares (a trial's blocks with enough frames)
                    least = clusterfit.MIN_FRAMES
                    w = np.array(
                        [
                            inside[dc.rows]
                            for p in within
                            if len(p) >= 2
                            for _, inside in p
                            if inside[dc.rows].sum() >= least
                        ],
                        float,
                    )
                    ref = reference_spread(dc, w, prior)
                    tot["ss"] += ss
                    tot["expected"] += expected
                    tot["drift"] += np.maximum(ss - expected, 0.0) / dof
                    tot["reference"] += ref
                    zero += int(np.sum(ss <= expected))
                    links += 3
                    if check is None and d == "index":
                        check = {"formula_mm2": (ref * 1e6).tolist(),
                                 "monte_carlo_mm2": (_monte_carlo(dc, w, prior, rng)
                                                     * 1e6).tolist()}  # fmt: skip
                print(simulator, spread, k, file=sys.stderr)
            m = {key: float(v.sum() / links * 1e6) for key, v in tot.items()}  # mm^2 per link
            rows.append({
                "simulator": "MyoHand" if simulator == "myohand" else "ours",
                "calibration": "spread" if spread else "levels",
                "drift_blocks_per_trial": blocks[0],
                "links": links,
                "mean_ss_mm2": m["ss"], "mean_expected_mm2": m["expected"],
                "mean_drift_mm2": m["drift"], "mean_reference_spread_mm2": m["reference"],
                "drift_zero_fraction": zero / links,
                "drift_over_expected": m["drift"] / m["expected"],
                "reference_over_ss": m["reference"] / m["ss"],
                "reference_check_first_index": check,
            })  # fmt: skip
    machine = benchrun_machine()
    lines = [
        "# The cluster protocol's drift term on trials without drift",
        "",
        f"Produced by `python experiments/cluster_drift.py --subjects {args.subjects} "
        f"--seed {args.seed}` ({machine}, one core, load average {load:.1f}; "
        f"{time.perf_counter() - t0:.0f} s). Right hands, the 10 s grasp and the calibration "
        "(levels, or with the spread segment), default artefacts, the `cluster` marker set, "
        "the four fingers' three phalanges (the script's doc). Per link, in mm^2 and averaged "
        "over links: the time blocks' spread, what their own bootstraps expect of it, the "
        "drift variance (the positive part of the difference), and the spread an error of the "
        "reference alone would give.",
        "",
        "| simulator | calibration | drift blocks per trial | links | spread mm^2 | expected mm^2 "
        "| drift mm^2 | drift / expected | drift zero | reference's spread mm^2 | "
        "reference / spread |",
        "|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        lines.append(
            f"| {r['simulator']} | {r['calibration']} | {r['drift_blocks_per_trial']} | "
            f"{r['links']} | {r['mean_ss_mm2']:.3f} | {r['mean_expected_mm2']:.3f} | "
            f"{r['mean_drift_mm2']:.3f} | {r['drift_over_expected']:.2f} | "
            f"{100 * r['drift_zero_fraction']:.0f} % | {r['mean_reference_spread_mm2']:.4f} | "
            f"{100 * r['reference_over_ss']:.1f} % |"
        )
    c = rows[0]["reference_check_first_index"]
    formula = ", ".join(f"{v:.4f}" for v in c["formula_mm2"])
    drawn = ", ".join(f"{v:.4f}" for v in c["monte_carlo_mm2"])
    lines += ["", "The reference's spread by its formula against 200 draws of the reference "
              f"(ours, levels, the first index, mm^2): {formula} against {drawn}."]  # fmt: skip
    return write_cohort(args, json_path, lines, rows, machine)


if __name__ == "__main__":
    raise SystemExit(main())
