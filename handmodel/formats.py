"""Reading and writing marker trials: C3D (via ezc3d), TRC (OpenSim) and CSV.

Every reader returns a :class:`~handmodel.markers.MarkerTrial` in metres with NaN gaps. A bad
file ends in one :class:`~handmodel.errors.TrialError` sentence naming it, never a raw
exception. Writers are atomic and refuse to overwrite without ``force``.

CSV layout (handmodel's own): a header ``frame,time,LABEL_X,LABEL_Y,LABEL_Z,...``, one row per
frame, empty fields for gaps; the file carries no units, so reading needs them (``--units``).
"""

from __future__ import annotations

import csv
import io
import math
import warnings
from collections import Counter
from pathlib import Path
from typing import NamedTuple

import numpy as np

from . import c3d
from .c3d import WILD_SAMPLE_M
from .errors import DependencyError, TrialError, TrialWarning, UnitsError
from .markers import DEFAULT_LABELS, MarkerSet, MarkerTrial, canonical_label, validate_trial
from .output import atomic_path, write_atomic

SUFFIXES: tuple[str, ...] = (".c3d", ".trc", ".csv")
"""File types :func:`load_trial` and :func:`write_trial` know (case-insensitive)."""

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


class _Raw(NamedTuple):
    positions: np.ndarray  # frames x markers x 3, in `units`, NaN gaps
    labels: list[str]
    rate_hz: float
    units: str | None  # the file's own units as written, None if it has none
    side: str | None = None
    subject: str | None = None
    wild: np.ndarray | None = None  # frames x markers, samples the reader finds implausible


def unit_name(units: str, path: str | Path | None = None) -> str:
    """Canonical unit name (``"m"``, ``"cm"`` or ``"mm"``) of a unit string.

    Raises:
        UnitsError: the unit is not one of metres, centimetres, millimetres.
    """
    key = str(units).strip().lower()
    if key not in _UNIT_ALIASES:
        raise UnitsError(f"unknown units '{units}'; use m, cm or mm", path)
    return _UNIT_ALIASES[key]


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return text or type(exc).__name__


def _suffix(path: Path) -> str:
    suffix = path.suffix.lower()
    if suffix not in SUFFIXES:
        shown = f"'{path.suffix}'" if path.suffix else "no suffix"
        raise TrialError(f"unknown file type ({shown}); expected .c3d, .trc or .csv", path)
    return suffix


def _check_input(path: str | Path) -> Path:
    path = Path(path)
    if not path.exists():
        raise TrialError("no such file", path)
    if path.is_dir():
        raise TrialError("is a folder, not a trial file", path)
    return path


def _read_bytes(path: Path) -> bytes:
    try:
        return path.read_bytes()
    except OSError as exc:
        raise TrialError(f"cannot be read ({exc.strerror or _one_line(exc)})", path) from None


def _read_text(path: Path) -> str:
    raw = _read_bytes(path)
    if b"\x00" in raw:
        raise TrialError("is not a text file (it contains NUL bytes)", path)
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        return raw.decode("latin-1")


def _split_prefix(labels: list[str]) -> str | None:
    """The subject of Vicon-style labels ``Subject:LABEL`` if all share one prefix."""
    prefixes = {lb.rsplit(":", 1)[0].strip() for lb in labels if ":" in lb}
    if len(prefixes) == 1 and all(":" in lb for lb in labels):
        return prefixes.pop() or None
    return None


