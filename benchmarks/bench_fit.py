#!/usr/bin/env python
"""Benchmark: fit time and accuracy of one subject (five digits, 10 s at 60 Hz) on one core.

Usage: python benchmarks/bench_fit.py [--subjects 5] [--repeats 2] [--json out/bench_fit.json]

Runs on one core with BLAS threads pinned to one (set before numpy loads), simulates subjects
with the default skin artefacts (0.3 mm noise, sliding, compression, gaps), and times
``fit_trial`` for both methods on the 10 s grasp alone and on the grasp plus the 3.9 s
calibration motion, and the default fit with its default intervals (``handmodel fit``:
every source of uncertainty, :mod:`handmodel.estimate.uncertainty`); reports the phalanx
length errors (15 per subject) against the truth.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from handmodel.estimate.fit import fit_trial  # noqa: E402
from handmodel.estimate.result import FitOptions  # noqa: E402
from handmodel.estimate.uncertainty import REPLICATES  # noqa: E402
from handmodel.names import DIGITS  # noqa: E402
from handmodel.simulate.synth import GraspSpec, simulate_study  # noqa: E402

METHODS = {  # row name -> options: both methods, and the default fit with its intervals
    "refined": {"method": "refined"},
    "esm": {"method": "esm"},
    "refined+intervals": {"method": "refined", "bootstrap": REPLICATES},
}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--subjects", type=int, default=5)
    ap.add_argument("--repeats", type=int, default=2, help="timed fits per subject (best)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", type=Path)
    args = ap.parse_args(argv)
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    load_before = os.getloadavg()[0]
    study = simulate_study(args.subjects, args.seed, spec=GraspSpec(duration_s=10.0))
    rows = []
    for trials in ("grasp", "grasp+calibration"):
        for method, kw in METHODS.items():
            times, cpu, errs = [], [], []
            for grasp, cal in study:
                data = [grasp.trial] if trials == "grasp" else [grasp.trial, cal.trial]
                best, best_cpu = np.inf, np.inf
                for _ in range(args.repeats):
                    t0, c0 = time.perf_counter(), time.process_time()
                    result = fit_trial(data, options=FitOptions(seed=args.seed, **kw))
                    best = min(best, time.perf_counter() - t0)
                    best_cpu = min(best_cpu, time.process_time() - c0)
                times.append(best)
                cpu.append(best_cpu)
                errs += [
                    result.params.digit(d).lengths_m[i] - grasp.truth.digit(d).lengths_m[i]
                    for d in DIGITS
                    for i in range(3)
                ]
            errs_mm = np.array(errs) * 1000
            rows.append({
                "trials": trials,
                "method": method,
                "frames": int(sum(t.n_frames for t in data)),
                "seconds_per_subject_median": float(np.median(times)),
                "seconds_per_subject_max": float(np.max(times)),
                "cpu_seconds_per_subject_median": float(np.median(cpu)),
                "phalanx_rms_mm": float(np.sqrt(np.mean(errs_mm**2))),
                "phalanx_max_abs_mm": float(np.max(np.abs(errs_mm))),
            })  # fmt: skip
    info = {
        "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
        f"Python {platform.python_version()}, one core used",
        "trial": f"grasp {study[0][0].trial.n_frames} frames at 60 Hz, 21 markers",
        "subjects": args.subjects,
        "load_average_1min": {"before": load_before, "after": os.getloadavg()[0]},
        "results": rows,
    }
    print(
        f"machine: {info['machine']}; trial: {info['trial']}; load average "
        f"{load_before:.1f} before, {info['load_average_1min']['after']:.1f} after"
    )
    print(
        f"{'trials':<18} {'method':<8} {'frames':>6} {'s/subject (median)':>18} {'max':>6} "
        f"{'CPU s (median)':>14} "
        f"{'phalanx RMS mm':>15} {'max |err| mm':>13}"
    )
    for r in rows:
        print(f"{r['trials']:<18} {r['method']:<8} {r['frames']:6d} "
              f"{r['seconds_per_subject_median']:18.2f} "
              f"{r['seconds_per_subject_max']:6.2f} {r['cpu_seconds_per_subject_median']:14.2f} "
              f"{r['phalanx_rms_mm']:15.3f} "
              f"{r['phalanx_max_abs_mm']:13.3f}")  # fmt: skip
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(info, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
