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
import functools
import math
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from .. import anthropometry as anth
from ..errors import FitError, MissingMarkerError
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
from ..hand.parameters import (
    THUMB_REST_RPY_RIGHT,
    DigitParameters,
    HandParameters,
    size_from_digits,
)
from ..trials.markers import MarkerTrial
from ..trials.outliers import screened_fit

METHODS = ("refined", "esm")
FRAME_BUDGET = 20_000
"""Default :attr:`FitOptions.frame_budget`: most frames a fit uses (docs/method.md)."""
POINTS = ("markers", "centres")  # skin markers over the joints, or joint centres (keypoints)
# Stated priors of the refined method's skin model (see docs/method.md).
PRIOR_DEPTH_SD_M = 0.0015  # marker depth around the nominal anthropometric depth
PRIOR_COMPRESSION_SD = 0.002  # change of depth per radian of bend (m/rad)
PRIOR_SLIDE_SD = 0.003  # skin excursion along the digit per radian of bend (m/rad)
ALONG_BOUND_M = 0.004  # bound of a joint marker's constant offset along the digit
LINK_NAMES = {
    "thumb": ("wrist-CMC", "metacarpal", "proximal", "distal"),
    **{f: ("wrist-MCP", "proximal", "middle", "distal") for f in anth.FINGERS},
}


@dataclass(frozen=True)
class FitOptions:
    """Settings of the estimator.

    Attributes:
        method: "refined" (default: ESM plus the bend-dependent marker model, see docs) or
            "esm" (the paper's cost as it stands).
        seed: seed of every random draw of CMA-ES.
        restarts: CMA-ES restarts after the first run (from random starts, larger population).
        popsize: population of the first run.
        max_iterations: generation limit of one run.
        depth_bounds_m: box bounds of every marker depth.
        wrist_depth_m: the stated prior of the wrist marker depth; with the wrist held still
            the data cannot identify it, so it is used as given and the wrist-to-MCP links
            that rest on it are flagged.
        passes: ESM passes after the first (palm axes from the last pass's MCP centres, then a
            local least-squares refit of every digit).
        skin_bound_m_per_rad: bound of the refined method's depth change and skin excursion
            per radian of bend.
        min_skin_model_gain: the refined method keeps its skin model for a digit only when it
            removes at least this fraction of the variance of the phalanx lengths over the
            frames left by the paper's cost; otherwise that digit keeps the ESM solution (a
            skin model the data do not ask for only adds freedom).
        min_length_noise_m: floor of the length noise that weighs the data against the
            priors (skin is never noise-free; without a floor, clean data would let model
            error decide what the data leave free).
        min_bend_range_rad: a digit whose joints bend less than this over the trial cannot
            identify its depths; its depths stay at the priors and a warning is raised.
        slide_penalty: weight of the D term in the refined method (per m^2 of depth change).
        along_prior_sd_m: with a positive value the refined method also estimates, per
            joint, where along the digit the marker sits (a constant offset along the digit
            in the joint's half-angle frame, zero on the bisector through the centre), with
            this Gaussian prior around zero. Default 0: every marker on its bisector, a
            stated prior. A grasp cannot identify the offset (it changes the two adjacent
            links by a term quadratic in the bend, which the depths nearly absorb); grasp +
            calibration can on markers that do not slide, but with skin sliding the estimate
            was worse than the prior on our simulator (docs/results/myohand_geometry.md).
            At the DIP (IP) it is the same unknown as the nail height.
        nail_height_ratio: the fingertip marker sits on the nail, dorsal of the distal
            segment's axis, by this fraction of the DIP (IP) marker's depth (a stated prior
            from anatomy: the dorsal skin runs from the DIP to the nail at about the same
            height, a little lower toward the tip; a grasp cannot identify it, see
            docs/method.md). 0 puts the marker on the axis.
        max_frames: complete frames (evenly spread) the optimizer uses per digit; the lengths
            are then averaged over all complete frames.
        points: "markers" (skin markers) or "centres" (joint-centre keypoints: the fit of
            :mod:`handmodel.estimate.keypointfit`, no depths, no skin model); a trial whose marker set
            says its points are joint centres is fitted as "centres" in any case.
        bootstrap: block-bootstrap replicates for the 95 % interval of every length
            (:mod:`handmodel.estimate.bootstrap`); 0 for none.
        frame_budget: most frames a fit uses (bounds its memory and time on long trials): a
            longer trial is thinned to every k-th frame (the smallest k that fits, times kept:
            the rate becomes rate / k) and the fit says so in its warnings; a trial of at most
            this many frames is fitted exactly as it is. 0: no budget.
    """

    method: str = "refined"
    seed: int = 0
    restarts: int = 1
    popsize: int = 10
    max_iterations: int = 120
    depth_bounds_m: tuple[float, float] = (0.0, 0.025)
    wrist_depth_m: float = anth.NOMINAL_WRIST_DEPTH_M
    min_bend_range_rad: float = math.radians(25.0)
    slide_penalty: float = 1.0
    max_frames: int = 120
    passes: int = 3
    skin_bound_m_per_rad: float = 0.008
    min_length_noise_m: float = 3e-4
    min_skin_model_gain: float = 0.05
    nail_height_ratio: float = 0.75
    along_prior_sd_m: float = 0.0
    points: str = "markers"
    bootstrap: int = 0
    frame_budget: int = FRAME_BUDGET

    def __post_init__(self) -> None:
        if self.points not in POINTS or self.bootstrap < 0:
            raise FitError(f"points must be one of {', '.join(POINTS)} and bootstrap >= 0")
        if self.frame_budget != 0 and self.frame_budget < 100:
            raise FitError(f"frame_budget must be 0 or at least 100, not {self.frame_budget}")
        if self.method not in METHODS:
            raise FitError(
                f"unknown fit method {self.method!r}; choose one of {', '.join(METHODS)}"
            )
        lo, hi = self.depth_bounds_m
        if not (0 <= lo < hi <= 0.05):
            raise FitError(
                f"depth bounds must satisfy 0 <= lower < upper <= 0.05 m, got {lo}, {hi}"
            )
        if not (math.isfinite(self.along_prior_sd_m) and 0 <= self.along_prior_sd_m < 0.01):
            raise FitError("along_prior_sd_m must lie in [0, 0.01) m")
        if self.restarts < 0 or self.popsize < 4 or self.max_iterations < 5:
            raise FitError("restarts >= 0, popsize >= 4 and max_iterations >= 5 are needed")