def _drop_unneeded_duplicates(raw: _Raw, markerset: MarkerSet, path: Path) -> _Raw:
    """Drop, with a warning, labels outside the marker set that are empty or occur twice.

    A lab's body marker set must not keep the hand from being read; the markers the marker
    set needs must still be unique (MarkerSet.apply refuses a duplicate of those).
    """
    needed = set(DEFAULT_LABELS) | set(markerset.mapping.values())
    keys = [markerset.mapping.get(canonical_label(lb), canonical_label(lb)) for lb in raw.labels]
    counts = Counter(keys)
    drop = {k for k, n in counts.items() if k not in needed and (n > 1 or not k)}
    if not drop:
        return raw
    shown = ", ".join(f"'{k}' ({counts[k]}x)" if k else f"{counts[k]} empty" for k in sorted(drop))
    warnings.warn(
        TrialWarning(f"ignoring marker labels that are not in the marker set: {shown}", path),
        stacklevel=4,
    )
    keep = [i for i, k in enumerate(keys) if k not in drop]
    wild = None if raw.wild is None else raw.wild[:, keep]
    return raw._replace(
        positions=raw.positions[:, keep], labels=[raw.labels[i] for i in keep], wild=wild
    )


def _warn_wild(raw: _Raw, labels: tuple[str, ...], markerset: MarkerSet, path: Path) -> None:
    """Warn of implausible samples (as the reader found them) of the markers in use."""
    if raw.wild is None:
        return
    needed = set(DEFAULT_LABELS) | set(markerset.mapping.values())
    cols = [i for i, lb in enumerate(labels) if lb in needed]
    wild = raw.wild[:, cols]
    if not wild.any():
        return
    frame, col = (int(v) for v in np.argwhere(wild)[0])
    more = int(wild.sum()) - 1
    warnings.warn(
        TrialWarning(
            f"marker {labels[cols[col]]} leaves its neighbouring frames by more than "
            f"{WILD_SAMPLE_M * 1000:g} mm and comes back at frame index {frame} (0-based)"
            + (f", and {more} more such sample(s)" if more else "")
            + ": a corrupt sample?",
            path,
        ),
        stacklevel=4,
    )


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
            f"the file's units '{raw.units}' are not m, cm or mm; pass --units m, cm or mm", path
        )
    raw = _drop_unneeded_duplicates(raw, markerset, path)
    labels = markerset.apply(raw.labels, path)
    _warn_wild(raw, labels, markerset, path)
    positions = raw.positions * UNIT_FACTORS[unit]
    positions[np.isnan(positions).any(axis=2)] = np.nan  # a gap in one coordinate is a gap
    trial = MarkerTrial(
        positions_m=positions,
        labels=labels,
        rate_hz=raw.rate_hz,
        side=side if side is not None else raw.side,
        source=path,
        subject=raw.subject if raw.subject is not None else _split_prefix(raw.labels),
    )
    return trial, unit


def load_trial(
    path: str | Path,
    markerset: MarkerSet | str | Path | None = None,
    units: str | None = None,
    side: str | None = None,
    validate: bool = True,
) -> MarkerTrial:
    """Read a trial file (``.c3d``, ``.trc`` or ``.csv``) into metres with canonical labels.

    Args:
        path: the trial file; the reader is chosen by its suffix (case-insensitive).
        markerset: a MarkerSet or a marker-set file mapping the lab's labels onto the
            defaults; None keeps the file's labels (upper-cased).
        units: ``"m"``, ``"cm"`` or ``"mm"``, overriding the file's units (required for CSV).
        side: ``"right"`` or ``"left"``; None keeps what the file says, if anything.
        validate: run :func:`~handmodel.markers.validate_trial`.

    Raises:
        TrialError: missing, unreadable, corrupt or truncated file, unknown suffix, or (with
            ``validate``) unusable content; MissingMarkerError and UnitsError are subclasses.
    """
    path = _check_input(path)
    suffix = _suffix(path)
    if markerset is None:
        mset = MarkerSet.default()
    elif isinstance(markerset, MarkerSet):
        mset = markerset
    else:
        mset = MarkerSet.from_file(markerset)
    if units is not None:
        unit_name(units, path)
    readers = {".c3d": _read_c3d_raw, ".trc": _read_trc_raw, ".csv": _read_csv_raw}
    raw = readers[suffix](path)
    trial, unit = _to_trial(raw, path, units, mset, side)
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
    """Write a trial as C3D in millimetres; gaps get residual -1 and zero coordinates.

    The side and subject, if known, go to ``HANDMODEL:SIDE`` and ``SUBJECTS:NAMES``.

    Raises:
        OutputExistsError: ``path`` exists and ``force`` is false.
    """
    try:
        import ezc3d
    except ImportError as exc:  # pragma: no cover - ezc3d is a dependency
        raise DependencyError("ezc3d", "writing C3D files") from exc

    c3d = ezc3d.c3d()
    c3d["parameters"]["POINT"]["RATE"]["value"] = [float(trial.rate_hz)]
    c3d["parameters"]["POINT"]["LABELS"]["value"] = list(trial.labels)
    c3d["parameters"]["POINT"]["UNITS"]["value"] = ["mm"]
    xyz_mm = np.transpose(trial.positions_m, (2, 1, 0)) * 1000.0  # 3 x markers x frames
    gaps = np.any(np.isnan(xyz_mm), axis=0)
    points = np.ones((4, trial.n_markers, trial.n_frames))
    points[:3] = np.where(gaps[None], 0.0, xyz_mm)
    c3d["data"]["points"] = points
    residuals = np.where(gaps, -1.0, 0.0)[None]
    c3d["data"]["meta_points"]["residuals"] = residuals
    if trial.side is not None:
        c3d.add_parameter("HANDMODEL", "SIDE", [trial.side])
    if trial.subject is not None:
        c3d.add_parameter("SUBJECTS", "NAMES", [trial.subject])
    with atomic_path(path, force) as tmp:
        c3d.write(str(tmp))
    return Path(path)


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


