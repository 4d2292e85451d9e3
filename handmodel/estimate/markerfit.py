"""Link-length estimation: the paper's ESM cost (1), minimized per digit with CMA-ES.

Our reading of cost (1) (Yang et al., section 2.2), written out in docs/method.md: every joint
centre is its skin marker moved by a constant depth toward the palm along the joint bisector
(:mod:`handmodel.hand.landmarks`); the link vectors are the differences of consecutive centres (the
wrist centre first, the fingertip marker last); CMA-ES chooses the depths so that each link's
length varies as little as possible over the trial; the fitted length is the mean over frames.
With constant depths the paper's D term is identically zero; it comes back in the refined
method, where a depth may change with the joint's bend and the D term penalizes that change.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..errors import FitError, MissingMarkerError
from ..hand import anthropometry as anth
from ..hand.digit import THUMB_REST_RPY_RIGHT, DigitParameters, size_from_digits
from ..hand.landmarks import (
    centres_from_markers,
    flexion_axis,
    joint_bends,
    palm_axes,
    palm_frame,
    thumb_axis_reference,
    to_frame,
    unit,
)
from ..hand.parameters import HandParameters
from ..hand.placements import digit_offsets, with_marker_offsets
from ..names import DIGITS, WRIST_MARKER
from ..trials.markers import MarkerTrial
from .result import (
    LINK_NAMES,
    DigitFit,
    FitOptions,
    FitResult,
    LinkDiagnostics,
    resolve_side_and_subject,
)
from .shaftfit import (
    ALONG_PRIOR_SD_M,
    AXIS_TILT_BOUND_RAD,
    AXIS_TILT_PRIOR_SD_RAD,
    N_TILT,
    SHAFT_SLIDE_PRIOR_SD,
    ShaftTerms,
    fitted_offsets,
    shaft_chains,
    smoothed,
)

PRIOR_DEPTH_SD_M = 0.0015  # marker depth around the nominal anthropometric depth
PRIOR_COMPRESSION_SD = 0.002  # change of depth per radian of bend (m/rad)
PRIOR_SLIDE_SD = 0.003  # skin excursion along the digit per radian of bend (m/rad)
ALONG_BOUND_M = 0.004  # bound of a joint marker's constant offset along the digit


@dataclass(frozen=True)
class _Prepared:
    side_sign: int
    wrist_centre: np.ndarray  # (T, 3)
    rotation: np.ndarray  # (T, 3, 3) palm axes
    back: np.ndarray  # (T, 3) back-of-hand normal (the MCP bisectors' palm side)
    chains: dict[str, np.ndarray]  # digit -> (T, 4, 3)
    shafts: dict[str, np.ndarray] | None = None  # digit -> (T, n, 3) shaft markers (shaftfit)


def _prepare(
    wrist: np.ndarray,
    chains: dict[str, np.ndarray],
    side_sign: int,
    wrist_depth_m: float,
    mcp_centres: dict | None = None,
    shafts: dict[str, np.ndarray] | None = None,
) -> _Prepared:
    """Wrist centre, palm axes and back normal per frame, from the MCP markers or centres."""
    mcp = mcp_centres or {f: chains[f][:, 0] for f in ("index", "middle", "little")}
    R, wc, back = palm_axes(
        wrist, mcp["index"], mcp["middle"], mcp["little"], wrist_depth_m, side_sign,
        fill_gaps=mcp_centres is not None,
    )  # fmt: skip
    return _Prepared(side_sign, wc, R, back, chains, shafts)


def _bend_range(chain: np.ndarray) -> float:
    u = unit(np.diff(chain, axis=-2))
    cos = np.clip(np.sum(u[:, :-1] * u[:, 1:], axis=-1), -1, 1)
    bend = np.arccos(cos).sum(axis=-1)
    bend = bend[np.isfinite(bend)]
    if bend.size < 2:
        return 0.0
    return float(np.percentile(bend, 95) - np.percentile(bend, 5))


SEARCH_FRAMES = 40
"""Most frames of the global CMA-ES search of a digit: it only has to find the basin, which
the local passes (on up to :attr:`FitOptions.max_frames` frames) then polish; the fitted
lengths do not depend on where in the basin it stops (any seed gives the same hand)."""

START_ITERATIONS = 8
"""Fixed-point steps (centre -> bisector -> centre) that converge the refined method's
starting centres (its search then takes three from them)."""

POLISH_MAX_EVALUATIONS = 30
"""Cap on the cost evaluations (scipy's ``max_nfev``) of one least-squares pass: the passes
polish a solution already in its basin, and the cap bounds the fit's time."""

CHUNK_FRAMES = 20_000
"""Frames per chunk of the per-frame computations over every frame (bounds their memory)."""


def _by_chunks(n: int, fn: Callable[[slice], np.ndarray], axis: int = 0, rows: int = 1):
    """``fn(slice(None))`` computed on chunks of the ``n`` frames and concatenated along
    ``axis``: the same numbers (every frame is computed on its own), bounded memory.
    ``rows``: how many frames' worth each frame costs (a population evaluated at once)."""
    step = max(1, CHUNK_FRAMES // max(rows, 1))
    if n <= step:
        return fn(slice(None))
    return np.concatenate([fn(slice(a, a + step)) for a in range(0, n, step)], axis=axis)


KEY_QUANTUM_M = 1e-4
"""Grid (metres) the distances are rounded to before a frame's key is computed: a trial
written to a file and read back (rounded far below it) keeps its keys."""


def frame_keys(markers: np.ndarray) -> np.ndarray:
    """A pseudo-random key (uint64) per frame of ``markers`` (T, K, 3): a function of the
    distances between that frame's K points alone (rounded to :data:`KEY_QUANTUM_M`, mixed
    by splitmix64). The frames of least key are a well-spread sample that depends neither
    on where a frame sits in the trial, nor on any other frame, nor on the lab frame (a
    moved, turned or mirrored trial has the same keys)."""
    x = np.asarray(markers, dtype=float)
    i, j = np.triu_indices(x.shape[1], 1)
    q = np.round(np.linalg.norm(x[:, i] - x[:, j], axis=-1) / KEY_QUANTUM_M)
    h = np.zeros(len(q), dtype=np.uint64)
    with np.errstate(over="ignore", invalid="ignore"):
        for col in np.nan_to_num(q, nan=-1.0).T.astype(np.int64).view(np.uint64):
            h = h ^ col
            h = h + np.uint64(0x9E3779B97F4A7C15)
            h = (h ^ (h >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
            h = (h ^ (h >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
            h = h ^ (h >> np.uint64(31))
    return h


class _DigitCost:
    """Vectorized cost (1) of one digit over a population of parameter vectors.

    ESM parameters: the three marker depths. Refined parameters: the depths at the reference
    posture, their change per radian of bend, and the skin excursion along the digit per
    radian of bend (nine numbers); the bend is counted from the trial's most extended posture.
    """

    def __init__(
        self,
        digit: str,
        prep: _Prepared,
        method: str,
        slide_penalty: float,
        nail_ratio: float,
        along_sd_m: float = 0.0,
        along_fixed_m=None,
    ):
        chain = prep.chains[digit]
        ok = np.isfinite(chain).all(axis=(1, 2)) & np.isfinite(prep.wrist_centre).all(axis=1)
        ok &= np.isfinite(prep.rotation).all(axis=(1, 2))
        self.digit = digit
        self.valid = ok
        self.markers = chain[ok]
        self.wc = prep.wrist_centre[ok]
        # the palm side of the base joint's bisector: the back of the metacarpals, whose
        # dorsal normal is the palm frame's z (not the normal through the wrist *marker*,
        # which tilts with the tissue over the wrist)
        self.z = prep.rotation[ok][:, :, 2]
        self.nail_ratio = nail_ratio
        ref = thumb_axis_reference(prep.side_sign)
        self.thumb_ref = np.einsum("tij,j->ti", prep.rotation[ok], ref)
        n = self.markers.shape[0]
        self.axis = _by_chunks(n, lambda c: flexion_axis(
            digit, self.markers[c], self.z[c], self.thumb_ref[c]))  # fmt: skip
        prior = np.array(anth.NOMINAL_MARKER_DEPTH_M[digit])
        self.start = _by_chunks(n, lambda c: centres_from_markers(
            digit, self.markers[c], prior[None], self.z[c], axis=self.axis[c], iterations=4,
            tip_height_m=nail_ratio * prior[2],
        ))  # fmt: skip
        bend = _by_chunks(n, lambda c: joint_bends(
            self.start[c], self.axis[c], self.z[c], nail_ratio * prior[2]))  # fmt: skip
        self.bend_ref = np.percentile(bend, 2, axis=0) if len(bend) else np.zeros(3)
        self.bend = bend - self.bend_ref
        self.method = method
        self.slide_penalty = slide_penalty
        self.evaluations = 0
        # fixed-point steps of centre -> bisector -> centre from the prior-depth centres: two
        # suffice for the global search; the final, local steps converge to micrometres
        self.iterations = 2
        # refined: depths, their change and the skin excursion per radian of bend, and with
        # an along prior each marker's constant offset along the digit
        self.along = along_sd_m > 0
        self.prior_mean = np.concatenate([prior, np.zeros(9 if self.along else 6)])
        self.prior_sd = np.concatenate(
            [
                np.full(3, PRIOR_DEPTH_SD_M),
                np.full(3, PRIOR_COMPRESSION_SD),
                np.full(3, PRIOR_SLIDE_SD),
                np.full(3 if self.along else 0, along_sd_m),
            ]
        )
        self.noise_m = 1.0
        # the shaft protocol: the shaft markers' distances to the centres join the refined
        # cost, and each joint marker's offset along the digit is fitted (shaftfit)
        shafts = getattr(prep, "shafts", None) or {}
        self.shaft = None
        self.n_tilt = 0
        if method != "esm" and digit in shafts:
            self.shaft = ShaftTerms(digit, shafts[digit][ok], self.bend, self.wc)
            if not self.along:
                self.along = True
                self.prior_mean = np.concatenate([self.prior_mean, np.zeros(3)])
                self.prior_sd = np.concatenate([self.prior_sd, np.full(3, ALONG_PRIOR_SD_M)])
            k = self.shaft.n_params  # the shaft markers' slides, after the along offsets
            self.prior_mean = np.concatenate([self.prior_mean, np.zeros(k)])
            self.prior_sd = np.concatenate([self.prior_sd, np.full(k, SHAFT_SLIDE_PRIOR_SD)])
            # then each joint's flexion axis tilted from the digit's (shaftfit, two angles)
            self.n_tilt = N_TILT
            self.prior_mean = np.concatenate([self.prior_mean, np.zeros(N_TILT)])
            self.prior_sd = np.concatenate([self.prior_sd, np.full(N_TILT, AXIS_TILT_PRIOR_SD_RAD)])
        # measured placements (a placements file): each joint marker's offset along the digit
        self.along_fixed = None if along_fixed_m is None or not np.any(along_fixed_m) else (
            np.asarray(along_fixed_m, dtype=float))  # fmt: skip

    def subset(self, max_frames: int) -> _DigitCost:
        """The same cost on at most ``max_frames`` of its frames, chosen by their content
        (:func:`frame_keys`), not by their index: removing or screening one frame of the trial
        changes at most one frame of the subset (an evenly spaced subset shifts by one frame
        everywhere after it, and the fit with it)."""
        sub = copy.copy(self)
        sub.prior_mean, sub.prior_sd = self.prior_mean.copy(), self.prior_sd.copy()
        n = self.markers.shape[0]
        if max_frames and n > max_frames:
            rows = np.sort(np.argsort(frame_keys(self.markers), kind="stable")[:max_frames])
            for name in ("markers", "wc", "z", "thumb_ref", "axis", "start", "bend"):
                setattr(sub, name, getattr(self, name)[rows])
            if self.shaft is not None:
                sub.shaft = self.shaft.rows(rows)
            sub.valid = None  # the frame mask belongs to the full cost
        return sub

    def offsets(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        """Per-frame depths and excursions (P, T, 3) of a population x (P, n_params)."""
        d0 = x[:, None, :3]
        if self.method == "esm":
            return np.broadcast_to(d0, (x.shape[0], self.markers.shape[0], 3)), None
        slide = x[:, None, 6:9] * self.bend[None]
        if x.shape[1] > 9:  # the constant offset along the digit
            slide = slide + x[:, None, 9:12]
        return d0 + x[:, None, 3:6] * self.bend[None], slide

    def centres(self, x: np.ndarray) -> np.ndarray:
        """Joint centres (P, T, 4, 3) of a population x (P, n_params), in chunks of frames."""
        skin = along = None
        if self.method != "esm":
            skin = (x[:, None, 3:6], x[:, None, 6:9], self.bend_ref)
            along = x[:, None, 9:12] if x.shape[1] > 9 else None
        if self.along_fixed is not None:
            along = self.along_fixed if along is None else along + self.along_fixed
        tilt = self.tilts(x)
        return _by_chunks(self.markers.shape[0], lambda c: centres_from_markers(
            self.digit, self.markers[None, c], x[:, None, :3], self.z[None, c],
            axis=self.axis[None, c], start=self.start[None, c], iterations=self.iterations,
            skin=skin, tip_height_m=self.nail_ratio * x[:, None, 2], along_m=along,
            tilt_rad=tilt,
        ), axis=1, rows=x.shape[0])  # fmt: skip

    def tilts(self, x: np.ndarray) -> np.ndarray | None:
        """Each joint's axis tilt (P, 1, 3, 2) of a population x (its last parameters), or
        None without them."""
        if not self.n_tilt or x.shape[1] < 12 + self.n_tilt:  # (the skin terms alone)
            return None
        return x[:, -self.n_tilt :].reshape(x.shape[0], 1, 3, 2)

    def slides(self, x: np.ndarray) -> np.ndarray:
        """The shaft markers' slide coefficients (P, k) of a population x."""
        return x[:, 12 : x.shape[1] - self.n_tilt]

    def lengths(self, x: np.ndarray, centres: np.ndarray | None = None) -> np.ndarray:
        """Link lengths (P, T, 4) of a population x, from its ``centres`` if already computed."""
        c = self.centres(x) if centres is None else centres
        l0 = np.linalg.norm(c[..., 0, :] - self.wc[None], axis=-1)
        rest = np.linalg.norm(np.diff(c, axis=-2), axis=-1)
        return np.concatenate([l0[..., None], rest], axis=-1)  # (P, T, 4)

    def residuals(self, x: np.ndarray, lengths: np.ndarray | None = None) -> np.ndarray:
        """The terms of cost (1) as residual vectors (P, n_residuals); ``lengths``: the
        population's link lengths if already computed."""
        x = np.atleast_2d(np.asarray(x, dtype=float))
        self.evaluations += x.shape[0]
        shaft = None
        if self.shaft is not None:  # the shaft markers' distances to the centres
            centres = self.centres(x)
            lengths = self.lengths(x, centres) if lengths is None else lengths
            shaft = self.shaft.residuals(centres, self.noise_m, self.slides(x))
        lengths = self.lengths(x) if lengths is None else lengths
        r = (lengths - lengths.mean(axis=1, keepdims=True)).reshape(x.shape[0], -1)
        if self.method == "esm":  # constant depths: the D term is identically zero
            return r
        depth, slide = self.offsets(x)
        dist = np.sqrt(depth**2 + slide**2)  # |D(t)|, marker to joint centre
        rd = math.sqrt(self.slide_penalty) * (dist - dist.mean(axis=1, keepdims=True))
        # weighted by the length noise, plus the stated priors of the skin model
        data = np.concatenate([r, rd.reshape(x.shape[0], -1)], axis=1) / self.noise_m
        if shaft is not None:
            data = np.concatenate([data, shaft], axis=1)
        return np.concatenate([data, (x - self.prior_mean) / self.prior_sd], axis=1)

    def length_noise(self, x: np.ndarray) -> float:
        """Frame-to-frame noise of the link lengths, a model-free estimate (metres)."""
        lengths = self.lengths(np.atleast_2d(x))[0]  # with the skin terms of x
        return float(np.median(np.std(np.diff(lengths, axis=0), axis=0)) / math.sqrt(2))

    def __call__(self, x: np.ndarray, lengths: np.ndarray | None = None) -> np.ndarray:
        r = self.residuals(x, lengths)
        return np.sum(r * r, axis=1)


def _least_squares(cost: _DigitCost, x0, lower, upper):
    """Trust-region least squares on the residuals of cost (1), Jacobian by batched differences."""
    from scipy.optimize import least_squares

    h = 1e-7

    def fun(x):
        return cost.residuals(x[None])[0]

    def jac(x):
        steps = np.where(x + h <= upper, h, -h)
        xs = np.vstack([x[None], x[None] + np.diag(steps)])
        r = cost.residuals(xs)
        return ((r[1:] - r[0]) / steps[:, None]).T

    x0 = np.clip(x0, lower + 1e-9, upper - 1e-9)
    res = least_squares(fun, x0, jac=jac, bounds=(lower, upper), method="trf", x_scale=0.001,
                        xtol=1e-6, ftol=1e-8, max_nfev=POLISH_MAX_EVALUATIONS)  # fmt: skip
    return res.x, float(2 * res.cost)


def _cma_minimize(
    cost: _DigitCost, x0, lower, upper, options: FitOptions, seed: int, restarts=None, sigma=0.25
):
    import cma

    restarts = options.restarts if restarts is None else restarts
    rng = np.random.default_rng(seed)
    best_x, best_f = None, np.inf
    span = np.asarray(upper) - np.asarray(lower)
    for run in range(restarts + 1):
        start = x0 if run == 0 else rng.uniform(lower + 0.15 * span, upper - 0.15 * span)
        opts = cma.CMAOptions()
        opts.set(
            {
                "bounds": [list(lower), list(upper)],
                "popsize": options.popsize * (2**run),
                "seed": int(rng.integers(1, 2**31 - 1)),
                "maxiter": options.max_iterations,
                "tolfun": 1e-13,
                "tolx": 1e-4,  # 100 um: the basin; the local passes that follow polish
                "verbose": -9,
                "CMA_stds": list(span / 4),
            }
        )
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            es = cma.CMAEvolutionStrategy(list(start), sigma, opts)
            while not es.stop():
                xs = es.ask()
                es.tell(xs, list(cost(np.array(xs))))
        x = np.asarray(es.result.xbest, dtype=float)
        f = float(cost(x[None])[0])
        if f < best_f:
            best_x, best_f = x, f
    return best_x, best_f


def combine_trials(trials: list[MarkerTrial]) -> MarkerTrial:
    """One trial holding the frames of several trials of a subject (same markers, same rate)."""
    first = trials[0]
    if len(trials) == 1:  # nothing to combine (no copy of a long trial)
        return first
    labels = tuple(first.labels)
    parts = []
    for t in trials:
        missing = sorted(set(labels) - set(t.labels))
        if missing:
            raise MissingMarkerError(missing, t.labels, t.source)
        parts.append(t.select(labels).positions_m)
    side = next((t.side for t in trials if t.side), None)
    return MarkerTrial(np.concatenate(parts, axis=0), labels, first.rate_hz, side, first.source,
                       first.subject, first.markerset)  # fmt: skip


def thin_frames(trial: MarkerTrial, budget: int) -> tuple[MarkerTrial, str]:
    """A trial of at most ``budget`` frames: every k-th frame (the smallest such k) at the rate
    ``rate_hz / k``, so every kept frame keeps its time; and a note saying so. A trial within
    the budget (or a budget of 0) comes back as it is, with an empty note."""
    n = trial.n_frames
    if not budget or n <= budget:
        return trial, ""
    k = -(-n // budget)
    thinned = dataclasses.replace(
        trial, positions_m=np.ascontiguousarray(trial.positions_m[::k]), rate_hz=trial.rate_hz / k,
        copy=False,
    )  # fmt: skip
    note = (
        f"the trial has {n} frames, more than the fit's frame budget of {budget}: the fit used "
        f"one frame in {k} ({thinned.n_frames} frames at {thinned.rate_hz:g} Hz)"
    )
    return thinned, note


def fit_markers(
    trial: MarkerTrial,
    subject: str | None = None,
    side: str | None = None,
    options: FitOptions | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> FitResult:
    """The marker fit of one trial (skin markers over the joints): the paper's ESM, then the
    refined method's skin model (:func:`handmodel.estimate.fit.fit_trial` screens, thins and
    dispatches to it).

    Raises:
        FitError: a digit has too few complete frames.
    """
    options = options or FitOptions()
    t0 = time.perf_counter()
    side, subject, warns = resolve_side_and_subject(trial, side, subject, "markers")
    s = 1 if side == "right" else -1
    # The schedule: a global CMA-ES run per digit on the paper's cost (palm axes from the MCP
    # markers, the wrist depth prior), then passes that take the palm axes from the MCP
    # centres of the last step (the MCP markers sit above the joints and slide) and refit
    # every digit locally. The wrist depth stays at its stated prior: with a still wrist the
    # data cannot identify it, and no phalanx length depends on it (landmarks.back_normal).
    # The refined method then continues from the ESM solution with its skin model, by least
    # squares.
    schedule = ["esm"] * (1 + options.passes)
    if options.method != "esm":  # the palm frame has converged with the ESM passes
        schedule += [options.method]
    trial = smoothed(trial, options.trial_frames)  # a shaft-protocol trial is filtered
    wrist = trial.marker(WRIST_MARKER)
    chains = {d: trial.chain(d)[:, 1:] for d in DIGITS}  # the digit's four markers
    shafts = shaft_chains(trial)  # the shaft protocol's markers, if the trial has them
    prep = _prepare(wrist, chains, s, options.wrist_depth_m, shafts=shafts)
    xs: dict[str, np.ndarray] | None = None
    out = {}
    for step, method in enumerate(schedule):
        fits, centres = {}, {}
        for k, d in enumerate(DIGITS):
            seed = options.seed * 1000 + 10 * k + step
            start = None if xs is None else xs[d]
            fits[d], centres[d] = _fit_digit(d, prep, method, options, seed, start)
            if progress is not None:
                progress(step * len(DIGITS) + k + 1, len(schedule) * len(DIGITS))
        if method == "esm":
            esm_fits, esm_centres = dict(fits), dict(centres)
        else:  # keep the skin model only for digits whose length variation it explains
            for d in DIGITS:
                gain = 1.0 - _phalanx_variance(fits[d]) / max(_phalanx_variance(esm_fits[d]), 1e-30)
                # with shaft markers the refined solution is the one that uses them
                if gain >= options.min_skin_model_gain or (shafts and d in shafts):
                    fits[d] = dataclasses.replace(fits[d], skin_model=True)
                else:
                    fits[d], centres[d] = esm_fits[d], esm_centres[d]
        xs = {d: fits[d].x for d in DIGITS}
        last = step + 1 == len(schedule) or schedule[step + 1] != method
        if last:
            out[method] = _assemble(prep, subject, side, fits, centres, options, method)
        if step + 1 < len(schedule):
            mcp = {f: centres[f][:, 0] for f in ("index", "middle", "little")}
            prep = _prepare(wrist, chains, s, options.wrist_depth_m, mcp, shafts)
    seconds = time.perf_counter() - t0
    esm_params, esm_digits, esm_w = out["esm"]
    esm = FitResult(esm_params, "esm", esm_digits, tuple(warns + esm_w), seconds)
    if options.method == "esm":
        return esm
    params, digit_fits, w = out[options.method]
    return FitResult(params, options.method, digit_fits, tuple(warns + w), seconds, esm)


def placement_offsets(options: FitOptions, digit: str):
    """The measured offsets along the digit (3,) of a digit's joint markers, or None."""
    if not options.placements:
        return None
    return np.array(digit_offsets(options.placements, digit))


def _phalanx_variance(fit: DigitFit) -> float:
    """Summed variance over the frames of a digit's three phalanx lengths (m^2)."""
    return sum(link.sd_m**2 for link in fit.links[1:])


def _fit_digit(
    digit: str, prep: _Prepared, method: str, options: FitOptions, seed: int, start=None
):
    full_cost = _DigitCost(  # every complete frame
        digit, prep, method, options.slide_penalty, options.nail_height_ratio,
        options.along_prior_sd_m, placement_offsets(options, digit),
    )  # fmt: skip
    cost = full_cost.subset(options.max_frames)  # what the optimizer iterates on
    n = int(full_cost.valid.sum())
    if n < 10:
        raise FitError(
            f"the {digit} has only {n} frames in which all its markers and the wrist are visible; "
            "at least 10 are needed"
        )
    prior = np.array(anth.NOMINAL_MARKER_DEPTH_M[digit])
    bend_range = _bend_range(full_cost.markers)
    identifiable = bend_range >= options.min_bend_range_rad
    lo, hi = options.depth_bounds_m
    if method == "esm":
        lower, upper = np.full(3, lo), np.full(3, hi)
        x0 = prior if start is None else np.asarray(start)[:3]
    else:  # depth change and skin excursion per radian of bend
        lim = options.skin_bound_m_per_rad
        n_along = 3 if full_cost.along else 0
        lower = np.concatenate([np.full(3, lo), np.full(6, -lim), np.full(n_along, -ALONG_BOUND_M)])
        upper = np.concatenate([np.full(3, hi), np.full(6, lim), np.full(n_along, ALONG_BOUND_M)])
        if full_cost.shaft is not None:  # the shaft markers' slides
            n_slide = full_cost.shaft.n_params
            lower, upper = np.r_[lower, np.full(n_slide, -lim)], np.r_[upper, np.full(n_slide, lim)]
            n_tilt = full_cost.n_tilt  # each joint's axis tilt
            lower = np.r_[lower, np.full(n_tilt, -AXIS_TILT_BOUND_RAD)]
            upper = np.r_[upper, np.full(n_tilt, AXIS_TILT_BOUND_RAD)]
        x0 = prior if start is None else np.asarray(start)
        x0 = np.concatenate([x0, np.zeros(lower.size - x0.size)])
    if method != "esm":  # the bends move with the centres too
        if start is not None and identifiable:
            # the fixed-point steps start from the centres of the start, converged: from the
            # prior-depth centres, three steps leave them unconverged where the depths are
            # far from the priors, and the local search then stops where the truncation,
            # not the data, puts it (MyoHand's thumb: 5 mm on one frame more or less)
            full_cost.iterations = START_ITERATIONS
            full_cost.start = full_cost.centres(x0[None])[0]
            cost = full_cost.subset(options.max_frames)
        cost.iterations = full_cost.iterations = 3
    elif start is not None:
        cost.iterations = full_cost.iterations = 6
    if not identifiable:
        x = np.concatenate([prior, np.zeros(x0.size - 3)])
    elif method != "esm":
        cost.noise_m = max(full_cost.length_noise(x0), options.min_length_noise_m)
        x, _ = _least_squares(cost, x0, lower, upper)
    elif start is None:  # the paper's evolutionary strategy, with restarts; the global
        # search only has to find the basin, on fewer frames; the later passes polish
        search = full_cost.subset(min(SEARCH_FRAMES, max(12, options.max_frames // 3)))
        x, _ = _cma_minimize(search, x0, lower, upper, options, seed)
        cost.evaluations += search.evaluations
    else:  # a later pass: polish the last solution locally (the cost is a sum of squares)
        x, _ = _least_squares(cost, x0, lower, upper)
    # every complete frame's centres, once: the cost, the lengths and the postures' start
    centres = full_cost.centres(x[None])
    lengths = full_cost.lengths(x[None], centres)
    f = float(full_cost(x[None], lengths)[0])
    lengths = lengths[0]
    fit = DigitFit(
        digit=digit,
        depths_m=tuple(float(v) for v in x[:3]),
        x=np.asarray(x, dtype=float),
        cost_m2=f,
        n_frames=n,
        evaluations=cost.evaluations,
        bend_range_rad=bend_range,
        links=tuple(
            LinkDiagnostics(name, float(lengths[:, i].mean()), float(lengths[:, i].std()), n)
            for i, name in enumerate(LINK_NAMES[digit])
        ),
        identifiable=identifiable,
    )
    full = np.full((prep.wrist_centre.shape[0], 4, 3), np.nan)
    full[full_cost.valid] = centres[0]
    return fit, full


def _thumb_rest_rpy(centres_in_palm: np.ndarray, s: int, ip_depth_m: float, options) -> tuple:
    """The thumb's base frame at q = 0, measured: the metacarpal frame of its most extended
    postures (x along the metacarpal, y the MCP/IP flexion axis, the normal of the thumb's
    plane), as roll, pitch, yaw in the palm frame; the nominal one without such frames."""
    c = centres_in_palm[np.isfinite(centres_in_palm).all(axis=(1, 2))]
    nominal = THUMB_REST_RPY_RIGHT
    if len(c) < 10:
        return (s * nominal[0], nominal[1], s * nominal[2])
    ref = thumb_axis_reference(s)
    axis = flexion_axis("thumb", c, np.broadcast_to([0.0, 0.0, 1.0], (len(c), 3)), ref[None])
    h = options.nail_height_ratio * ip_depth_m
    bend = joint_bends(c, axis, np.broadcast_to([0.0, 0.0, 1.0], (len(c), 3)), h).sum(axis=1)
    ext = bend <= np.percentile(bend, 5)
    x = unit(unit(c[ext, 1] - c[ext, 0]).mean(axis=0))
    y = axis[ext].mean(axis=0)
    y = unit(y - np.dot(y, x) * x)
    z = np.cross(x, y)
    return _rpy(np.stack([x, y, z], axis=1))


def _rpy(m: np.ndarray) -> tuple[float, float, float]:
    """URDF roll, pitch, yaw of a rotation matrix (R = Rz(yaw) Ry(pitch) Rx(roll))."""
    pitch = -math.asin(max(-1.0, min(1.0, float(m[2, 0]))))
    return (math.atan2(m[2, 1], m[2, 2]), pitch, math.atan2(m[1, 0], m[0, 0]))


def _assemble(prep, subject, side, fits, centres, options, method):
    warns: list[str] = []
    wrist_depth = options.wrist_depth_m
    s = prep.side_sign
    R, o = palm_frame(
        prep.wrist_centre,
        centres["index"][:, 0],
        centres["middle"][:, 0],
        centres["little"][:, 0],
        s,
    )
    digits = {}
    digit_fits = {}
    for d in DIGITS:
        fit = fits[d]
        base = np.nanmean(to_frame(centres[d][:, 0], R, o), axis=0)
        if not np.all(np.isfinite(base)):
            raise FitError(f"the {d} base joint could not be located in the palm frame")
        if d == "middle":  # on the palm x axis by the frame's definition
            base = np.array([np.linalg.norm(base), 0.0, 0.0])
        lengths = tuple(link.length_m for link in fit.links[1:])
        rest = (0.0, 0.0, 0.0)
        if d == "thumb":
            rest = _thumb_rest_rpy(to_frame(centres[d], R, o), s, fit.depths_m[2], options)
        tip_h = options.nail_height_ratio * fit.depths_m[2]
        digits[d] = DigitParameters(tuple(base), lengths, fit.depths_m, rest, tip_h, name=d,
                                    links_estimated_by=("markers",) * 4)  # fmt: skip
        links = list(fit.links)
        links[0] = LinkDiagnostics(
            links[0].name,
            float(np.linalg.norm(base)),
            links[0].sd_m,
            links[0].n_frames,
            constrained=False,
            note=f"rests on the wrist depth prior ({wrist_depth * 1e3:.0f} mm)",
        )
        if not fit.identifiable:
            bend_deg = math.degrees(fit.bend_range_rad)
            note = f"too little motion ({bend_deg:.0f} deg): depths are priors"
            links = [
                LinkDiagnostics(lk.name, lk.length_m, lk.sd_m, lk.n_frames, False, note)
                for lk in links
            ]
            warns.append(too_little_motion(d, fit.bend_range_rad, options.min_bend_range_rad))
        digit_fits[d] = dataclasses.replace(fit, links=tuple(links))
    hl, hb = size_from_digits(digits)
    params = HandParameters(
        subject=subject,
        side=side,
        hand_length_m=hl,
        hand_breadth_m=hb,
        wrist_depth_m=wrist_depth,
        source=f"fit:{method}",
        **digits,
    )
    if options.placements:  # the fitted hand's markers (and so the IK) at their offsets
        params = with_marker_offsets(params, options.placements)
    if prep.shafts:  # and at the offsets the shaft protocol fitted
        params = with_marker_offsets(params, fitted_offsets(fits))
    return params, digit_fits, warns


def too_little_motion(digit: str, bend_rad: float, needed_rad: float) -> str:
    """The warning for a digit whose bend range cannot identify its marker depths.

    Its figures are rounded down and up, so a bend just short of the threshold never reads
    as equal to it.
    """
    have = math.floor(math.degrees(bend_rad) * 10) / 10
    need = math.ceil(math.degrees(needed_rad) * 10 - 1e-9) / 10
    return (
        f"the {digit} moves too little ({have:.1f} deg of bend, {need:.1f} needed) to "
        "identify its marker depths; its lengths rest on the depth priors"
    )
