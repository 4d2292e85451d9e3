"""Reading long-format keypoint CSV files, as caliscope writes them.

One row per point and frame: ``sync_index, point_id, x_coord, y_coord, z_coord`` (also
``x, y, z``; other columns, such as the unnamed row number pandas writes first, are ignored),
in metres. Which ``point_id`` is which keypoint of which hand comes from the marker set
(``mediapipe``: right hand = 100 + MediaPipe index, left = 200 + index). The file carries no
rate: it is taken from a ``frame_time`` column if there is one, else from
``frame_time_history.csv`` beside the file (caliscope's per-camera frame times), else it must be
given (``--rate-hz``).
"""

from __future__ import annotations

import csv
import math
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from ..errors import TrialError
from ..textio import (
    LineReader,
    RawTrial,
    RowSink,
    check_regular_file,
    csv_records,
    parse_cell,
    plain_line,
    shown,
)
from .labels import SIDES

UNITS = "m"
"""The unit of caliscope's triangulated points."""

FRAME_TIMES_FILE = "frame_time_history.csv"
"""caliscope's file of frame times (``sync_index, cam_id, frame_time``), beside the points."""

_SYNC = "sync_index"
_POINT = "point_id"
_AXES = (("x_coord", "x"), ("y_coord", "y"), ("z_coord", "z"))
_TIME = "frame_time"


def _columns(header: list[str]) -> dict[str, int] | None:
    names = [h.strip().lower() for h in header]
    if _SYNC not in names or _POINT not in names:
        return None
    cols = {_SYNC: names.index(_SYNC), _POINT: names.index(_POINT)}
    for axis in _AXES:
        found = next((names.index(a) for a in axis if a in names), None)
        if found is None:
            return None
        cols[axis[1]] = found
    if _TIME in names:
        cols[_TIME] = names.index(_TIME)
    return cols


def looks_like_keypoint_csv(first_line: str) -> bool:
    """Whether a CSV header line is that of a long-format keypoint file."""
    try:
        header = next(csv.reader([first_line.lstrip("\ufeff")]))
    except (csv.Error, StopIteration):
        return False
    return _columns(header) is not None


def _integer(text: str, what: str, line_no: int, path: Path) -> int:
    value = parse_cell(text, lambda: f"line {line_no}, the {what} column", path)
    if math.isnan(value) or value != int(value) or abs(value) > 1e12:
        raise TrialError(
            f"line {line_no}, the {what} column: {shown(text)} is not a whole number", path
        )
    return int(value)


def read_keypoint_csv_raw(
    path: Path,
    point_ids: Mapping[str, Mapping[int, str]],
    side: str | None,
    rate_hz: float | None = None,
) -> RawTrial:
    """Read one hand of a long-format keypoint CSV.

    Args:
        path: the file.
        point_ids: per side, point id -> canonical label (the marker set's ``point_ids``).
        side: ``"right"`` or ``"left"``; None when only one hand's ids are in the file.
        rate_hz: the sampling rate; None to take it from the frame times.

    Raises:
        TrialError: not a keypoint CSV, both hands and no side, no points of the hand,
            a bad cell, a point given twice in one frame, no rate to be found.
    """
    wanted: dict[int, tuple[str, int]] = {}
    labels_of: dict[str, list[str]] = {}
    for s in SIDES:
        ids = point_ids.get(s, {})
        labels_of[s] = list(dict.fromkeys(ids.values()))
        for pid, label in ids.items():
            wanted[int(pid)] = (s, labels_of[s].index(label))
    with LineReader(path) as lines:
        records = csv_records(lines, path)
        first = next(records, None)
        cols = None if first is None else _columns(first[1])
        if cols is None:
            raise TrialError(
                "is not a keypoint CSV file (the header needs sync_index, point_id and x, y, z "
                "columns)",
                path,
            )
        n_cols = max(cols.values()) + 1
        has_time = _TIME in cols
        current: list = [None, None]  # sync index and label of the row being parsed

        def describe(col: int, line_no: int, row: int) -> str:
            return (
                f"line {line_no} (sync_index {current[0]}), point {current[1]}, the "
                f"{_SINK_COLUMNS[col]} column"
            )

        sink = RowSink(7, path, describe)
        all_sync: list[int] = []  # every row's (any point id): the frames are shared
        all_lines: list[int] = []
        for line_no, row in records:
            if len(row) < n_cols:
                raise TrialError(f"line {line_no} has {len(row)} of {n_cols} fields", path)
            pid = _integer(row[cols[_POINT]], _POINT, line_no, path)
            sync = _integer(row[cols[_SYNC]], _SYNC, line_no, path)
            all_sync.append(sync)
            all_lines.append(line_no)
            if pid not in wanted:
                continue
            s, k = wanted[pid]
            current[:] = [sync, f"{labels_of[s][k]} ({s}, id {pid})"]
            cells = [
                str(sync),
                str(SIDES.index(s)),
                str(k),
                row[cols["x"]],
                row[cols["y"]],
                row[cols["z"]],
                row[cols[_TIME]] if has_time else "",
            ]
            sink.add(cells, line_no, all(plain_line(c) for c in cells[3:]))
    data, line_nos = sink.array()
    present = sorted({SIDES[int(v)] for v in np.unique(data[:, 1])}) if len(data) else []
    if side is None:
        if len(present) > 1:
            raise TrialError(
                "holds both hands (right and left point ids); pass --side right or --side left",
                path,
            )
        if not present:
            raise TrialError(f"holds no point id of a hand ({_id_ranges(point_ids)})", path)
        side = present[0]
    elif side not in present:
        raise TrialError(
            f"holds no point id of the {side} hand ({_id_ranges({side: point_ids[side]})})",
            path,
        )
    # every point id shares the frame indices (the hands' and the body's): the range is
    # over every row, checked first, so that one corrupt row is named, not allocated
    every = np.asarray(all_sync, dtype=np.int64)
    _check_sync(every, np.asarray(all_lines, dtype=np.int64), path)
    first, n_frames = int(every.min()), int(every.max() - every.min()) + 1
    keep = data[:, 1] == SIDES.index(side)
    data, line_nos = data[keep], line_nos[keep]
    labels = labels_of[side]
    sync = data[:, 0].astype(np.int64)
    frames = sync - first
    points = data[:, 2].astype(np.int64)
    flat = frames * len(labels) + points
    order = np.argsort(flat, kind="stable")
    dup = np.flatnonzero(np.diff(flat[order]) == 0)
    if dup.size:
        i = order[dup[0] + 1]
        raise TrialError(
            f"line {int(line_nos[i])}: point {labels[points[i]]} of sync_index {int(sync[i])} is "
            "given twice",
            path,
        )
    positions = np.full((n_frames, len(labels), 3), np.nan)
    positions[frames, points] = data[:, 3:6]
    if rate_hz is None:
        rate_hz = _rate_from_times(data, frames, path) if has_time else None
    if rate_hz is None:
        rate_hz = _rate_from_history(path)
    return RawTrial(positions, labels, float(rate_hz), UNITS, side)


