"""Marker trials: labelled 3D marker trajectories in metres, and the checks they must pass.

A :class:`MarkerTrial` holds frames x markers x 3 positions in metres with NaN where a marker is
occluded, the canonical (upper-case) labels of docs/method.md and the sampling rate. A
:class:`MarkerSet` maps a lab's own marker names onto those labels and says what each point is
(:data:`POINT_KINDS`): a skin marker over a joint, a marker fixed on one segment, or a joint
centre (a keypoint). :func:`validate_trial` checks that a trial is usable for fitting and
explains in one sentence why not. Marker sets are in :mod:`handmodel.trials.markerset`.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable, Sequence
from dataclasses import InitVar, dataclass, field
from pathlib import Path

import numpy as np

from ..errors import MissingMarkerError, TrialError, UnitsError
from ..names import DIGITS, REQUIRED_MARKERS, WRIST_MARKER, digit_markers
from .labels import (
    SIDES,
)
from .labels import quoted as _quoted
from .markerset import MarkerSet

HAND_SIZE_RANGE_M: tuple[float, float] = (0.05, 0.5)
"""Plausible median distance WRIST to MIDDLE_TIP (or extent of the marker cloud)."""

_SIZE_MARKERS: tuple[str, str] = (WRIST_MARKER, "MIDDLE_TIP")
_TYPICAL_HAND_M = 0.19
_UNIT_FACTORS: dict[str, float] = {"m": 1.0, "cm": 0.01, "mm": 0.001}
_UNIT_WORDS: dict[str, str] = {"m": "metres", "cm": "centimetres", "mm": "millimetres"}


@dataclass(frozen=True, eq=False)
class MarkerTrial:
    """One motion-capture trial of one hand.

    Attributes:
        positions_m: frames x markers x 3 positions in metres, NaN where a marker is occluded;
            stored as a read-only float64 copy (see ``copy``).
        labels: canonical upper-case marker labels, one per marker column.
        rate_hz: sampling rate.
        side: ``"right"``, ``"left"`` or None if unknown.
        source: the file the trial was read from, or None.
        subject: subject name, or None.
        markerset: the marker set the labels were read with, or None (then every point is a
            skin marker, as docs/method.md's defaults are); it says what each point is
            (:attr:`point_kinds`) and what :func:`validate_trial` requires.
    """

    positions_m: np.ndarray = field(repr=False)
    labels: tuple[str, ...]
    rate_hz: float
    side: str | None = None
    source: Path | None = None
    subject: str | None = None
    markerset: MarkerSet | None = field(default=None, repr=False)
    copy: InitVar[bool] = True

    def __post_init__(self, copy: bool) -> None:
        source = None if self.source is None else Path(self.source)
        object.__setattr__(self, "source", source)
        given = self.positions_m
        try:
            if (
                not copy
                and isinstance(given, np.ndarray)
                and type(given) is np.ndarray
                and given.dtype == np.float64
                and given.flags.c_contiguous
            ):
                positions = given  # handed over: no second copy of a long trial
            else:
                positions = np.array(given, dtype=np.float64, copy=True)
        except (TypeError, ValueError) as exc:
            raise TrialError(f"marker positions are not a numeric array ({exc})", source) from None
        if positions.ndim != 3 or positions.shape[2] != 3:
            raise TrialError(
                f"marker positions must have shape frames x markers x 3, not {positions.shape}",
                source,
            )
        if isinstance(self.labels, str):
            raise TrialError("labels must be a sequence of strings, not one string", source)
        labels = tuple(str(label).strip().upper() for label in self.labels)
        if len(labels) != positions.shape[1]:
            raise TrialError(
                f"the trial has {positions.shape[1]} marker columns but {len(labels)} labels",
                source,
            )
        if any(not label for label in labels):
            raise TrialError("a marker label is empty", source)
        seen: set[str] = set()
        duplicates = sorted({lb for lb in labels if lb in seen or seen.add(lb)})
        if duplicates:
            raise TrialError(f"marker label(s) {', '.join(duplicates)} occur twice", source)
        try:
            rate_hz = float(self.rate_hz)
        except (TypeError, ValueError):
            raise TrialError(f"the rate {self.rate_hz!r} is not a number", source) from None
        if not (math.isfinite(rate_hz) and rate_hz > 0):
            raise TrialError(f"the rate must be a positive number of Hz, not {rate_hz}", source)
        side = self.side
        if side is not None:
            side = str(side).strip().lower()
            if side not in SIDES:
                raise TrialError(f"side must be 'right', 'left' or None, not {self.side!r}", source)
        if self.markerset is not None and not isinstance(self.markerset, MarkerSet):
            raise TrialError(
                f"markerset must be a MarkerSet or None, not {type(self.markerset).__name__}",
                source,
            )
        positions.setflags(write=False)
        object.__setattr__(self, "positions_m", positions)
        object.__setattr__(self, "labels", labels)
        object.__setattr__(self, "rate_hz", rate_hz)
        object.__setattr__(self, "side", side)
        object.__setattr__(self, "subject", None if self.subject is None else str(self.subject))

    def __repr__(self) -> str:
        return (
            f"MarkerTrial({self.n_frames} frames x {self.n_markers} markers at {self.rate_hz:g} Hz,"
            f" side={self.side!r}, subject={self.subject!r}, source={self.source!r})"
        )

    @property
    def point_kinds(self) -> dict[str, str]:
        """Per label, what the point is: ``"skin"``, ``"segment"`` or ``"centre"``."""
        if self.markerset is None:
            return {label: "skin" for label in self.labels}
        return {label: self.markerset.kind(label) for label in self.labels}

    def kind(self, label: str) -> str:
        """What one point is (``"skin"``, ``"segment"`` or ``"centre"``).

        Raises:
            MissingMarkerError: the trial has no such marker.
        """
        key = self.labels[self.index(label)]
        return "skin" if self.markerset is None else self.markerset.kind(key)

    def segment(self, label: str) -> str | None:
        """The URDF link a ``"segment"`` marker sits on, else None.

        Raises:
            MissingMarkerError: the trial has no such marker.
        """
        key = self.labels[self.index(label)]
        return None if self.markerset is None else self.markerset.segment(key)

    @property
    def n_frames(self) -> int:
        """Number of frames."""
        return int(self.positions_m.shape[0])

    @property
    def n_markers(self) -> int:
        """Number of markers."""
        return int(self.positions_m.shape[1])

    @property
    def duration_s(self) -> float:
        """Time from the first to the last frame."""
        return max(self.n_frames - 1, 0) / self.rate_hz

    @property
    def times_s(self) -> np.ndarray:
        """Time of each frame, starting at 0."""
        return np.arange(self.n_frames, dtype=np.float64) / self.rate_hz

    def has(self, label: str) -> bool:
        """Whether the trial has a marker of that label (case-insensitive)."""
        return str(label).strip().upper() in self.labels

    def index(self, label: str) -> int:
        """Column of a marker (case-insensitive).

        Raises:
            MissingMarkerError: the trial has no such marker.
        """
        key = str(label).strip().upper()
        try:
            return self.labels.index(key)
        except ValueError:
            raise MissingMarkerError([key], self.labels, self.source) from None

    def _indices(self, labels: Iterable[str]) -> list[int]:
        keys = [str(label).strip().upper() for label in labels]
        missing = [k for k in keys if k not in self.labels]
        if missing:
            raise MissingMarkerError(missing, self.labels, self.source)
        return [self.labels.index(k) for k in keys]

    def marker(self, label: str) -> np.ndarray:
        """Trajectory of one marker, frames x 3 in metres (read-only).

        Raises:
            MissingMarkerError: the trial has no such marker.
        """
        return self.positions_m[:, self.index(label), :]

    def chain(self, digit: str) -> np.ndarray:
        """The wrist marker and the digit's four markers, proximal to distal: frames x 5 x 3.

        Raises:
            ValueError: ``digit`` is not one of ``anthropometry.DIGITS``.
            MissingMarkerError: one of the five markers is absent.
        """
        if digit not in DIGITS:
            raise ValueError(f"unknown digit {digit!r}; expected one of {', '.join(DIGITS)}")
        return self.positions_m[:, self._indices((WRIST_MARKER, *digit_markers(digit))), :]

    def visible(self) -> np.ndarray:
        """Frames x markers booleans: True where all three coordinates are finite."""
        return np.all(np.isfinite(self.positions_m), axis=2)

    def missing_fraction(self) -> dict[str, float]:
        """Per label, the fraction of frames in which the marker is missing (NaN)."""
        if self.n_frames == 0:
            return {label: 1.0 for label in self.labels}
        gaps = np.any(np.isnan(self.positions_m), axis=2).mean(axis=0)
        return {label: float(g) for label, g in zip(self.labels, gaps)}

    def select(self, labels: Sequence[str]) -> MarkerTrial:
        """A trial with only these markers, in this order.

        Raises:
            MissingMarkerError: one of them is absent.
        """
        idx = self._indices(labels)
        return dataclasses.replace(
            self,
            positions_m=self.positions_m[:, idx, :],
            labels=tuple(self.labels[i] for i in idx),
        )

    def slice_frames(
        self, start: int | None = None, stop: int | None = None, copy: bool = True
    ) -> MarkerTrial:
        """A trial with frames ``start:stop`` (Python slice semantics).

        ``copy=False`` shares this trial's (read-only) positions instead of copying them.
        """
        return dataclasses.replace(self, positions_m=self.positions_m[start:stop], copy=copy)

    def with_positions(self, positions_m: np.ndarray, copy: bool = True) -> MarkerTrial:
        """The same trial with other positions (same markers; the frame count may differ).

        ``copy=False`` hands the array over (see the class's ``copy``).
        """
        return dataclasses.replace(self, positions_m=positions_m, copy=copy)


def _format_length(length_m: float) -> str:
    if length_m >= 1.0:
        return f"{length_m:.3g} m"
    return f"{length_m * 1000:.3g} mm"


def _hand_size_m(trial: MarkerTrial, labels: Sequence[str] = ()) -> tuple[float, str]:
    """Median wrist-to-middle-tip distance, else median largest extent of the marker cloud.

    The cloud is made of ``labels`` (those the trial has), or of every marker if none; it is
    measured on at most 2000 evenly spaced frames.
    """
    if all(trial.has(m) for m in _SIZE_MARKERS):
        d = np.linalg.norm(trial.marker(_SIZE_MARKERS[1]) - trial.marker(_SIZE_MARKERS[0]), axis=1)
        d = d[np.isfinite(d)]
        if d.size:
            return float(np.median(d)), f"median distance {_SIZE_MARKERS[0]} to {_SIZE_MARKERS[1]}"
    present = [lb for lb in labels if trial.has(lb)]
    pos = trial.positions_m
    if present:
        pos = pos[:, [trial.index(lb) for lb in present], :]
    if len(pos) > 2000:
        pos = pos[np.linspace(0, len(pos) - 1, 2000).astype(int)]
    extents = []
    for frame in pos:
        pts = frame[np.all(np.isfinite(frame), axis=1)]
        if len(pts) >= 2:
            diff = pts[:, None, :] - pts[None, :, :]
            extents.append(float(np.sqrt((diff**2).sum(axis=2)).max()))
    if not extents:
        return math.nan, "no two markers visible together"
    return float(np.median(extents)), "median largest extent of the marker cloud"


def _units_hint(size_m: float, declared: str | None) -> str:
    lo, hi = HAND_SIZE_RANGE_M
    factor = _UNIT_FACTORS.get(declared or "m", 1.0)
    raw = size_m / factor
    candidates = [
        (abs(math.log(raw * f / _TYPICAL_HAND_M)), u)
        for u, f in _UNIT_FACTORS.items()
        if lo <= raw * f <= hi and u != (declared or "m")
    ]
    if candidates:
        unit = min(candidates)[1]
        return f"are the units {_UNIT_WORDS[unit]}? pass --units {unit}"
    return f"expected {lo * 1000:g} to {hi * 1000:g} mm; check the units and the marker labels"


MAX_COORDINATE_M = 1000.0
"""Largest coordinate a lab can have (1 km from its origin); beyond it a cell is corrupt."""


def validate_trial(
    trial: MarkerTrial,
    required: Sequence[str] | None = None,
    max_missing_fraction: float = 0.5,
    min_frames: int = 10,
    units: str | None = None,
) -> MarkerTrial:
    """Check that a trial can be fitted; return it unchanged.

    Args:
        trial: the trial.
        required: labels that must be present; None: what the trial's marker set requires
            (its ``required``; the 21 default markers without a marker set).
        max_missing_fraction: largest allowed fraction of frames in which a required marker
            is missing.
        min_frames: smallest allowed number of frames.
        units: the units the file was read in (``"m"``, ``"cm"``, ``"mm"``), only to phrase
            the hint of a UnitsError; None means metres.

    Raises:
        MissingMarkerError: required markers are absent (lists them and the trial's labels).
        TrialError: too few frames, a required marker missing in too many frames, an
            infinite coordinate or one farther than 1 km from the origin, a required marker
            that never moves (a constant or all-zero column).
        UnitsError: the hand's size is implausible (0.05 to 0.5 m), e.g. mm declared as m.
    """
    path = trial.source
    if required is None:
        required = REQUIRED_MARKERS if trial.markerset is None else trial.markerset.required
    required = tuple(str(r).strip().upper() for r in required)
    missing = [r for r in required if not trial.has(r)]
    if missing:
        raise MissingMarkerError(missing, trial.labels, path)
    if trial.n_frames < min_frames:
        raise TrialError(
            f"the trial has {trial.n_frames} frame(s) but at least {min_frames} are needed", path
        )
    inf = np.isinf(trial.positions_m).any(axis=2)
    if inf.any():
        frame, col = (int(v) for v in np.argwhere(inf)[0])
        raise TrialError(
            f"marker {trial.labels[col]} has an infinite coordinate at frame index {frame} "
            f"(0-based)",
            path,
        )
    fractions = trial.missing_fraction()
    too_sparse = sorted(
        ((fractions[r], r) for r in required if fractions[r] > max_missing_fraction),
        reverse=True,
    )
    if too_sparse:
        listed = ", ".join(f"{r} ({100 * f:.0f}%)" for f, r in too_sparse)
        raise TrialError(
            f"marker(s) {listed} missing in more than {100 * max_missing_fraction:.0f}% of the "
            f"frames",
            path,
        )
    size_m, what = _hand_size_m(trial, required)
    lo, hi = HAND_SIZE_RANGE_M
    if not math.isfinite(size_m):
        raise TrialError(f"the size of the hand cannot be measured ({what})", path)
    if not lo <= size_m <= hi:
        raise UnitsError(
            f"the hand is {_format_length(size_m)} long ({what}); {_units_hint(size_m, units)}",
            path,
        )
    with np.errstate(invalid="ignore"):
        far = (trial.positions_m > MAX_COORDINATE_M) | (trial.positions_m < -MAX_COORDINATE_M)
    if far.any():
        frame, col, axis = (int(v) for v in np.argwhere(far)[0])
        value = trial.positions_m[frame, col, axis]
        raise TrialError(
            f"marker {_quoted(trial.labels[col])} has {'XYZ'[axis]} = {value:.3g} m at frame "
            f"index {frame} (0-based), farther than {MAX_COORDINATE_M:g} m from the origin; the "
            "cell is corrupt or the units are wrong",
            path,
        )
    still = {}
    for label in required:  # a column that never moves while the others do is not a marker
        track = trial.marker(label)
        track = track[np.all(np.isfinite(track), axis=1)]
        if len(track) >= min_frames:
            # the first position copied: a view would keep every marker's track alive
            still[label] = (not np.ptp(track, axis=0).any(), track[0].copy(), len(track))
    if not all(s for s, _, _ in still.values()):
        for label, (constant, first, n_seen) in still.items():
            if not constant:
                continue
            where = ", ".join(f"{v:.6g}" for v in first)
            raise TrialError(
                f"marker {_quoted(label)} stays at exactly ({where}) m in all its {n_seen} "
                "frames while the others move: a constant column, not a tracked marker",
                path,
            )
    return trial
