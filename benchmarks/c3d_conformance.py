#!/usr/bin/env python
"""Read every C3D file under a folder with ezc3d, with py-c3d and with load_trial; write a table.

Result: docs/results/c3d.md (the README's C3D row).

Usage: python benchmarks/c3d_conformance.py DIR [--markdown docs/results/c3d.md]

c3d.json beside the markdown holds its counts (the README's C3D row);
:func:`counts_from_markdown` reads the same counts back from the markdown.

DIR holds one folder per source (a repository's files, e.g. ``owner+name/...``). Per file
(duplicates by content counted once): the vendor (``MANUFACTURER``), byte order, storage,
points, frames, rate and units, what ezc3d and py-c3d make of it (each read in the isolated
worker), what ``load_trial`` makes of it and with which reader, and the largest difference
between the coordinates ``load_trial`` keeps and that reader's own (metres; gaps aside). For
a body trial "loads to the marker set" means load_trial read it up to naming the hand
markers the file lacks. Per source: how many files load, and why each other one does not.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import os
import platform
import re
import sys
import time
import warnings
from collections import Counter
from pathlib import Path

import numpy as np

from handmodel.errors import MissingMarkerError, TrialError, TrialWarning, UnitsError
from handmodel.trials import c3d
from handmodel.trials.fileformat import _UNIT_ALIASES, UNIT_FACTORS, unit_name
from handmodel.trials.formats import load_trial


def _short(text: str, limit: int = 150) -> str:
    text = " ".join(str(text).split()).replace("|", "/")
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _message(exc: Exception, path: Path) -> str:
    return _short(str(exc).replace(f"{path}: ", ""))


def _load(path: Path, units: str | None) -> tuple[str, bool]:
    """What load_trial says, and whether it got as far as the marker set."""
    try:
        load_trial(path, units=units)
        return "loads and validates", True
    except MissingMarkerError as exc:
        return f"loads to the marker set ({len(exc.missing)} hand markers missing)", True
    except UnitsError as exc:
        return f"units: {_message(exc, path)}", False
    except TrialError as exc:
        if "holds no marker data" in str(exc):
            return "no marker data (analog only)", False
        return f"refused: {_message(exc, path)}", False


def _reader(path: Path, read) -> tuple[str, dict | None]:
    try:
        raw = read(path)
        shape = raw["points"].shape
        return f"reads ({shape[1]} points, {shape[2]} frames)", raw
    except TrialError as exc:
        return _message(exc, path).replace("is not a readable C3D file ", ""), None


def _difference_m(content, raw: dict, units: str | None) -> float:
    """Largest |ours - reader's| (metres) over the samples both hold (NaN: nothing to compare)."""
    theirs = np.transpose(raw["points"], (2, 1, 0))
    ours = content.positions
    if theirs.shape != ours.shape:
        return math.inf
    name = (units or content.units or "mm").strip().lower()
    try:
        factor = UNIT_FACTORS[unit_name(name, None)]
    except TrialError:
        factor = UNIT_FACTORS.get(_UNIT_ALIASES.get(name, "mm"), 0.001)
    both = np.isfinite(ours).all(axis=2)
    if not both.any():
        return math.nan
    return float(np.max(np.abs(ours[both] - theirs[both])) * factor)


def survey(path: Path, source: str) -> dict:
    """One row of the table."""
    row: dict = {"file": path, "source": source}
    row["ezc3d"], raw_e = _reader(path, c3d.read_ezc3d)
    row["py-c3d"], raw_p = _reader(path, c3d.read_pyc3d)
    content = None
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            content = c3d.read(path)
        row.update(content.info)
    except TrialError:
        pass
    units = None
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", TrialWarning)
        row["ours"], row["ours_ok"] = _load(path, None)
        if row["ours"].startswith("units:"):  # the file's units are missing or unknown
            units = "mm"
            outcome, ok = _load(path, units)
            row["ours"], row["ours_ok"] = f"{row['ours']}; with --units mm: {outcome}", ok
    notes = [str(w.message).replace(f"{path}: ", "") for w in caught]
    pyc3d_note = [n for n in notes if n.startswith("read with py-c3d")]
    if row["ours_ok"]:
        row["ours"] += " with py-c3d" if pyc3d_note else " with ezc3d"
    other = [n for n in notes if not n.startswith("read with py-c3d")]
    if other:
        row["ours"] += "; warning: " + _short("; ".join(other), 100)
    row["diff_m"] = math.nan
    if content is not None:
        raw = raw_p if content.info.get("reader") == "py-c3d" else raw_e
        if raw is not None:
            row["diff_m"] = _difference_m(content, raw, units)
    return row


def _reason(row: dict) -> str:
    """Why a file does not load, in a few words (for the per-source summary)."""
    text = row["ours"]
    if "no marker data" in text:
        return "analog data only (no points)"
    if row["ezc3d"].startswith("reads") or row["py-c3d"].startswith("reads"):
        return "a reader reads it, the checks refuse: " + _short(text.replace("refused: ", ""), 90)
    return "neither reader reads it"


COUNTS_MD = re.compile(
    r"on (?P<files>\d+) distinct C3D files \((?P<files_with_duplicates>\d+) with duplicates\)"
    r" from (?P<sources>\d+) public repositories"
    r".*?ezc3d reads \*\*(?P<ezc3d_reads>\d+)\*\*, py-c3d \*\*(?P<pyc3d_reads>\d+)\*\*,"
    r" either of them \*\*(?P<either_reads>\d+)\*\*"
    r".*?`load_trial` loads \*\*(?P<load_trial_loads>\d+)\*\*"
    r".*?, (?P<through_pyc3d>\d+) of them through py-c3d",
    re.S,
)


