"""The cluster protocol's resampled normal equations (docs/method.md, "The cluster protocol"):
the least squares of a digit's frames reweighted so, along the directions it keeps and held
toward the reference by the prior; each direction's bootstrap SD; and the data's weight
against the reference's there. :mod:`handmodel.estimate.clusterfit` builds on it."""

from __future__ import annotations

import numpy as np

from .bootstrap import block_count, draw_blocks

SELECT_REPLICATES = 50
"""Block-bootstrap replicates :func:`direction_sd` judges each direction by."""
SELECT_SEED = 0
"""Their seed (the same trial gives the same lengths)."""


def reweighted(gram, rhs, x0, basis, weights, penalty=None) -> np.ndarray:
    """The least-squares solution's coordinates (W, r) along ``basis`` (N, r) about ``x0``
    with the frames' normal equations (``gram`` (n, N, N), ``rhs`` (n, N)) weighted by
    ``weights`` (W, n), each coordinate held toward 0 (the reference) by ``penalty`` ((r,) or
    (W, r)) on the normal equations' diagonal, if given."""
    n, size = gram.shape[0], gram.shape[1]
    g = (weights @ gram.reshape(n, size * size)).reshape(-1, size, size)  # BLAS, not einsum
    h = weights @ rhs - g @ x0
    small = basis.T @ g @ basis
    if penalty is not None:
        small = small + np.asarray(penalty)[..., None] * np.eye(basis.shape[1])
    return np.linalg.solve(small, (h @ basis)[..., None])[..., 0]


def part_sizes(rows: np.ndarray, trial_frames) -> tuple[int, ...]:
    """How many of the frames ``rows`` (sorted indices into the trials put together) each
    trial of ``trial_frames`` holds (all of them one part without ``trial_frames``)."""
    if not trial_frames:
        return (int(rows.size),)
    ends = np.cumsum(trial_frames)
    part = np.searchsorted(ends, rows, side="right")
    return tuple(np.bincount(part, minlength=len(trial_frames))[: len(trial_frames)].tolist())


def direction_sd(gram, rhs, x0, basis, rate_hz: float, sizes=None) -> np.ndarray:
    """The SD (r,) of the least-squares solution's coordinate along each direction of
    ``basis`` (N, r), from the frames' normal equations ``gram`` (n, N, N) and ``rhs``
    (n, N) about ``x0``, by a block bootstrap over the frames (:data:`SELECT_REPLICATES`
    replicates of 1 s blocks, :data:`SELECT_SEED`), within each trial (``sizes``: the frames
    of each, consecutive; default one): what the data pin, whatever the residuals'
    structure (the markers' filter, the skin under the palm's markers and the clusters' slides
    make them neither white nor free of systematic parts)."""
    n = gram.shape[0]
    counts = draw_blocks(sizes or (n,), rate_hz, SELECT_REPLICATES, SELECT_SEED).counts()
    coef = reweighted(gram, rhs, x0, basis, counts)
    k = max(block_count(n, rate_hz), 2.0)
    return np.std(coef, axis=0) * np.sqrt(k / (k - 1.0))


def data_weight(sd, prior_sd) -> np.ndarray:
    """The weight of the data's estimate along a direction against the reference's
    (``clusterfit.SELECTION`` ``"weighted"``): inverse-variance, ``prior^2 / (prior^2 +
    sd^2)``, from the data's block-bootstrap SD ``sd`` and the reference's prior ``prior_sd``
    there."""
    sd2, p2 = np.square(sd), np.square(prior_sd)
    return p2 / (p2 + sd2)


__all__ = [
    "data_weight",
    "direction_sd",
    "part_sizes",
    "reweighted",
]
