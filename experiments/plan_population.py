#!/usr/bin/env python
"""The population's median half-width per phalanx, from a large simulated cohort of its own.

Result: docs/results/plan_population.md and docs/results/plan_population.json.

Usage: python experiments/plan_population.py [--subjects 20] [--seed 2]
       [--protocols paper,placements,shaft] [--out docs/results/plan_population.md] [--force]

`handmodel plan` (10 subjects, seed 1) and `benchmarks/bench_coverage.py` (20 subjects, seed 0)
both estimate one population quantity: per link, the median 95 % half-width over the
anthropometric population's subjects, for a protocol. Neither sample is large. This runs
`handmodel.apps.planning.plan` on a third, larger cohort (seed 2: neither of theirs), keeps
every subject's half-widths, and writes them with the cohort's per-phalanx median and its own
95 % spread (bootstrap over subjects); `benchmarks/bench_plan.py --population` compares the
plan and the benchmark with it. Same simulators, motions, artefacts and fit options as the
plan and the benchmark; the placements file: every joint marker with the benchmark's SD.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import platform  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

import numpy as np  # noqa: E402
from bench_coverage import PLACEMENT_SD_M, PROTOCOL_KEYS  # noqa: E402
from benchrun import start, write_results  # noqa: E402

from handmodel.apps.planning import SIMULATORS, plan, subject_spread  # noqa: E402
from handmodel.hand.placements import JOINT_MARKERS  # noqa: E402

SIM_NAME = {"ours": "ours", "myohand": "MyoHand"}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--subjects", type=int, default=20)
    ap.add_argument("--seed", type=int, default=2)
    ap.add_argument("--protocols", default="paper,placements,shaft")
    args, json_path, load_before = start(ap, "docs/results/plan_population.md", argv)
    rows, lines = [], []
    for motion in ("grasp", "grasp+calibration"):
        for key in (k.strip() for k in args.protocols.split(",")):
            protocol = PROTOCOL_KEYS[key]
            placements = ()
            if key == "placements":
                placements = tuple((m, 0.0, PLACEMENT_SD_M) for m in JOINT_MARKERS)
            t0 = time.perf_counter()
            pl = plan("shaft" if key == "shaft" else "paper", motion, placements, args.subjects,
                      SIMULATORS, args.seed)  # fmt: skip
            seconds = time.perf_counter() - t0
            print(f"{motion} {protocol}: {seconds:.0f} s", file=sys.stderr)
            for sim, hw in pl.per_subject_m.items():
                per_subject = hw[:, :, 1:] * 1e3  # (S, 5, 3) the phalanges, mm
                median = np.median(per_subject, axis=0)
                lo, hi = subject_spread(per_subject, seed=args.seed)
                rows.append({
                    "simulator": SIM_NAME[sim], "motion": motion, "protocol": protocol,
                    "subjects": args.subjects, "seed": args.seed,
                    "median_mm": median.tolist(),
                    "median_ci95_relative": [lo.tolist(), hi.tolist()],
                    "half_width_per_subject_mm": per_subject.tolist(),
                    "without_skin_model_per_subject": pl.without_per_subject[sim].tolist(),
                    "seconds": seconds,
                })  # fmt: skip
                fingers = np.maximum(-lo[1:], hi[1:])
                lines.append(
                    f"| {SIM_NAME[sim]}, {motion}, {protocol} | {np.median(median):.2f} | "
                    f"{np.min(per_subject):.2f}-{np.max(per_subject):.2f} | "
                    f"{100 * np.max(np.maximum(-lo[0], hi[0])):.0f} % | "
                    f"{100 * np.median(fingers):.0f} % | {100 * np.max(fingers):.0f} % |"
                )
    machine = f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}"
    text = [
        "# The population's median half-width per phalanx (a large simulated cohort)",
        "",
        f"`python experiments/plan_population.py --subjects {args.subjects} --seed {args.seed} "
        f"--protocols {args.protocols}` ({machine}, one core, load average {load_before:.1f} "
        f"before, {os.getloadavg()[0]:.1f} after). `handmodel.apps.planning.plan` on "
        f"{args.subjects} simulated subjects per simulator (seed {args.seed}: neither the plan's "
        "cohort, seed 1, nor the coverage benchmark's, seed 0), every subject's 95 % half-widths "
        "kept. Per row: the median over phalanges of the per-phalanx medians, the range of "
        "single subjects' half-widths, and the 95 % spread of a per-phalanx median of this many "
        "subjects (bootstrap over subjects, relative to the median; worst thumb phalanx, "
        "median and worst finger phalanx).",
        "",
        "| simulator, motion, protocol | median half-width mm | single subjects mm | thumb: "
        "median's 95 % spread | fingers: median | fingers: worst |",
        "|---|---:|---:|---:|---:|---:|",
        *lines,
        "",
    ]
    return write_results(
        args.out, json_path, "\n".join(text), {"machine": machine, "rows": rows}, args.force
    )


if __name__ == "__main__":
    raise SystemExit(main())
