"""Peak memory (RSS) of reading, fitting and evaluating a long trial .

Result: docs/results/memory.md (the README's peak memory row).

Generates a 200k-frame TRC of a simulated hand in a temporary folder (``--frames``), then runs
in fresh subprocesses, one at a time, and reports the peak resident set size of each:

- ``load_trial`` on it (the reader alone);
- ``handmodel fit`` on it;
- ``handmodel evaluate`` on it with the fitted model.

Peak RSS is ``resource.getrusage(RUSAGE_CHILDREN).ru_maxrss`` of each child (Linux: KiB), so
it covers the whole process, Python and its imports included; the import baseline (a process
that only imports the package) is reported too. The result goes to ``docs/results/memory.md``
(``--out``). Deterministic: the trial comes from ``handmodel synth`` with a seed.

Usage: ``python benchmarks/bench_memory.py [--frames 200000] [--out docs/results/memory.md]``;
``memory.json`` beside ``--out`` holds the table's figures (the README's peak memory row),
``--from-md`` writes that JSON from ``--out``'s table alone (run once when it was introduced).
"""

from __future__ import annotations

import argparse
import json
import platform
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
LIMIT_MB = 400.0


def _child_peak_mb(args: list[str], cwd: Path) -> tuple[float, float, float, int, str]:
    """Run one child alone; its peak RSS (MB), wall time (s), CPU time (s, user + system),
    exit code and last stderr line."""
    code = (
        "import resource, subprocess, sys, time\n"
        "t = time.perf_counter()\n"
        "p = subprocess.run(sys.argv[1:], capture_output=True, text=True)\n"
        "dt = time.perf_counter() - t\n"
        "use = resource.getrusage(resource.RUSAGE_CHILDREN)\n"
        "err = (p.stderr.strip().splitlines() or [''])[-1]\n"
        "print(use.ru_maxrss, dt, use.ru_utime + use.ru_stime, p.returncode, err, sep='\\t')\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code, *args], capture_output=True, text=True, cwd=cwd, check=True
    ).stdout.strip()
    kb, dt, cpu, rc, err = ([*out.split("\t"), ""])[:5]
    return int(kb) / 1024.0, float(dt), float(cpu), int(rc), err


def _make_trial(work: Path, frames: int) -> Path:
    """A simulated trial of ``frames`` frames at 120 Hz (TRC, mm), from handmodel synth."""
    rate_hz = 120.0
    duration_s = (frames - 1) / rate_hz
    subprocess.run(
        [
            sys.executable,
            "-m",
            "handmodel",
            "synth",
            "--out",
            str(work / "data"),
            "--subjects",
            "1",
            "--seed",
            "7",
            "--rate-hz",
            str(rate_hz),
            "--duration-s",
            f"{duration_s:.6f}",
        ],
        check=True,
        capture_output=True,
        text=True,
    )
    trials = sorted((work / "data").rglob("*.trc"))
    if not trials:
        raise SystemExit("handmodel synth wrote no TRC file")
    return trials[0]


