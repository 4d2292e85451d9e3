"""Keypoint fit: a hand from joint-centre points (markerless keypoints), no skin model.

Markerless pipelines (MediaPipe, OpenPose, caliscope, Pose2Sim, ...) give the joint centres
themselves: WRIST, per finger MCP, PIP, DIP and TIP, the thumb's CMC, MCP, IP and TIP. There
are no marker depths to fit, but far more noise and outlier frames than with markers, so:

* every link's length is a Huber M-estimate of its distance over the frames (iteratively
  reweighted mean, scale from the median absolute deviation): frames that agree get full
  weight, outlier frames are down-weighted; the upward bias that point noise gives a
  distance is removed (:func:`robust_lengths`);
* a digit's frame is dropped when one of its points is missing or one of its links is
  implausible (outside :data:`PLAUSIBLE_RATIO` of that link's median over the trial);
* the segment geometry comes from the same points: the palm frame per frame from WRIST and
  the index, middle and little MCP points; each base joint's direction in that frame is the
  Huber mean of its coordinates, scaled to the link's length; the thumb's base orientation
  (rest roll, pitch, yaw) is the mean orientation of its metacarpal frame, so q = 0 of the
  thumb is the trial's mean thumb posture.

Marker depths and the wrist depth are zero: the points are the centres.
"""

from __future__ import annotations

import functools
import math
import time
import warnings

import numpy as np

from ..errors import FitError
from ..hand.digit import DigitParameters, size_from_digits
from ..hand.landmarks import flexion_axis, palm_frame, thumb_axis_reference, to_frame, unit
from ..hand.parameters import HandParameters
from ..names import DIGITS, WRIST_MARKER
from ..trials.markers import MarkerTrial
from .result import LINK_NAMES, DigitFit, FitResult, LinkDiagnostics, resolve_side_and_subject

METHOD = "keypoints"
HUBER_K = 1.345
"""Huber tuning constant (95 % efficiency under Gaussian noise)."""
PLAUSIBLE_RATIO = (0.35, 2.5)
"""A link's distance in a frame, relative to its median over the trial, outside which the
digit's points in that frame are taken as a detection failure and the frame is dropped."""
MIN_FRAMES = 10
_SCALE_FLOOR_M = 1e-9
_MAD_TO_SD = 1.4826


def huber_location(
    x: np.ndarray, k: float = HUBER_K, iterations: int = 30
) -> tuple[np.ndarray, np.ndarray]:
    """Huber M-estimate of location along axis -2 (frames), NaN entries ignored.

    Args:
        x: (..., T, L) samples; NaN where a frame is missing.
        k: tuning constant in units of the robust scale.
        iterations: reweighting steps (converges in far fewer on typical data).

    Returns:
        location (..., L) and robust scale (..., L) (1.4826 x median absolute deviation).
        Both are NaN for a column without samples.
    """
    x = np.asarray(x, dtype=float)
    ok = np.isfinite(x)
    with warnings.catch_warnings():  # all-NaN columns are handled below
        warnings.simplefilter("ignore", RuntimeWarning)
        med = np.nanmedian(x, axis=-2)
        scale = _MAD_TO_SD * np.nanmedian(np.abs(x - med[..., None, :]), axis=-2)
    scale = np.maximum(np.nan_to_num(scale), _SCALE_FLOOR_M)
    xz = np.where(ok, x, 0.0)
    loc = np.nan_to_num(med)
    for _ in range(iterations):
        r = np.abs(xz - loc[..., None, :]) / scale[..., None, :]
        w = np.where(ok, np.minimum(1.0, k / np.maximum(r, 1e-12)), 0.0)
        sw = w.sum(axis=-2)
        new = (w * xz).sum(axis=-2) / np.where(sw > 0, sw, 1.0)
        done = np.allclose(new, loc, rtol=0.0, atol=1e-12)
        loc = new
        if done:
            break
    none = ok.sum(axis=-2) == 0
    return np.where(none, np.nan, loc), np.where(none, np.nan, scale)


def keypoint_distances(trial: MarkerTrial) -> tuple[np.ndarray, np.ndarray]:
    """Per frame, digit and link the distance between consecutive joint-centre points.

    Returns:
        distances (T, 5, 4) in metres (wrist to base joint, then the three segments), NaN
        where the digit's frame is dropped (a point missing or a link implausible), and the
        (T, 5) mask of kept frames.
    """
    dist = np.stack(
        [np.linalg.norm(np.diff(trial.chain(d), axis=1), axis=-1) for d in DIGITS], axis=1
    )  # (T, 5, 4)
    ok = np.isfinite(dist).all(axis=-1)
    if ok.any():
        with warnings.catch_warnings():  # a digit never complete: all NaN, dropped below
            warnings.simplefilter("ignore", RuntimeWarning)
            med = np.nanmedian(np.where(ok[..., None], dist, np.nan), axis=0)  # (5, 4)
        ratio = dist / med[None]
        lo, hi = PLAUSIBLE_RATIO
        ok &= ((ratio >= lo) & (ratio <= hi)).all(axis=-1)
    return np.where(ok[..., None], dist, np.nan), ok


