"""Peak memory (RSS) of reading, fitting and evaluating a long trial (issue 14, item 10).

Generates a 200k-frame TRC of a simulated hand in a temporary folder (``--frames``), then runs
in fresh subprocesses, one at a time, and reports the peak resident set size of each:

- ``load_trial`` on it (the reader alone);
- ``handmodel fit`` on it;
- ``handmodel evaluate`` on it with the fitted model.

Peak RSS is ``resource.getrusage(RUSAGE_CHILDREN).ru_maxrss`` of each child (Linux: KiB), so
it covers the whole process, Python and its imports included; the import baseline (a process
that only imports the package) is reported too. The result goes to ``docs/results/memory.md``
(``--out``). Deterministic: the trial comes from ``handmodel synth`` with a seed.

Usage: ``python scripts/bench_memory.py [--frames 200000] [--out docs/results/memory.md]``
"""

from __future__ import annotations

import argparse
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
LIMIT_MB = 400.0


def _child_peak_mb(args: list[str], cwd: Path) -> tuple[float, float, int, str]:
    """Run one child alone; its peak RSS (MB), wall time (s), exit code and last stderr line."""
    code = (
        "import resource, subprocess, sys, time\n"
        "t = time.perf_counter()\n"
        "p = subprocess.run(sys.argv[1:], capture_output=True, text=True)\n"
        "dt = time.perf_counter() - t\n"
        "kb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss\n"
        "err = (p.stderr.strip().splitlines() or [''])[-1]\n"
        "print(kb, dt, p.returncode, err, sep='\\t')\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code, *args], capture_output=True, text=True, cwd=cwd, check=True
    ).stdout.strip()
    kb, dt, rc, err = ([*out.split("\t"), ""])[:4]
    return int(kb) / 1024.0, float(dt), int(rc), err


def _make_trial(work: Path, frames: int) -> Path:
    """A simulated trial of ``frames`` frames at 120 Hz (TRC, mm), from handmodel synth."""
    rate_hz = 120.0
    duration_s = (frames - 1) / rate_hz
    subprocess.run(
        [sys.executable, "-m", "handmodel", "synth", "--out", str(work / "data"), "--subjects",
         "1", "--seed", "7", "--rate-hz", str(rate_hz), "--duration-s", f"{duration_s:.6f}"],
        check=True, capture_output=True, text=True,
    )
    trials = sorted((work / "data").rglob("*.trc"))
    if not trials:
        raise SystemExit("handmodel synth wrote no TRC file")
    return trials[0]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=200_000)
    ap.add_argument("--out", type=Path, default=REPO / "docs" / "results" / "memory.md")
    ap.add_argument("--skip-fit", action="store_true", help="measure the reader only")
    args = ap.parse_args(argv)

    with tempfile.TemporaryDirectory(prefix="hm_bench_memory_") as tmp:
        work = Path(tmp)
        t0 = time.perf_counter()
        trc = _make_trial(work, args.frames)
        size_mb = trc.stat().st_size / 1e6
        print(f"trial {trc.name}: {size_mb:.0f} MB, made in {time.perf_counter() - t0:.0f} s")
        py = sys.executable
        rows = []
        base = _child_peak_mb([py, "-c", "import handmodel.formats"], work)
        rows.append(("import handmodel.formats (baseline)", *base))
        load = _child_peak_mb(
            [py, "-c", "import sys; from handmodel.formats import load_trial; "
             "t = load_trial(sys.argv[1]); print(t)", str(trc)],
            work,
        )
        rows.append(("load_trial", *load))
        print(rows[-1])
        if not args.skip_fit:
            model_dir = work / "models"
            fit = _child_peak_mb(
                [py, "-m", "handmodel", "fit", str(trc), "--out", str(model_dir), "--subject",
                 "S01", "--quiet"],
                work,
            )
            rows.append(("handmodel fit", *fit))
            print(rows[-1])
            urdf = model_dir / "S01.urdf"
            if urdf.exists():
                ev = _child_peak_mb(
                    [py, "-m", "handmodel", "evaluate", str(trc), "--model", str(urdf),
                     "--json", str(work / "ev.json")],
                    work,
                )
                rows.append(("handmodel evaluate", *ev))
                print(rows[-1])

    lines = [
        "# Peak memory on a long trial",
        "",
        f"Produced by `python scripts/bench_memory.py --frames {args.frames}` on "
        f"{platform.machine()}, {_cores()} cores, Python {platform.python_version()}.",
        "",
        f"Trial: {args.frames} frames at 120 Hz, 21 markers, TRC in mm ({size_mb:.0f} MB), "
        "simulated by `handmodel synth --seed 7`. Peak RSS of the whole process (Python and "
        "imports included), measured with `resource.getrusage(RUSAGE_CHILDREN)` of a fresh "
        f"child per row. Target (issue 14): under {LIMIT_MB:.0f} MB.",
        "",
        "| step | peak RSS (MB) | wall time (s) | exit | under 400 MB |",
        "|---|---:|---:|---:|---|",
    ]
    for name, mb, dt, rc, err in rows:
        ok = "yes" if mb < LIMIT_MB else "**no**"
        lines.append(f"| {name} | {mb:.0f} | {dt:.1f} | {rc} | {ok} |")
        if rc != 0:
            lines.append(f"|  | error: {err[:120]} | | | |")
    lines += ["", *NOTES, ""]
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text("\n".join(lines))
    print(f"wrote {args.out}")
    return 0


def _cores() -> int:
    import os

    return os.cpu_count() or 1


NOTES: list[str] = []


if __name__ == "__main__":
    raise SystemExit(main())
