"""Intervals with every source of uncertainty, and what each link's interval rests on.

A length's 95 % interval combines these kinds of uncertainty (docs/method.md, "Intervals"):

* **frame noise**: a circular block bootstrap of the frames within each trial
  (:func:`handmodel.estimate.bootstrap.draw_blocks`).
  For the marker fit each replicate is one Gauss-Newton step of the digit's own estimator
  (its cost, its priors, its weights) from the full solution, computed from the per-frame
  Jacobian of the link lengths: linear algebra instead of 30 local refits.
* **what the motion does not identify**: every parameter the estimator holds at a stated
  prior (each joint marker's offset along the digit, the nail marker's height, the wrist
  marker's depth, each joint's own flexion axis, which the fit takes to be the digit's one
  axis, and for a digit fitted without the skin model its compression and sliding), and the
  pull of the priors on the parameters it fits (marker depths, skin model). Each is
  propagated into the lengths with its prior's SD through the estimator's own sensitivity
  (the implicit-function theorem on its normal equations: a held parameter moves the fitted
  ones as a refit would).
* **non-stationarity**: the spread of the estimate between time blocks of at least
  :data:`DRIFT_BLOCK_S` within each trial, beyond what frame noise explains, and, when the
  trials repeat one motion (``FitOptions.trials_repeat``), between the trials.
* **a keypoint detector's length bias** (keypoint fit only): a stated relative SD of every
  link's systematic error (``FitOptions.keypoint_bias_sd``, default 0).

Per link the variance of every source is kept (``DigitParameters.links_sd_by_source_m``);
:func:`handmodel.estimate.result.rests_on` says in words what an interval rests on.
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import itertools
import math
from dataclasses import dataclass

import numpy as np

from ..errors import FitError
from ..hand.landmarks import centres_from_markers
from ..names import DIGITS, WRIST_MARKER, digit_markers
from ..trials.markers import MarkerTrial
from . import markerfit as F
from .bootstrap import BlockDraw, block_count, draw_blocks, frame_counts, keypoint_replicates
from .keypointfit import frame_steps, keypoint_distances, robust_lengths
from .result import PRIOR_SOURCES, SOURCES, LinkDiagnostics, rests_on
from .shaftfit import (
    ALONG_PRIOR_SD_M,
    AXIS_TILT_PRIOR_SD_RAD,
    N_TILT,
    SHAFT_SLIDE_PRIOR_SD,
    shaft_chains,
    smoothed,
)

LEVEL_Z = 1.959963984540054  # the normal 95 % quantile (Gaussian prior and drift terms)
DRIFT_BLOCK_S = 5.0
"""Shortest time block whose estimate is compared with the others' (seconds)."""
REPLICATES = 200
"""Replicates of the linearised block bootstrap (cheap: a small linear solve each)."""

REPLICATE_CHUNK = 25
"""Replicates (or time blocks) whose frame weights are built at a time (bounds memory)."""

PRIOR_SHARE_FLAG = 0.5
"""A link whose interval owes at least this share of its variance to priors is flagged."""

AXIS_TILT_MAX_RAD = 0.6
"""Widest axis-tilt prior accepted (about 34 degrees, the fit's own tilt bound)."""


@dataclass(frozen=True)
class PriorWidths:
    """SDs of the stated priors that the estimator holds or leans on (docs/method.md).

    Attributes:
        placement_m: a joint marker's offset along the digit from the bisector through the
            joint centre (where over the joint it was stuck), one SD, every joint.
        nail_height_m: the nail marker's height above the distal axis, around its prior
            (``FitOptions.nail_height_ratio`` x the DIP marker's depth).
        wrist_depth_m: the wrist marker's depth above the wrist joint centre.
        depth_m, compression_m_per_rad, slide_m_per_rad: the refined method's skin-model
            priors (``fit.PRIOR_*``); the same widths hold the skin terms of a digit that the
            estimator fits without them.
        placement_by_marker_m: optional per-marker (label -> SD) placement widths, e.g.
            measured at placement (a placements file); missing labels use ``placement_m``.
        thumb_base_m: where along the metacarpal the thumb's CMC centre lies, one SD: the
            fit's CMC is one fixed centre, the saddle joint's is not (its metacarpal base
            travels millimetres on the trapezium over the thumb's range), so no placement
            measurement fixes it.
        axis_tilt_rad: each joint's flexion axis tilted from the digit's one axis, one SD per
            angle (two per joint, :func:`handmodel.hand.landmarks.tilted_axes`): the paper's
            markers give one axis per digit, real joints' axes are oblique to the bones and
            differ from joint to joint (``shaftfit.AXIS_TILT_PRIOR_SD_RAD``, its sources).
            The shaft protocol fits the tilts under this prior instead of holding them.
    """

    placement_m: float = 0.0015
    nail_height_m: float = 0.0015
    wrist_depth_m: float = 0.0030
    thumb_base_m: float = 0.0020
    axis_tilt_rad: float = AXIS_TILT_PRIOR_SD_RAD
    depth_m: float | None = None
    compression_m_per_rad: float | None = None
    slide_m_per_rad: float | None = None
    placement_by_marker_m: tuple[tuple[str, float], ...] = ()

    def __post_init__(self) -> None:
        for name in ("placement_m", "nail_height_m", "wrist_depth_m", "thumb_base_m"):
            v = getattr(self, name)
            if not (math.isfinite(v) and 0 <= v < 0.02):
                raise FitError(f"prior width {name} must lie in [0, 0.02) m, not {v}")
        if not (math.isfinite(self.axis_tilt_rad) and 0 <= self.axis_tilt_rad < AXIS_TILT_MAX_RAD):
            raise FitError(f"prior width axis_tilt_rad must lie in [0, {AXIS_TILT_MAX_RAD:.2f}) "
                           f"rad, not {self.axis_tilt_rad}")  # fmt: skip
        for label, v in self.placement_by_marker_m:
            if not (math.isfinite(v) and 0 <= v < 0.02):
                raise FitError(f"placement SD of {label} must lie in [0, 0.02) m, not {v}")

    def placement_sd(self, digit: str) -> np.ndarray:
        """The three joint markers' placement SDs (m) of a digit."""
        by = dict(self.placement_by_marker_m)
        labels = digit_markers(digit)[:3]
        return np.array([by.get(lab, self.placement_m) for lab in labels])


