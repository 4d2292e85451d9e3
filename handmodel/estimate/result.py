"""What every fit takes and gives back: the options, the per-link and per-digit diagnostics,
the result, and the side and subject a fit resolves (shared by the marker and keypoint fits)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..errors import FitError
from ..hand import anthropometry as anth
from ..hand.digit import LENGTH_ESTIMATORS
from ..hand.parameters import HandParameters
from ..hand.placements import check_placements
from ..names import FINGERS, WRIST_MARKER
from ..trials.markers import MarkerTrial

METHODS = ("refined", "esm")
FRAME_BUDGET = 20_000
"""Default :attr:`FitOptions.frame_budget`: most frames a fit uses (docs/method.md)."""
POINTS = ("markers", "centres")  # skin markers over the joints, or joint centres (keypoints)
# Stated priors of the refined method's skin model (see docs/method.md).
LINK_NAMES = {
    "thumb": ("wrist-CMC", "metacarpal", "proximal", "distal"),
    **{f: ("wrist-MCP", "proximal", "middle", "distal") for f in FINGERS},
}


SOURCE_WORDS = {
    "frames": "frame noise",
    "drift": "drift between time blocks",
    "trials": "spread between repeated trials",
    "depth": "marker-depth prior",
    "skin": "skin-model prior (compression, sliding)",
    "placement": "marker-placement prior (offset along the digit)",
    "axis": "joint-axis prior (each joint's flexion axis tilted from the digit's one axis)",
    "reference": "the joint markers' point (below the thumb's CMC marker by the nominal depth "
    "where the clusters give its metacarpal), on a joint's axis the digit's midline, where the "
    "clusters leave a centre free (cluster protocol)",
    "nail": "nail-height prior",
    "wrist": "wrist-depth prior",
    "base": "thumb-base prior (where along the metacarpal the CMC's centre lies)",
    "detector": "keypoint-detector length bias (stated relative SD, keypoint fit)",
}
"""Each variance source in words, in the order of the fit's table."""
SOURCES = tuple(SOURCE_WORDS)
"""Variance sources, in the order of the fit's table."""
PRIOR_SOURCES = tuple(k for k in SOURCE_WORDS if k not in ("frames", "drift", "trials"))
"""The sources that are stated priors (the others are what the recording shows)."""
MAJOR_SHARE = 0.05
"""A source with at least this share of a link's variance is named in the tables."""


def source_legend(named) -> str:
    """One line saying what each source in ``named`` is, in the order of :data:`SOURCES`."""
    return "sources: " + "; ".join(f"{k} = {SOURCE_WORDS[k]}" for k in SOURCES if k in named)


def major_sources(shares: dict[str, float]) -> list[tuple[float, str]]:
    """The sources with at least :data:`MAJOR_SHARE` of the variance, largest first, as
    (share, source)."""
    return sorted(((v, k) for k, v in shares.items() if v >= MAJOR_SHARE), reverse=True)


def share_words(major: list[tuple[float, str]]) -> str:
    """:func:`major_sources` in words: ``"placement 71 %, frames 20 %"``."""
    return ", ".join(f"{k} {100 * v:.0f} %" for v, k in major)


def interval_sources(sd_by_source: dict[str, float]) -> tuple[list[tuple[float, str]], float]:
    """An interval's :func:`major_sources` (from per-source SDs) and the share of its variance
    held by priors; no sources and 0 for an interval without variance."""
    var = {k: float(np.nan_to_num(v)) ** 2 for k, v in sd_by_source.items()}
    total = sum(var.values())
    if total <= 0:
        return [], 0.0
    prior = sum(var[k] for k in PRIOR_SOURCES if k in var) / total
    return major_sources({k: v / total for k, v in var.items()}), prior


