#!/usr/bin/env python3
"""Summarize a mutmut run (``make mutation``) into docs/results/mutation.md.

Usage: python scripts/mutation_report.py [--out docs/results/mutation.md] MODULE [MODULE ...]

Reads mutmut's per-file results under ``mutants/`` and writes, per module, the mutants
generated, checked, killed and surviving, the score (killed / (checked - equivalent)) and every
survivor with its one-line change; equivalent mutants (no behaviour can tell them apart) are
listed in ``EQUIVALENT`` below with a one-line reason each (mutant names change when their
function changes: review them after each run).
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MUTMUT = Path(sys.executable).parent / "mutmut"
KILLED = {1, 3, -11, -9, 36, -24, 24, 152, 255}  # test failure, crash, or timeout
STATUS = {0: "survived", 33: "no tests", 34: "skipped", 35: "suspicious", 37: "type error"}

NOTES = "<!-- notes: kept by scripts/mutation_report.py -->"
# mutant name -> why no test can kill it (filled in after reviewing a run's survivors)
_EMPTY = "numpy's mean and SD of an empty array are NaN too (with a RuntimeWarning)"
_UTF8 = "equivalent where the locale's encoding is UTF-8 (this machine and CI)"
_FLOAT = "without dtype=float: cos, sin and products give floats for any numeric input"
EQUIVALENT: dict[str, str] = {
    "handmodel.kinematics.x_rpy_matrix__mutmut_3": _FLOAT,
    "handmodel.kinematics.x_rpy_matrix__mutmut_5": _FLOAT,
    "handmodel.kinematics.x_digit_fk__mutmut_4": _FLOAT,
    "handmodel.kinematics.x_digit_fk__mutmut_6": _FLOAT,
    "handmodel.kinematics.x_digit_fk__mutmut_33": "base_in_palm_m is a validated tuple of floats",
    "handmodel.kinematics.x_digit_fk__mutmut_35": "base_in_palm_m is a validated tuple of floats",
    "handmodel.kinematics.x_digit_fk__mutmut_51": "q / s equals q * s for the only sides, s = +-1",
    "handmodel.evaluation.x__summary__mutmut_30": _EMPTY,
    "handmodel.evaluation.x__summary__mutmut_33": _EMPTY,
    "handmodel.parameters.xǁHandParametersǁload__mutmut_4": _UTF8,
    "handmodel.template.x__read_urdf__mutmut_7": _UTF8,
    "handmodel.template.x__read_urdf__mutmut_9": "'UTF-8' and 'utf-8' name the same codec",
}


def _diff(name: str) -> str:
    """The changed line of a mutant, as ``-old`` / ``+new``."""
    out = subprocess.run([str(MUTMUT), "show", name], cwd=ROOT, capture_output=True, text=True)
    lines = [
        ln.strip()
        for ln in out.stdout.splitlines()
        if ln.startswith(("-", "+")) and not ln.startswith(("---", "+++"))
    ]
    return " / ".join(f"`{ln}`" for ln in lines[:2]) or "(no diff)"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("modules", nargs="+")
    ap.add_argument("--out", type=Path, default=ROOT / "docs/results/mutation.md")
    args = ap.parse_args()
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT,
                            capture_output=True, text=True).stdout.strip()  # fmt: skip
    version = subprocess.run([str(MUTMUT), "--version"], capture_output=True, text=True).stdout
    rows, survivors = [], []
    totals = dict.fromkeys(("n", "checked", "killed", "survived", "equivalent", "other"), 0)
    for module in args.modules:
        meta = ROOT / "mutants" / "handmodel" / f"{module}.py.meta"
        if not meta.exists():
            rows.append(f"| {module} | not run | | | | | |")
            continue
        codes = json.loads(meta.read_text())["exit_code_by_key"]
        checked = {k: v for k, v in codes.items() if v is not None}
        killed = sum(v in KILLED for v in checked.values())
        surv = sorted(k for k, v in checked.items() if v == 0)
        equivalent = [k for k in surv if k in EQUIVALENT]
        other = len(checked) - killed - len(surv)
        denom = len(checked) - len(equivalent)
        score = f"{100 * killed / denom:.1f} %" if denom else "-"
        rows.append(
            f"| {module} | {len(codes)} | {len(checked)} | {killed} | {len(surv)} "
            f"| {len(equivalent)} | {other} | {score} |"
        )
        for key, value in zip(
            ("n", "checked", "killed", "survived", "equivalent", "other"),
            (len(codes), len(checked), killed, len(surv), len(equivalent), other),
        ):
            totals[key] += value
        survivors += [(module, k) for k in surv]
    denom = totals["checked"] - totals["equivalent"]
    score = f"{100 * totals['killed'] / denom:.1f} %" if denom else "-"
    today = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    text = [
        "# Mutation testing",
        "",
        f"Run {today} on commit `{commit}` with {version.strip()} (`make mutation`), on "
        f"{platform.machine()}, {os.cpu_count()} cores shared with "
        f"other jobs, Python {platform.python_version()}. Test subset: pyproject "
        "`[tool.mutmut]` (the fitter's tests only for fit.py's mutants).",
        "",
        "| module | mutants | checked | killed | survived | equivalent | other | score |",
        "|---|---|---|---|---|---|---|---|",
        *rows,
        f"| **total** | {totals['n']} | {totals['checked']} | {totals['killed']} "
        f"| {totals['survived']} | {totals['equivalent']} | {totals['other']} | **{score}** |",
        "",
        "Score = killed / (checked - equivalent); *other* = no covering test, skipped or "
        "suspicious; mutants not checked (time ran out) are not counted.",
        "",
        "## Survivors",
        "",
    ]
    for _module, key in survivors:
        reason = EQUIVALENT.get(key)
        tag = f" — equivalent: {reason}" if reason else ""
        text.append(f"- `{key}`: {_diff(key)}{tag}")
    notes = ""  # the hand-written part of the file (below NOTES) is kept across runs
    if args.out.exists() and NOTES in args.out.read_text(encoding="utf-8"):
        notes = args.out.read_text(encoding="utf-8").split(NOTES, 1)[1]
    text += ["", NOTES + notes.rstrip("\n")]
    args.out.write_text("\n".join(text) + "\n", encoding="utf-8")
    print(f"wrote {args.out}: score {score} over {denom} mutants")
    return 0


if __name__ == "__main__":
    sys.exit(main())