def _skin_sds(widths: PriorWidths):
    return (
        widths.depth_m if widths.depth_m is not None else F.PRIOR_DEPTH_SD_M,
        widths.compression_m_per_rad
        if widths.compression_m_per_rad is not None
        else F.PRIOR_COMPRESSION_SD,
        widths.slide_m_per_rad if widths.slide_m_per_rad is not None else F.PRIOR_SLIDE_SD,
    )


# ------------------------------------------------------------------ the digit's linear model
N_THETA = 14  # depths (3), compression (3), sliding (3), placement (3), nail height, wrist depth
GROUP_OF = ("depth",) * 3 + ("skin",) * 6 + ("placement",) * 3 + ("nail", "wrist")
"""The source group of each of the first :data:`N_THETA` parameters; the shaft protocol's
shaft-marker slides follow in "skin", its axis tilts in "axis" (:func:`digit_model`)."""


N_LATERAL = 3
"""With the joints' axis tilts (the shaft protocol), each joint marker's offset along its
joint's axis: a held parameter of the intervals under the placement width (docs/method.md,
"The shaft protocol"), after the tilts."""


@dataclass(frozen=True)
class _DigitModel:
    """A digit's per-frame observables and their Jacobian at the fitted solution."""

    obs: np.ndarray  # (T, C) observables: 4 lengths then the D term's 3 distances
    jac: np.ndarray  # (T, C, N_THETA)
    channels: np.ndarray  # which observables the estimator's cost uses
    fitted: np.ndarray  # indices of theta the estimator fits
    prior_sd: np.ndarray  # (N_THETA,) prior SD of every parameter
    prior_weight: np.ndarray  # (N_THETA,) 1/SD where the estimator's cost holds a prior, else 0
    noise_m: float  # the estimator's weight of the data (length noise)
    n_opt: int  # frames the estimator iterates on (sets the data's weight against the priors)
    rows: np.ndarray  # (T,) frame index of every row in the trial
    groups: tuple[str, ...]  # each parameter's source group (:data:`SOURCES`)

    @functools.cached_property
    def products(self) -> tuple[np.ndarray, ...]:
        """Per-frame terms of the normal equations, computed once per digit: the used
        channels' Jacobian (T, C * N) and observables (T, C), their products G'G (T, N * N)
        and G'f (T, N), and the lengths' Jacobian (T, 4 * N)."""
        G = self.jac[:, : self.channels.size]  # the channels are the first C
        Fo = self.obs[:, : self.channels.size]
        T, C, N = G.shape
        gg = np.einsum("tcn,tcm->tnm", G, G).reshape(T, N * N)
        gf = np.einsum("tcn,tc->tn", G, Fo)
        return G.reshape(T, C * N), Fo, gg, gf, self.jac[:, :4].reshape(T, 4 * N)


PER_FRAME = ("markers", "wc", "z", "thumb_ref", "axis", "start", "bend")
"""The per-frame arrays of a ``_DigitCost`` (its other attributes hold for every frame)."""


def _frames_of(cost, c: slice):
    """The cost on the frames ``c`` of its own (a shallow copy, per-frame arrays sliced)."""
    sub = copy.copy(cost)
    for name in PER_FRAME:
        setattr(sub, name, getattr(cost, name)[c])
    if getattr(cost, "shaft", None) is not None:
        sub.shaft = cost.shaft.rows(c)
    return sub


def _observables(cost, theta: np.ndarray, wc: np.ndarray) -> np.ndarray:
    """(P, T, C) link lengths, marker-to-centre distances and (the shaft protocol) shaft
    distances of a population theta, in chunks of frames (every frame is computed on its
    own, the memory of one chunk of the population); a shaft distance in a gap is at the
    mean of the pair's other frames (``ShaftTerms.filled``)."""
    obs = F._by_chunks(
        cost.markers.shape[0],
        lambda c: _frame_observables(_frames_of(cost, c), theta, wc[c]),
        axis=1,
        rows=theta.shape[0],
    )
    shaft = obs[..., 7:]
    ok = np.isfinite(shaft)
    if not ok.all():
        mean = np.where(ok, shaft, 0.0).sum(axis=1, keepdims=True) / np.maximum(
            ok.sum(axis=1, keepdims=True), 1
        )
        obs[..., 7:] = np.where(ok, shaft, mean)
    return obs