@dataclass(frozen=True)
class LinkDiagnostics:
    """One link of one digit.

    Attributes:
        name: e.g. "proximal".
        length_m: fitted length (mean over frames).
        sd_m: SD of the link's length over the frames used.
        n_frames: frames used.
        constrained: False when the data barely constrain the link (see ``note``).
        note: why a link is flagged.
    """

    name: str
    length_m: float
    sd_m: float
    n_frames: int
    constrained: bool = True
    note: str = ""


@dataclass(frozen=True)
class DigitFit:
    """The fit of one digit: depths, cost, per-link diagnostics."""

    digit: str
    depths_m: tuple[float, float, float]
    x: np.ndarray = field(repr=False, compare=False)
    cost_m2: float
    n_frames: int
    evaluations: int
    bend_range_rad: float
    links: tuple[LinkDiagnostics, ...]
    identifiable: bool = True
    skin_model: bool = False


@dataclass(frozen=True)
class FitResult:
    """Outcome of :func:`fit_trial`.

    Attributes:
        params: the fitted hand.
        method: the method that produced ``params``.
        digits: per-digit fits.
        warnings: things the user must know (unidentifiable depths, side mismatch, ...).
        seconds: wall time of the fit.
        esm: the paper's ESM result when ``method`` is "refined" (for comparison).
    """

    params: HandParameters
    method: str
    digits: dict[str, DigitFit]
    warnings: tuple[str, ...] = ()
    seconds: float = 0.0
    esm: FitResult | None = field(default=None, repr=False)

    def table(self) -> str:
        """A per-link text table of fitted lengths, their 95 % intervals (when bootstrapped)
        and their variation over frames."""
        lines = [
            f"{'digit':<7} {'link':<11} {'length mm':>9} {'95% CI mm':>13} {'SD mm':>6} "
            f"{'frames':>6}  note",
        ]
        for d, fit in self.digits.items():
            ci = self.params.digit(d).links_ci95_m or ((math.nan, math.nan),) * 4
            for link, (lo, hi) in zip(fit.links, ci):
                flag = "" if link.constrained else f"weak: {link.note}"
                cell = f"{lo * 1e3:6.2f}-{hi * 1e3:6.2f}" if math.isfinite(lo) else "-"
                lines.append(
                    f"{d:<7} {link.name:<11} {link.length_m * 1e3:9.2f} {cell:>13} "
                    f"{link.sd_m * 1e3:6.2f} {link.n_frames:6d}  {flag}"
                )
            depths = ", ".join(f"{v * 1e3:.1f}" for v in fit.depths_m)
            skin = "  (skin model)" if fit.skin_model else ""
            lines.append(f"{'':<7} {'depths':<11} {depths:>9} mm{skin}")
        return "\n".join(lines)


