"""Reading and writing marker trials: C3D (via ezc3d), TRC (OpenSim), CSV, Qualisys TSV and
long-format keypoint CSV (caliscope).

Every reader returns a :class:`~handmodel.trials.markers.MarkerTrial` in metres with NaN gaps. A bad
file ends in one :class:`~handmodel.errors.TrialError` sentence naming it (and the line, frame
and marker where there is one), never a raw exception. Text files are read line by line into
numpy chunks, so a long trial costs about its numbers in memory, not its text. Writers are
atomic and refuse to overwrite without ``force``.

CSV layout (handmodel's own): a header ``frame,time,LABEL_X,LABEL_Y,LABEL_Z,...``, one row per
frame, empty fields for gaps; the file carries no units, so reading needs them (``--units``).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ..errors import TrialError, UnitsError
from ..output import write_atomic
from ..textio import (
    MAX_LINE_CHARS,
    LineReader,
    RawTrial,
    RowSink,
    check_labels,
    check_regular_file,
    csv_records,
    decode_label,
    parse_cell,
    plain_line,
    shown,
    xyz_describer,
)
from . import c3d
from .markers import MarkerSet, MarkerTrial, validate_trial

SUFFIXES: tuple[str, ...] = (".c3d", ".trc", ".csv")
"""File types :func:`write_trial` writes (case-insensitive)."""

READ_SUFFIXES: tuple[str, ...] = (".c3d", ".trc", ".csv", ".tsv")
"""File types :func:`load_trial` reads; a text file is recognised by its content first."""

UNIT_FACTORS: dict[str, float] = {"m": 1.0, "cm": 0.01, "mm": 0.001}
"""Metres per unit."""

_UNIT_ALIASES: dict[str, str] = {
    "m": "m",
    "meter": "m",
    "meters": "m",
    "metre": "m",
    "metres": "m",
    "mete": "m",  # "meters" cut to C3D's 4-character unit field (c3d.org sample15)
    "cm": "cm",
    "centimeter": "cm",
    "centimeters": "cm",
    "centimetre": "cm",
    "centimetres": "cm",
    "mm": "mm",
    "millimeter": "mm",
    "millimeters": "mm",
    "millimetre": "mm",
    "millimetres": "mm",
}
# Decimal places that keep 1e-9 m in each unit.
_DECIMALS: dict[str, int] = {"m": 9, "cm": 7, "mm": 6}

_Raw = RawTrial


def unit_name(units: str, path: str | Path | None = None) -> str:
    """Canonical unit name (``"m"``, ``"cm"`` or ``"mm"``) of a unit string.

    Raises:
        UnitsError: the unit is not one of metres, centimetres, millimetres.
    """
    key = str(units).strip().lower()
    if key not in _UNIT_ALIASES:
        raise UnitsError(f"unknown units {shown(units)}; use m, cm or mm", path)
    return _UNIT_ALIASES[key]


def _suffix(path: Path, known: tuple[str, ...] = SUFFIXES) -> str:
    suffix = path.suffix.lower()
    if suffix not in known:
        what = shown(path.suffix) if path.suffix else "no suffix"
        raise TrialError(
            f"unknown file type ({what}); expected {', '.join(known[:-1])} or {known[-1]}", path
        )
    return suffix


def _check_input(path: str | Path) -> Path:
    return check_regular_file(path)


def open_binary_file(path: Path):
    """Open a regular file for reading (never blocks on a FIFO)."""
    from ..textio import open_binary

    return open_binary(path)


def _split_prefix(labels: list[str]) -> str | None:
    """The subject of Vicon-style labels ``Subject:LABEL`` if all share one prefix."""
    prefixes = {lb.rsplit(":", 1)[0].strip() for lb in labels if ":" in lb}
    if len(prefixes) == 1 and all(":" in lb for lb in labels):
        return prefixes.pop() or None
    return None


def _to_trial(
    raw: _Raw,
    path: Path,
    units: str | None,
    markerset: MarkerSet,
    side: str | None,
) -> tuple[MarkerTrial, str]:
    if units is not None:
        unit = unit_name(units, path)
    elif raw.units is None:
        raise UnitsError("the file does not say its units; pass --units m, cm or mm", path)
    elif raw.units.strip().lower() in _UNIT_ALIASES:
        unit = _UNIT_ALIASES[raw.units.strip().lower()]
    else:
        raise UnitsError(
            f"the file's units {shown(raw.units)} are not m, cm or mm; pass --units m, cm or mm",
            path,
        )
    raw = c3d.drop_unneeded_duplicates(raw, markerset, path)
    side = side if side is not None else raw.side
    labels = markerset.apply(raw.labels, path, side)
    if side is None:
        side = markerset.side_of(raw.labels)
    c3d.warn_wild(raw, labels, markerset, path)
    positions = raw.positions  # the reader's own array: scaled in place, not copied
    if UNIT_FACTORS[unit] != 1.0:
        positions *= UNIT_FACTORS[unit]
    positions[np.isnan(positions).any(axis=2)] = np.nan  # a gap in one coordinate is a gap
    trial = MarkerTrial(
        positions_m=positions,
        labels=labels,
        rate_hz=raw.rate_hz,
        side=side,
        source=path,
        subject=raw.subject if raw.subject is not None else _split_prefix(raw.labels),
        markerset=markerset,
        copy=False,  # the reader's array is handed over (copied only if not contiguous)
    )
    return trial, unit


def _sniff(path: Path) -> str:
    """The format of a trial file: ``c3d``, ``trc``, ``csv``, ``keypoint-csv``, ``qualisys``.

    Text formats are told by their first line (a ``.txt`` TRC is a TRC); a file whose content
    says nothing falls back on its suffix, whose reader then explains what is wrong.
    """
    from .keypointcsv import looks_like_keypoint_csv
    from .qualisys import looks_like_qualisys

    suffix = path.suffix.lower()
    if suffix == ".c3d":
        return "c3d"
    with open_binary_file(path) as handle:
        head = handle.read(4096)
    if len(head) >= 2 and head[1] == 0x50 and suffix not in READ_SUFFIXES and b"\n" not in head:
        return "c3d"
    first = head.split(b"\n", 1)[0].split(b"\r", 1)[0].decode("latin-1").lstrip("\xef\xbb\xbf")
    if first.startswith("PathFileType"):
        return "trc"
    if looks_like_qualisys(first):
        return "qualisys"
    if looks_like_keypoint_csv(first):
        return "keypoint-csv"
    fields = [f.strip().strip('"').lower() for f in first.split(",")[:2]]
    if fields == ["frame", "time"]:
        return "csv"
    return {".trc": "trc", ".csv": "csv", ".tsv": "qualisys"}[_suffix(path, READ_SUFFIXES)]


def _read_raw(
    fmt: str, path: Path, mset: MarkerSet, side: str | None, rate_hz: float | None
) -> tuple[_Raw, MarkerSet]:
    if rate_hz is not None and fmt not in ("keypoint-csv", "qualisys"):
        raise TrialError(
            "states its own rate; --rate-hz applies only to keypoint CSV files and Qualisys "
            "exports without one",
            path,
        )
    if fmt == "keypoint-csv":
        from .keypointcsv import read_keypoint_csv_raw

        if not mset.point_ids:
            if mset.name is None and not mset.mapping and mset.source is None:
                mset = MarkerSet.from_name("mediapipe")
            else:
                raise TrialError(
                    f"is a keypoint CSV (points by id) but the marker set "
                    f"{shown(mset.name or mset.source or 'given')} has no point ids; use "
                    "--markerset mediapipe",
                    path,
                )
        return read_keypoint_csv_raw(path, mset.point_ids, side, rate_hz), mset
    if fmt == "qualisys":
        from .qualisys import read_qualisys_raw

        return read_qualisys_raw(path, rate_hz), mset
    readers = {"c3d": _read_c3d_raw, "trc": _read_trc_raw, "csv": _read_csv_raw}
    return readers[fmt](path), mset


def load_trial(
    path: str | Path,
    markerset: MarkerSet | str | Path | None = None,
    units: str | None = None,
    side: str | None = None,
    validate: bool = True,
    rate_hz: float | None = None,
) -> MarkerTrial:
    """Read a trial file into metres with canonical labels.

    Formats: C3D, TRC (OpenSim, Pose2Sim, ...), handmodel CSV, Qualisys TSV and long-format
    keypoint CSV (caliscope: ``sync_index, point_id, x, y, z``). A text file is recognised by
    its first line, then by its suffix (``.trc``, ``.csv``, ``.tsv``).

    Args:
        path: the trial file (a regular file; a FIFO or device is refused).
        markerset: a MarkerSet, a built-in's name (``"mediapipe"``, ``"keypoints"``,
            ``"dfki-glove"``) or a marker-set file; None keeps the file's labels
            (upper-cased) as skin markers, except that a keypoint CSV is read as ``mediapipe``.
        units: ``"m"``, ``"cm"`` or ``"mm"``, overriding the file's units (required for CSV).
        side: ``"right"`` or ``"left"``; None keeps what the file says, if anything. For a
            keypoint CSV or a whole-body file with both hands, it chooses the hand.
        validate: run :func:`~handmodel.trials.markers.validate_trial` (requiring what the marker
            set requires).
        rate_hz: the sampling rate of a file without one (a keypoint CSV without frame times,
            a Qualisys export with FREQUENCY EXT); refused for files that state theirs.

    Raises:
        TrialError: missing, unreadable, special, corrupt or truncated file, unknown type, or
            (with ``validate``) unusable content; MissingMarkerError and UnitsError are
            subclasses.
    """
    path = _check_input(path)
    if side is not None:
        side = str(side).strip().lower()
        if side not in ("right", "left"):
            raise TrialError(f"side must be right or left, not {shown(side)}", path)
    if rate_hz is not None:
        try:
            rate_hz = float(rate_hz)
        except (TypeError, ValueError):
            raise TrialError(f"the rate {shown(rate_hz)} is not a number", path) from None
        if not (math.isfinite(rate_hz) and 0 < rate_hz <= 1e6):
            raise TrialError(f"the rate must be a positive number of Hz, not {rate_hz:g}", path)
    fmt = _sniff(path)
    mset = MarkerSet.resolve(markerset)
    if units is not None:
        unit_name(units, path)
    raw, mset = _read_raw(fmt, path, mset, side, rate_hz)
    trial, unit = _to_trial(raw, path, units, mset, side)
    del raw
    if validate:
        validate_trial(trial, units=unit)
    return trial


def _read_as(reader, path: str | Path, units: str | None) -> MarkerTrial:
    path = _check_input(path)
    return _to_trial(reader(path), path, units, MarkerSet.default(), None)[0]


def read_c3d(path: str | Path, units: str | None = None) -> MarkerTrial:
    """Read a C3D file (not validated); ``units`` overrides ``POINT:UNITS``.

    Samples with a negative residual or with all three coordinates exactly zero are gaps.
    """
    return _read_as(_read_c3d_raw, path, units)


def read_trc(path: str | Path, units: str | None = None) -> MarkerTrial:
    """Read an OpenSim TRC file (not validated); ``units`` overrides the header's Units."""
    return _read_as(_read_trc_raw, path, units)


