"""Outlier frames of a marker trial: positions no hand can take, found per marker and dropped.

Three tests, each one a hand cannot fail:

- a length no hand has: the distance between two markers that sit on one rigid stretch of the
  hand (consecutive markers of a digit, the wrist marker and a digit's base, neighbouring MCPs)
  departs from its median over the trial by more than :attr:`OutlierLimits.length_m` plus
  :attr:`OutlierLimits.length_fraction` of that median. The marker to blame is the one whose
  every such distance is off (a marker at the end of a chain when its partner is fine);
- a spike: up to 3 frames away from the marker's running median over 7 frames (which follows
  any smooth motion) by more than a hand accelerates;
- a place no hand reaches: farther than :attr:`OutlierLimits.reach_m` from the median of the
  hand's markers in that frame.

Dropped positions become NaN (a gap), which the fit, the posture estimate and the evaluation
already handle. Frames are reported 1-based, as the trial files number them.
"""

from __future__ import annotations

import dataclasses
import functools
import itertools
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from ..names import DIGITS, FINGERS, REQUIRED_MARKERS, WRIST_MARKER, digit_markers
from .markers import MarkerTrial

_WINDOW = 7  # frames of the running median
_MOVED_M = 0.005  # a departure from the running median this small is noise


@dataclass(frozen=True)
class OutlierLimits:
    """What no hand does (metres, seconds).

    Attributes:
        length_m: a rigid marker distance departing from its median by more than this (plus
            ``length_fraction`` of the median) is no hand's.
        length_fraction: see ``length_m``.
        spike_m: a departure from the marker's running median (7 frames) larger than this
            (or than ``accel_m_s2 * (2 dt)**2 / 2``) is no hand's.
        accel_m_s2: acceleration no hand marker keeps up over 2 frames.
        reach_m: distance from the hand's median marker no marker of the hand reaches.
        absurd_sd_m: a fitted link whose length SD over the frames exceeds this is absurd.
    """

    length_m: float = 0.012
    length_fraction: float = 0.35
    spike_m: float = 0.015
    accel_m_s2: float = 40.0
    reach_m: float = 0.35
    absurd_sd_m: float = 0.008

    def __post_init__(self) -> None:
        for name in ("length_m", "spike_m", "accel_m_s2", "reach_m", "absurd_sd_m"):
            if not getattr(self, name) > 0:
                raise ValueError(f"OutlierLimits.{name} must be positive")


def rigid_pairs() -> tuple[tuple[str, str], ...]:
    """The marker pairs whose distance a hand keeps nearly constant."""
    pairs = []
    for d in DIGITS:
        chain = (WRIST_MARKER, *digit_markers(d))
        pairs += list(itertools.pairwise(chain))
    mcps = [digit_markers(f)[0] for f in FINGERS]
    pairs += list(itertools.pairwise(mcps))
    return tuple(pairs)


@dataclass(frozen=True)
class OutlierReport:
    """The outlier frames of one trial.

    Attributes:
        source: the trial's file (or a name), for messages.
        frames: per marker label, the 0-based frame indices dropped.
        n_frames: frames in the trial.
    """

    source: str
    frames: dict[str, tuple[int, ...]] = field(default_factory=dict)
    n_frames: int = 0

    @property
    def count(self) -> int:
        """Dropped positions (marker-frames) in total."""
        return sum(len(v) for v in self.frames.values())

    def warnings(self) -> tuple[str, ...]:
        """One line per marker with outliers: count and (1-based) frames."""
        out = []
        for label, frames in self.frames.items():
            shown = ", ".join(str(i + 1) for i in frames[:10])
            shown += " ..." if len(frames) > 10 else ""
            out.append(
                f"{self.source}: marker {label}: {len(frames)} outlier frame(s) dropped "
                f"(frame {shown})"
            )
        return tuple(out)


CHUNK_FRAMES = 2048
"""Frames per block of the outlier tests (with a halo of 3 frames for the running median, so
every frame's numbers are those of one pass over the whole trial; bounds their memory)."""


def _pair_distances(x: np.ndarray, pairs: list[tuple[int, int]]) -> np.ndarray:
    """(P, T) distances of the marker pairs in each frame of x (T, M, 3)."""
    out = np.empty((len(pairs), x.shape[0]))
    for p, (a, b) in enumerate(pairs):
        out[p] = np.linalg.norm(x[:, a] - x[:, b], axis=1)
    return out