# ---------------------------------------------------------------------------- geometry
def infer_side(trial: MarkerTrial) -> str:
    """Right or left from the marker layout: the fingertips flex away from the markers."""
    w = trial.marker(anth.WRIST_MARKER)
    mid = trial.marker("MIDDLE_MCP")
    n = np.cross(mid - w, trial.marker("INDEX_MCP") - trial.marker("LITTLE_MCP"))
    rel = [
        trial.marker(f"{f.upper()}_TIP") - trial.marker(f"{f.upper()}_MCP") for f in anth.FINGERS
    ]
    s = np.nansum([np.nansum(np.sum(r * n, axis=-1)) for r in rel])
    return "right" if s < 0 else "left"


def resolve_side_and_subject(
    trial: MarkerTrial, side: str | None, subject: str | None, points: str
) -> tuple[str, str, list[str]]:
    """The side (given, the trial's, else inferred) and subject id of a fit, and a warning
    when the given side disagrees with the layout of the ``points`` ("markers", "points")."""
    warns: list[str] = []
    inferred = infer_side(trial)
    side = side or trial.side or inferred
    if side != inferred:
        warns.append(
            f"the {points} look like a {inferred} hand but the side given is {side}; check --side"
        )
    return side, subject or trial.subject or "subject", warns


@dataclass(frozen=True)
class _Prepared:
    side_sign: int
    wrist_centre: np.ndarray  # (T, 3)
    rotation: np.ndarray  # (T, 3, 3) palm axes
    back: np.ndarray  # (T, 3) back-of-hand normal (the MCP bisectors' palm side)
    chains: dict[str, np.ndarray]  # digit -> (T, 4, 3)


def _prepare(
    wrist: np.ndarray,
    chains: dict[str, np.ndarray],
    side_sign: int,
    wrist_depth_m: float,
    mcp_centres: dict | None = None,
) -> _Prepared:
    """Wrist centre, palm axes and back normal per frame, from the MCP markers or centres."""
    mcp = mcp_centres or {f: chains[f][:, 0] for f in ("index", "middle", "little")}
    R, wc, back = palm_axes(
        wrist, mcp["index"], mcp["middle"], mcp["little"], wrist_depth_m, side_sign,
        fill_gaps=mcp_centres is not None,
    )  # fmt: skip
    return _Prepared(side_sign, wc, R, back, chains)


def _bend_range(chain: np.ndarray) -> float:
    u = unit(np.diff(chain, axis=-2))
    cos = np.clip(np.sum(u[:, :-1] * u[:, 1:], axis=-1), -1, 1)
    bend = np.arccos(cos).sum(axis=-1)
    bend = bend[np.isfinite(bend)]
    if bend.size < 2:
        return 0.0
    return float(np.percentile(bend, 95) - np.percentile(bend, 5))