def digit_straightness(trial: MarkerTrial) -> np.ndarray:
    """Per frame and digit, the base-to-tip chord over the sum of the digit's three bones.

    Returns:
        (T, 5) ratios, 1 for a straight digit, NaN where a point is missing.
    """
    out = []
    for d in DIGITS:
        c = trial.chain(d)[:, 1:]
        bones = np.linalg.norm(np.diff(c, axis=1), axis=-1).sum(axis=1)
        out.append(np.linalg.norm(c[:, -1] - c[:, 0], axis=-1) / bones)
    return np.stack(out, axis=1)


@functools.lru_cache(maxsize=1)
def _noise_bias_table() -> tuple[np.ndarray, np.ndarray]:
    """Relative bias of the estimator (plausibility check + Huber mean) of a distance whose
    end points carry isotropic Gaussian noise, against noise SD / length (a fixed-seed
    Monte Carlo table: the estimator is scale-equivariant, so the ratio is all it depends on).
    """
    ratios = np.linspace(0.0, 0.6, 61)
    z = np.random.default_rng(0).normal(size=(20000, 3))
    d = np.linalg.norm(np.array([1.0, 0.0, 0.0]) + ratios[:, None, None] * z, axis=-1).T
    lo, hi = PLAUSIBLE_RATIO
    med = np.median(d, axis=0)
    d = np.where((d >= lo * med) & (d <= hi * med), d, np.nan)
    loc, _ = huber_location(d)
    return ratios, loc - 1.0


def frame_steps(distances: np.ndarray) -> np.ndarray:
    """Change of every distance from the previous frame (..., T, 5, 4); NaN at the first."""
    d = np.asarray(distances, dtype=float)
    first = np.full_like(d[..., :1, :, :], np.nan)
    return np.concatenate([first, np.diff(d, axis=-3)], axis=-3)