def _profile(step: str, trc: Path, model: Path | None) -> str:
    """Where the memory of ``step`` (fit or evaluate) is at its peak: tracemalloc's largest
    allocation sites (handmodel's own lines) when traced memory was highest. Run in a child."""
    import threading
    import tracemalloc

    tracemalloc.start(8)
    best: dict = {"mb": 0.0, "snap": None}
    done = threading.Event()

    def watch() -> None:
        while not done.is_set():
            current = tracemalloc.get_traced_memory()[0] / 1e6
            if current > best["mb"] + 25:
                best["mb"], best["snap"] = current, tracemalloc.take_snapshot()
            time.sleep(0.05)

    watcher = threading.Thread(target=watch, daemon=True)
    watcher.start()
    from handmodel.trials.formats import load_trial

    trial = load_trial(trc)
    if step == "fit":  # as `handmodel fit` does it (its default intervals)
        from handmodel.estimate.fit import fit_trial
        from handmodel.estimate.result import FitOptions
        from handmodel.estimate.uncertainty import REPLICATES

        fit_trial([trial], subject="S01", options=FitOptions(bootstrap=REPLICATES))
    else:  # as `handmodel evaluate` does it
        from handmodel.apps.commands import _load_params
        from handmodel.evaluation.accuracy import evaluate
        from handmodel.simulate import synth

        truth = synth.load_truth(trc, arrays=False)
        evaluate(
            trial,
            _load_params(model)[0],
            truth=None if truth is None else truth[0],
            trial_name=trc.name,
            keep_postures=False,
        )
    done.set()
    watcher.join()
    peak_mb = tracemalloc.get_traced_memory()[1] / 1e6
    size_mb = trial.positions_m.nbytes / 1e6
    lines = [
        f"{step}: tracemalloc peak {peak_mb:.0f} MB ({peak_mb / size_mb:.1f} x the "
        f"positions, {size_mb:.0f} MB); at the largest snapshot "
        f"({best['mb']:.0f} MB) the biggest live allocations were made at:"
    ]
    if best["snap"] is None:
        return "\n".join(lines)
    sites: dict[str, int] = {}
    total = 0
    for stat in best["snap"].statistics("traceback"):
        total += stat.size
        frames = [f for f in stat.traceback if "handmodel" in f.filename]
        key = (
            " <- ".join(f"{Path(f.filename).name}:{f.lineno}" for f in list(reversed(frames))[:2])
            if frames
            else "outside handmodel"
        )
        sites[key] = sites.get(key, 0) + stat.size
    for key, size in sorted(sites.items(), key=lambda kv: -kv[1])[:8]:
        lines.append(f"- {size / 1e6:.0f} MB ({100 * size / max(total, 1):.0f} %): {key}")
    return "\n".join(lines)