def counts_from_markdown(text: str) -> dict:
    """The counts a c3d.md states (the keys of c3d.json but the coordinates' difference)."""
    return {k: int(v) for k, v in COUNTS_MD.search(text).groupdict().items()}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folder", type=Path)
    parser.add_argument("--markdown", type=Path, default=Path("docs/results/c3d.md"))
    args = parser.parse_args(argv)
    files = sorted(p for p in args.folder.rglob("*") if p.suffix.lower() == ".c3d" and p.is_file())
    seen: dict[str, list[Path]] = {}
    for path in files:
        seen.setdefault(hashlib.sha1(path.read_bytes()).hexdigest(), []).append(path)
    copies = {paths[0]: paths[1:] for paths in seen.values()}
    unique = sorted(copies)
    load_before = os.getloadavg()[0]
    t0 = time.perf_counter()
    rows = []
    for path in unique:
        source = path.relative_to(args.folder).parts[0]
        rows.append(survey(path, source))
        print(f"{len(rows)}/{len(unique)} {path.relative_to(args.folder)}", file=sys.stderr)
    seconds = time.perf_counter() - t0
    n_e = sum(r["ezc3d"].startswith("reads") for r in rows)
    n_p = sum(r["py-c3d"].startswith("reads") for r in rows)
    n_either = sum(r["ezc3d"].startswith("reads") or r["py-c3d"].startswith("reads") for r in rows)
    loaded = [r for r in rows if r["ours_ok"]]
    diffs = [r["diff_m"] for r in loaded if math.isfinite(r["diff_m"])]
    sources = sorted({r["source"] for r in rows})
    lines = [
        "# C3D conformance",
        "",
        f"`python benchmarks/c3d_conformance.py DIR` on {len(unique)} distinct C3D files "
        f"({len(files)} with duplicates) from {len(sources)} public repositories (fetched "
        "copies; the files are not ours to commit; Git LFS files absent from the copies are "
        f"not counted). Machine: {platform.machine()}, Python {platform.python_version()}, "
        f"load average {load_before:.1f} before, {os.getloadavg()[0]:.1f} after; "
        f"{seconds:.0f} s.",
        "",
        f"- ezc3d reads **{n_e}**, py-c3d **{n_p}**, either of them **{n_either}** of "
        f"{len(unique)} files.",
        f"- `load_trial` loads **{len(loaded)}** (to their marker labels: a body trial stops "
        "at naming the hand markers it lacks), "
        f"{sum('with py-c3d' in r['ours'] for r in loaded)} of them through py-c3d (ezc3d "
        "cannot open them or reads their points out of step).",
        "- Coordinates: the largest difference between what `load_trial` keeps and the "
        f"reader's own points is **{max(diffs) if diffs else math.nan:.1e} m** over the "
        f"{len(diffs)} loaded files with points.",
        "",
        "| source | files | ezc3d reads | py-c3d reads | load | through py-c3d | "
        "why the others do not |",
        "|---|---|---|---|---|---|---|",
    ]
    for s in sources:
        rs = [r for r in rows if r["source"] == s]
        why = Counter(_reason(r) for r in rs if not r["ours_ok"])
        lines.append(
            f"| {s} | {len(rs)} | {sum(r['ezc3d'].startswith('reads') for r in rs)} | "
            f"{sum(r['py-c3d'].startswith('reads') for r in rs)} | "
            f"{sum(r['ours_ok'] for r in rs)} | {sum('with py-c3d' in r['ours'] for r in rs)} "
            f"| {'; '.join(f'{n} x {k}' for k, n in why.most_common()) or '-'} |"
        )
    lines += [
        "",
        "Files that do not load:",
        "",
        *(
            f"- `{r['file'].relative_to(args.folder)}`: {r['ours']} (ezc3d: {r['ezc3d']}; "
            f"py-c3d: {r['py-c3d']})"
            for r in rows
            if not r["ours_ok"]
        ),
        "",
        "| file | vendor | byte order | storage | points | frames | rate (Hz) | units | ezc3d "
        "| py-c3d | load_trial | max diff m |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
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
            _short(r["ezc3d"], 80),
            _short(r["py-c3d"], 80),
            r["ours"],
            "" if math.isnan(r["diff_m"]) else f"{r['diff_m']:.1e}",
        ]
        lines.append("| " + " | ".join(cells) + " |")
    args.markdown.parent.mkdir(parents=True, exist_ok=True)
    args.markdown.write_text("\n".join(lines) + "\n")
    counts = {
        "files": len(unique),
        "files_with_duplicates": len(files),
        "sources": len(sources),
        "ezc3d_reads": n_e,
        "pyc3d_reads": n_p,
        "either_reads": n_either,
        "load_trial_loads": len(loaded),
        "through_pyc3d": sum("with py-c3d" in r["ours"] for r in loaded),
        "max_coordinate_difference_m": max(diffs) if diffs else None,
    }
    args.markdown.with_suffix(".json").write_text(json.dumps(counts, indent=2) + "\n")
    print(f"wrote {args.markdown}: either reader {n_either}, load_trial {len(loaded)}",
          file=sys.stderr)  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
