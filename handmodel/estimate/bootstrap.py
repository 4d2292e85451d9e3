"""Intervals on every fitted length: a circular block bootstrap over the frames of a trial.

Neighbouring frames are strongly correlated (a hand moves smoothly; keypoint errors persist
for several frames), so resampling single frames would treat them as independent and give
intervals that are too narrow. Instead blocks of consecutive frames (about a second,
:data:`BLOCK_S`) are drawn with replacement until a replicate has as many frames as the trial
(the circular block bootstrap of Politis and Romano: blocks may wrap from the last frame
to the first, so that every frame is drawn equally often); the 95 % interval of a length is
its estimate -/+ a Student quantile times the SD of its replicates (:func:`interval`).
Several trials put together are resampled each within itself (:func:`draw_blocks`), so every
replicate holds each trial's frames as the fit does.

* Keypoint fit: each replicate re-runs the whole estimator (a Huber mean per link), exact.
* Marker fit (refined or ESM): :func:`marker_replicates` starts each replicate from the full
  solution and runs the local least-squares stage of each digit on the resampled frames
  (~0.1 s a replicate). The fit's intervals use a linearised step instead, with every other
  source of uncertainty (:mod:`handmodel.estimate.uncertainty`);
  ``benchmarks/bench_linearisation.py`` compares the two.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..hand.landmarks import palm_frame, to_frame
from ..names import DIGITS, WRIST_MARKER
from ..trials.markers import MarkerTrial
from . import markerfit as F
from .keypointfit import frame_steps, keypoint_distances, robust_lengths

BLOCK_S = 1.0
"""Block length of the bootstrap (seconds of frames)."""
LEVEL = 0.95


def block_rows(
    n_frames: int, rate_hz: float, replicates: int, seed: int, block_s: float = BLOCK_S
) -> np.ndarray:
    """Frame indices (replicates, n_frames) of a circular block bootstrap.

    Args:
        n_frames: frames of the trial.
        rate_hz: its frame rate (sets the block length).
        replicates: number of replicates.
        seed: seed of the draw.
        block_s: block length in seconds (at least one frame, at most the trial).
    """
    starts, b = block_starts(n_frames, rate_hz, replicates, seed, block_s)
    return rows_from_starts(starts, b, n_frames)


def block_starts(
    n_frames: int, rate_hz: float, replicates: int, seed: int, block_s: float = BLOCK_S
) -> tuple[np.ndarray, int]:
    """The draw of :func:`block_rows` before it is expanded into frames: the first frame of
    every block (replicates, blocks) and the block length in frames. A long trial's
    replicates then need not all be held as frame indices at once (:func:`rows_from_starts`
    on a slice of the replicates gives their rows)."""
    b = int(min(max(1, round(block_s * rate_hz)), n_frames))
    n_blocks = math.ceil(n_frames / b)
    rng = np.random.default_rng(seed)
    return rng.integers(0, n_frames, size=(replicates, n_blocks)), b


def rows_from_starts(starts: np.ndarray, block: int, n_frames: int) -> np.ndarray:
    """Frame indices (replicates, n_frames) of the blocks starting at ``starts``."""
    rows = (starts[..., None] + np.arange(block)).reshape(starts.shape[0], -1) % n_frames
    return rows[:, :n_frames]


@dataclass(frozen=True, eq=False)
class BlockDraw:
    """A circular block bootstrap drawn within each trial of a recording put together.

    Each replicate holds every trial's frames exactly as often as the trial has frames,
    drawn in blocks that wrap inside the trial (one draw over all trials let a replicate hold
    a short calibration's blocks several times or not at all, and what only it identifies
    then swung with the draw, not with the data's noise). Built by :func:`draw_blocks`.

    Attributes:
        sizes: frames of each trial, consecutive.
        block_frames: block length of each trial's draw (frames).
        starts: per trial, the first frame (within the trial) of each block,
            (replicates, blocks).
    """

    sizes: tuple[int, ...]
    block_frames: tuple[int, ...]
    starts: tuple[np.ndarray, ...]

    def __post_init__(self) -> None:
        if not (len(self.sizes) == len(self.block_frames) == len(self.starts) >= 1):
            raise ValueError("a block draw needs one block length and draw per trial")
        if len({s.shape[0] for s in self.starts}) != 1:
            raise ValueError("every trial's draw needs the same number of replicates")

    @property
    def n_frames(self) -> int:
        """Frames of the trials put together."""
        return sum(self.sizes)

    @property
    def replicates(self) -> int:
        """Number of replicates."""
        return int(self.starts[0].shape[0])

    def rows(self, lo: int = 0, hi: int | None = None) -> np.ndarray:
        """Frame indices (replicates ``lo:hi``, n_frames) into the trials put together."""
        offsets = np.cumsum([0, *self.sizes[:-1]])
        return np.concatenate(
            [a + rows_from_starts(s[lo:hi], b, n)
             for a, n, b, s in zip(offsets, self.sizes, self.block_frames, self.starts)],
            axis=1,
        )  # fmt: skip

    def counts(self, lo: int = 0, hi: int | None = None) -> np.ndarray:
        """How often each frame is drawn (replicates ``lo:hi``, n_frames), as floats."""
        return frame_counts(self.rows(lo, hi), self.n_frames)


def frame_counts(rows: np.ndarray, n_frames: int) -> np.ndarray:
    """How often each of ``n_frames`` frames appears in each row of ``rows`` (R, m) of frame
    indices: (R, n_frames) floats, one ``bincount`` over all rows."""
    r = rows.shape[0]
    flat = (np.arange(r)[:, None] * n_frames + rows).ravel()
    return np.bincount(flat, minlength=r * n_frames).reshape(r, n_frames).astype(float)


def draw_blocks(
    sizes, rate_hz: float, replicates: int, seed: int, block_s: float = BLOCK_S
) -> BlockDraw:
    """The circular block bootstrap within each trial (:class:`BlockDraw`).

    Args:
        sizes: frames of each trial put together, in order (trials without frames are
            left out).
        rate_hz: the frame rate (sets the block length).
        replicates: number of replicates.
        seed: seed of the draw. One trial: exactly :func:`block_rows` with this seed; trial
            ``i`` of several: its own seed spawned from ``(seed, i)``.
        block_s: block length in seconds (at least one frame, at most the trial).
    """
    sizes = tuple(int(v) for v in sizes if int(v) > 0)
    if not sizes:
        raise ValueError("a block bootstrap needs at least one frame")
    if len(sizes) == 1:
        seeds = [seed]
    else:
        spawned = np.random.SeedSequence(seed).spawn(len(sizes))
        seeds = [int(ss.generate_state(1)[0]) for ss in spawned]
    drawn = [block_starts(n, rate_hz, replicates, sd, block_s) for n, sd in zip(sizes, seeds)]
    return BlockDraw(sizes, tuple(b for _, b in drawn), tuple(s for s, _ in drawn))


def block_count(n_frames: int, rate_hz: float, block_s: float = BLOCK_S) -> float:
    """How many blocks of :func:`block_rows` a trial holds (frames / block length)."""
    return n_frames / int(min(max(1, round(block_s * rate_hz)), n_frames))


def replicate_sd(samples: np.ndarray, n_blocks: float) -> np.ndarray:
    """The SD of the replicates (axis 0) times ``sqrt(k / (k - 1))`` for a trial of k blocks:
    the SD a new trial's estimate would have (see :func:`interval`)."""
    k = max(float(n_blocks), 2.0)
    return np.nanstd(np.asarray(samples, dtype=float), axis=0) * math.sqrt(k / (k - 1.0))


def interval(
    estimate: np.ndarray, samples: np.ndarray, n_blocks: float, level: float = LEVEL
) -> np.ndarray:
    """The interval ``estimate -/+ t * sd``: (..., 2) low and high.

    ``sd`` is the SD of the replicates (axis 0), times ``sqrt(k / (k - 1))`` for a trial of
    k blocks (a replicate of k blocks drawn from the trial's own k blocks varies less than a
    new trial would, by ``(k - 1) / k`` in variance, the bootstrap's analogue of the
    ``n - 1`` of a sample variance); ``t`` is Student's quantile with ``k - 1`` degrees of
    freedom, because only about k blocks of the trial are independent, so the SD itself is
    uncertain (with 46 blocks, as caliscope's 46 s, t = 2.01; with 6 blocks t = 2.57).
    """
    from scipy.stats import t as student

    k = max(float(n_blocks), 2.0)
    half = float(student.ppf(0.5 + level / 2.0, k - 1.0)) * replicate_sd(samples, k)
    est = np.asarray(estimate, dtype=float)
    return np.stack([est - half, est + half], axis=-1)


def keypoint_replicates(trial: MarkerTrial, rows: np.ndarray) -> np.ndarray:
    """Link lengths (B, 5, 4) of the keypoint fit on each replicate's frames."""
    dist, _ = keypoint_distances(trial)
    steps = frame_steps(dist)
    out = np.empty((rows.shape[0], 5, 4))
    for i in range(0, rows.shape[0], 50):  # bounded memory on long trials
        r = rows[i : i + 50]
        out[i : i + 50] = robust_lengths(dist[r], steps[r])[0]
    return out


def _final_prep(trial: MarkerTrial, result, options):
    """The fit's converged palm axes: MCP centres of the final solution, two fixed-point steps."""
    s = 1 if result.params.side == "right" else -1
    wrist = trial.marker(WRIST_MARKER)
    chains = {d: trial.chain(d)[:, 1:] for d in DIGITS}
    prep = F._prepare(wrist, chains, s, options.wrist_depth_m)
    for _ in range(2):
        mcp = {}
        for f in ("index", "middle", "little"):
            fit = result.digits[f]
            method = "refined" if fit.skin_model else "esm"
            cost = F._DigitCost(f, prep, method, options.slide_penalty, options.nail_height_ratio)
            cost.iterations = 6
            full = np.full((prep.wrist_centre.shape[0], 4, 3), np.nan)
            full[cost.valid] = cost.centres(fit.x[None])[0]
            mcp[f] = full[:, 0]
        prep = F._prepare(wrist, chains, s, options.wrist_depth_m, mcp)
    return prep


def marker_replicates(trial: MarkerTrial, result, options, rows: np.ndarray) -> np.ndarray:
    """Link lengths (B, 5, 4) of the marker fit on each replicate, warm-started locally."""
    prep = _final_prep(trial, result, options)
    out = np.full((rows.shape[0], 5, 4), np.nan)
    for b, r in enumerate(rows):
        sub = F._Prepared(
            prep.side_sign, prep.wrist_centre[r], prep.rotation[r], prep.back[r],
            {d: c[r] for d, c in prep.chains.items()},
        )  # fmt: skip
        centres = {}
        for k, d in enumerate(DIGITS):
            fit = result.digits[d]
            method = "refined" if fit.skin_model else "esm"
            f, centres[d] = F._fit_digit(d, sub, method, options, options.seed, start=fit.x)
            out[b, k, 1:] = [lk.length_m for lk in f.links[1:]]
        rot, origin = palm_frame(
            sub.wrist_centre, centres["index"][:, 0], centres["middle"][:, 0],
            centres["little"][:, 0], sub.side_sign,
        )  # fmt: skip
        for k, d in enumerate(DIGITS):
            base = np.nanmean(to_frame(centres[d][:, 0], rot, origin), axis=0)
            out[b, k, 0] = np.linalg.norm(base)
    return out
