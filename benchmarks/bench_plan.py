#!/usr/bin/env python
"""`handmodel plan` against the coverage benchmark: predicted and measured half-widths.

Usage: python benchmarks/bench_plan.py [--coverage docs/results/coverage.json]
       [--protocols paper,placements] [--out docs/results/plan.md] [--force]
       python benchmarks/bench_plan.py --protocols shaft
       --coverage docs/results/coverage_shaft.json --out docs/results/plan_shaft.md
       python benchmarks/bench_plan.py --protocols cluster
       --coverage docs/results/coverage_cluster.json --out docs/results/plan_cluster.md
       python benchmarks/bench_plan.py --protocols cluster
       --coverage docs/results/coverage_cluster_spread.json
       --out docs/results/plan_cluster_spread.md

For the paper's marker set and for it with a placements file (every joint marker measured
with the benchmark's SD), the motions of the coverage JSON: `handmodel.apps.planning.plan`
(10 subjects per simulator, seed 1) against the per-link median half-widths
`benchmarks/bench_coverage.py` measured on its own cohort (its ``--marker-subjects``, seed
0); the shaft marker set (``--protocols shaft``) against the coverage benchmark's shaft rows,
the cluster marker set likewise. Target: every phalanx within 25 %.

Both are medians of a few simulated subjects, and a link's half-width differs between
subjects (MyoHand's thumb metacarpal 2.6-6.5 mm): each median has its own sampling spread.
Where the coverage JSON holds every subject's half-widths, the report gives the benchmark's
own spread (bootstrap over its subjects, `planning.subject_spread`) and the band the plan's
deviation falls in by sampling alone (both cohorts drawn from their pooled subjects, each
with its own estimator); with ``--population`` (`experiments/plan_population.py`'s JSON, a
larger cohort of a third seed) it also compares both with that cohort's median.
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
from bench_coverage import MARKERSETS, PLACEMENT_SD_M, PROTOCOL_KEYS  # noqa: E402
from benchrun import start, write_results  # noqa: E402

from handmodel.apps.planning import PLAN_SUBJECTS, plan, pooled_over_fingers, subject_spread  # noqa: E402
from handmodel.hand.placements import JOINT_MARKERS  # noqa: E402

SIM_KEY = {"ours": "ours", "MyoHand": "myohand"}
SEED = 0  # of the bootstraps over subjects


def _phalanges(hw: np.ndarray) -> np.ndarray:
    """(S, 5, 4) link half-widths -> (S, 5, 3) phalanges; (S, 5, 3) passes."""
    return hw[..., 1:] if hw.shape[-1] == 4 else hw


def sampling_band(plan_mm, plan_without, bench_mm, bench_without, replicates=500):
    """The 95 % band (lo, hi), per phalanx (5, 3), of plan / benchmark - 1 by sampling alone:
    both cohorts drawn with replacement from their pooled subjects (their sizes kept), the
    plan's with its own estimator (`planning.pooled_over_fingers`, 50 replicates), the
    benchmark's with the plain median."""
    pooled = np.concatenate([plan_mm, bench_mm])  # (S, 5, 3)
    flags = np.concatenate([plan_without, bench_without]).astype(bool)
    rng = np.random.default_rng(SEED)
    n_plan, n_bench = len(plan_mm), len(bench_mm)
    ratios = []
    for _ in range(replicates):
        a = rng.integers(0, len(pooled), n_plan)
        b = rng.integers(0, len(pooled), n_bench)
        padded = np.concatenate([pooled[a][..., :1], pooled[a]], axis=-1)  # the (5, 4) layout
        predicted = pooled_over_fingers(padded, flags[a], SEED, 50)[0][:, 1:]
        ratios.append(predicted / np.median(pooled[b], axis=0) - 1.0)
    return np.quantile(ratios, 0.025, axis=0), np.quantile(ratios, 0.975, axis=0)


def _worst(x: np.ndarray) -> tuple[float, float]:
    """Worst |x| of the thumb's phalanges and of the 12 finger phalanges."""
    return float(np.max(np.abs(x[0]))), float(np.max(np.abs(x[1:])))