def _bad_lengths(
    x: np.ndarray,
    dist: np.ndarray,
    medians: dict[tuple[int, int], tuple[int, float]],
    limits: OutlierLimits,
    dep: np.ndarray,
) -> np.ndarray:
    """(T, M) True where a marker's rigid distances are off.

    Args:
        x: (T, M, 3) positions, NaN gaps.
        dist: (P, T) the pair distances of :func:`_pair_distances`.
        medians: per usable pair ``(a, b)`` its row in ``dist`` and its median over the whole
            trial (pairs with fewer than 3 distances are not usable).
        dep: (T, M) the departures of :func:`_departures`.
    """
    n_frames, n_markers = x.shape[:2]
    bad_pair = {}
    for (a, b), (row, med) in medians.items():
        limit = limits.length_m + limits.length_fraction * med
        with np.errstate(invalid="ignore"):
            bad_pair[(a, b)] = np.abs(dist[row] - med) > limit
    n_pairs = np.zeros((n_frames, n_markers), int)
    n_bad = np.zeros((n_frames, n_markers), int)
    for (a, b), bad in bad_pair.items():
        valid = np.isfinite(x[:, a, 0]) & np.isfinite(x[:, b, 0])
        for m in (a, b):
            n_pairs[:, m] += valid
            n_bad[:, m] += bad
    flagged = (n_pairs >= 2) & (n_bad == n_pairs)
    for (a, b), bad in bad_pair.items():  # a bad pair neither end explains: blame the end
        left = bad & ~flagged[:, a] & ~flagged[:, b]  # that left its path, else a chain end
        for m, other in ((a, b), (b, a)):
            moved = dep[:, m] > np.maximum(2.0 * dep[:, other], _MOVED_M)
            still = dep[:, other] <= np.maximum(2.0 * dep[:, m], _MOVED_M)
            end = (n_pairs[:, m] == 1) & (n_bad[:, other] < n_pairs[:, other]) & still
            flagged[:, m] |= left & (moved | end)
    return flagged


def _departures(
    x: np.ndarray, start: int = 0, stop: int | None = None, n_trial: int | None = None
) -> np.ndarray:
    """(stop - start, M) distance of each position of frames ``start:stop`` of x (T, M, 3)
    from its marker's running median over 7 frames; zeros for a trial (``n_trial`` frames,
    default T) shorter than that.

    The median follows any smooth motion and ignores runs of up to 3 wild frames. Only the
    frames ``start - 3`` to ``stop + 3`` of x are read, those beyond its ends taken as its
    first and last frame: x is the whole trial, or a block of it that holds this 3-frame
    halo wherever the trial goes on (then every number is that of the whole trial).
    """
    n = x.shape[0]
    stop = n if stop is None else stop
    half = _WINDOW // 2
    if (n if n_trial is None else n_trial) < _WINDOW:
        return np.zeros((stop - start, x.shape[1]))
    rows = np.clip(np.arange(start - half, stop + half), 0, n - 1)  # edge frames repeated
    windows = np.sort(np.lib.stride_tricks.sliding_window_view(x[rows], _WINDOW, axis=0))
    median = _sorted_nanmedian(windows)  # (t, M, 3)
    with np.errstate(invalid="ignore"):
        return np.nan_to_num(np.linalg.norm(x[start:stop] - median, axis=-1), nan=0.0)