def read_csv(path: str | Path, units: str | None = None) -> MarkerTrial:
    """Read a handmodel CSV file (not validated); ``units`` is required.

    Raises:
        UnitsError: ``units`` is None.
    """
    return _read_as(_read_csv_raw, path, units)


# --------------------------------------------------------------------------------------------
# C3D


def _read_c3d_raw(path: Path) -> _Raw:
    content = c3d.read(path)
    return _Raw(
        content.positions,
        content.labels,
        content.rate_hz,
        content.units,
        content.side,
        content.subject,
        content.wild,
    )


def write_c3d(trial: MarkerTrial, path: str | Path, force: bool = False) -> Path:
    """Write a trial as C3D in millimetres (:func:`handmodel.trials.c3d.write`)."""
    return c3d.write(trial, path, force)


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


def _fit_fields(
    fields: list[str], n_values: int, path: Path, line_no: int, short: str
) -> list[str]:
    """The first ``n_values`` fields of a row.

    ``short`` says what a row with too few fields is: ``"pad"`` (trailing gaps left out, pad
    with empty fields), ``"truncated"`` (the file ends inside it) or ``"error"``.
    """
    if len(fields) > n_values:
        if any(f.strip() for f in fields[n_values:]):
            raise TrialError(
                f"line {line_no} has {len(fields)} fields, more than the {n_values} expected",
                path,
            )
        return fields[:n_values]
    if len(fields) < n_values:
        if short == "truncated":
            raise TrialError(
                f"is truncated (its last line {line_no} has {len(fields)} of {n_values} fields)",
                path,
            )
        if short == "error":
            raise TrialError(f"line {line_no} has {len(fields)} of {n_values} fields", path)
        return fields + [""] * (n_values - len(fields))
    return fields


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