def budget_accuracy(
    seconds: float = 60.0, rate_hz: float = 120.0, thin: int = 10, subjects: int = 3
) -> list[str]:
    """What the fit's frame budget costs: phalanx-length RMS error vs the truth of the fit of
    every frame and of one frame in ``thin`` (the thinning a 200k-frame trial gets), on
    simulated grasps of ``seconds`` (seeded, ``handmodel synth``'s simulator)."""
    from handmodel.estimate.fit import fit_trial
    from handmodel.estimate.result import FitOptions
    from handmodel.names import DIGITS
    from handmodel.simulate.synth import GraspSpec, simulate_cohort

    spec = GraspSpec(duration_s=seconds, rate_hz=rate_hz, cycles=max(1, round(seconds / 3)))
    lines = [f"| subject | frames | RMSE all frames (mm) | RMSE 1 in {thin} (mm) | "
             "CPU all (s) | CPU thinned (s) |", "|---|---:|---:|---:|---:|---:|"]  # fmt: skip
    sums = [0.0, 0.0]
    for sim in simulate_cohort(subjects, seed=7, spec=spec):
        n = sim.trial.n_frames
        errs, cpus = [], []
        for budget in (0, -(-n // thin)):
            c0 = time.process_time()
            fit = fit_trial(sim.trial, options=FitOptions(frame_budget=budget))
            cpus.append(time.process_time() - c0)
            e = [a - b for d in DIGITS for a, b in zip(
                fit.params.digit(d).lengths_m, sim.truth.digit(d).lengths_m)]  # fmt: skip
            errs.append(1e3 * float(sum(v * v for v in e) / len(e)) ** 0.5)
        sums = [sums[0] + errs[0] ** 2, sums[1] + errs[1] ** 2]
        lines.append(f"| {sim.truth.subject} | {n} | {errs[0]:.3f} | {errs[1]:.3f} | "
                     f"{cpus[0]:.1f} | {cpus[1]:.1f} |")  # fmt: skip
        print(lines[-1], flush=True)
    k = subjects
    lines.append(f"| all | | {(sums[0] / k) ** 0.5:.3f} | {(sums[1] / k) ** 0.5:.3f} | | |")
    return lines


def step_key(name: str) -> str:
    """The JSON key of a row: ``baseline``, ``load_trial``, ``fit`` or ``evaluate``."""
    if name.startswith("import"):
        return "baseline"
    if name.endswith("--bootstrap 0"):
        return "fit_point"
    return name.replace("handmodel ", "").split(" (")[0]


def record(frames: int, rows) -> dict:
    """The table as JSON: per step its peak RSS (MB), wall and CPU time (s) and exit status."""
    return {
        "frames": frames,
        "limit_mb": LIMIT_MB,
        "steps": {
            step_key(name): {"peak_rss_mb": mb, "wall_s": dt, "cpu_s": cpu, "exit": rc}
            for name, mb, dt, cpu, rc, *_ in rows
        },
    }


def rows_from_markdown(text: str) -> tuple[int, list]:
    """The frames and table rows of a memory.md (its own rounding)."""
    frames = int(re.search(r"--frames (\d+)", text).group(1))
    rows = []
    for line in text.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) == 6 and cells[4].isdigit():
            rows.append((cells[0], *map(float, cells[1:4]), int(cells[4]), ""))
    return frames, rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=200_000)
    ap.add_argument("--out", type=Path, default=REPO / "docs" / "results" / "memory.md")
    ap.add_argument("--skip-fit", action="store_true", help="measure the reader only")
    ap.add_argument(
        "--where",
        action="store_true",
        help="for a step over the limit, also report where its memory goes (tracemalloc)",
    )
    ap.add_argument("--profile", nargs=3, metavar=("STEP", "TRC", "MODEL"), help=argparse.SUPPRESS)
    ap.add_argument(
        "--budget-accuracy", action="store_true",
        help="only measure what the fit's frame budget costs in accuracy (60 s trials, "
        "every frame vs one in 10) and print a Markdown table",
    )  # fmt: skip
    ap.add_argument("--from-md", action="store_true", help="only write the JSON from --out's table")
    args = ap.parse_args(argv)
    json_path = args.out.with_suffix(".json")
    if args.from_md:
        frames, rows = rows_from_markdown(args.out.read_text(encoding="utf-8"))
        data = {"source": f"{args.out.name} (--from-md)", **record(frames, rows)}
        json_path.write_text(json.dumps(data, indent=2) + "\n", encoding="utf-8")
        print(f"wrote {json_path}")
        return 0
    if args.budget_accuracy:
        print("\n".join(budget_accuracy()))
        return 0
    if args.profile:
        step, trc, model = args.profile
        print(_profile(step, Path(trc), Path(model) if model != "-" else None))
        return 0

    load0 = _load()
    with tempfile.TemporaryDirectory(prefix="hm_bench_memory_") as tmp:
        work = Path(tmp)
        t0 = time.perf_counter()
        trc = _make_trial(work, args.frames)
        size_mb = trc.stat().st_size / 1e6
        print(f"trial {trc.name}: {size_mb:.0f} MB, made in {time.perf_counter() - t0:.0f} s",
              flush=True)  # fmt: skip
        py = sys.executable
        rows = []
        where: list[str] = []
        base = _child_peak_mb([py, "-c", "import handmodel.trials.formats"], work)
        rows.append(("import handmodel.trials.formats (baseline)", *base))
        load = _child_peak_mb(
            [
                py,
                "-c",
                "import sys; from handmodel.trials.formats import load_trial; "
                "t = load_trial(sys.argv[1]); print(t)",
                str(trc),
            ],
            work,
        )
        rows.append(("load_trial", *load))
        print(rows[-1], flush=True)
        if not args.skip_fit:
            model_dir = work / "models"
            fit = _child_peak_mb(
                [
                    py,
                    "-m",
                    "handmodel",
                    "fit",
                    str(trc),
                    "--out",
                    str(model_dir),
                    "--subject",
                    "S01",
                    "--quiet",
                ],
                work,
            )
            rows.append(("handmodel fit", *fit))
            print(rows[-1], flush=True)
            point = _child_peak_mb(
                [py, "-m", "handmodel", "fit", str(trc), "--out", str(work / "point"),
                 "--subject", "S01", "--quiet", "--bootstrap", "0"],
                work,
            )  # fmt: skip
            rows.append(("handmodel fit --bootstrap 0", *point))
            print(rows[-1], flush=True)
            urdf = model_dir / "S01.urdf"
            if urdf.exists():
                ev = _child_peak_mb(
                    [
                        py,
                        "-m",
                        "handmodel",
                        "evaluate",
                        str(trc),
                        "--model",
                        str(urdf),
                        "--json",
                        str(work / "ev.json"),
                    ],
                    work,
                )
                rows.append(("handmodel evaluate", *ev))
                print(rows[-1], flush=True)
            if args.where:
                for name, mb, *_ in rows:
                    step = name.replace("handmodel ", "")
                    if step in ("fit", "evaluate") and mb >= LIMIT_MB:
                        report = subprocess.run(
                            [
                                py,
                                str(Path(__file__).resolve()),
                                "--profile",
                                step,
                                str(trc),
                                str(urdf) if step == "evaluate" else "-",
                            ],
                            capture_output=True,
                            text=True,
                            cwd=work,
                        )
                        where.append(report.stdout.strip() or report.stderr.strip()[-500:])
                        print(where[-1], flush=True)

    lines = [
        "# Peak memory on a long trial",
        "",
        f"Produced by `python benchmarks/bench_memory.py --frames {args.frames}` on "
        f"{platform.machine()}, {_cores()} cores, Python {platform.python_version()}.",
        "",
        f"Trial: {args.frames} frames at 120 Hz, 21 markers, TRC in mm ({size_mb:.0f} MB), "
        "simulated by `handmodel synth --seed 7`. Peak RSS of the whole process (Python and "
        "imports included), measured with `resource.getrusage(RUSAGE_CHILDREN)` of a fresh "
        f"child per row. Target (docs/method.md, quality targets): under {LIMIT_MB:.0f} MB.",
        "",
        f"Load average (1, 5, 15 min) at the start: {load0}; at the end: {_load()}.",
        "",
        "| step | peak RSS (MB) | wall time (s) | CPU time (s) | exit | under 400 MB |",
        "|---|---:|---:|---:|---:|---|",
    ]
    for name, mb, dt, cpu, rc, err in rows:
        ok = "yes" if mb < LIMIT_MB else "**no**"
        lines.append(f"| {name} | {mb:.0f} | {dt:.1f} | {cpu:.1f} | {rc} | {ok} |")
        if rc != 0:
            lines.append(f"|  | error: {err[:120]} | | | |")
    if where:
        lines += [
            "",
            "## Where the memory goes",
            "",
            "tracemalloc (numpy arrays and Python "
            "objects, not the whole RSS) in a separate run of the same step, at the moment "
            "its traced memory was highest; sites in handmodel, innermost first:",
            "",
        ]
        for report in where:
            lines += [report, ""]
    lines += ["", *kept_notes(args.out), ""]
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text("\n".join(lines))
    data = {"load_average_start": load0, **record(args.frames, rows)}
    json_path.write_text(json.dumps(data, indent=2) + "\n", encoding="utf-8")
    print(f"wrote {args.out} and {json_path}")
    return 0


def _load() -> str:
    import os

    return ", ".join(f"{v:.1f}" for v in os.getloadavg())


def _cores() -> int:
    import os

    return os.cpu_count() or 1


NOTES_MARK = "<!-- notes below: written by hand, kept by bench_memory.py -->"


def kept_notes(path: Path) -> list[str]:
    """The hand-written analysis of an earlier ``path`` (from :data:`NOTES_MARK` on), kept
    when the table is measured again."""
    text = path.read_text(encoding="utf-8") if path.exists() else ""
    if NOTES_MARK not in text:
        return [NOTES_MARK]
    return text[text.index(NOTES_MARK) :].rstrip("\n").splitlines()


if __name__ == "__main__":
    raise SystemExit(main())
