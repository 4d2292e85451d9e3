"""handmodel's own marker CSV: the reader and the writer.

Layout: a header ``frame,time,LABEL_X,LABEL_Y,LABEL_Z,...``, one row per frame, empty fields for
gaps; the file carries no units, so reading needs them (``--units``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import TrialError
from ..output import write_atomic
from ..textio import (
    LineReader,
    RowSink,
    check_labels,
    csv_records,
    decode_label,
    plain_line,
    shown,
    xyz_describer,
)
from .fileformat import _fit_fields, _format_rows, _Raw, unit_name
from .markers import MarkerTrial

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
            names = {h.lower() for h in header}
            if names & {"sync_index", "point_id"}:  # a keypoint (caliscope) CSV, mislabelled
                given = ", ".join(repr(h) for h in header[:8])
                raise TrialError(
                    "is not a keypoint CSV file: the header needs sync_index, point_id and "
                    f"x_coord, y_coord, z_coord (or x, y, z) columns; it has {given}",
                    path,
                )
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