def _observables_jacobian(cost, pop: np.ndarray, h: float, n_theta: int, moved: np.ndarray):
    """The observables (1, T, C) at ``pop[0]`` and their Jacobian (T, C, n_theta) by forward
    differences ``pop[1:]`` (steps ``h`` in the parameters ``moved``; the other columns are
    left for the caller), frames in chunks so that the population's memory stays bounded.
    A shaft distance in a gap is at the mean of the pair's other frames, as in
    :func:`_observables`, and its derivative that of the mean."""
    n = cost.markers.shape[0]
    step = max(1, F.CHUNK_FRAMES // pop.shape[0])
    obs = jac = sums = counts = None
    for a in range(0, n, step):
        c = slice(a, a + step)
        o = _frame_observables(_frames_of(cost, c), pop, cost.wc[c])  # (P, t, C)
        if obs is None:
            n_ch = o.shape[-1]
            obs, jac = np.empty((1, n, n_ch)), np.empty((n, n_ch, n_theta))
            sums, counts = np.zeros((pop.shape[0], n_ch)), np.zeros(n_ch)
        ok = np.isfinite(o)
        sums += np.where(ok, o, 0.0).sum(axis=1)
        counts += ok[0].sum(axis=0)
        obs[0, c] = o[0]
        jac[c][..., moved] = np.moveaxis((o[1:] - o[0]) / h, 0, -1)
    gap = ~np.isfinite(obs[0])  # (T, C): shaft markers missing (the same for every member)
    if gap.any():
        mean = sums / np.maximum(counts, 1)  # (P, C)
        t_idx, ch_idx = np.nonzero(gap)
        obs[0][gap] = mean[0][ch_idx]
        d = ((mean[1:] - mean[0]) / h).T  # (C, moved)
        jac[t_idx[:, None], ch_idx[:, None], moved[None, :]] = d[ch_idx]
    return obs, jac


def _frame_observables(cost, theta: np.ndarray, wc: np.ndarray) -> np.ndarray:
    """:func:`_observables` on all of ``cost``'s frames at once, shaft gaps left NaN."""
    x = theta[:, :12]
    skin = (x[:, None, 3:6], x[:, None, 6:9], cost.bend_ref)
    tip_h = cost.nail_ratio * x[:, None, 2] + theta[:, None, 12]
    along = x[:, None, 9:12]
    if cost.along_fixed is not None:
        along = along + cost.along_fixed
    # the shaft protocol's extras: the shaft markers' slides, the axis tilts, the lateral offsets
    k = cost.shaft.n_params if cost.shaft is not None else 0
    n_tilt = cost.n_tilt
    a, b = N_THETA + k, N_THETA + k + n_tilt
    tilt = theta[:, a:b].reshape(-1, 1, 3, 2) if n_tilt else None
    lateral = theta[:, None, b : b + N_LATERAL] if theta.shape[1] > b else None
    centres = centres_from_markers(
        cost.digit, cost.markers[None], x[:, None, :3], cost.z[None], axis=cost.axis[None],
        start=cost.start[None], iterations=6, skin=skin, tip_height_m=tip_h, along_m=along,
        tilt_rad=tilt, lateral_m=lateral,
    )  # fmt: skip
    l0 = np.linalg.norm(centres[..., 0, :] - wc[None], axis=-1)
    rest = np.linalg.norm(np.diff(centres, axis=-2), axis=-1)
    lengths = np.concatenate([l0[..., None], rest], axis=-1)
    depth, slide = cost.offsets(x)
    dist = np.sqrt(depth**2 + slide**2) * math.sqrt(cost.slide_penalty)
    if cost.shaft is not None:  # the shaft protocol's distances (shaftfit), NaN in a gap
        shaft = cost.shaft.distances(centres, theta[:, N_THETA:a])
        return np.concatenate([lengths, dist, shaft], axis=-1)
    return np.concatenate([lengths, dist], axis=-1)


def digit_model(digit, prep, fit, options, widths: PriorWidths) -> _DigitModel:
    """The linear model of one digit's estimator around its fitted solution ``fit``."""
    fixed = F.placement_offsets(options, digit)
    cost = F._DigitCost(digit, prep, "refined", options.slide_penalty, options.nail_height_ratio,
                        along_sd_m=1e-3, along_fixed_m=fixed)  # fmt: skip
    cost.iterations = 6
    n_extra = max(fit.x.size - 12, 0)  # the shaft markers' slides and axis tilts (shaftfit)
    n_lat = N_LATERAL if cost.n_tilt and fit.x.size > 12 else 0  # held: after the fit's extras
    n_theta = N_THETA + n_extra + n_lat
    theta = np.zeros(n_theta)
    theta[: min(fit.x.size, 12)] = fit.x[:12]
    theta[N_THETA : N_THETA + n_extra] = fit.x[12:]
    refined = bool(fit.skin_model)
    if refined:
        fitted = np.r_[np.arange(12 if fit.x.size > 9 else 9), N_THETA + np.arange(n_extra)]
    elif fit.identifiable:
        fitted = np.arange(3)
    else:
        fitted = np.arange(0)
    dsd, csd, ssd = _skin_sds(widths)
    # the extras: the shaft markers' slides, then the joints' axis tilts (shaftfit), whose
    # prior in the fit's cost is shaftfit's and whose stated width is the intervals'
    extra_sd = np.full(n_extra, SHAFT_SLIDE_PRIOR_SD)
    extra_weight = 1.0 / extra_sd
    extra_groups = ["skin"] * n_extra
    if cost.n_tilt and n_extra:  # the tilts fitted (the last extras)
        tilts = slice(n_extra - cost.n_tilt, n_extra)
        extra_sd[tilts] = widths.axis_tilt_rad
        extra_weight[tilts] = 1.0 / AXIS_TILT_PRIOR_SD_RAD
        extra_groups[tilts] = ["axis"] * cost.n_tilt
    groups = [*GROUP_OF, *extra_groups, *["placement"] * n_lat]
    prior_sd = np.concatenate(
        [np.full(3, dsd), np.full(3, csd), np.full(3, ssd), widths.placement_sd(digit),
         [widths.nail_height_m, widths.wrist_depth_m], extra_sd,
         np.full(n_lat, widths.placement_m)]
    )  # fmt: skip
    prior_weight = np.zeros(n_theta)
    prior_weight[N_THETA : N_THETA + n_extra] = extra_weight
    if refined:  # the refined cost's own priors
        prior_weight[:9] = 1.0 / np.concatenate(
            [np.full(3, F.PRIOR_DEPTH_SD_M), np.full(3, F.PRIOR_COMPRESSION_SD),
             np.full(3, F.PRIOR_SLIDE_SD)]
        )  # fmt: skip
        if fit.x.size > 9:  # the along prior of the fit (the shaft protocol's by default)
            prior_weight[9:12] = 1.0 / (options.along_prior_sd_m or ALONG_PRIOR_SD_M)
    moved = np.r_[np.arange(13), np.arange(N_THETA, n_theta)]  # all but the wrist depth
    h = 1e-5
    pop = np.vstack([theta[None], theta[None] + h * np.eye(n_theta)[moved]])
    obs, jac = _observables_jacobian(cost, pop, h, n_theta, moved)
    # the wrist depth: the palm axes and the wrist centre move with it
    dw = 1e-4
    prep_w = F._prepare(prep.wrist_marker, prep.chains, prep.side_sign, prep.wrist_depth_m + dw,
                        prep.mcp_centres, prep.shafts)  # fmt: skip
    cost_w = F._DigitCost(digit, prep_w, "refined", options.slide_penalty,
                          options.nail_height_ratio, 1e-3, fixed)  # fmt: skip
    if cost_w.markers.shape != cost.markers.shape:  # a frame's validity changed: skip it
        jac[..., 13] = 0.0
    else:
        cost_w.start, cost_w.bend_ref = cost.start, cost.bend_ref
        jac[..., 13] = (_observables(cost_w, theta[None], cost_w.wc)[0] - obs[0]) / dw
    noise = 1.0
    if refined:
        noise = max(cost.length_noise(theta[None, :12]), options.min_length_noise_m)
    channels = np.arange(obs.shape[-1]) if refined else np.arange(4)
    if not cost.n_tilt and widths.axis_tilt_rad > 0:  # each joint's axis, held at the digit's
        jac = np.concatenate([jac, _axis_columns(cost, theta, widths.axis_tilt_rad)], axis=-1)
        prior_sd = np.r_[prior_sd, np.full(N_TILT, widths.axis_tilt_rad)]
        prior_weight = np.r_[prior_weight, np.zeros(N_TILT)]
        groups += ["axis"] * N_TILT
    if digit == "thumb":  # the thumb's base: its CMC centre moved along the metacarpal
        jac, prior_sd, prior_weight, groups = _with_thumb_base(
            jac, prior_sd, prior_weight, groups, widths.thumb_base_m
        )
    return _DigitModel(
        obs[0], jac, channels, fitted, prior_sd, prior_weight, noise,
        min(options.max_frames or 10**9, obs.shape[1]), np.flatnonzero(cost.valid),
        tuple(groups),
    )  # fmt: skip


def _axis_columns(cost, theta: np.ndarray, sd_rad: float) -> np.ndarray:
    """The observables' slopes (T, C, N_TILT) in each joint's axis tilt, held at zero by a fit
    with one axis per digit: secants over +-``sd_rad`` (the prior's SD), not derivatives. The
    fit's centre construction is smooth in the tilt on average over the frames but not in
    every frame (a bisector turning through a near-straight joint), and a derivative of
    ``h = 1e-5`` rad picks such a frame's jump up as tens of millimetres per radian where
    the tilt's SD moves the lengths by tenths of a millimetre; on a planar digit both are
    zero to first order."""
    if theta.size != N_THETA:
        raise FitError("held axis tilts need a fit without extra parameters")
    tilted = copy.copy(cost)
    tilted.n_tilt = N_TILT
    step = sd_rad * np.eye(N_TILT)
    pop = np.hstack([np.repeat(theta[None], 2 * N_TILT, axis=0), np.vstack([-step, step])])
    obs = _observables(tilted, pop, cost.wc)  # (2 N_TILT, T, C)
    return np.moveaxis((obs[N_TILT:] - obs[:N_TILT]) / (2 * sd_rad), 0, -1)


def _with_thumb_base(jac, prior_sd, prior_weight, groups, sd_m: float):
    """The thumb's linear model with one more held parameter, "base": its CMC centre's
    position along the metacarpal. The centre is the CMC marker less its offset along the
    digit (``centres_from_markers``), so moving the centre by ``s`` is moving that offset by
    ``-s``: the column is the CMC marker's placement column (index 9), with its own SD."""
    jac = np.concatenate([jac, -jac[..., 9:10]], axis=-1)
    return jac, np.r_[prior_sd, sd_m], np.r_[prior_weight, 0.0], (*groups, "base")


@dataclass(frozen=True)
class _Prep:
    """A fit's converged palm axes plus what rebuilding them needs (for the wrist depth)."""

    side_sign: int
    wrist_centre: np.ndarray
    rotation: np.ndarray
    back: np.ndarray
    chains: dict
    wrist_marker: np.ndarray
    wrist_depth_m: float
    mcp_centres: dict
    shafts: dict | None = None  # the shaft protocol's markers per digit (shaftfit)


def final_prep(trial: MarkerTrial, result, options) -> _Prep:
    """The fit's converged palm axes (MCP centres of the final solution, two fixed-point
    steps), with the wrist marker and MCP centres kept to rebuild them."""
    s = 1 if result.params.side == "right" else -1
    wrist = trial.marker(WRIST_MARKER)
    chains = {d: trial.chain(d)[:, 1:] for d in DIGITS}
    shafts = shaft_chains(trial)
    prep = F._prepare(wrist, chains, s, options.wrist_depth_m, shafts=shafts)
    mcp = None
    for _ in range(2):
        mcp = {}
        for f in ("index", "middle", "little"):
            fit = result.digits[f]
            method = "refined" if fit.skin_model else "esm"
            cost = F._DigitCost(
                f,
                prep,
                method,
                options.slide_penalty,
                options.nail_height_ratio,
                options.along_prior_sd_m,
                F.placement_offsets(options, f),
            )
            cost.iterations = 6
            full = np.full((prep.wrist_centre.shape[0], 4, 3), np.nan)
            full[cost.valid] = cost.centres(fit.x[None])[0]
            mcp[f] = full[:, 0]
        prep = F._prepare(wrist, chains, s, options.wrist_depth_m, mcp, shafts)
    return _Prep(prep.side_sign, prep.wrist_centre, prep.rotation, prep.back, prep.chains,
                 wrist, options.wrist_depth_m, mcp, shafts)  # fmt: skip


# ------------------------------------------------------------------ the estimator, linearised
def _normal_terms(m: _DigitModel, weights: np.ndarray):
    """Weighted sums of the estimator's normal equations; weights (B, T) (any scale)."""
    G, Fo, gg, gf, gl = m.products
    C, N = m.channels.size, m.jac.shape[-1]
    w = weights * (m.n_opt / weights.sum(axis=1, keepdims=True))  # the estimator's weight
    W = w.sum(axis=1)  # (B,)
    s_g = (w @ G).reshape(-1, C, N)
    s_f = w @ Fo
    s_gg = (w @ gg).reshape(-1, N, N)
    s_gf = w @ gf
    A = (s_gg - np.einsum("bcn,bcm->bnm", s_g, s_g) / W[:, None, None]) / m.noise_m**2
    b = (s_gf - np.einsum("bcn,bc->bn", s_g, s_f) / W[:, None]) / m.noise_m**2
    Gl = (w @ gl).reshape(-1, 4, N) / W[:, None, None]
    lengths = (w @ m.obs[:, :4]) / W[:, None]
    return A, b, lengths, Gl


def fitted_part(m: _DigitModel) -> _DigitModel:
    """The model on its fitted parameters alone: what a Gauss-Newton step of the estimator
    (a replicate, a time block) needs, since the held parameters' step is zero. The steps
    and lengths are the same as the whole model's; its normal equations are the fitted
    block's, so their per-frame products are (F x F) instead of (N x N) (N: every held
    prior too)."""
    f = m.fitted
    if f.size == 0 or f.size == m.prior_sd.size:
        return m
    groups = tuple(m.groups[j] for j in f)
    return dataclasses.replace(
        m, jac=np.ascontiguousarray(m.jac[..., f]), fitted=np.arange(f.size),
        prior_sd=m.prior_sd[f], prior_weight=m.prior_weight[f], groups=groups,
    )  # fmt: skip


def _solve_fitted(m: _DigitModel, A, b) -> np.ndarray:
    """The Gauss-Newton step (B, N) of the fitted parameters (zero for held ones)."""
    f = m.fitted
    step = np.zeros(b.shape)
    if f.size == 0:
        return step
    P2 = np.diag(m.prior_weight[f] ** 2)
    Aff = A[:, f][:, :, f] + P2 + 1e-12 * np.eye(f.size)
    step[:, f] = -np.linalg.solve(Aff, b[:, f][..., None])[..., 0]
    return step


def optimizer_weights(m: _DigitModel, n_frames: int, rows_list) -> np.ndarray:
    """(B, T) weights of the frames the estimator iterates on, for each frame selection in
    ``rows_list`` (trial frame indices in order, e.g. a replicate's draw): at most
    ``n_opt`` evenly spaced among the digit's complete frames, as ``_DigitCost.subset``."""
    pos = np.full(n_frames, -1)
    pos[m.rows] = np.arange(m.rows.size)
    out = np.zeros((len(rows_list), m.rows.size))
    for i, r in enumerate(rows_list):
        p = pos[np.asarray(r)]
        p = p[p >= 0]
        if p.size > m.n_opt:
            p = p[np.linspace(0, p.size - 1, m.n_opt).round().astype(int)]
        out[i] = np.bincount(p, minlength=m.rows.size)
    return out


def full_step_lengths(m: _DigitModel, n_frames: int) -> np.ndarray:
    """The digit's four lengths (4,) after the full data's own Gauss-Newton step (every
    frame averaged, the estimator's own frames iterated on): the reference that
    :func:`resampled_lengths` is relative to."""
    A1, b1, _, _ = _normal_terms(m, optimizer_weights(m, n_frames, [np.arange(n_frames)]))
    _, _, l1, Gl1 = _normal_terms(m, np.ones((1, m.rows.size)))
    return l1[0] + Gl1[0] @ _solve_fitted(m, A1, b1)[0]


def resampled_lengths(m: _DigitModel, weights: np.ndarray, opt_weights, full) -> np.ndarray:
    """The digit's four lengths (B, 4) the estimator would give on frames reweighted by
    ``weights`` (B, T) (a bootstrap replicate, a time block): one Gauss-Newton step of its
    cost from the full solution on the frames it iterates on (``opt_weights``, B, T), the
    lengths averaged over all (``weights``), relative to the full data's own step ``full``
    (:func:`full_step_lengths`)."""
    A, b, _, _ = _normal_terms(m, opt_weights)
    step = _solve_fitted(m, A, b)
    del A, b
    _, _, lengths, Gl = _normal_terms(m, weights)
    return lengths + np.einsum("bkn,bn->bk", Gl, step) - full


def replicate_lengths(m: _DigitModel, draw: BlockDraw, full):
    """:func:`resampled_lengths` (B, 4) of the block-bootstrap replicates ``draw``
    (:func:`handmodel.estimate.bootstrap.draw_blocks`): their frame counts built
    :data:`REPLICATE_CHUNK` replicates at a time, never all as frame indices."""
    out, n_frames = [], draw.n_frames
    for i in range(0, draw.replicates, REPLICATE_CHUNK):
        rows = draw.rows(i, i + REPLICATE_CHUNK)
        counts = frame_counts(rows, n_frames)[:, m.rows]
        out.append(resampled_lengths(m, counts, optimizer_weights(m, n_frames, rows), full))
    return np.concatenate(out)


def block_lengths(m: _DigitModel, n_frames: int, ranges, full):
    """:func:`resampled_lengths` of the time blocks ``ranges`` ((start, stop) frames of the
    trial), and the digit's frames in each: blocks with fewer than 10 are left out. Built
    :data:`REPLICATE_CHUNK` blocks at a time (a long trial has hundreds)."""
    est, counts = [], []
    for i in range(0, len(ranges), REPLICATE_CHUNK):
        part = ranges[i : i + REPLICATE_CHUNK]
        w = np.array([(m.rows >= a) & (m.rows < b) for a, b in part], dtype=float)
        w = w.reshape(len(part), m.rows.size)
        keep = w.sum(axis=1) >= 10
        if not keep.any():
            continue
        sel = [np.arange(a, b) for (a, b), k in zip(part, keep) if k]
        est.append(resampled_lengths(m, w[keep], optimizer_weights(m, n_frames, sel), full))
        counts += [int(c) for c in w[keep].sum(axis=1)]
    return (np.concatenate(est) if est else np.zeros((0, 4))), counts


def prior_variances(m: _DigitModel) -> dict[str, np.ndarray]:
    """Per source group the variance (4,) of the four lengths from the priors.

    A held parameter j moves the lengths by ``g_j - g_F A_FF^-1 A_Fj`` per unit (the fitted
    parameters follow it, as in a refit), times its prior SD; a fitted parameter with a prior
    in the estimator's cost pulls the estimate toward the prior mean by
    ``g_F A_FF^-1 P_j^2 (mu_j - truth_j)``.
    """
    A, _, _, Gl = _normal_terms(m, np.ones((1, m.obs.shape[0])))
    A, g = A[0], Gl[0]  # (N, N), (4, N)
    f = m.fitted
    held = np.setdiff1d(np.arange(m.prior_sd.size), f)
    out = {k: np.zeros(4) for k in PRIOR_SOURCES}
    if f.size:
        Aff = A[np.ix_(f, f)] + np.diag(m.prior_weight[f] ** 2) + 1e-12 * np.eye(f.size)
        gA = np.linalg.solve(Aff, g[:, f].T).T  # (4, F): g_F A_FF^-1
        k_held = g[:, held] - gA @ A[np.ix_(f, held)]
        pulled = (gA * m.prior_weight[f] ** 2 * m.prior_sd[f]) ** 2  # (4, F)
        for i, j in enumerate(f):
            out[m.groups[j]] += pulled[:, i]
    else:
        k_held = g[:, held]
    for i, j in enumerate(held):
        out[m.groups[j]] += (k_held[:, i] * m.prior_sd[j]) ** 2
    return out


# ------------------------------------------------------------------ time blocks
def time_blocks(lengths_s: list[float], rate_hz: float, block_s: float = DRIFT_BLOCK_S):
    """Contiguous blocks of at least ``block_s`` within each trial: a list (one per trial)
    of lists of (start, stop) frame ranges of the trials put together."""
    out, start = [], 0
    for n in lengths_s:
        k = int(n / rate_hz // block_s)
        edges = np.linspace(start, start + n, k + 1).round().astype(int) if k >= 2 else []
        out.append([(int(a), int(b)) for a, b in itertools.pairwise(edges)])
        start += n
    return out


def drift_variance(
    block_estimates: list[np.ndarray], block_frames: list[list[int]], n_frames: int,
    frame_var: np.ndarray,
) -> np.ndarray:  # fmt: skip
    """Between-block variance beyond frame noise, pooled over trials.

    Args:
        block_estimates: per trial (K_i, ...) estimates of its K_i blocks.
        block_frames: per trial the frames of each block.
        n_frames: frames of the whole fit.
        frame_var: the whole fit's frame-noise variance (...); a block of n frames is taken
            to have ``frame_var * n_frames / n``.

    Returns:
        (...) the drift variance (zero where the blocks agree within their frame noise), or
        NaN where no trial has two blocks.
    """
    block_vars = [[frame_var * (n_frames / n) for n in frames] for frames in block_frames]
    ss, expected, dof = block_spread(block_estimates, block_vars)
    if dof == 0:
        return np.full(np.shape(frame_var), np.nan)
    return np.maximum(0.0, (ss - expected) / dof)


def block_spread(block_estimates, block_vars):
    """The time blocks' spread and what their own noise expects of it, pooled over trials.

    Args:
        block_estimates: per trial (K_i, ...) estimates of its K_i blocks.
        block_vars: per trial the K_i blocks' own variances (...).

    Returns:
        ``(ss, expected, dof)``: the sum of squared deviations from each trial's block mean,
        its expectation from the blocks' variances, and the degrees of freedom (trials of
        fewer than two blocks left out). The drift variance is the positive part of
        ``(ss - expected) / dof`` (:func:`drift_variance`, ``clusterfit.cluster_variances``).
    """
    ss, expected, dof = 0.0, 0.0, 0
    for est, var in zip(block_estimates, block_vars):
        k = len(est)
        if k < 2:
            continue
        est = np.asarray(est)
        ss = ss + np.sum((est - est.mean(axis=0)) ** 2, axis=0)
        expected = expected + np.sum(var, axis=0) * ((k - 1) / k)
        dof += k - 1
    return ss, expected, dof


def trial_ranges(trial_frames) -> list[tuple[int, int]]:
    """(start, stop) frames of each trial of the trials put together."""
    edges = np.cumsum([0, *trial_frames])
    return [(int(a), int(b)) for a, b in itertools.pairwise(edges)]


def between_trials(estimates, frames: list[int], n_frames: int, frame_var) -> np.ndarray:
    """The variance between repeated trials' estimates beyond their frame noise
    (:func:`drift_variance` with each trial one block; zero with fewer than two)."""
    v = drift_variance([np.asarray(estimates)], [frames], n_frames, frame_var)
    return np.nan_to_num(v)


# ------------------------------------------------------------------ the whole fit
@dataclass(frozen=True)
class LinkUncertainty:
    """Every digit's four links: SD per source (5, 4) each, and the 95 % interval."""

    sd_by_source_m: dict[str, np.ndarray]
    half_width_m: np.ndarray  # (5, 4)
    student_t: float


def combine(sd: dict[str, np.ndarray], t_frames: float) -> np.ndarray:
    """The 95 % half-width from per-source SDs: Student t on the frame noise (its SD is
    estimated from k blocks), the normal quantile on the rest."""
    rest = sum(np.nan_to_num(sd[k]) ** 2 for k in sd if k != "frames")
    return np.sqrt((t_frames * sd["frames"]) ** 2 + LEVEL_Z**2 * rest)


def marker_uncertainty(
    trial, result, options, trial_frames, widths=None, replicates=REPLICATES, progress=None
):
    """Per-source SDs and 95 % half-widths of every link of a marker fit; ``progress`` is
    called with the number of digits done after each digit."""
    from scipy.stats import t as student

    if widths is None:
        widths = PriorWidths(
            placement_by_marker_m=tuple((m, sd) for m, _, sd in options.placements)
        )
    trial = smoothed(trial, trial_frames)  # as the fit filtered it (the shaft protocol)
    prep = final_prep(trial, result, options)
    n = trial.n_frames
    draw = draw_blocks(trial_frames or (n,), trial.rate_hz, replicates, options.seed)
    k_blocks = block_count(n, trial.rate_hz)
    blocks = time_blocks(trial_frames, trial.rate_hz)
    var = {k: np.zeros((5, 4)) for k in SOURCES}
    var["drift"] = np.full((5, 4), np.nan)
    for i, d in enumerate(DIGITS):
        m = digit_model(d, prep, result.digits[d], options, widths)
        for k, v in prior_variances(m).items():
            var[k][i] = v
        m = fitted_part(m)  # the steps below need the fitted parameters only
        full = full_step_lengths(m, n)
        reps = replicate_lengths(m, draw, full)
        kk = max(k_blocks, 2.0)
        var["frames"][i] = np.var(reps, axis=0) * kk / (kk - 1.0)
        est, frames = zip(*(block_lengths(m, n, b, full) for b in blocks))
        var["drift"][i] = drift_variance(est, frames, m.rows.size, var["frames"][i])
        if options.trials_repeat:  # each trial one block: the spread between the trials
            est, frames = block_lengths(m, n, trial_ranges(trial_frames), full)
            var["trials"][i] = between_trials(est, frames, m.rows.size, var["frames"][i])
        del m, reps, est  # before the next digit's model is built
        if progress is not None:
            progress(i + 1)
    t = float(student.ppf(0.975, max(k_blocks, 2.0) - 1.0))
    sd = {k: np.sqrt(v) for k, v in var.items()}
    return LinkUncertainty(sd, combine(sd, t), t)


def keypoint_uncertainty(
    trial, trial_frames, seed: int, replicates: int = REPLICATES, bias_sd: float = 0.0,
    trials_repeat: bool = False,
):  # fmt: skip
    """Per-source SDs and 95 % half-widths of every link of a keypoint fit: frame noise by
    the exact block bootstrap of the Huber means, drift between time blocks, and the stated
    keypoint-detector length bias ``bias_sd`` (relative SD: ``bias_sd`` x each length, the
    "detector" source; ``FitOptions.keypoint_bias_sd``). No other priors."""
    from scipy.stats import t as student

    n = trial.n_frames
    rows = draw_blocks(trial_frames or (n,), trial.rate_hz, replicates, seed).rows()
    k_blocks = max(block_count(n, trial.rate_hz), 2.0)
    reps = keypoint_replicates(trial, rows)
    frame_var = np.nanvar(reps, axis=0) * k_blocks / (k_blocks - 1.0)
    dist, _ = keypoint_distances(trial)
    steps = frame_steps(dist)
    est, frames = [], []
    for trial_blocks in time_blocks(trial_frames, trial.rate_hz):
        est.append([robust_lengths(dist[a:b], steps[a:b])[0] for a, b in trial_blocks])
        frames.append([b - a for a, b in trial_blocks])
    var = {k: np.zeros((5, 4)) for k in SOURCES}
    var["frames"] = frame_var
    var["drift"] = drift_variance(est, frames, n, frame_var)
    if trials_repeat:
        ranges = trial_ranges(trial_frames)
        est = [robust_lengths(dist[a:b], steps[a:b])[0] for a, b in ranges]
        var["trials"] = between_trials(est, [b - a for a, b in ranges], n, frame_var)
    if bias_sd > 0:  # the fit's own lengths (a second Huber pass over every frame: only if asked)
        var["detector"] = (bias_sd * robust_lengths(dist, steps)[0]) ** 2
    t = float(student.ppf(0.975, k_blocks - 1.0))
    sd = {k: np.sqrt(v) for k, v in var.items()}
    return LinkUncertainty(sd, combine(sd, t), t)


def attach(result, unc: LinkUncertainty):
    """The fit ``result`` with intervals and per-source SDs on every digit, and its link
    diagnostics flagged where an interval rests mostly on priors."""
    digits, fits = {}, {}
    for i, d in enumerate(DIGITS):
        p = result.params.digit(d)
        est = np.array(p.links_m)
        half = unc.half_width_m[i]
        ci = tuple((float(e - h), float(e + h)) for e, h in zip(est, half))
        by = {k: tuple(float(np.nan_to_num(v[i, j])) for j in range(4))
              for k, v in unc.sd_by_source_m.items()}  # fmt: skip
        digits[d] = dataclasses.replace(p, links_ci95_m=ci, links_sd_by_source_m=by)
        fit = result.digits.get(d)
        if fit is None:
            continue
        links = []
        for j, lk in enumerate(fit.links):
            _, prior = rests_on({k: by[k][j] for k in by})
            note, ok = lk.note, lk.constrained
            if prior >= PRIOR_SHARE_FLAG:
                ok = False
                note = (f"{note}; " if note else "") + f"{100 * prior:.0f} % prior"
            links.append(LinkDiagnostics(lk.name, lk.length_m, lk.sd_m, lk.n_frames, ok, note))
        fits[d] = dataclasses.replace(fit, links=tuple(links))
    params = result.params.replace(**digits)
    return dataclasses.replace(result, params=params, digits={**result.digits, **fits})