def _format_rows(
    trial: MarkerTrial, unit: str, first_frame: int, time_fmt: str, sep: str
) -> list[str]:
    values = trial.positions_m / UNIT_FACTORS[unit]
    fmt = f"{{:.{_DECIMALS[unit]}f}}"
    rows = []
    for i in range(trial.n_frames):
        fields = [str(i + first_frame), time_fmt.format(i / trial.rate_hz)]
        fields += ["" if math.isnan(v) else fmt.format(v) for v in values[i].ravel()]
        rows.append(sep.join(fields))
    return rows


def write_trc(trial: MarkerTrial, path: str | Path, force: bool = False, units: str = "mm") -> Path:
    """Write a trial as an OpenSim TRC file (gaps as empty fields), atomically.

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
    lines += _format_rows(trial, unit, 1, "{:.6f}", "\t")
    return write_atomic(path, "\n".join(lines) + "\n", force)


# --------------------------------------------------------------------------------------------
# CSV

_AXES = ("_X", "_Y", "_Z")


def _read_csv_raw(path: Path) -> _Raw:
    with LineReader(path) as lines:
        records = csv_records(lines, path)
        first = next(records, None)
        if first is None:
            raise TrialError("is empty", path)
        header = [decode_label(h.strip()) for h in first[1]]
        while header and not header[-1]:
            header.pop()
        if len(header) < 2 or [h.lower() for h in header[:2]] != ["frame", "time"]:
            raise TrialError(
                "is not a handmodel CSV file (the header must start with frame,time)", path
            )
        check_labels(header, path, "the header")
        columns = header[2:]
        if len(columns) % 3:
            raise TrialError(
                f"has {len(columns)} coordinate columns, not a multiple of three (LABEL_X,_Y,_Z)",
                path,
            )
        labels = []
        for k in range(0, len(columns), 3):
            triple = columns[k : k + 3]
            base = triple[0][:-2]
            if not base or [c.upper() for c in triple] != [(base + a).upper() for a in _AXES]:
                raise TrialError(
                    f"columns {shown(', '.join(triple), 60)} are not LABEL_X, LABEL_Y, LABEL_Z "
                    "of one marker",
                    path,
                )
            labels.append(base)
        n_values = len(header)
        sink = RowSink(n_values, path, xyz_describer(labels, 2, ("frame", "time")), lead=2)
        pending: tuple[int, list[str]] | None = None
        for record in records:
            if pending is not None:
                _add_csv_row(sink, pending, n_values, path, "error")
            pending = record
        if pending is not None:
            cut = "error" if lines.ended_with_newline else "truncated"
            _add_csv_row(sink, pending, n_values, path, cut)
    if sink.n_rows < 2:
        raise TrialError("needs at least two rows to tell the sampling rate from the time", path)
    head, xyz, _ = sink.split()  # the positions, contiguous: the trial keeps this very array
    rate_hz = _rate_from_times(head[:, 1], path)
    return _Raw(xyz.reshape(len(xyz), len(labels), 3), labels, rate_hz, None)


def _add_csv_row(sink: RowSink, record: tuple[int, list[str]], n_values: int, path, short):
    line_no, fields = record
    fields = _fit_fields(fields, n_values, path, line_no, short)
    sink.add(fields, line_no, all(plain_line(f) for f in fields))


def _rate_from_times(times: np.ndarray, path: Path) -> float:
    """The sampling rate of evenly spaced times (seconds)."""
    if not np.all(np.isfinite(times)):
        row = int(np.flatnonzero(~np.isfinite(times))[0])
        raise TrialError(
            f"has a missing value in the time column at frame index {row} (0-based)", path
        )
    steps = np.diff(times)
    span = times[-1] - times[0]
    if np.any(steps <= 0) or span <= 0:
        row = int(np.flatnonzero(steps <= 0)[0]) + 1 if np.any(steps <= 0) else len(times) - 1
        raise TrialError(
            f"has a time column that does not increase (at frame index {row}, 0-based)", path
        )
    mean_step = span / (len(times) - 1)
    if np.max(np.abs(steps - mean_step)) > 0.01 * mean_step + 1e-6:
        row = int(np.argmax(np.abs(steps - mean_step))) + 1
        raise TrialError(
            f"has unevenly spaced times (dropped frames? first at frame index {row}, 0-based)",
            path,
        )
    rate_hz = 1.0 / mean_step
    if abs(rate_hz - round(rate_hz)) <= 1e-6 * rate_hz:
        rate_hz = float(round(rate_hz))
    return rate_hz


def write_csv(trial: MarkerTrial, path: str | Path, units: str = "m", force: bool = False) -> Path:
    """Write a trial as handmodel CSV (``frame,time,LABEL_X,...``; gaps empty), atomically.

    Raises:
        OutputExistsError: ``path`` exists and ``force`` is false.
        UnitsError: ``units`` is not m, cm or mm.
    """
    unit = unit_name(units)
    header = ",".join(["frame", "time", *(f"{lb}{a}" for lb in trial.labels for a in _AXES)])
    lines = [header, *_format_rows(trial, unit, 0, "{:.9f}", ",")]
    return write_atomic(path, "\n".join(lines) + "\n", force)


def write_trial(
    trial: MarkerTrial, path: str | Path, force: bool = False, units: str | None = None
) -> Path:
    """Write a trial in the format of the suffix of ``path``.

    Args:
        trial: the trial.
        path: ``.c3d`` (always mm), ``.trc`` (default mm) or ``.csv`` (default m).
        force: overwrite an existing file.
        units: units of TRC and CSV output.

    Raises:
        TrialError: unknown suffix.
        OutputExistsError: ``path`` exists and ``force`` is false.
    """
    path = Path(path)
    suffix = _suffix(path)
    if suffix == ".c3d":
        return write_c3d(trial, path, force=force)
    if suffix == ".trc":
        return write_trc(trial, path, force=force, units=units or "mm")
    return write_csv(trial, path, units=units or "m", force=force)
