"""What the trial file formats share: their suffixes, units and decimals, the checks of an input
path, the fields of a text row, and a raw table of numbers turned into a
:class:`~handmodel.trials.markers.MarkerTrial`."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ..errors import TrialError, UnitsError
from ..textio import (
    RawTrial,
    check_regular_file,
    shown,
)
from . import c3d
from .markers import MarkerTrial
from .markerset import MarkerSet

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


def _format_rows(
    trial: MarkerTrial, unit: str, first_frame: int, time_fmt: str, sep: str, gap: str = ""
) -> list[str]:
    values = trial.positions_m / UNIT_FACTORS[unit]
    fmt = f"{{:.{_DECIMALS[unit]}f}}"
    rows = []
    for i in range(trial.n_frames):
        fields = [str(i + first_frame), time_fmt.format(i / trial.rate_hz)]
        fields += [gap if math.isnan(v) else fmt.format(v) for v in values[i].ravel()]
        rows.append(sep.join(fields))
    return rows