POLISH_MAX_EVALUATIONS = 30
"""Cap on the cost evaluations (scipy's ``max_nfev``) of one least-squares pass: the passes
polish a solution already in its basin, and the cap bounds the fit's time (issue 13)."""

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

    def subset(self, max_frames: int) -> _DigitCost:
        """The same cost on an even subset of at most ``max_frames`` of its frames."""
        sub = copy.copy(self)
        sub.prior_mean, sub.prior_sd = self.prior_mean.copy(), self.prior_sd.copy()
        n = self.markers.shape[0]
        if max_frames and n > max_frames:
            rows = np.linspace(0, n - 1, max_frames).round().astype(int)
            for name in ("markers", "wc", "z", "thumb_ref", "axis", "start", "bend"):
                setattr(sub, name, getattr(self, name)[rows])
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
        return _by_chunks(self.markers.shape[0], lambda c: centres_from_markers(
            self.digit, self.markers[None, c], x[:, None, :3], self.z[None, c],
            axis=self.axis[None, c], start=self.start[None, c], iterations=self.iterations,
            skin=skin, tip_height_m=self.nail_ratio * x[:, None, 2], along_m=along,
        ), axis=1, rows=x.shape[0])  # fmt: skip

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
        lengths = self.lengths(x) if lengths is None else lengths
        r = (lengths - lengths.mean(axis=1, keepdims=True)).reshape(x.shape[0], -1)
        if self.method == "esm":  # constant depths: the D term is identically zero
            return r
        depth, slide = self.offsets(x)
        dist = np.sqrt(depth**2 + slide**2)  # |D(t)|, marker to joint centre
        rd = math.sqrt(self.slide_penalty) * (dist - dist.mean(axis=1, keepdims=True))
        # weighted by the length noise, plus the stated priors of the skin model
        data = np.concatenate([r, rd.reshape(x.shape[0], -1)], axis=1) / self.noise_m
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


def _with_note(result: FitResult, note: str) -> FitResult:
    esm = None if result.esm is None else _with_note(result.esm, note)
    return dataclasses.replace(result, warnings=(note, *result.warnings), esm=esm)


def _frame_budget(fit):
    """Decorate ``fit_trial``: a trial longer than ``options.frame_budget`` is thinned first
    (:func:`thin_frames`) and the result says so in its warnings."""

    @functools.wraps(fit)
    def wrapper(trial, subject=None, side=None, options=None, progress=None):
        budget = (options or FitOptions()).frame_budget
        if isinstance(trial, (list, tuple)) and len(trial) > 1:
            trial = combine_trials(list(trial))
        one = trial[0] if isinstance(trial, (list, tuple)) and trial else trial
        if not isinstance(one, MarkerTrial) or not budget or one.n_frames <= budget:
            return fit(trial, subject, side, options, progress)  # as it is
        thinned, note = thin_frames(one, budget)
        return _with_note(fit(thinned, subject, side, options, progress), note)

    return wrapper


