#!/usr/bin/env python
"""Why one subject's cluster-protocol interval is four times another's: which source, and
whether the errors follow.

Result: docs/results/cluster_halfwidths.md and docs/results/cluster_halfwidths.json.

Usage: python experiments/cluster_halfwidths.py [--subjects 20] [--seed 0]
       [--out docs/results/cluster_halfwidths.md] [--force]

The coverage benchmark's cluster rows (``benchmarks/bench_coverage.py --protocols clusters``,
the same subjects, seeds and options: right hands, the 10 s grasp and the calibration, levels
or with the spread segment, default artefacts, the `cluster` marker set, the default fit with
200 replicates) refitted, keeping per (subject, finger phalanx) the 95 % half-width, the error
against the truth and the interval's variance per source (``links_sd_by_source_m``). The
pairs are split into thirds by their half-width; per third: the median half-width, the RMS
error, the coverage and the mean variance of each source; over all pairs, the share of the
half-widths' variance (of the total variance over pairs) each source carries. Where the
errors do not grow with the half-width, the spread between subjects is the prior's, not
what the simulator's errors do.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

import numpy as np  # noqa: E402
from bench_coverage import MARKER_SPEC  # noqa: E402
from benchrun import cohort_study, write_cohort  # noqa: E402
from benchrun import machine as benchrun_machine  # noqa: E402

from handmodel.estimate.fit import fit_trial  # noqa: E402
from handmodel.estimate.result import FitOptions  # noqa: E402
from handmodel.estimate.uncertainty import REPLICATES  # noqa: E402
from handmodel.names import FINGERS  # noqa: E402
from handmodel.simulate import studies  # noqa: E402

THIRDS = ("narrowest", "middle", "widest")


def pairs(simulator: str, spread: bool, subjects: int, seed: int):
    """Per (subject, finger phalanx): half-width mm, error mm, {source: variance mm^2}."""
    study = studies.simulate_study(subjects, seed, "right", MARKER_SPEC, None, True,
                                   simulator, "cluster", spread)  # fmt: skip
    out = []
    for k, (grasp, cal) in enumerate(study):
        fit = fit_trial([grasp.trial, cal.trial],
                        options=FitOptions(seed=seed + k, bootstrap=REPLICATES))  # fmt: skip
        for d in FINGERS:
            p, t = fit.params.digit(d), grasp.truth.digit(d)
            by = p.links_sd_by_source_m
            for i in range(3):
                lo, hi = p.links_ci95_m[i + 1]
                out.append(((hi - lo) / 2 * 1e3, (p.lengths_m[i] - t.lengths_m[i]) * 1e3,
                            {s: (v[i + 1] * 1e3) ** 2 for s, v in by.items()}))  # fmt: skip
        print(simulator, spread, k, file=sys.stderr)
    return out


def summary(found) -> dict:
    """The thirds and the sources' shares of one row (module doc)."""
    hw = np.array([h for h, _, _ in found])
    err = np.array([e for _, e, _ in found])
    sources = list(found[0][2])
    var = np.array([[v[s] for s in sources] for _, _, v in found])
    third = np.digitize(hw, np.quantile(hw, [1 / 3, 2 / 3]))
    thirds = {}
    for k, name in enumerate(THIRDS):
        m = third == k
        thirds[name] = {
            "pairs": int(m.sum()),
            "median_half_width_mm": float(np.median(hw[m])),
            "rms_error_mm": float(np.sqrt(np.mean(err[m] ** 2))),
            "coverage": float(np.mean(np.abs(err[m]) <= hw[m])),
            "mean_variance_mm2": {s: float(var[m, j].mean()) for j, s in enumerate(sources)},
        }
    total = var.sum(axis=1)
    share = {s: float(np.cov(var[:, j], total)[0, 1] / np.var(total, ddof=1))
             for j, s in enumerate(sources)}  # fmt: skip
    return {
        "pairs": len(found),
        "coverage": float(np.mean(np.abs(err) <= hw)),
        "half_width_ratio_widest_to_narrowest": thirds["widest"]["median_half_width_mm"]
        / thirds["narrowest"]["median_half_width_mm"],
        "rms_ratio_widest_to_narrowest": thirds["widest"]["rms_error_mm"]
        / thirds["narrowest"]["rms_error_mm"],
        "thirds": thirds,
        "share_of_spread_between_pairs": share,
    }


def main(argv=None) -> int:
    args, json_path, t0, load = cohort_study(__doc__, 20, "docs/results/cluster_halfwidths.md",
                                             argv)  # fmt: skip
    rows = []
    for simulator in ("ours", "myohand"):
        for spread in (False, True):
            found = pairs(simulator, spread, args.subjects, args.seed)
            name = "MyoHand" if simulator == "myohand" else "ours"
            calibration = "spread" if spread else "levels"
            rows.append({"simulator": name, "calibration": calibration, **summary(found)})
    machine = benchrun_machine()
    lines = [
        "# The cluster protocol's half-widths between subjects",
        "",
        f"Produced by `python experiments/cluster_halfwidths.py --subjects {args.subjects} "
        f"--seed {args.seed}` ({machine}, one core, load average {load:.1f}; "
        f"{time.perf_counter() - t0:.0f} s). The coverage benchmark's cluster rows refitted (the "
        "script's doc): the four fingers' twelve phalanges per subject, split into thirds by "
        "their 95 % half-width; per third the median half-width, the RMS error, the coverage "
        "and the mean variance (mm^2) of the two sources that carry the clustered lengths' "
        "intervals (`frames` and `reference`; `drift` beside them).",
        "",
        "| simulator | calibration | third | pairs | median half-width mm | RMS error mm | "
        "coverage | frames mm^2 | drift mm^2 | reference mm^2 |",
        "|---|---|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        for name in THIRDS:
            t = r["thirds"][name]
            v = t["mean_variance_mm2"]
            lines.append(
                f"| {r['simulator']} | {r['calibration']} | {name} | {t['pairs']} | "
                f"{t['median_half_width_mm']:.2f} | {t['rms_error_mm']:.2f} | "
                f"{100 * t['coverage']:.1f} % | {v['frames']:.3f} | {v['drift']:.3f} | "
                f"{v['reference']:.3f} |"
            )
    lines += [
        "",
        "The share of the spread of the intervals' variance between (subject, phalanx) pairs "
        "that each source carries (its covariance with the total over the total's variance):",
        "",
        "| simulator | calibration | frames | drift | reference | widest / narrowest third: "
        "half-width | RMS error |",
        "|---|---|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        s = r["share_of_spread_between_pairs"]
        lines.append(
            f"| {r['simulator']} | {r['calibration']} | {100 * s['frames']:.0f} % | "
            f"{100 * s['drift']:.0f} % | {100 * s['reference']:.0f} % | "
            f"{r['half_width_ratio_widest_to_narrowest']:.1f} | "
            f"{r['rms_ratio_widest_to_narrowest']:.1f} |"
        )
    return write_cohort(args, json_path, lines, rows, machine)


if __name__ == "__main__":
    raise SystemExit(main())
