#!/usr/bin/env python
"""Read every C3D file under a folder with ezc3d and with load_trial; write a table.

Result: docs/results/c3d.md (the README's C3D row).

Usage: python benchmarks/c3d_conformance.py DIR [--markdown docs/results/c3d.md]
       python benchmarks/c3d_conformance.py --from-md   # c3d.json from the md's counts alone

c3d.json beside the markdown holds the counts (the README's C3D row).

Per file (duplicates by content counted once): the vendor (``MANUFACTURER``), byte order,
storage, points, frames, rate and units, what ezc3d makes of it (read in the isolated worker)
and what ``load_trial`` makes of it. For a body trial "read to the marker set" means that
load_trial got as far as naming the hand markers the file lacks. The cost of the isolation is
measured on every file ezc3d reads: the isolated read against ezc3d called in this process
(only after the isolated read succeeded, so a file that crashes ezc3d never runs here).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import os
import platform
import re
import statistics
import sys
import time
import warnings
from pathlib import Path

from handmodel.errors import MissingMarkerError, TrialError, TrialWarning, UnitsError
from handmodel.trials import c3d
from handmodel.trials.formats import load_trial


def _short(text: str, limit: int = 150) -> str:
    text = " ".join(str(text).split()).replace("|", "/")
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _message(exc: Exception, path: Path) -> str:
    return _short(str(exc).replace(f"{path}: ", ""))


def _median_step(points) -> float:
    """Median frame-to-frame displacement of ezc3d's points (file units): smooth motion gives
    a few units, points read out of step give hundreds."""
    import numpy as np

    xyz = np.where(np.all(points == 0, axis=0, keepdims=True), np.nan, points)
    if xyz.shape[2] < 2:
        return math.nan
    step = np.linalg.norm(np.diff(xyz, axis=2), axis=0)
    return float(np.nanmedian(step)) if np.isfinite(step).any() else math.nan


def _load(path: Path, units: str | None) -> tuple[str, bool]:
    """What load_trial says, and whether it got as far as the marker set."""
    try:
        load_trial(path, units=units)
        return "read and validated", True
    except MissingMarkerError as exc:
        return f"read to the marker set ({len(exc.missing)} hand markers missing)", True
    except UnitsError as exc:
        return f"units: {_message(exc, path)}", False
    except TrialError as exc:
        if "holds no marker data" in str(exc):
            return "read to the marker set (no markers: analog data only)", True
        return f"refused: {_message(exc, path)}", False


def survey(path: Path) -> dict:
    """One row of the table."""
    row: dict = {"file": path}
    try:
        raw = c3d.read_ezc3d(path)
        shape = raw["points"].shape
        row["ezc3d"] = f"reads ({shape[1]} points, {shape[2]} frames)"
        row["step_mm"] = _median_step(raw["points"])
        row["ezc3d_ok"] = True
    except TrialError as exc:
        row["ezc3d"] = _message(exc, path)
        row["ezc3d_ok"] = False
    try:
        info = c3d.read(path).info
        row.update(info)
    except TrialError:
        pass
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", TrialWarning)
        row["ours"], row["ours_ok"] = _load(path, None)
        if row["ours"].startswith("units:"):  # the file's units are missing or unknown
            outcome, ok = _load(path, "mm")
            row["ours"], row["ours_ok"] = f"{row['ours']}; with --units mm: {outcome}", ok
    notes = [str(w.message).replace(f"{path}: ", "") for w in caught]
    if notes:
        row["ours"] += "; warning: " + _short("; ".join(notes), 100)
    if row["ezc3d_ok"]:
        import ezc3d

        start = time.perf_counter()
        c3d.read_ezc3d(path)
        isolated = time.perf_counter() - start
        start = time.perf_counter()
        ezc3d.c3d(str(path))
        direct = time.perf_counter() - start
        row["overhead_ms"] = 1000 * (isolated - direct)
    return row


COUNTS_MD = re.compile(
    r"on (?P<files>\d+) distinct C3D files \((?P<files_with_duplicates>\d+) with duplicates\)"
    r".*?ezc3d reads \*\*(?P<ezc3d_reads>\d+)\*\*"
    r".*?`load_trial` reads \*\*(?P<load_trial_reads>\d+)\*\*"
    r".*?refuses\s+\*\*(?P<refused>\d+)\*\*",
    re.S,
)


def counts_from_markdown(text: str) -> dict:
    """The counts a c3d.md states (files, ezc3d_reads, load_trial_reads, refused)."""
    return {k: int(v) for k, v in COUNTS_MD.search(text).groupdict().items()}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folder", type=Path, nargs="?")
    parser.add_argument("--markdown", type=Path, default=Path("docs/results/c3d.md"))
    parser.add_argument("--from-md", action="store_true", help="only write the JSON from the md")
    args = parser.parse_args(argv)
    json_path = args.markdown.with_suffix(".json")
    if args.from_md:
        data = {"source": f"{args.markdown.name} (--from-md)"}
        data |= counts_from_markdown(args.markdown.read_text(encoding="utf-8"))
        json_path.write_text(json.dumps(data, indent=2) + "\n", encoding="utf-8")
        print(f"wrote {json_path}", file=sys.stderr)
        return 0
    if args.folder is None:
        parser.error("name the folder of C3D files (or --from-md)")
    files = sorted(p for p in args.folder.rglob("*") if p.suffix.lower() == ".c3d" and p.is_file())
    seen: dict[str, list[Path]] = {}
    for path in files:
        seen.setdefault(hashlib.sha1(path.read_bytes()).hexdigest(), []).append(path)
    copies = {paths[0]: paths[1:] for paths in seen.values()}
    unique = sorted(copies)
    load_before = os.getloadavg()[0]
    rows = []
    for path in unique:
        rows.append(survey(path))
        print(f"{len(rows)}/{len(unique)} {path.relative_to(args.folder)}", file=sys.stderr)

    load_after = os.getloadavg()[0]
    first = next((r["file"] for r in rows if r["ezc3d_ok"]), None)
    start_ms = math.nan
    if first is not None:  # the first read of a session also starts the worker
        c3d._close_worker()
        start = time.perf_counter()
        c3d.read_ezc3d(first)
        start_ms = 1000 * (time.perf_counter() - start)
    n_ezc3d = sum(r["ezc3d_ok"] for r in rows)
    read_both = [r for r in rows if r["ezc3d_ok"] and r["ours_ok"]]
    refused = [r for r in rows if r["ezc3d_ok"] and not r["ours_ok"]]
    overheads = sorted(r["overhead_ms"] for r in rows if "overhead_ms" in r)
    lines = [
        "# C3D conformance",
        "",
        f"`python benchmarks/c3d_conformance.py DIR` on {len(unique)} distinct C3D files "
        f"({len(files)} with duplicates) from public repositories (the c3d.org samples as kept "
        "in cvhammond/c3dio and Biomechanical-ToolKit/BTKData, pyomeca/ezc3d-testFiles, "
        "opensim-org/opensim-core, felixchenier/kineticstoolkit; files of 4 MiB and more were "
        "not available). Machine: "
        f"{platform.machine()}, Python {platform.python_version()}.",
        "",
        f"- ezc3d reads **{n_ezc3d}** of {len(unique)} files.",
        f"- `load_trial` reads **{len(read_both)}** of those {n_ezc3d} up to the marker-set step "
        "(these are body trials: it names the hand markers they lack) and refuses "
        f"**{len(refused)}**, each because ezc3d's data for it are wrong (the message says what "
        "disagrees).",
        f"- Cost of reading in the isolated worker instead of in the process: median "
        f"{statistics.median(overheads):.1f} ms per file (min {overheads[0]:.1f}, max "
        f"{overheads[-1]:.1f}) over the {len(overheads)} files ezc3d reads; the first read of "
        f"a session also starts the worker process: {start_ms:.0f} ms. Measured with the "
        f"machine's load average at {load_before:.1f} to {load_after:.1f} on "
        f"{os.cpu_count()} cores (other jobs running), so these are upper bounds."
        if overheads
        else "",
        "",
        "Files ezc3d reads but `load_trial` refuses, with the median frame-to-frame step of "
        "ezc3d's points (file units; smooth motion moves a few units per frame):",
        "",
        *(
            f"- `{r['file'].relative_to(args.folder)}`: {r['ours']} (median step "
            f"{r['step_mm']:.1f})"
            for r in refused
        ),
        "",
        "| file | vendor | byte order | storage | points | frames | rate (Hz) | units | ezc3d "
        "| load_trial |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        rate = f"{r['rate_hz']:g}" if "rate_hz" in r else ""
        name = str(r["file"].relative_to(args.folder))
        name = name if len(name) <= 80 else "..." + name[-77:]
        also = ", ".join(f"`{p.name}`" for p in copies[r["file"]])
        cells = [
            f"`{name}`" + (f" (also {also})" if also else ""),
            _short(r.get("vendor") or "", 40),
            r.get("byte_order", ""),
            r.get("storage", ""),
            str(r.get("points", "")),
            str(r.get("frames", "")),
            rate,
            _short(r.get("units") or "", 10),
            r["ezc3d"],
            r["ours"],
        ]
        lines.append("| " + " | ".join(cells) + " |")
    args.markdown.parent.mkdir(parents=True, exist_ok=True)
    args.markdown.write_text("\n".join(lines) + "\n")
    data = {
        "files": len(unique),
        "files_with_duplicates": len(files),
        "ezc3d_reads": n_ezc3d,
        "load_trial_reads": len(read_both),
        "refused": len(refused),
        "worker_overhead_ms_median": statistics.median(overheads) if overheads else None,
        "worker_start_ms": None if math.isnan(start_ms) else start_ms,
        "load_average": [load_before, load_after],
    }
    json_path.write_text(json.dumps(data, indent=2) + "\n", encoding="utf-8")
    print(f"wrote {args.markdown}: ezc3d {n_ezc3d}, load_trial {len(read_both)}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
