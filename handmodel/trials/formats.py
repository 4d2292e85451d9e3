"""Reading and writing marker trials: C3D (via ezc3d), TRC (OpenSim), CSV, Qualisys TSV and
long-format keypoint CSV (caliscope), one function for every format.

Every reader returns a :class:`~handmodel.trials.markers.MarkerTrial` in metres with NaN gaps. A bad
file ends in one :class:`~handmodel.errors.TrialError` sentence naming it (and the line, frame
and marker where there is one), never a raw exception. Text files are read line by line into
numpy chunks, so a long trial costs about its numbers in memory, not its text. Writers are
atomic and refuse to overwrite without ``force``.

CSV layout (handmodel's own): a header ``frame,time,LABEL_X,LABEL_Y,LABEL_Z,...``, one row per
frame, empty fields for gaps; the file carries no units, so reading needs them (``--units``).

One module per format: :mod:`~handmodel.trials.c3d`, :mod:`~handmodel.trials.trc`,
:mod:`~handmodel.trials.markercsv`, :mod:`~handmodel.trials.qualisys`,
:mod:`~handmodel.trials.keypointcsv`; this one sniffs a file and dispatches.
"""

from __future__ import annotations

import math
from pathlib import Path

from ..errors import TrialError
from ..textio import (
    shown,
)
from . import c3d
from .fileformat import (
    READ_SUFFIXES,
    _check_input,
    _Raw,
    _suffix,
    _to_trial,
    open_binary_file,
    unit_name,
)
from .markercsv import _read_csv_raw, write_csv
from .markers import MarkerTrial, validate_trial
from .markerset import MarkerSet
from .trc import _read_trc_raw, write_trc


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


def looks_like_trial(path: Path) -> bool:
    """Whether a file found in a folder is a trial: any file of a trial suffix, except a
    ``.csv`` whose first line is no trial CSV's header (a cohort's ``lengths.csv``,
    caliscope's ``frame_time_history.csv``)."""
    from .keypointcsv import looks_like_keypoint_csv

    if path.suffix.lower() != ".csv":
        return True
    try:
        with open_binary_file(path) as handle:
            head = handle.read(4096)
    except TrialError:
        return True  # its reader says what is wrong with it
    first = head.split(b"\n", 1)[0].split(b"\r", 1)[0].decode("latin-1").lstrip("\xef\xbb\xbf")
    fields = [f.strip().strip('"').lower() for f in first.split(",")[:2]]
    return fields == ["frame", "time"] or looks_like_keypoint_csv(first)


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