@screened_fit  # outlier frames dropped and reported (handmodel.trials.outliers)
@_frame_budget  # long trials thinned to the frame budget (FitOptions.frame_budget)
def fit_trial(
    trial: MarkerTrial | list[MarkerTrial],
    subject: str | None = None,
    side: str | None = None,
    options: FitOptions | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> FitResult:
    """Estimate a subject's hand from one marker trial.

    Args:
        trial: the markers (any lab frame, metres), or several trials of one subject (a grasp
            and a calibration motion) to fit together.
        subject: subject id (default: the trial's, else "subject").
        side: "right" or "left" (default: the trial's, else inferred from the markers).
        options: estimator settings.
        progress: called with ``(step, total)`` after each digit of each optimization step
            (for progress bars).

    Returns:
        A FitResult; with the refined method its ``esm`` holds the paper's ESM fit.

    Raises:
        FitError: a digit has too few complete frames.
    """
    options = options or FitOptions()
    t0 = time.perf_counter()
    if options.bootstrap:  # fit, then intervals on every length
        from .bootstrap import with_intervals

        return with_intervals(trial, subject, side, options, progress)
    if isinstance(trial, (list, tuple)):
        if not trial:
            raise FitError("no trial to fit")
        trial = combine_trials(list(trial))
    w = anth.WRIST_MARKER
    if options.points == "centres" or (trial.has(w) and trial.kind(w) == "centre"):  # keypoints
        from .keypointfit import fit_keypoints

        return fit_keypoints(trial, subject, side)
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
    wrist = trial.marker(anth.WRIST_MARKER)
    chains = {d: trial.chain(d)[:, 1:] for d in anth.DIGITS}  # the digit's four markers
    prep = _prepare(wrist, chains, s, options.wrist_depth_m)
    xs: dict[str, np.ndarray] | None = None
    out = {}
    for step, method in enumerate(schedule):
        fits, centres = {}, {}
        for k, d in enumerate(anth.DIGITS):
            seed = options.seed * 1000 + 10 * k + step
            start = None if xs is None else xs[d]
            fits[d], centres[d] = _fit_digit(d, prep, method, options, seed, start)
            if progress is not None:
                progress(step * len(anth.DIGITS) + k + 1, len(schedule) * len(anth.DIGITS))
        if method == "esm":
            esm_fits, esm_centres = dict(fits), dict(centres)
        else:  # keep the skin model only for digits whose length variation it explains
            for d in anth.DIGITS:
                gain = 1.0 - _phalanx_variance(fits[d]) / max(_phalanx_variance(esm_fits[d]), 1e-30)
                if gain >= options.min_skin_model_gain:
                    fits[d] = dataclasses.replace(fits[d], skin_model=True)
                else:
                    fits[d], centres[d] = esm_fits[d], esm_centres[d]
        xs = {d: fits[d].x for d in anth.DIGITS}
        last = step + 1 == len(schedule) or schedule[step + 1] != method
        if last:
            out[method] = _assemble(prep, subject, side, fits, centres, options, method)
        if step + 1 < len(schedule):
            mcp = {f: centres[f][:, 0] for f in ("index", "middle", "little")}
            prep = _prepare(wrist, chains, s, options.wrist_depth_m, mcp)
    seconds = time.perf_counter() - t0
    esm_params, esm_digits, esm_w = out["esm"]
    esm = FitResult(esm_params, "esm", esm_digits, tuple(warns + esm_w), seconds)
    if options.method == "esm":
        return esm
    params, digit_fits, w = out[options.method]
    return FitResult(params, options.method, digit_fits, tuple(warns + w), seconds, esm)


def _phalanx_variance(fit: DigitFit) -> float:
    """Summed variance over the frames of a digit's three phalanx lengths (m^2)."""
    return sum(link.sd_m**2 for link in fit.links[1:])


def _fit_digit(
    digit: str, prep: _Prepared, method: str, options: FitOptions, seed: int, start=None
):
    full_cost = _DigitCost(  # every complete frame
        digit, prep, method, options.slide_penalty, options.nail_height_ratio,
        options.along_prior_sd_m,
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
        x0 = prior if start is None else np.asarray(start)
        x0 = np.concatenate([x0, np.zeros(lower.size - x0.size)])
    if method != "esm":  # the bends move with the centres too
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
        search = full_cost.subset(max(12, options.max_frames // 3))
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
    for d in anth.DIGITS:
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
        digits[d] = DigitParameters(tuple(base), lengths, fit.depths_m, rest, tip_h, name=d)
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
            warns.append(
                f"the {d} moves too little ({math.degrees(fit.bend_range_rad):.0f} deg of bend, "
                f"{math.degrees(options.min_bend_range_rad):.0f} needed) to identify its marker "
                "depths; its lengths rest on the depth priors"
            )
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
    return params, digit_fits, warns
