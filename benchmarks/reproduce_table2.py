#!/usr/bin/env python
"""Reproduce the paper's Table 2 on the simulated five-subject ball-grasp cohort.

Result: docs/results/table2.md, table2.png, error_over_time.png and summary.json (``make
reproduce UPDATE=1``; the README's Table 2 row). ``make reproduce`` writes them to
out/reproduce/ instead and leaves the committed results as they are (the run is deterministic:
with the same code the files are the same bytes).

Usage: python benchmarks/reproduce_table2.py [--out out/reproduce] [--subjects 5] [--seed 0]

Fits every subject (default method), evaluates the fingertip prediction error against the
SANTOS (Buchholz) baseline and the oracle (the true hand), and writes:
``table2.md`` (Markdown, laid out like the paper's Table 2, with the paper's rows and our
thumb), ``table2.png`` (per-digit mean with SD bars) and ``error_over_time.png``.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

from handmodel.apps.study import run_demo


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("out/reproduce"))
    ap.add_argument("--subjects", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        result = run_demo(work, args.subjects, args.seed, force=True, viewer=False, progress=False)
        args.out.mkdir(parents=True, exist_ok=True)
        for name in ("table2.md", "table2.png", "error_over_time.png", "summary.json"):
            (args.out / name).write_bytes((work / name).read_bytes())
    print((args.out / "table2.md").read_text())
    print(json.dumps(result.summary, indent=2))
    print(f"wrote {args.out}/table2.md, table2.png, error_over_time.png in "
          f"{time.perf_counter() - t0:.1f} s", file=sys.stderr)  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
