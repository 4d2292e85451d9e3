"""Reading Qualisys Track Manager (QTM) TSV exports of 3D marker data.

A QTM TSV file starts with a header of ``KEY<TAB>value`` lines (``NO_OF_FRAMES``,
``NO_OF_MARKERS``, ``FREQUENCY``, ``DATA_INCLUDED``, ``MARKER_NAMES`` with one name per field,
optionally ``FILE_VERSION``, ``EVENT``, ``TRAJECTORY_TYPES`` and others), then, if QTM was told
to export them, a column header ``Frame Time <name> X <name> Y ...``, then one row per frame.
QTM writes 3D positions in millimetres; a missing sample is ``nan`` (newer QTM) or ``0 0 0``
(older QTM), both read as gaps.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np

from ..errors import TrialError
from ..textio import (
    LineReader,
    RawTrial,
    RowSink,
    check_labels,
    decode_label,
    parse_cell,
    plain_line,
    shown,
    xyz_describer,
)

FIRST_KEYS: tuple[str, ...] = ("NO_OF_FRAMES", "FILE_VERSION")
"""Keys a QTM TSV export starts with (how a file is recognised as one)."""

UNITS = "mm"
"""The unit of QTM's 3D TSV export."""

_KEY = re.compile(r"[A-Z][A-Z0-9_]*")
_REQUIRED = ("NO_OF_FRAMES", "NO_OF_MARKERS", "FREQUENCY", "MARKER_NAMES")


def looks_like_qualisys(first_line: str) -> bool:
    """Whether a file's first line is the first line of a QTM TSV export."""
    return first_line.lstrip("\ufeff").split("\t", 1)[0].strip() in FIRST_KEYS


def _count(header: dict[str, list[str]], key: str, path: Path) -> int:
    text = header[key][0] if header[key] else ""
    value = parse_cell(text, lambda: f"the header's {key}", path)
    if math.isnan(value) or value < 0 or value != int(value) or value > 1e12:
        raise TrialError(f"has an invalid {key} {shown(text)} in its header", path)
    return int(value)


def read_qualisys_raw(path: Path, rate_hz: float | None = None) -> RawTrial:
    """Read a QTM TSV export (3D data) without applying units or a marker set.

    Args:
        path: the file.
        rate_hz: the sampling rate, only for an export whose FREQUENCY is ``EXT`` (external
            timebase); otherwise the file's FREQUENCY is used and this must be None.

    Raises:
        TrialError: not a QTM 3D export, a header that lies or misses keys, truncated, bad cells.
    """
    header: dict[str, list[str]] = {}
    with LineReader(path) as lines:
        line = lines.readline()
        if line is None or not looks_like_qualisys(line):
            raise TrialError(
                "is not a Qualisys TSV file (the first line is not NO_OF_FRAMES or "
                "FILE_VERSION); export it from QTM with the TSV header included",
                path,
            )
        while line is not None:
            fields = line.split("\t")
            key = fields[0].strip()
            if not _KEY.fullmatch(key):
                break
            if key != "EVENT":
                header[key] = [f.strip() for f in fields[1:]]
            line = lines.readline()
        missing = [k for k in _REQUIRED if k not in header]
        if missing:
            raise TrialError(f"has a Qualisys TSV header without {', '.join(missing)}", path)
        included = " ".join(header.get("DATA_INCLUDED", ["3D"])).upper()
        if included and "3D" not in included:
            raise TrialError(
                f"holds Qualisys {shown(included)} data, not 3D marker positions", path
            )
        n_frames = _count(header, "NO_OF_FRAMES", path)
        n_markers = _count(header, "NO_OF_MARKERS", path)
        rate_hz = _rate(header, path, rate_hz)
        names = header["MARKER_NAMES"]
        while names and not names[-1]:
            names.pop()
        labels = [decode_label(n) for n in names]
        check_labels(labels, path, "MARKER_NAMES")
        if len(labels) != n_markers:
            raise TrialError(
                f"declares NO_OF_MARKERS {n_markers} but MARKER_NAMES names {len(labels)}", path
            )
        leading: tuple[str, ...] | None = None
        if line is not None and line.split("\t", 1)[0].strip().lower() == "frame":
            columns = [c.strip() for c in line.split("\t")]
            first_x = next((i for i, c in enumerate(columns) if c.upper().endswith(" X")), None)
            if first_x is None:
                raise TrialError(f"line {lines.line_no} names no marker X column after Frame", path)
            leading = tuple(columns[:first_x])
            line = lines.readline()
        n_xyz = 3 * n_markers
        lines.max_chars = max(lines.max_chars, 64 * (n_xyz + 4))
        sink: RowSink | None = None
        n_lead = 0
        while line is not None:
            if line.strip():
                fields = line.split("\t")
                if fields and not fields[-1].strip():
                    fields = fields[:-1]
                if sink is None:
                    if leading is None:
                        n_lead = len(fields) - n_xyz if len(fields) - n_xyz in (0, 2) else 2
                        leading = ("Frame", "Time")[:n_lead]
                    n_lead = len(leading)
                    sink = RowSink(
                        n_lead + n_xyz,
                        path,
                        xyz_describer(labels, n_lead, leading),
                        min(n_frames, max(1, path.stat().st_size // max(1, n_xyz))),
                    )
                if len(fields) != sink.n_values:
                    if lines.readline() is None and not lines.ended_with_newline:
                        raise TrialError(
                            f"is truncated (its last line {lines.line_no} has {len(fields)} of "
                            f"{sink.n_values} fields)",
                            path,
                        )
                    raise TrialError(
                        f"line {lines.line_no} has {len(fields)} fields, not the "
                        f"{sink.n_values} of {n_lead} leading columns and {n_markers} markers",
                        path,
                    )
                sink.add(fields, lines.line_no, plain_line(line))
            line = lines.readline()
    n_read = 0 if sink is None else sink.n_rows
    if n_read < n_frames:
        raise TrialError(
            f"is a truncated Qualisys TSV file (NO_OF_FRAMES is {n_frames}, {n_read} frames "
            "were read)",
            path,
        )
    if sink is None:
        positions = np.empty((0, n_markers, 3))
    else:
        data, _ = sink.array()
        positions = data[:, n_lead:].reshape(len(data), n_markers, 3)
        del data
        positions[np.all(positions == 0.0, axis=2)] = np.nan  # older QTM: 0 0 0 is a gap
    return RawTrial(positions, labels, rate_hz, UNITS)


def _rate(header: dict[str, list[str]], path: Path, rate_hz: float | None) -> float:
    text = header["FREQUENCY"][0] if header["FREQUENCY"] else ""
    if text.upper() == "EXT":
        if rate_hz is None:
            raise TrialError(
                "has FREQUENCY EXT (an external timebase) and no rate; pass --rate-hz", path
            )
        return float(rate_hz)
    if rate_hz is not None:
        raise TrialError(
            f"states its FREQUENCY ({shown(text)}); --rate-hz applies only to files without one",
            path,
        )
    value = parse_cell(text, lambda: "the header's FREQUENCY", path)
    if not value > 0:
        raise TrialError(f"has an invalid FREQUENCY {shown(text)} in its header", path)
    return value