def _check_sync(sync: np.ndarray, line_nos: np.ndarray, path: Path) -> None:
    """Refuse sync indices that would size the trial absurdly, naming the row to blame: one
    that lies far from all the others (a corrupt row), or a range far wider than the rows."""
    if not len(sync):
        return
    values = np.unique(sync)
    limit = 50 * len(values) + 1000  # frames of gap no recording of these rows has
    gaps = np.diff(values)
    if gaps.size and gaps.max() > limit:
        at = int(np.argmax(gaps))
        # the row on the side of the gap that holds fewer frames is the one to blame
        lone = values[at + 1] if values.size - at - 1 <= at + 1 else values[at]
        row = int(np.flatnonzero(sync == lone)[0])
        raise TrialError(
            f"line {int(line_nos[row])}: sync_index {int(lone)} lies {int(gaps.max())} frames "
            "from the other rows of the hand; a corrupt row?",
            path,
        )
    if values[-1] - values[0] + 1 > limit:
        raise TrialError(
            f"has sync indices from {int(values[0])} to {int(values[-1])} for only "
            f"{len(sync)} points of the hand; the sync_index column is corrupt",
            path,
        )


_SINK_COLUMNS = ("sync_index", "point_id", "point_id", "x", "y", "z", "frame_time")


def _id_ranges(point_ids: Mapping[str, Mapping[int, str]]) -> str:
    parts = []
    for s, ids in point_ids.items():
        if ids:
            parts.append(f"{s} {min(ids)}-{max(ids)}")
    return "; ".join(parts) or "the marker set has no point ids"


def _rate_from_step(steps: np.ndarray, path: Path, source: str) -> float:
    steps = steps[np.isfinite(steps)]
    if steps.size == 0 or not np.all(steps > 0):
        raise TrialError(f"{source} do not increase with the sync index; pass --rate-hz", path)
    step = float(np.median(steps))
    return 1.0 / step


def _rate_from_times(data: np.ndarray, frames: np.ndarray, path: Path) -> float | None:
    times = data[:, 6]
    ok = np.isfinite(times)
    if ok.sum() < 2:
        return None
    n = int(frames.max()) + 1
    total = np.bincount(frames[ok], weights=times[ok], minlength=n)
    count = np.bincount(frames[ok], minlength=n)
    have = np.flatnonzero(count)
    if have.size < 2:
        return None
    mean = total[have] / count[have]
    return _rate_from_step(np.diff(mean) / np.diff(have), path, "the frame_time values")


def _rate_from_history(path: Path) -> float:
    history = path.with_name(FRAME_TIMES_FILE)
    try:
        check_regular_file(history)
    except TrialError:
        raise TrialError(
            f"states no rate and there is no {FRAME_TIMES_FILE} beside it; pass --rate-hz", path
        ) from None
    with LineReader(history) as lines:
        records = csv_records(lines, history)
        first = next(records, None)
        names = [h.strip().lower() for h in first[1]] if first else []
        if _SYNC not in names or _TIME not in names:
            raise TrialError(
                f"has no sync_index and frame_time columns; pass --rate-hz for {path.name}",
                history,
            )
        c_sync, c_time = names.index(_SYNC), names.index(_TIME)
        sink = RowSink(2, history, lambda c, ln, r: f"line {ln}, the {(_SYNC, _TIME)[c]} column")
        for line_no, row in records:
            if len(row) <= max(c_sync, c_time):
                raise TrialError(f"line {line_no} has {len(row)} fields", history)
            cells = [row[c_sync], row[c_time]]
            sink.add(cells, line_no, all(plain_line(c) for c in cells))
    data, _ = sink.array()
    ok = np.isfinite(data).all(axis=1)
    data = data[ok]
    if len(data) < 2:
        raise TrialError(f"has fewer than two frame times; pass --rate-hz for {path.name}", history)
    sync = data[:, 0].astype(np.int64)
    frames = sync - sync.min()
    n = int(frames.max()) + 1
    total = np.bincount(frames, weights=data[:, 1], minlength=n)
    count = np.bincount(frames, minlength=n)
    have = np.flatnonzero(count)
    if have.size < 2:
        raise TrialError(
            f"has frame times of one sync index only; pass --rate-hz for {path.name}", history
        )
    mean = total[have] / count[have]
    return _rate_from_step(np.diff(mean) / np.diff(have), history, "the frame times")