def rests_on(sd_by_source: dict[str, float]) -> tuple[str, float]:
    """What an interval rests on, in words, and the share of its variance held by priors.

    E.g. ``("placement 71 %, frames 20 %, skin 9 %", 0.80)``: the sources with at least 5 %
    of the variance, largest first.
    """
    major, prior = interval_sources(sd_by_source)
    return (share_words(major) or "-"), prior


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
        max_frames: complete frames the local passes use per digit, chosen by content
            (:func:`handmodel.estimate.markerfit.frame_keys`) when there are more; the global
            search uses at most ``SEARCH_FRAMES`` of them (it only finds the basin); the lengths
            are then averaged over all complete frames.
        points: "markers" (skin markers) or "centres" (joint-centre keypoints: the fit of
            :mod:`handmodel.estimate.keypointfit`, no depths, no skin model); a trial whose marker
            set says its points are joint centres is fitted as "centres" in any case.
        bootstrap: block-bootstrap replicates for the 95 % interval of every length
            (:mod:`handmodel.estimate.bootstrap`); 0 for none.
        frame_budget: most frames a fit uses (bounds its memory and time on long trials): a
            longer trial is thinned to every k-th frame (the smallest k that fits, times kept:
            the rate becomes rate / k) and the fit says so in its warnings; a trial of at most
            this many frames is fitted exactly as it is. 0: no budget.
        placements: measured placements ``(marker, offset_m, sd_m)`` of joint markers
            (:mod:`handmodel.hand.placements`): each such marker is put at its offset along
            the digit, and the intervals use its SD as that marker's placement prior.
        keypoint_bias_sd: the keypoint fit's stated SD of a keypoint detector's systematic
            error of every link's length, relative to the length (0.04: 4 %), a source of
            each interval ("detector"). Default 0: none stated; the caliscope recording shows
            such an error (docs/results/caliscope_drift.md) but we found no published width
            for triangulated MediaPipe hands (docs/method.md, "Intervals"). The marker fit
            ignores it.
        trials_repeat: the trials given repeat one motion (three grasps, say), so their
            estimates' spread beyond frame noise is a source of each interval ("trials").
            Default False: a grasp and a calibration motion identify different things, and
            their estimates differ for that reason, not by the recording's drift.
        trial_frames: the frames of each trial when several were put together (set by
            :func:`handmodel.estimate.fit.fit_trial`): the intervals compare time blocks
            within each trial, and the trials themselves only with ``trials_repeat``.
            Empty: one trial.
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
    max_frames: int = 200
    passes: int = 3
    skin_bound_m_per_rad: float = 0.008
    min_length_noise_m: float = 3e-4
    min_skin_model_gain: float = 0.05
    nail_height_ratio: float = 0.75
    along_prior_sd_m: float = 0.0
    points: str = "markers"
    bootstrap: int = 0
    frame_budget: int = FRAME_BUDGET
    placements: tuple[tuple[str, float, float], ...] = ()
    keypoint_bias_sd: float = 0.0
    trials_repeat: bool = False
    trial_frames: tuple[int, ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "placements", check_placements(self.placements))
        object.__setattr__(self, "trial_frames", tuple(int(n) for n in self.trial_frames))
        if any(n < 1 for n in self.trial_frames):
            raise FitError(f"trial_frames must be positive frame counts, not {self.trial_frames}")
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
        if not (math.isfinite(self.keypoint_bias_sd) and 0 <= self.keypoint_bias_sd <= 0.5):
            raise FitError(
                f"keypoint_bias_sd must lie in [0, 0.5] (a fraction of the length), not "
                f"{self.keypoint_bias_sd}"
            )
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
        clusters: with the cluster protocol its estimate, for its intervals
            (:class:`handmodel.estimate.clusterfit.ClusterFit`).
    """

    params: HandParameters
    method: str
    digits: dict[str, DigitFit]
    warnings: tuple[str, ...] = ()
    seconds: float = 0.0
    esm: FitResult | None = field(default=None, repr=False)
    # a clusterfit.ClusterFit (not imported here: clusterfit builds on this module)
    clusters: object | None = field(default=None, repr=False, compare=False)

    def table(self) -> str:
        """A per-link text table of fitted lengths, their 95 % intervals (when computed) with
        what each rests on (:func:`rests_on`), and the SD of each link's per-frame length
        ("frame SD": the spread over the frames, not the SD of the estimate, which the
        interval gives)."""
        lines = [
            f"{'digit':<7} {'link':<11} {'length mm':>9} {'95% CI mm':>13} "
            f"{'frame SD mm':>11} {'frames':>6} {'from':<9}  interval rests on; note",
        ]
        named: set[str] = set()  # the sources the table names, for its legend
        estimators: set[str] = set()  # and the estimators
        for d, fit in self.digits.items():
            p = self.params.digit(d)
            ci = p.links_ci95_m or ((math.nan, math.nan),) * 4
            by = p.links_sd_by_source_m
            came = p.links_estimated_by or ("-",) * 4
            estimators.update(came)
            for j, (link, (lo, hi)) in enumerate(zip(fit.links, ci)):
                flag = "" if link.constrained else f"weak: {link.note}"
                if by:
                    major, _ = interval_sources({k: v[j] for k, v in by.items()})
                    named.update(k for _, k in major)
                    flag = (share_words(major) or "-") + (f"; {flag}" if flag else "")
                cell = f"{lo * 1e3:6.2f}-{hi * 1e3:6.2f}" if math.isfinite(lo) else "-"
                lines.append(
                    f"{d:<7} {link.name:<11} {link.length_m * 1e3:9.2f} {cell:>13} "
                    f"{link.sd_m * 1e3:11.2f} {link.n_frames:6d} {came[j]:<9}  {flag}"
                )
            depths = ", ".join(f"{v * 1e3:.1f}" for v in fit.depths_m)
            skin = "  (skin model)" if fit.skin_model else ""
            lines.append(f"{'':<7} {'depths':<11} {depths:>9} mm{skin}")
        known = [k for k in LENGTH_ESTIMATORS if k in estimators]
        if known:
            lines.append("from: " + "; ".join(f"{k} = {LENGTH_ESTIMATORS[k]}" for k in known))
        if named:
            lines.append(source_legend(named))
        return "\n".join(lines)


def infer_side(trial: MarkerTrial) -> str:
    """Right or left from the marker layout: the fingertips flex away from the markers."""
    w = trial.marker(WRIST_MARKER)
    mid = trial.marker("MIDDLE_MCP")
    n = np.cross(mid - w, trial.marker("INDEX_MCP") - trial.marker("LITTLE_MCP"))
    rel = [trial.marker(f"{f.upper()}_TIP") - trial.marker(f"{f.upper()}_MCP") for f in FINGERS]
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
