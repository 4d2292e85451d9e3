#!/usr/bin/env python
"""Does it matter that the marker fit's bootstrap draws within each trial? Its frame-noise SD
and intervals on grasp + calibration, drawn within each trial against one draw over both.

Result: docs/results/bootstrap_trials.md and docs/results/bootstrap_trials.json.

Usage: python experiments/bootstrap_trials.py [--subjects 5] [--seed 0]
       [--out docs/results/bootstrap_trials.md] [--force]

Two trials put together (the 10 s grasp and the 3.9 s calibration at 60 Hz) are resampled by
the package within each trial (``handmodel.estimate.bootstrap.draw_blocks``): every replicate
holds the grasp's 600 frames and the calibration's 234, as the fit does. Before, one circular
block bootstrap ran over the 834 frames put together, so a replicate held anywhere from none
to twice the calibration's blocks, and what only the calibration identifies moved with that
count, not with the noise. Each subject is fitted twice with the default options (the paper's
markers, and the paper's markers with a placements file of SD 0.5 mm), once with each draw:
per link, the frame-noise SD's ratio (within / one draw), the frames' share of the interval's
variance, and how far the 95 % half-width moves. Both simulators, default artefacts.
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
from bench_coverage import MARKER_SPEC, PLACEMENT_SD_M  # noqa: E402
from benchrun import cohort_study, write_cohort  # noqa: E402
from benchrun import machine as benchrun_machine  # noqa: E402

from handmodel.estimate import bootstrap, uncertainty  # noqa: E402
from handmodel.estimate.fit import fit_trial  # noqa: E402
from handmodel.estimate.result import FitOptions  # noqa: E402
from handmodel.hand.placements import simulated_placements  # noqa: E402
from handmodel.names import DIGITS  # noqa: E402
from handmodel.simulate import studies  # noqa: E402

WITHIN = bootstrap.draw_blocks


def _one_draw(sizes, *args, **kwargs):
    """The draw before: one circular block bootstrap over the trials put together."""
    return WITHIN((sum(int(v) for v in sizes),), *args, **kwargs)


def _fit(trials, opts, draw):
    uncertainty.draw_blocks = draw
    try:
        p = fit_trial(trials, options=opts).params
    finally:
        uncertainty.draw_blocks = WITHIN
    frames = np.array([p.digit(d).links_sd_by_source_m["frames"] for d in DIGITS])
    total = np.array([[sum(v[j] ** 2 for v in p.digit(d).links_sd_by_source_m.values())
                       for j in range(4)] for d in DIGITS])  # fmt: skip
    half = np.array([[(hi - lo) / 2 for lo, hi in p.digit(d).links_ci95_m] for d in DIGITS])
    return frames, frames**2 / total, half


def _summary(within, across, share_w, share_a, half_w, half_a, part) -> dict:
    ratio = (within / across)[part]
    moved = np.abs(half_w - half_a)[part] * 1e3
    return {
        "links": int(ratio.size),
        "frames_sd_ratio_median": float(np.median(ratio)),
        "frames_sd_ratio_p05": float(np.percentile(ratio, 5)),
        "frames_sd_ratio_p95": float(np.percentile(ratio, 95)),
        "frames_share_within_median": float(np.median(share_w[part])),
        "frames_share_one_draw_median": float(np.median(share_a[part])),
        "half_width_within_median_mm": float(np.median(half_w[part]) * 1e3),
        "half_width_moved_median_mm": float(np.median(moved)),
        "half_width_moved_max_mm": float(np.max(moved)),
    }


def main(argv=None) -> int:
    args, json_path, t0, load = cohort_study(__doc__, 5, "docs/results/bootstrap_trials.md", argv)
    rows = []
    for simulator in ("ours", "myohand"):
        study = studies.simulate_study(args.subjects, args.seed, "right", MARKER_SPEC, None, True,
                                       simulator, "paper", False)  # fmt: skip
        for protocol in ("paper", "paper + placements file"):
            got = {k: [] for k in ("fw", "fa", "sw", "sa", "hw", "ha")}
            for k, (grasp, cal) in enumerate(study):
                placements = ()
                if protocol != "paper":
                    placements = simulated_placements(grasp, PLACEMENT_SD_M,
                                                      args.seed * 1000 + k,
                                                      FitOptions().nail_height_ratio)  # fmt: skip
                opts = FitOptions(seed=args.seed + k, bootstrap=200, placements=placements)
                trials = [grasp.trial, cal.trial]
                fw, sw, hw = _fit(trials, opts, WITHIN)
                fa, sa, ha = _fit(trials, opts, _one_draw)
                for key, v in zip(got, (fw, fa, sw, sa, hw, ha)):
                    got[key].append(v)
                print(simulator, protocol, k, file=sys.stderr)
            a = {key: np.array(v) for key, v in got.items()}  # (subjects, 5, 4)
            row = {"simulator": "MyoHand" if simulator == "myohand" else "ours",
                   "protocol": protocol}  # fmt: skip
            for name, part in (("phalanges", (slice(None), slice(None), slice(1, None))),
                               ("wrist_mcp", (slice(None), slice(None), 0))):  # fmt: skip
                row[name] = _summary(a["fw"], a["fa"], a["sw"], a["sa"], a["hw"], a["ha"], part)
            rows.append(row)
    machine = benchrun_machine()
    lines = [
        "# The marker fit's bootstrap: within each trial against one draw over both",
        "",
        f"Produced by `python experiments/bootstrap_trials.py --subjects {args.subjects} "
        f"--seed {args.seed}` ({machine}, one core, load average {load:.1f}; "
        f"{time.perf_counter() - t0:.0f} s). Right hands, the 10 s grasp and the 3.9 s "
        "calibration at 60 Hz, default artefacts, the fit's default options and intervals "
        "(200 replicates), each subject fitted once with each draw (the script's doc). "
        "Ratio: the frame-noise SD drawn within each trial over the SD of one draw over both "
        "trials (median and 5-95 % of the links); share: the frames' part of the interval's "
        "variance (median); moved: |half-width within - half-width one draw|.",
        "",
        "| simulator | protocol | links | frames SD ratio, median (5-95 %) | frames share, "
        "within / one draw | median half-width mm | half-width moved, median / max mm |",
        "|---|---|---|---|---|---:|---|",
    ]
    for r in rows:
        for name, label in (("phalanges", "15 phalanges"), ("wrist_mcp", "5 wrist-MCP links")):
            s = r[name]
            lines.append(
                f"| {r['simulator']} | {r['protocol']} | {label} x {args.subjects} | "
                f"{s['frames_sd_ratio_median']:.2f} ({s['frames_sd_ratio_p05']:.2f}-"
                f"{s['frames_sd_ratio_p95']:.2f}) | {100 * s['frames_share_within_median']:.1f} / "
                f"{100 * s['frames_share_one_draw_median']:.1f} % | "
                f"{s['half_width_within_median_mm']:.2f} | {s['half_width_moved_median_mm']:.3f} / "
                f"{s['half_width_moved_max_mm']:.3f} |"
            )
    return write_cohort(args, json_path, lines, rows, machine)


if __name__ == "__main__":
    raise SystemExit(main())
