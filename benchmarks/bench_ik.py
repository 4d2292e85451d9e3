"""Benchmark of the IK: frames per second for a whole hand (palm pose + 25 joint angles).

Result: the speed section of docs/results/ik.md and the README's inverse kinematics row (printed).

Simulates one subject's ball grasp with the default artefacts (noise, skin sliding, gaps),
fits nothing (the IK runs with the Buchholz hand scaled to the subject, i.e. a hand whose
geometry differs from the truth, as a fitted one does) and times ``handmodel.motion.ik.solve``.
Run on one core: ``taskset -c 0 .venv/bin/python benchmarks/bench_ik.py``; ``--profile`` adds
where the CPU time goes (cProfile on CPU time, one more run).
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import numpy as np

from handmodel.hand.parameters import HandParameters
from handmodel.motion.ik import solve
from handmodel.simulate import synth


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0, help="trial length (s) at 60 Hz")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--profile", action="store_true", help="also profile one run (CPU time)")
    args = ap.parse_args()
    spec = synth.GraspSpec(duration_s=args.seconds, cycles=max(1, round(args.seconds / 3)))
    sim = synth.simulate_cohort(1, args.seed, "right", spec)[0]
    hand = HandParameters.from_buchholz(sim.truth.hand_length_m, sim.truth.hand_breadth_m)
    n = sim.trial.n_frames
    load_before = os.getloadavg()
    times, cpu = [], []
    for _ in range(args.repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        post = solve(sim.trial, hand)
        times.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    best = min(times)
    load = ", ".join(f"{v:.2f}" for v in load_before)
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, Python "
          f"{platform.python_version()}, numpy {np.__version__}; load average (1, 5, 15 min) "
          f"{load} before, {os.getloadavg()[0]:.2f} after")  # fmt: skip
    print(
        f"frames: {n}, best of {args.repeat}: {best:.3f} s wall -> {n / best:,.0f} frames/s; "
        f"CPU time {min(cpu):.3f} s -> {n / min(cpu):,.0f} frames/s "
        "(CPU time is the figure on a shared machine; run pinned to one core)"
    )
    print(f"converged: {post.converged.mean() * 100:.1f} % of frames; "
          f"median marker residual {np.nanmedian(post.residuals_m) * 1e3:.2f} mm")  # fmt: skip
    if args.profile:
        import cProfile
        import pstats

        prof = cProfile.Profile(time.process_time)
        prof.runcall(solve, sim.trial, hand)
        pstats.Stats(prof).sort_stats("tottime").print_stats(15)


if __name__ == "__main__":
    main()
