#!/usr/bin/env python
"""The linearised bootstrap against refits: the frame-noise SD of every phalanx.

Usage: python benchmarks/bench_linearisation.py [--subjects 2] [--replicates 40]
       [--out docs/results/linearisation.md] [--force]

`handmodel.estimate.uncertainty` computes the frame-noise term of the marker fit's intervals by one
Gauss-Newton step of each digit's estimator per bootstrap replicate. Here the same block
bootstrap is run with a local least-squares refit of every digit per replicate, warm-started
from the full solution (`handmodel.estimate.bootstrap.marker_replicates`, the method before
the uncertainty model of `handmodel.estimate.uncertainty`),
on both simulators (grasp + calibration, default artefacts), and the two SDs are compared
phalanx by phalanx; both draw their blocks within each trial. The refits have their own
sampling noise (40 replicates: about 11 % in an SD).
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402
from bench_coverage import MARKER_SPEC  # noqa: E402
from benchrun import start  # noqa: E402

from handmodel.estimate.bootstrap import block_count, draw_blocks, marker_replicates  # noqa: E402
from handmodel.estimate.fit import fit_trial  # noqa: E402
from handmodel.estimate.markerfit import combine_trials  # noqa: E402
from handmodel.estimate.result import FitOptions  # noqa: E402
from handmodel.estimate.uncertainty import REPLICATES, marker_uncertainty  # noqa: E402
from handmodel.output import write_atomic  # noqa: E402
from handmodel.simulate import studies  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--subjects", type=int, default=2)
    ap.add_argument("--replicates", type=int, default=40, help="refit replicates")
    ap.add_argument("--seed", type=int, default=3)
    args, json_path, _ = start(ap, "docs/results/linearisation.md", argv)
    rows, out = [], {}
    for sim in ("ours", "MyoHand"):
        study = studies.simulate_study(args.subjects, args.seed, "right", MARKER_SPEC,
                                       simulator=sim.lower())  # fmt: skip
        ratios, old_s, new_s = [], [], []
        for k, (grasp, cal) in enumerate(study):
            trial = combine_trials([grasp.trial, cal.trial])
            opts = FitOptions(seed=k)
            result = fit_trial(trial, options=opts)
            sizes = (grasp.trial.n_frames, cal.trial.n_frames)
            draws = draw_blocks(sizes, trial.rate_hz, args.replicates, 7 + k).rows()
            t0 = time.process_time()
            refits = marker_replicates(trial, result, opts, draws)[:, :, 1:]
            old_s.append(time.process_time() - t0)
            kb = block_count(trial.n_frames, trial.rate_hz)
            sd_old = refits.std(axis=0) * np.sqrt(kb / (kb - 1))
            t0 = time.process_time()
            unc = marker_uncertainty(trial, result, opts, list(sizes), replicates=REPLICATES)
            new_s.append(time.process_time() - t0)
            sd_new = unc.sd_by_source_m["frames"][:, 1:]
            ratios.append((sd_new / sd_old).ravel())
        r = np.concatenate(ratios)
        q25, q50, q75 = np.percentile(r, [25, 50, 75])
        out[sim] = {"ratio_median": q50, "ratio_iqr": [q25, q75], "phalanges": int(r.size),
                    "refit_cpu_s": float(np.median(old_s)),
                    "linearised_cpu_s": float(np.median(new_s))}  # fmt: skip
        rows.append(f"| {sim} | {r.size} | {q50:.2f} | {q25:.2f}-{q75:.2f} | "
                    f"{np.median(old_s):.1f} | {np.median(new_s):.2f} |")  # fmt: skip
    machine = f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}"
    lines = [
        "# The linearised bootstrap against refits",
        "",
        f"`python benchmarks/bench_linearisation.py --subjects {args.subjects} --replicates "
        f"{args.replicates} --seed {args.seed}` ({machine}, one core, load average "
        f"{os.getloadavg()[0]:.1f}): grasp + calibration, default artefacts. Frame-noise SD of "
        "every phalanx by the linearised bootstrap (`handmodel.estimate.uncertainty`, "
        f"{REPLICATES} replicates) over the SD of local refits "
        "(`handmodel.estimate.bootstrap.marker_replicates`, "
        f"{args.replicates} replicates, the same "
        "1 s blocks). CPU seconds per subject (the intervals' every source for the "
        "linearised column).",
        "",
        "| simulator | phalanges | SD ratio linearised / refits, median | IQR | refits CPU s "
        "| linearised CPU s |",
        "|---|---:|---:|---|---:|---:|",
        *rows,
        "",
    ]
    write_atomic(args.out, "\n".join(lines), force=args.force)
    write_atomic(json_path, json.dumps({"machine": machine, **out}, indent=2) + "\n",
                 force=args.force)  # fmt: skip
    print(args.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