def _sorted_nanmedian(windows: np.ndarray) -> np.ndarray:
    """``np.nanmedian(windows, axis=-1)`` of windows sorted along their last axis (NaNs last),
    without its copies: the middle value, or the mean of the two middle values; NaN for a
    window of gaps only."""
    count = np.sum(~np.isnan(windows), axis=-1, keepdims=True)
    low = np.take_along_axis(windows, np.maximum((count - 1) // 2, 0), axis=-1)[..., 0]
    high = np.take_along_axis(windows, np.maximum(count // 2, 0), axis=-1)[..., 0]
    median = np.where(low == high, low, (low + high) / 2.0)
    median[count[..., 0] == 0] = np.nan
    return median


def _spikes(dep: np.ndarray, rate_hz: float, limits: OutlierLimits) -> np.ndarray:
    """(T, M) True where a marker leaves its smooth path by more than a hand can."""
    limit = max(limits.spike_m, 0.5 * limits.accel_m_s2 * (2.0 / rate_hz) ** 2)
    return dep > limit


def _far(x: np.ndarray, hand: list[int], limits: OutlierLimits) -> np.ndarray:
    out = np.zeros(x.shape[:2], bool)
    if not hand:
        return out
    with np.errstate(invalid="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN frames
        centre = np.nanmedian(x[:, hand], axis=1)  # (T, 3)
        out[:, hand] = np.linalg.norm(x[:, hand] - centre[:, None], axis=-1) > limits.reach_m
    return out


def _finite(x: np.ndarray) -> np.ndarray:
    """A float copy of positions with every partly non-finite position NaN."""
    x = np.asarray(x, float)
    with np.errstate(invalid="ignore", over="ignore"):
        return np.where(np.isfinite(x).all(axis=-1, keepdims=True), x, np.nan)


def find_outliers(
    trial: MarkerTrial,
    limits: OutlierLimits | None = None,
    name: str | None = None,
    chunk_frames: int = CHUNK_FRAMES,
) -> OutlierReport:
    """The outlier frames of every marker of a trial (see the module's docstring).

    The trial is read in blocks of ``chunk_frames`` frames (the result does not depend on it;
    only the memory does).
    """
    limits = limits or OutlierLimits()
    pos = trial.positions_m
    n_frames = pos.shape[0]
    step = max(int(chunk_frames), _WINDOW)
    blocks = [(a, min(a + step, n_frames)) for a in range(0, n_frames, step)]
    index = {label: i for i, label in enumerate(trial.labels)}
    hand = [index[m] for m in REQUIRED_MARKERS if m in index]
    pairs = [(index[a], index[b]) for a, b in rigid_pairs() if a in index and b in index]
    # first pass: places no hand reaches, and the rigid distances of the rest (whole trial)
    far = np.zeros(pos.shape[:2], bool)
    dist = np.empty((len(pairs), n_frames))
    for a, b in blocks:
        x = _finite(pos[a:b])
        far[a:b] = _far(x, hand, limits)
        dist[:, a:b] = _pair_distances(np.where(far[a:b, :, None], np.nan, x), pairs)
    medians = {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        for row, pair in enumerate(pairs):
            if np.isfinite(dist[row]).sum() >= 3:
                medians[pair] = (row, float(np.nanmedian(dist[row])))
    # second pass: spikes and lengths, per block with the running median's halo
    half = _WINDOW // 2
    bad = np.zeros(pos.shape[:2], bool)
    for a, b in blocks:
        lo, hi = max(0, a - half), min(n_frames, b + half)
        # wild values would spoil the other tests
        x_far = np.where(far[lo:hi, :, None], np.nan, _finite(pos[lo:hi]))
        dep = _departures(x_far, a - lo, b - lo, n_frames)
        core = x_far[a - lo : b - lo]
        bad[a:b] = (
            far[a:b]
            | _bad_lengths(core, dist[:, a:b], medians, limits, dep)
            | _spikes(dep, trial.rate_hz, limits)
        )
    frames = {
        label: tuple(int(i) for i in np.flatnonzero(bad[:, k]))
        for k, label in enumerate(trial.labels)
        if bad[:, k].any()
    }
    source = name or (str(trial.source) if trial.source is not None else "the trial")
    return OutlierReport(source, frames, n_frames)


def drop_outliers(
    trial: MarkerTrial | Sequence[MarkerTrial], limits: OutlierLimits | None = None
) -> tuple[MarkerTrial | list[MarkerTrial], tuple[str, ...]]:
    """The trial(s) with outlier positions set to NaN, and one warning line per marker.

    Args:
        trial: one trial, or several (each checked on its own).
        limits: what no hand does.

    Returns:
        The cleaned trial (a list for a list) and the warnings.
    """
    if not isinstance(trial, MarkerTrial):
        pairs = [drop_outliers(t, limits) for t in trial]
        return [t for t, _ in pairs], tuple(w for _, ws in pairs for w in ws)
    report = find_outliers(trial, limits)
    if not report.frames:
        return trial, ()
    x = np.array(trial.positions_m, float)  # the one copy: the caller keeps the original
    for label, frames in report.frames.items():
        x[list(frames), trial.labels.index(label)] = np.nan
    return trial.with_positions(x, copy=False), report.warnings()


def absurd_links(
    fit, trials: Sequence[MarkerTrial], limits: OutlierLimits | None = None
) -> tuple[str, ...]:
    """Warnings for fitted links whose length SD over the frames is absurd for a hand.

    Each names the frames (1-based, per trial) where the link's two markers are farthest
    from their usual distance.

    Args:
        fit: a :class:`handmodel.estimate.fit.FitResult`.
        trials: the trials it was fitted on.
    """
    limits = limits or OutlierLimits()
    out = []
    for d, digit in fit.digits.items():
        chain = (WRIST_MARKER, *digit_markers(d))
        for k, link in enumerate(digit.links):
            if not link.sd_m > limits.absurd_sd_m:
                continue
            where = []
            for t in trials:
                if not (t.has(chain[k]) and t.has(chain[k + 1])):
                    continue
                dist = np.linalg.norm(t.marker(chain[k + 1]) - t.marker(chain[k]), axis=1)
                if np.isfinite(dist).sum() < 3:
                    continue
                dev = np.abs(dist - np.nanmedian(dist))
                mad = float(np.nanmedian(dev))
                with np.errstate(invalid="ignore"):
                    odd = np.flatnonzero(dev > max(6 * 1.4826 * mad, 0.003))
                if odd.size:
                    odd = odd[np.argsort(-dev[odd], kind="stable")][:5]
                    name = t.source.name if t.source is not None else "the trial"
                    where.append(f"{name} frame " + ", ".join(str(i + 1) for i in sorted(odd)))
            out.append(
                f"{d} {link.name}: its length varies by {link.sd_m * 1e3:.1f} mm (SD) over "
                f"the frames, more than a hand's {limits.absurd_sd_m * 1e3:.0f} mm; look at "
                + ("; ".join(where) if where else "the trial's markers")
            )
    return tuple(out)


UNSTEADY_RATIO = 3.0
"""A phalanx whose length SD over the frames is this many times the median of the hand's
phalanges (and above :data:`UNSTEADY_SD_M`) moves as no bone does: a marker slipped or was
knocked and stayed (on both simulators the clean ratio stays below 2.3, a 10 mm slip of one
tip marker gives 4 to 5)."""
UNSTEADY_SD_M = 0.0012


def unsteady_links(fit, limits: OutlierLimits | None = None) -> tuple[str, ...]:
    """Warnings for phalanges of a marker fit whose length varies far more than the hand's
    others (below the absurd limit of :func:`absurd_links`, which names its frames)."""
    limits = limits or OutlierLimits()
    if fit.method not in ("esm", "refined"):
        return ()
    sds = {(d, lk.name): lk.sd_m for d, dfit in fit.digits.items() for lk in dfit.links[1:]}
    if not sds:
        return ()
    typical = float(np.median(list(sds.values())))
    out = []
    for (d, name), sd in sds.items():
        if UNSTEADY_SD_M < sd <= limits.absurd_sd_m and sd > UNSTEADY_RATIO * typical:
            out.append(
                f"{d} {name}: its length varies by {sd * 1e3:.1f} mm (SD) over the frames, "
                f"{sd / typical:.1f} x the hand's other phalanges ({typical * 1e3:.1f} mm): a "
                f"marker of the {d} that slipped or was knocked? its length is then wrong"
            )
    return tuple(out)


def screened_fit(fit_trial):
    """Decorate ``fit_trial``: outliers dropped first, reported with absurd links in warnings."""

    @functools.wraps(fit_trial)
    def wrapper(trial, *args, **kwargs):
        trials = [trial] if isinstance(trial, MarkerTrial) else list(trial)
        cleaned, warns = drop_outliers(trials)
        result = fit_trial(cleaned if not isinstance(trial, MarkerTrial) else cleaned[0],
                           *args, **kwargs)  # fmt: skip

        def amend(res):
            extra = warns + absurd_links(res, cleaned) + unsteady_links(res)
            return dataclasses.replace(res, warnings=tuple(extra) + tuple(res.warnings))

        esm = None if result.esm is None else amend(result.esm)
        return dataclasses.replace(amend(result), esm=esm)

    return wrapper


class OutlierWarning(UserWarning):
    """Outlier positions were dropped from a trial."""


def screened_evaluation(evaluate):
    """Decorate ``evaluate``: outliers dropped first, each marker's reported as a warning."""

    @functools.wraps(evaluate)
    def wrapper(trial, *args, **kwargs):
        cleaned, warns = drop_outliers(trial)
        for w in warns:
            warnings.warn(w, OutlierWarning, stacklevel=2)
        return evaluate(cleaned, *args, **kwargs)

    return wrapper
