#!/usr/bin/env python
"""Benchmark: ``handmodel batch`` on simulated cohorts, serial against 2 workers against Dask.

Result: docs/results/batch.md and docs/results/batch.json (the README's cohort throughput row).

Usage: python benchmarks/bench_batch.py [--subjects 40] [--duration-s 4] [--out out/bench_batch]
                                     [--md docs/results/batch.md] [--quick]

Simulates a cohort (one ball grasp per subject, 60 Hz, default skin artefacts, truth files
beside) and runs it with the default fit settings through :func:`handmodel.apps.batch.run_batch`:
in-process (serial), in a process pool of 2, and on a Dask ``LocalCluster`` of 2 worker
processes (one thread each). Every configuration runs in a fresh Python process with BLAS
pinned to one thread, as the pool's workers are. Reports wall time, throughput, peak resident
memory per worker, CPU time against wall time (what other programs on the machine took), the
rerun that skips every subject, and how the time grows with the trial's length (1, 10, 60 s)
and with the number of subjects. The load average of the machine is recorded around each run.
Writes the Markdown report (``--md``) and a JSON file beside it.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import shutil  # noqa: E402
import statistics  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


# ---------------------------------------------------------------------------- one run
def run_one(config: dict) -> dict:
    """One configuration in this process: the batch, then (optionally) the skipping rerun."""
    from handmodel.apps.batch import BatchSettings, run_batch

    cluster, scheduler, cluster_s = None, None, 0.0
    if config["mode"] == "dask":
        from distributed import LocalCluster

        t0 = time.perf_counter()
        cluster = LocalCluster(
            n_workers=config["workers"],
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            dashboard_address=None,
        )
        scheduler, cluster_s = cluster.scheduler_address, time.perf_counter() - t0
    workers = 1 if config["mode"] == "serial" else config["workers"]
    load_before = os.getloadavg()
    t0 = time.perf_counter()
    result = run_batch(config["source"], config["out"], BatchSettings(), workers=workers,
                       scheduler=scheduler, force=True, progress=False)  # fmt: skip
    wall = time.perf_counter() - t0
    load_after = os.getloadavg()
    rerun = None
    if config.get("rerun"):
        t1 = time.perf_counter()
        again = run_batch(config["source"], config["out"], BatchSettings(), workers=workers,
                          scheduler=scheduler, progress=False)  # fmt: skip
        rerun = {"seconds": time.perf_counter() - t1, "skipped": again.count("skipped")}
    if cluster is not None:
        cluster.close()
    peak: dict[str, float] = {}
    for o in result.outcomes:
        peak[o.worker] = max(peak.get(o.worker, 0.0), o.peak_rss_mb)
    return {
        "config": config,
        "wall_s": wall,
        "cluster_start_s": cluster_s,
        "subjects": len(result.outcomes),
        "done": result.count("done"),
        "failed": [f"{o.subject}: {o.error}" for o in result.failed],
        "subject_s": [o.seconds for o in result.outcomes],
        "subject_cpu_s": [o.cpu_seconds for o in result.outcomes],
        "peak_rss_mb_per_worker": peak,
        "load_before": load_before,
        "load_after": load_after,
        "rerun": rerun,
    }


def run_isolated(config: dict) -> dict:
    """``run_one`` in a fresh Python process (clean imports, its own memory peak)."""
    proc = subprocess.run([sys.executable, __file__, "--run", json.dumps(config)],
                          capture_output=True, text=True, check=False)  # fmt: skip
    if proc.returncode != 0:
        raise SystemExit(f"benchmark run {config} failed:\n{proc.stderr[-3000:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


# ---------------------------------------------------------------------------- cohorts
def make_cohort(folder: Path, n: int, duration_s: float, seed: int) -> Path:
    from handmodel.simulate import synth

    if folder.exists():
        shutil.rmtree(folder)
    spec = synth.GraspSpec(duration_s=duration_s)
    for grasp, _ in synth.simulate_study(n, seed, spec=spec, calibration=False):
        synth.write_simulated(grasp, folder / f"{grasp.truth.subject}.trc")
    return folder


def manifest_of(cohort: Path, n: int, path: Path) -> Path:
    """A CSV manifest of the first ``n`` subjects of a cohort folder."""
    ids = sorted(p.stem for p in cohort.glob("S*.trc"))[:n]
    cohort = cohort.resolve()  # a manifest's relative paths are relative to the manifest
    path.write_text("subject,trials\n" + "".join(f"{s},{cohort / s}.trc\n" for s in ids))
    return path


# ---------------------------------------------------------------------------- report
def machine() -> dict:
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {"machine": platform.machine(), "cpu": cpu, "cores": os.cpu_count(),
            "python": platform.python_version(), "system": platform.system()}  # fmt: skip


def scheduler_note() -> str:
    """How Linux shares the cores between sessions here (autogroup), in one sentence."""
    try:
        on = Path("/proc/sys/kernel/sched_autogroup_enabled").read_text().strip() == "1"
    except OSError:
        return ""
    if not on:
        return ""
    return ("Linux autogroup scheduling is on (kernel.sched_autogroup_enabled = 1): every "
            "session gets an equal share of the cores, so on a loaded machine the processes of "
            "one run together get about the same CPU however many workers it starts.")  # fmt: skip


def _load(r: dict) -> str:
    b, a = r["load_before"], r["load_after"]
    return f"{b[0]:.1f} / {a[0]:.1f}"


def _peak(r: dict) -> str:
    values = sorted(r["peak_rss_mb_per_worker"].values())
    return ", ".join(f"{v:.0f}" for v in values)


def write_markdown(results: dict, path: Path) -> None:
    m, main_runs = results["machine"], results["main"]
    serial = main_runs["serial"]
    lines = [
        "# `handmodel batch`: throughput on one machine and on Dask",
        "",
        f"Machine: {m['machine']}, {m['cores']} cores ({m['cpu']}), Python {m['python']}, "
        f"{m['system']}. Shared with other jobs: the load average (1 min) is shown before / "
        "after each run; CPU time against wall time says how much of the cores the run got.",
        "",
        f"Command: `python benchmarks/bench_batch.py{results['argv']}` "
        f"({results['date']}). Default fit settings (refined method, 120 CMA-ES generations), "
        f"one {results['duration_s']:g} s ball grasp at 60 Hz per subject, BLAS on one thread "
        "per process.",
        "",
        f"## {serial['subjects']} subjects",
        "",
        "| run | wall s | subjects/min | vs serial | s per subject (median, worker) | "
        "CPU s per subject (mean) | cores obtained | peak RSS per worker (MiB) | "
        "load avg before / after |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    thr_serial = serial["subjects"] / serial["wall_s"]
    for name, r in main_runs.items():
        thr = r["subjects"] / r["wall_s"]
        med = statistics.median(r["subject_s"])
        cpu = statistics.mean(r["subject_cpu_s"])
        cores = sum(r["subject_cpu_s"]) / r["wall_s"]
        label = {"serial": "serial (in-process)", "pool": "process pool, 2 workers",
                 "dask": "Dask LocalCluster, 2 workers x 1 thread"}[name]  # fmt: skip
        lines.append(
            f"| {label} | {r['wall_s']:.1f} | {60 * thr:.1f} | {thr / thr_serial:.2f}x "
            f"| {med:.2f} | {cpu:.2f} | {cores:.2f} | {_peak(r)} | {_load(r)} |"
        )
    pool, dask = main_runs["pool"], main_runs["dask"]
    speedup = (pool["subjects"] / pool["wall_s"]) / thr_serial
    cpu_ratio = statistics.mean(serial["subject_cpu_s"]) / statistics.mean(pool["subject_cpu_s"])
    lines += [
        "",
        f"- 2 workers against serial, measured: **{speedup:.2f}x** throughput "
        f"(target >= 1.7x: {'met' if speedup >= 1.7 else 'NOT met on this run'}).",
        "- \"cores obtained\" is the workers' CPU time over the wall time: what the run got of "
        "the machine. " + results.get("scheduler_note", ""),
        f"- From CPU time alone (an estimate, not a measurement): a subject costs "
        f"{statistics.mean(serial['subject_cpu_s']):.2f} CPU s serial and "
        f"{statistics.mean(pool['subject_cpu_s']):.2f} CPU s in a pool worker, so with both "
        f"cores free the pool would give about {2 * cpu_ratio:.2f}x the serial throughput "
        "(less the workers' start-up, in the wall time above).",
        f"- Dask: {(dask['subjects'] / dask['wall_s']) / thr_serial:.2f}x; starting the "
        f"LocalCluster took {dask['cluster_start_s']:.1f} s more (not in the wall time: a "
        "lab's cluster is already running).",
        f"- Rerun with nothing changed (every subject skipped, no file rewritten): "
        f"{pool['rerun']['seconds']:.2f} s for {pool['rerun']['skipped']} subjects.",
        "- Failed subjects: "
        + (", ".join(f for r in main_runs.values() for f in r["failed"]) or "none") + ".",
        "",
        "## Time against the trial's length (process pool of 2)",
        "",
        "| trial length s | subjects (failed) | wall s | s per subject (median, worker) | "
        "CPU s per subject (median) | load avg before / after |",
        "|---:|---:|---:|---:|---:|---:|",
    ]  # fmt: skip
    for r in results["by_length"]:
        lines.append(f"| {r['config']['duration_s']:g} | {r['subjects']} ({len(r['failed'])}) "
                     f"| {r['wall_s']:.1f} | "
                     f"{statistics.median(r['subject_s']):.2f} | "
                     f"{statistics.median(r['subject_cpu_s']):.2f} | {_load(r)} |")  # fmt: skip
    lines += [
        "",
        "## Time against the number of subjects (process pool of 2)",
        "",
        "| subjects (failed) | wall s | subjects/min | load avg before / after |",
        "|---:|---:|---:|---:|",
    ]
    for r in results["by_count"]:
        lines.append(f"| {r['subjects']} ({len(r['failed'])}) | {r['wall_s']:.1f} | "
                     f"{60 * r['subjects'] / r['wall_s']:.1f} | {_load(r)} |")  # fmt: skip
    lines += [
        "",
        "Wall time includes starting the pool's workers (each imports handmodel, SciPy, CMA-ES, "
        "Pinocchio and MuJoCo once) and writing the cohort report. The fit uses at most 120 "
        "frames per digit, so its time hardly grows with the trial; the evaluation (postures "
        "of every frame, for the fitted hand, the Buchholz hand and the true hand) grows "
        "linearly with the frames.",
        "",
    ]
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines))


# ---------------------------------------------------------------------------- main
def speedups(main_runs: dict) -> dict:
    """Throughput of the pool and of Dask against the serial run (the README's figures)."""
    serial = main_runs["serial"]["subjects"] / main_runs["serial"]["wall_s"]
    return {m: main_runs[m]["subjects"] / main_runs[m]["wall_s"] / serial for m in ("pool", "dask")}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--subjects", type=int, default=40)
    ap.add_argument("--duration-s", type=float, default=4.0)
    ap.add_argument("--lengths", default="1,10,60", help="trial lengths (s) to scale over")
    ap.add_argument("--length-subjects", type=int, default=2)
    ap.add_argument("--counts", default="10,20", help="cohort sizes to scale over")
    ap.add_argument("--out", type=Path, default=ROOT / "out" / "bench_batch")
    ap.add_argument("--md", type=Path, default=ROOT / "docs" / "results" / "batch.md")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--quick", action="store_true", help="a smoke run: 4 subjects, 2 s")
    ap.add_argument(
        "--from-json", type=Path, help="only rewrite --md and its JSON from an earlier JSON"
    )
    ap.add_argument("--run", help=argparse.SUPPRESS)  # internal: one configuration
    args = ap.parse_args(argv)
    if args.run:
        print(json.dumps(run_one(json.loads(args.run))))
        return 0
    if args.from_json:
        results = json.loads(args.from_json.read_text())
        results["scheduler_note"] = scheduler_note()
        results["speedup"] = speedups(results["main"])
        write_markdown(results, args.md)
        args.md.with_suffix(".json").write_text(json.dumps(results, indent=2) + "\n")
        print(args.md.read_text())
        return 0
    if args.quick:
        args.subjects, args.duration_s, args.lengths, args.counts = 4, 2.0, "1,2", "2"
        args.length_subjects = 2
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()
    cohort = make_cohort(out / "cohort", args.subjects, args.duration_s, args.seed)
    results = {
        "machine": machine(),
        "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
        "argv": "".join(f" {a}" for a in (argv if argv is not None else sys.argv[1:])),
        "duration_s": args.duration_s,
        "main": {},
    }
    for mode in ("serial", "pool", "dask"):
        print(f"{args.subjects} subjects, {mode} ...", file=sys.stderr, flush=True)
        r = run_isolated({"mode": mode, "workers": 2, "source": str(cohort),
                          "out": str(out / f"run_{mode}"), "rerun": mode == "pool"})  # fmt: skip
        print(f"  {r['wall_s']:.1f} s, load {_load(r)}", file=sys.stderr, flush=True)
        results["main"][mode] = r
    results["by_length"] = []
    for dur in (float(v) for v in args.lengths.split(",")):
        folder = make_cohort(out / f"cohort_{dur:g}s", args.length_subjects, dur, args.seed + 1)
        print(f"{args.length_subjects} subjects of {dur:g} s ...", file=sys.stderr, flush=True)
        r = run_isolated({"mode": "pool", "workers": 2, "source": str(folder),
                          "out": str(out / f"run_{dur:g}s"), "duration_s": dur})  # fmt: skip
        results["by_length"].append(r)
    results["by_count"] = []
    for n in (int(v) for v in args.counts.split(",")):
        manifest = manifest_of(cohort, n, out / f"first_{n}.csv")
        print(f"{n} subjects ...", file=sys.stderr, flush=True)
        r = run_isolated({"mode": "pool", "workers": 2, "source": str(manifest),
                          "out": str(out / f"run_n{n}")})  # fmt: skip
        results["by_count"].append(r)
    results["by_count"].append(results["main"]["pool"])
    results["seconds"] = time.perf_counter() - t_start
    results["scheduler_note"] = scheduler_note()
    results["speedup"] = speedups(results["main"])
    write_markdown(results, args.md)
    args.md.with_suffix(".json").write_text(json.dumps(results, indent=2) + "\n")
    print(args.md.read_text())
    return 0


if __name__ == "__main__":
    sys.exit(main())