def robust_lengths(
    distances: np.ndarray, steps: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Every link's length from its distances over frames: (..., T, 5, 4) -> (..., 5, 4).

    The Huber mean of the distances, less the upward bias that point noise gives a distance
    (noise across the link lengthens it on average; :func:`_noise_bias_table`). The noise is
    taken from the frame-to-frame differences of the distance (robustly), so that slow, real
    changes of the measured distance do not count as noise.

    Args:
        distances: (..., T, 5, 4) distances, NaN where dropped.
        steps: their :func:`frame_steps` (default: from ``distances``; a bootstrap passes the
            steps of the frames it drew, so that the noise estimate varies with the draw).

    Returns:
        lengths (..., 5, 4) and the robust scale (SD) of each link's distance over frames.
    """
    d = np.asarray(distances, dtype=float)
    flat = d.reshape(*d.shape[:-2], 20)
    loc, scale = huber_location(flat)
    steps = frame_steps(d) if steps is None else np.asarray(steps, dtype=float)
    step = steps.reshape(*steps.shape[:-2], 20)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        med = np.nanmedian(step, axis=-2, keepdims=True)
        white = _MAD_TO_SD * np.nanmedian(np.abs(step - med), axis=-2) / math.sqrt(2.0)
    white = np.nan_to_num(white)
    ratios, bias = _noise_bias_table()
    length = loc
    for _ in range(6):  # loc = length * (1 + bias(white / length))
        length = loc / (1.0 + np.interp(white / length, ratios, bias))
    return length.reshape(*loc.shape[:-1], 5, 4), scale.reshape(*scale.shape[:-1], 5, 4)


def _mean_rotation(rotations: np.ndarray) -> np.ndarray:
    """The rotation nearest (Frobenius) to the mean of (N, 3, 3) rotations."""
    u, _, vt = np.linalg.svd(rotations.mean(axis=0))
    d = np.sign(np.linalg.det(u @ vt))
    return u @ np.diag([1.0, 1.0, d]) @ vt


def _rpy(r: np.ndarray) -> tuple[float, float, float]:
    """URDF roll, pitch, yaw of a rotation ``Rz(yaw) Ry(pitch) Rx(roll)``."""
    pitch = -math.asin(float(np.clip(r[2, 0], -1.0, 1.0)))
    roll = math.atan2(float(r[2, 1]), float(r[2, 2]))
    yaw = math.atan2(float(r[1, 0]), float(r[0, 0]))
    return roll, pitch, yaw


def _palm(trial: MarkerTrial, side_sign: int, kept: np.ndarray):
    """Palm frame per frame from the WRIST and MCP points (NaN where a point is missing)."""
    wrist = trial.marker(WRIST_MARKER)
    mcp = {f: trial.marker(f"{f.upper()}_MCP") for f in ("index", "middle", "little")}
    rot, origin = palm_frame(wrist, mcp["index"], mcp["middle"], mcp["little"], side_sign)
    palm_ok = kept[:, [1, 2, 4]].all(axis=1) & np.isfinite(rot).all(axis=(1, 2))
    return rot, origin, palm_ok


def _thumb_rest_rpy(trial, rot, origin, ok, side_sign) -> tuple[float, float, float]:
    """Mean orientation of the thumb's metacarpal frame in the palm frame, as rest rpy."""
    chain = to_frame(trial.chain("thumb")[:, 1:], rot, origin)[ok]  # (N, 4, 3) in the palm
    x = unit(chain[:, 1] - chain[:, 0])
    ref = np.broadcast_to(thumb_axis_reference(side_sign), x.shape)
    y = flexion_axis("thumb", chain, np.broadcast_to([0.0, 0.0, 1.0], x.shape), ref)
    y = unit(y - np.sum(y * x, axis=-1, keepdims=True) * x)
    z = np.cross(x, y)
    return _rpy(_mean_rotation(np.stack([x, y, z], axis=-1)))


def fit_keypoints(
    trial: MarkerTrial, subject: str | None = None, side: str | None = None
) -> FitResult:
    """A hand from joint-centre points (see the module docstring).

    Args:
        trial: joint-centre points with the default labels (any lab frame, metres).
        subject: subject id (default: the trial's, else "subject").
        side: "right" or "left" (default: the trial's, else inferred from the points).

    Returns:
        A FitResult with method "keypoints" (marker depths 0, no ESM comparison).

    Raises:
        FitError: a digit or the palm has fewer than :data:`MIN_FRAMES` plausible frames.
    """
    t0 = time.perf_counter()
    side, subject, warns = resolve_side_and_subject(trial, side, subject, "points")
    s = 1 if side == "right" else -1
    dist, kept = keypoint_distances(trial)
    source = f"{trial.source}: " if trial.source else ""
    for k, d in enumerate(DIGITS):
        if kept[:, k].sum() < MIN_FRAMES:
            raise FitError(
                f"{source}the {d} has only {int(kept[:, k].sum())} frames with all its points "
                f"present and plausible; at least {MIN_FRAMES} are needed"
            )
    lengths, scales = robust_lengths(dist)
    rot, origin, palm_ok = _palm(trial, s, kept)
    if palm_ok.sum() < MIN_FRAMES:
        raise FitError(f"{source}only {int(palm_ok.sum())} frames show the whole palm")
    digits, fits = {}, {}
    for k, d in enumerate(DIGITS):
        base = to_frame(trial.chain(d)[:, 1], rot, origin)[palm_ok & kept[:, k]]
        direction, _ = huber_location(base)
        direction = unit(direction) if d != "middle" else np.array([1.0, 0.0, 0.0])
        base_in_palm = direction * lengths[k, 0]
        rest = (0.0, 0.0, 0.0)
        if d == "thumb":
            rest = _thumb_rest_rpy(trial, rot, origin, palm_ok & kept[:, 0], s)
        digits[d] = DigitParameters(
            tuple(float(v) for v in base_in_palm),
            tuple(float(v) for v in lengths[k, 1:]),
            (0.0, 0.0, 0.0),
            rest,
            name=d,
            links_estimated_by=("keypoints",) * 4,
        )
        n = int(kept[:, k].sum())
        links = tuple(
            LinkDiagnostics(name, float(lengths[k, i]), float(scales[k, i]), n)
            for i, name in enumerate(LINK_NAMES[d])
        )
        dropped = trial.n_frames - n
        if dropped > 0.2 * trial.n_frames:
            warns.append(
                f"the {d}: {dropped} of {trial.n_frames} frames dropped (points missing or "
                "implausible)"
            )
        fits[d] = DigitFit(
            digit=d,
            depths_m=(0.0, 0.0, 0.0),
            x=np.zeros(3),
            cost_m2=float(np.nansum((dist[:, k] - lengths[k]) ** 2)),
            n_frames=n,
            evaluations=0,
            bend_range_rad=math.nan,
            links=links,
        )
    hl, hb = size_from_digits(digits)
    params = HandParameters(
        subject=subject,
        side=side,
        hand_length_m=hl,
        hand_breadth_m=hb,
        wrist_depth_m=0.0,
        source=f"fit:{METHOD}",
        **digits,
    )
    return FitResult(params, METHOD, fits, tuple(warns), time.perf_counter() - t0)