def _spread(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    return np.maximum(-lo, hi)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--coverage", type=Path, default=Path("docs/results/coverage.json"))
    ap.add_argument("--population", type=Path,
                    help="experiments/plan_population.py's JSON: compare both with it")  # fmt: skip
    ap.add_argument("--subjects", type=int, default=PLAN_SUBJECTS)
    ap.add_argument("--protocols", default="paper,placements",
                    help="comma-separated: paper, placements, shaft, cluster")  # fmt: skip
    args, json_path, load_before = start(ap, "docs/results/plan.md", argv)
    coverage = json.loads(args.coverage.read_text())
    bench = coverage["markers"]
    n_bench = coverage["args"]["marker_subjects"]
    population = {}
    if args.population is not None:
        for r in json.loads(args.population.read_text())["rows"]:
            population[r["simulator"], r["motion"], r["protocol"]] = r
    rows, spread_rows, pop_rows, out = [], [], [], []
    for motion in dict.fromkeys(r["motion"] for r in bench):  # the benchmark's, in its order
        for protocol in (PROTOCOL_KEYS[k.strip()] for k in args.protocols.split(",")):
            placements = ()
            if protocol == "paper + placements file":
                placements = tuple((m, 0.0, PLACEMENT_SD_M) for m in JOINT_MARKERS)
            t0, c0 = time.perf_counter(), time.process_time()
            markerset = MARKERSETS.get(protocol, "paper")
            pl = plan(markerset, motion, placements, args.subjects)
            seconds, cpu_seconds = time.perf_counter() - t0, time.process_time() - c0
            for r in bench:
                if r["motion"] != motion or r["protocol"] != protocol:
                    continue
                sim = SIM_KEY[r["simulator"]]
                name = f"{r['simulator']}, {motion}, {protocol}"
                measured = np.array(r["half_width_per_link_mm"])  # (5, 3) phalanges
                predicted = pl.half_width_m[sim][:, 1:] * 1e3
                dev = predicted / measured - 1.0
                thumb, worst = _worst(dev)
                row = {
                    "simulator": r["simulator"], "motion": motion, "protocol": protocol,
                    "plan_seconds": seconds, "plan_cpu_seconds": cpu_seconds,
                    "plan_subjects": args.subjects,
                    "predicted_median_mm": float(np.median(predicted)),
                    "measured_median_mm": float(np.median(measured)),
                    "worst_finger_relative_deviation": worst,
                    "worst_thumb_relative_deviation": thumb,
                    "predicted_mm": predicted.tolist(), "measured_mm": measured.tolist(),
                    "relative_deviation": dev.tolist(),
                    "plan_half_width_per_subject_mm": (pl.per_subject_m[sim] * 1e3).tolist(),
                    "plan_without_skin_model_per_subject": pl.without_per_subject[sim].tolist(),
                    "plan_own_median_weight": pl.own_weight[sim].tolist(),
                }  # fmt: skip
                rows.append(
                    f"| {name} | {np.median(predicted):.2f} | {np.median(measured):.2f} | "
                    f"{100 * np.median(np.abs(dev)):.0f} % | {100 * worst:.0f} % | "
                    f"{100 * thumb:.0f} % | {'met' if max(worst, thumb) <= 0.25 else 'not met'} "
                    f"| {seconds:.0f} ({cpu_seconds:.0f}) |"
                )
                if "half_width_per_subject_mm" in r:
                    bench_mm = np.array(r["half_width_per_subject_mm"])
                    bench_without = np.array(r["without_skin_model_per_subject"], dtype=bool)
                    lo, hi = subject_spread(bench_mm, seed=SEED)
                    b_lo, b_hi = sampling_band(_phalanges(pl.per_subject_m[sim]) * 1e3,
                                               pl.without_per_subject[sim], bench_mm,
                                               bench_without)  # fmt: skip
                    inside = (b_lo <= dev) & (dev <= b_hi)
                    ref_thumb, ref_finger = _worst(_spread(lo, hi))
                    band_thumb, band_finger = _worst(_spread(b_lo, b_hi))
                    row.update({
                        "benchmark_median_ci95_relative": [lo.tolist(), hi.tolist()],
                        "benchmark_median_spread": {
                            "thumb_worst": ref_thumb, "fingers_worst": ref_finger,
                            "fingers_median": float(np.median(_spread(lo, hi)[1:])),
                        },
                        "sampling_band_relative": [b_lo.tolist(), b_hi.tolist()],
                        "sampling_band": {"thumb_worst": band_thumb, "fingers_worst": band_finger},
                        "phalanges_inside_sampling_band": int(inside.sum()),
                    })  # fmt: skip
                    spread_rows.append(
                        f"| {name} | {100 * ref_thumb:.0f} % | "
                        f"{100 * np.median(_spread(lo, hi)[1:]):.0f} % | "
                        f"{100 * ref_finger:.0f} % | {100 * band_thumb:.0f} % | "
                        f"{100 * band_finger:.0f} % | {int(inside.sum())} of 15 |"
                    )
                ref = population.get((r["simulator"], motion, protocol))
                if ref is not None:
                    truth = np.array(ref["median_mm"])
                    p_thumb, p_finger = _worst(predicted / truth - 1.0)
                    m_thumb, m_finger = _worst(measured / truth - 1.0)
                    own_lo, own_hi = (np.array(x) for x in ref["median_ci95_relative"])
                    own_thumb, own_finger = _worst(_spread(own_lo, own_hi))
                    row["population"] = {
                        "subjects": ref["subjects"], "seed": ref["seed"],
                        "median_mm": ref["median_mm"],
                        "plan_relative_deviation": (predicted / truth - 1.0).tolist(),
                        "benchmark_relative_deviation": (measured / truth - 1.0).tolist(),
                        "plan_worst": {"thumb": p_thumb, "fingers": p_finger},
                        "benchmark_worst": {"thumb": m_thumb, "fingers": m_finger},
                        "own_spread_worst": {"thumb": own_thumb, "fingers": own_finger},
                    }  # fmt: skip
                    pop_rows.append(
                        f"| {name} | {np.median(truth):.2f} | {100 * p_thumb:.0f} % | "
                        f"{100 * p_finger:.0f} % | {100 * m_thumb:.0f} % | "
                        f"{100 * m_finger:.0f} % | {100 * own_thumb:.0f} % / "
                        f"{100 * own_finger:.0f} % |"
                    )
                out.append(row)
    machine = f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}"
    command = f"python benchmarks/bench_plan.py --protocols {args.protocols} --coverage " + str(
        args.coverage
    )
    if args.population is not None:
        command += f" --population {args.population}"
    lines = [
        "# `handmodel plan` against the coverage benchmark",
        "",
        f"`{command}` ({machine}, one core, load average {load_before:.1f} before, "
        f"{os.getloadavg()[0]:.1f} after). The plan: {args.subjects} simulated subjects per "
        "simulator (seed 1), fitted with the default intervals, per link the mixture median "
        "of its subjects, each finger phalanx pooled with the other fingers' as far as the "
        "subjects do not resolve them (`planning.pooled_over_fingers`); the benchmark: "
        f"`benchmarks/bench_coverage.py`'s {n_bench} subjects (seed 0), per phalanx the median "
        "over subjects. Placements file: every joint marker measured with SD "
        f"{PLACEMENT_SD_M * 1e3:.1f} mm. Target: every one of the 15 phalanges within 25 %.",
        "",
        "| simulator, motion, protocol | plan median half-width mm | benchmark mm | median "
        "deviation | worst finger phalanx | worst thumb phalanx | every phalanx within 25 % "
        "| plan s wall (CPU), both simulators |",
        "|---|---:|---:|---:|---:|---:|---|---:|",
        *rows,
        "",
    ]
    if spread_rows:
        lines += [
            f"The reference is a median of {n_bench} subjects, and one subject's half-width "
            "differs from another's: how far that median moves by sampling alone (95 % range of "
            f"the median of {n_bench} subjects drawn with replacement from the benchmark's, "
            "relative to it; the thumb's worst phalanx, the finger phalanges' median and worst), "
            "and the band within which "
            "plan / benchmark - 1 falls by sampling alone (both cohorts drawn from their pooled "
            "subjects, each with its own estimator: the plan's pooled mixture median, the "
            "benchmark's plain median; worst phalanx), with how many of the 15 observed "
            "deviations lie inside it:",
            "",
            "| row | benchmark median's spread: thumb | fingers, median | fingers, worst | "
            "sampling band: thumb | fingers | deviations inside |",
            "|---|---:|---:|---:|---:|---:|---:|",
            *spread_rows,
            "",
        ]
    if pop_rows:
        n_pop = next(iter(population.values()))["subjects"]
        lines += [
            f"Against a larger cohort of its own ({n_pop} subjects per simulator, seed "
            f"{next(iter(population.values()))['seed']}, `experiments/plan_population.py`): "
            "the worst relative deviation of the plan and of the benchmark from that cohort's "
            "per-phalanx median, and that median's own 95 % spread (thumb / fingers, worst):",
            "",
            "| row | population median mm | plan: thumb | plan: fingers | benchmark: thumb | "
            "benchmark: fingers | population median's spread |",
            "|---|---:|---:|---:|---:|---:|---:|",
            *pop_rows,
            "",
        ]
    return write_results(
        args.out, json_path, "\n".join(lines), {"machine": machine, "rows": out}, args.force
    )


if __name__ == "__main__":
    raise SystemExit(main())