def _parse_row(
    fields: list[str], n_values: int, path: Path, line_no: int, short: str
) -> list[float]:
    """Floats of the first ``n_values`` fields; empty fields are NaN.

    ``short`` says what a row with too few fields is: ``"pad"`` (trailing gaps left out, pad
    with NaN), ``"truncated"`` (the file ends inside it) or ``"error"``.
    """
    if len(fields) > n_values:
        if any(f.strip() for f in fields[n_values:]):
            raise TrialError(
                f"line {line_no} has {len(fields)} fields, more than the {n_values} expected",
                path,
            )
        fields = fields[:n_values]
    elif len(fields) < n_values:
        if short == "truncated":
            raise TrialError(
                f"is truncated (its last line {line_no} has {len(fields)} of {n_values} fields)",
                path,
            )
        if short == "error":
            raise TrialError(f"line {line_no} has {len(fields)} of {n_values} fields", path)
        fields = fields + [""] * (n_values - len(fields))
    out = []
    for field in fields:
        text = field.strip()
        if not text:
            out.append(math.nan)
            continue
        try:
            out.append(float(text))
        except ValueError:
            raise TrialError(
                f"line {line_no} has a non-numeric value '{text[:20]}'", path
            ) from None
    return out


def _read_trc_raw(path: Path) -> _Raw:
    text = _read_text(path)
    lines = text.splitlines()
    if not lines or not lines[0].startswith("PathFileType"):
        raise TrialError(
            "is not a TRC file (the first line does not start with PathFileType)", path
        )
    if len(lines) < 5:
        raise TrialError("is a truncated TRC file (the TRC header needs five lines)", path)
    keys = [k.strip() for k in lines[1].split("\t")]
    values = [v.strip() for v in lines[2].split("\t")]
    header = {k: v for k, v in zip(keys, values) if k}
    missing = [k for k in ("DataRate", "NumFrames", "NumMarkers") if k not in header]
    if missing:
        raise TrialError(f"has a TRC header without {', '.join(missing)} on line 2", path)
    try:
        rate_hz = float(header["DataRate"])
        n_frames = int(float(header["NumFrames"]))
        n_markers = int(float(header["NumMarkers"]))
    except ValueError:
        raise TrialError(
            "has non-numeric DataRate, NumFrames or NumMarkers on line 3", path
        ) from None
    if not (math.isfinite(rate_hz) and rate_hz > 0):
        raise TrialError(f"has an invalid DataRate of {rate_hz} Hz", path)
    if n_frames < 0 or n_markers < 0:
        raise TrialError("has a negative NumFrames or NumMarkers", path)
    unit = header.get("Units", "").strip() or None
    axes = lines[4].split()
    if not axes or not axes[0].upper().startswith("X"):
        raise TrialError("is not a TRC file (line 5 does not name the axes X1 Y1 Z1 ...)", path)
    label_fields = lines[3].split("\t")
    if not label_fields[0].strip().lower().startswith("frame"):
        raise TrialError("is not a TRC file (line 4 does not start with Frame#)", path)
    labels = [f.strip() for f in label_fields[2:] if f.strip()]
    if len(labels) != n_markers:
        raise TrialError(f"declares {n_markers} markers but line 4 names {len(labels)}", path)

    n_values = 2 + 3 * n_markers
    rows: list[list[float]] = []
    data_lines = [(i + 1, line) for i, line in enumerate(lines[5:], start=5) if line.strip()]
    ends_with_newline = text.endswith(("\n", "\r"))
    for k, (line_no, line) in enumerate(data_lines):
        fields = line.split("\t") if "\t" in line else line.split()
        cut = k == len(data_lines) - 1 and not ends_with_newline
        rows.append(_parse_row(fields, n_values, path, line_no, "truncated" if cut else "pad"))
    if len(rows) < n_frames:
        raise TrialError(
            f"is a truncated TRC file (the header declares {n_frames} frames, "
            f"{len(rows)} were read)",
            path,
        )
    data = np.array(rows, dtype=np.float64).reshape(len(rows), n_values)
    positions = data[:, 2:].reshape(len(rows), n_markers, 3)
    return _Raw(positions, labels, rate_hz, unit)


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
    text = _read_text(path)
    try:
        table = list(csv.reader(io.StringIO(text)))
    except csv.Error as exc:
        raise TrialError(f"is not a valid CSV file ({_one_line(exc)})", path) from None
    table_lines = [(i + 1, row) for i, row in enumerate(table) if any(f.strip() for f in row)]
    if not table_lines:
        raise TrialError("is empty", path)
    header = [h.strip() for h in table_lines[0][1]]
    while header and not header[-1]:
        header.pop()
    if len(header) < 2 or [h.lower() for h in header[:2]] != ["frame", "time"]:
        raise TrialError(
            "is not a handmodel CSV file (the header must start with frame,time)", path
        )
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
                f"columns {', '.join(triple)} are not LABEL_X, LABEL_Y, LABEL_Z of one marker",
                path,
            )
        labels.append(base)
    n_values = len(header)
    ends_with_newline = text.endswith(("\n", "\r"))
    rows = []
    body = table_lines[1:]
    for k, (line_no, fields) in enumerate(body):
        cut = k == len(body) - 1 and not ends_with_newline
        rows.append(_parse_row(fields, n_values, path, line_no, "truncated" if cut else "error"))
    n_markers = len(labels)
    data = np.array(rows, dtype=np.float64).reshape(len(rows), n_values)
    times = data[:, 1]
    if len(rows) < 2:
        raise TrialError("needs at least two rows to tell the sampling rate from the time", path)
    if not np.all(np.isfinite(times)):
        raise TrialError("has a missing or non-finite value in the time column", path)
    steps = np.diff(times)
    span = times[-1] - times[0]
    if np.any(steps <= 0) or span <= 0:
        raise TrialError("has a time column that does not increase", path)
    mean_step = span / (len(rows) - 1)
    if np.max(np.abs(steps - mean_step)) > 0.01 * mean_step + 1e-6:
        raise TrialError("has unevenly spaced times (dropped frames?)", path)
    rate_hz = 1.0 / mean_step
    if abs(rate_hz - round(rate_hz)) <= 1e-6 * rate_hz:
        rate_hz = float(round(rate_hz))
    positions = data[:, 2:].reshape(len(rows), n_markers, 3)
    return _Raw(positions, labels, rate_hz, None)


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
