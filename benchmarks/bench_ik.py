"""Benchmark of the IK: frames per second for a whole hand (palm pose + 25 joint angles).

Result: docs/results/ik_speed.json (the README's inverse kinematics row; its history in the
speed section of docs/results/ik.md), and printed. ``--from-md docs/results/ik.md`` writes the
JSON from the last run recorded there instead (run once when the JSON was introduced).

Simulates one subject's ball grasp with the default artefacts (noise, skin sliding, gaps),
fits nothing (the IK runs with the Buchholz hand scaled to the subject, i.e. a hand whose
geometry differs from the truth, as a fitted one does) and times ``handmodel.motion.ik.solve``.
Run on one core: ``taskset -c 0 .venv/bin/python benchmarks/bench_ik.py``; ``--profile`` adds
where the CPU time goes (cProfile on CPU time, one more run).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
import time
from pathlib import Path

import numpy as np

from handmodel.hand.parameters import HandParameters
from handmodel.motion.ik import solve
from handmodel.simulate import synth

RESULT = Path(__file__).resolve().parents[1] / "docs" / "results" / "ik_speed.json"
RUN_LINE = re.compile(
    r"CPU time ([\d.]+) s -> ([\d,]+) frames/s; wall ([\d.]+) s -> +([\d,]+) frames/s"
)


def record_from_markdown(text: str) -> dict:
    """The last run of a markdown's ``## Speed`` section (``CPU time 1.002 s -> ...``)."""
    text = text.split("## Speed", 1)[1].split("\n## ", 1)[0]
    cpu_s, cpu_fps, wall_s, wall_fps = RUN_LINE.findall(text)[-1]
    load = re.findall(r"load average ([\d.]+) before and after", text)
    return {
        "source": "docs/results/ik.md (--from-md)",
        "frames": 3600,
        "cpu_seconds": float(cpu_s),
        "wall_seconds": float(wall_s),
        "frames_per_s_cpu": int(cpu_fps.replace(",", "")),
        "frames_per_s_wall": int(wall_fps.replace(",", "")),
        "load_average_before": float(load[-1]) if load else None,
    }


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0, help="trial length (s) at 60 Hz")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--profile", action="store_true", help="also profile one run (CPU time)")
    ap.add_argument("--json", type=Path, default=RESULT, help="where the result goes")
    ap.add_argument("--from-md", type=Path, help="only write --json from a markdown's last run")
    args = ap.parse_args(argv)
    if args.from_md:
        record = record_from_markdown(args.from_md.read_text(encoding="utf-8"))
        args.json.write_text(json.dumps(record, indent=2) + "\n", encoding="utf-8")
        print(f"{args.json}: {record}")
        return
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
    record = {
        "machine": f"{platform.machine()}, {os.cpu_count()} cores, Python "
        f"{platform.python_version()}, numpy {np.__version__}",
        "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
        "frames": n,
        "repeat": args.repeat,
        "cpu_seconds": round(min(cpu), 3),
        "wall_seconds": round(best, 3),
        "frames_per_s_cpu": round(n / min(cpu)),
        "frames_per_s_wall": round(n / best),
        "load_average_before": round(load_before[0], 2),
        "load_average_after": round(os.getloadavg()[0], 2),
        "converged_fraction": float(post.converged.mean()),
        "median_residual_mm": float(np.nanmedian(post.residuals_m) * 1e3),
    }
    args.json.write_text(json.dumps(record, indent=2) + "\n", encoding="utf-8")
    if args.profile:
        import cProfile
        import pstats

        prof = cProfile.Profile(time.process_time)
        prof.runcall(solve, sim.trial, hand)
        pstats.Stats(prof).sort_stats("tottime").print_stats(15)


if __name__ == "__main__":
    main()
