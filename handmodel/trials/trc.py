"""TRC files (OpenSim's marker trajectories): the reader and the writer."""

from __future__ import annotations

import math
from pathlib import Path

from ..errors import TrialError
from ..output import write_atomic
from ..textio import (
    MAX_LINE_CHARS,
    LineReader,
    RowSink,
    check_labels,
    decode_label,
    parse_cell,
    plain_line,
    shown,
    xyz_describer,
)
from .fileformat import _fit_fields, _format_rows, _Raw, unit_name
from .markers import MarkerTrial

# --------------------------------------------------------------------------------------------
# TRC

_TRC_KEYS = (
    "DataRate",
    "CameraRate",
    "NumFrames",
    "NumMarkers",
    "Units",
    "OrigDataRate",
    "OrigDataStartFrame",
    "OrigNumFrames",
)


def _header_line(lines: LineReader, what: str) -> str:
    line = lines.readline()
    if line is None:
        raise TrialError(f"is a truncated {what} file (the header ends early)", lines.path)
    return line


def _frames_bound(path: Path, n_values: int) -> int:
    """Most rows a file of this size can hold (for a header that claims more)."""
    try:
        size = path.stat().st_size
    except OSError:
        return 1
    return max(1, size // max(1, n_values))


def _read_trc_raw(path: Path) -> _Raw:
    with LineReader(path) as lines:
        first = lines.readline()
        if first is None or not first.startswith("PathFileType"):
            raise TrialError(
                "is not a TRC file (the first line does not start with PathFileType)", path
            )
        head = [first]
        for _ in range(4):
            line = lines.readline()
            if line is None:
                raise TrialError("is a truncated TRC file (the TRC header needs five lines)", path)
            head.append(line)
        keys = [k.strip() for k in head[1].split("\t")]
        values = [v.strip() for v in head[2].split("\t")]
        header = {k: v for k, v in zip(keys, values) if k}
        missing = [k for k in ("DataRate", "NumFrames", "NumMarkers") if k not in header]
        if missing:
            raise TrialError(f"has a TRC header without {', '.join(missing)} on line 2", path)
        rate_hz = _header_number(header["DataRate"], "DataRate", path, 3)
        n_frames = _header_count(header["NumFrames"], "NumFrames", path, 3)
        n_markers = _header_count(header["NumMarkers"], "NumMarkers", path, 3)
        if not rate_hz > 0:
            raise TrialError(f"has an invalid DataRate of {rate_hz:g} Hz on line 3", path)
        unit = header.get("Units", "").strip() or None
        if unit is not None:
            unit = decode_label(unit)
        axes = head[4].split()
        if not axes or not axes[0].upper().startswith("X"):
            raise TrialError("is not a TRC file (line 5 does not name the axes X1 Y1 Z1 ...)", path)
        label_fields = head[3].split("\t")
        if not label_fields[0].strip().lower().startswith("frame"):
            raise TrialError("is not a TRC file (line 4 does not start with Frame#)", path)
        labels = [decode_label(f.strip()) for f in label_fields[2:] if f.strip()]
        check_labels(labels, path, "line 4")
        if len(labels) != n_markers:
            raise TrialError(f"declares {n_markers} markers but line 4 names {len(labels)}", path)

        n_values = 2 + 3 * n_markers
        lines.max_chars = max(MAX_LINE_CHARS, 64 * n_values)
        sink = RowSink(
            n_values,
            path,
            xyz_describer(labels, 2, ("Frame#", "Time")),
            min(n_frames, _frames_bound(path, n_values)),
            lead=2,
        )
        pending: tuple[int, str] | None = None  # the last non-empty line, parsed one late
        for line in lines:
            if not line.strip():
                continue
            if pending is not None:
                _add_trc_row(sink, pending, n_values, path, "pad")
            pending = (lines.line_no, line)
        if pending is not None:
            cut = "pad" if lines.ended_with_newline else "truncated"
            _add_trc_row(sink, pending, n_values, path, cut)
    if sink.n_rows < n_frames:
        raise TrialError(
            f"is a truncated TRC file (the header declares {n_frames} frames, "
            f"{sink.n_rows} were read)",
            path,
        )
    _, xyz, _ = sink.split()  # the positions, contiguous: the trial keeps this very array
    return _Raw(xyz.reshape(len(xyz), n_markers, 3), labels, rate_hz, unit)


def _add_trc_row(sink: RowSink, pending: tuple[int, str], n_values: int, path: Path, short: str):
    line_no, line = pending
    sep = "\t" if "\t" in line else None
    fields = line.split(sep)
    fitted = _fit_fields(fields, n_values, path, line_no, short)
    if plain_line(line) and all(fitted):
        sink.add_line(
            line if fitted is fields else sep.join(fitted) if sep else " ".join(fitted),
            sep,
            line_no,
        )
    else:
        sink.add(fitted, line_no, plain_line(line))


def _header_number(text: str, key: str, path: Path, line_no: int) -> float:
    value = parse_cell(text, lambda: f"line {line_no}, {key}", path)
    if math.isnan(value):
        raise TrialError(f"line {line_no} has no value for {key}", path)
    return value


def _header_count(text: str, key: str, path: Path, line_no: int) -> int:
    value = _header_number(text, key, path, line_no)
    if value < 0 or value != int(value) or value > 1e12:
        raise TrialError(f"line {line_no} has an invalid {key} {shown(text)}", path)
    return int(value)


def write_trc(trial: MarkerTrial, path: str | Path, force: bool = False, units: str = "mm") -> Path:
    """Write a trial as an OpenSim TRC file, atomically.

    Gaps are written ``NaN``, which OpenSim reads (OpenSim 4.6 drops empty trailing fields and
    then rejects the row); :func:`read_trc` reads both forms.

    Raises:
        OutputExistsError: ``path`` exists and ``force`` is false.
        UnitsError: ``units`` is not m, cm or mm.
    """
    path = Path(path)
    unit = unit_name(units)
    rate = f"{trial.rate_hz:.12g}"
    lines = [
        f"PathFileType\t4\t(X/Y/Z)\t{path.name}",
        "\t".join(_TRC_KEYS),
        "\t".join(
            [
                rate,
                rate,
                str(trial.n_frames),
                str(trial.n_markers),
                unit,
                rate,
                "1",
                str(trial.n_frames),
            ]
        ),
        "Frame#\tTime\t" + "\t\t\t".join(trial.labels) + ("\t\t" if trial.labels else ""),
        "\t\t" + "\t".join(f"X{i}\tY{i}\tZ{i}" for i in range(1, trial.n_markers + 1)),
        "",
    ]
    lines += _format_rows(trial, unit, 1, "{:.6f}", "\t", gap="NaN")
    return write_atomic(path, "\n".join(lines) + "\n", force)
