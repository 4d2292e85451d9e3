"""Evaluation: fingertip error per digit, against the SANTOS baseline and the oracle.

Every hand is posed by the inverse kinematics on its own markers (:mod:`handmodel.motion.ik`: the
palm pose and the 25 joint angles per frame, the hand's marker model, the joint limits as
bounds), and its fingertip marker compared with the measured one. Two definitions:

* **all markers** (the paper's Table 2): every marker, the fingertip's included, in the IK;
  the error is the fingertip marker's residual;
* **tip left out** (stricter, a prediction): each digit's fingertip marker is left out of
  the IK and its distal joint (DIP, the thumb's IP) follows its proximal neighbour (PIP, the
  thumb's MCP flexion) by a linear coupling, by default the one measured on the same trial
  by the all-marker IK of the same hand (``distal = a + b * proximal``, least squares over
  its frames), or a fixed ratio (e.g. 2/3, the published DIP-PIP coupling).

The baseline is the Buchholz/SANTOS hand of the subject's size with the nominal marker
depths; on simulated data the oracle is the true hand with the simulator's own marker model
(its skin terms included when the simulator says them), the floor no estimator can beat.
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass, field

import numpy as np

from ..errors import HandModelError
from ..hand.markermodel import MarkerModel
from ..hand.parameters import HandParameters
from ..motion.coupling import PUBLISHED_DIP_PIP_RATIO, hand_coupling_prior
from ..motion.ik import COUPLED_JOINT, IKOptions, estimate_posture
from ..motion.posture import Posture
from ..names import (
    CLUSTER_MARKERS,
    DIGIT_JOINTS,
    DIGITS,
    JOINT_NAMES,
    SHAFT_MARKERS,
    digit_markers,
)
from ..trials.markers import MarkerTrial
from ..trials.outliers import screened_evaluation

DEFINITIONS = ("all_markers", "tip_left_out")
DEFINITION_TEXT = {
    "all_markers": "all markers in the IK, the fingertip's included (the paper's Table 2)",
    "tip_left_out": "the fingertip marker left out of its digit's IK; the distal joint "
    "follows the proximal one by the stated coupling (a prediction)",
}
"""What each error definition means, in the words every table and report uses."""


@dataclass(frozen=True)
class DigitError:
    """Fingertip error of one digit over the frames: mean, SD, median, 95th percentile (mm)."""

    mean_mm: float
    sd_mm: float
    n: int
    median_mm: float = math.nan
    p95_mm: float = math.nan

    @classmethod
    def of(cls, e: np.ndarray) -> DigitError:
        e = e[np.isfinite(e)]
        if not e.size:
            return cls(math.nan, math.nan, 0)
        return cls(
            float(e.mean()), float(e.std()), int(e.size),
            float(np.median(e)), float(np.percentile(e, 95)),
        )  # fmt: skip

    def to_dict(self) -> dict:
        return {
            "mean_mm": self.mean_mm,
            "sd_mm": self.sd_mm,
            "n": self.n,
            "median_mm": self.median_mm,
            "p95_mm": self.p95_mm,
        }


@dataclass(frozen=True)
class ErrorSummary:
    """Fingertip errors of one hand.

    Attributes:
        name: "model", "baseline" or "oracle".
        source: where the hand came from (e.g. "fit:refined", "buchholz").
        digits: per digit error, all markers in the IK (the paper's definition).
        grand_mean_mm: mean of the five digit means; ``grand_mean_fingers_mm`` of II-V.
        error_mm: (T, 5) error per frame and digit, NaN where the digit was not measured.
        predicted_tips_m: (T, 5) x 3 predicted fingertip markers in the palm frame.
        tip_left_out: the same with each fingertip left out of its digit's IK.
        tip_left_out_error_mm: (T, 5) per frame.
        coupling: per digit the ``(a, b)`` of ``distal = a + b * proximal`` used.
        marker_residual_mm: per marker label the median residual (all-marker IK).
        posture: the all-marker posture; ``strict_posture`` the tip-left-out one (None, as
            ``predicted_tips_m`` and the per-frame errors, when the evaluation did not keep
            them, ``keep_postures=False``).
        frames_not_converged: frames in which the all-marker IK did not converge.
        clipped_frames: per joint, frames of the all-marker IK at a joint limit.
    """

    name: str
    source: str
    digits: dict[str, DigitError]
    grand_mean_mm: float
    grand_mean_fingers_mm: float
    error_mm: np.ndarray = field(repr=False)
    predicted_tips_m: np.ndarray = field(repr=False)
    tip_left_out: dict[str, DigitError] = field(default_factory=dict)
    tip_left_out_error_mm: np.ndarray = field(default=None, repr=False)  # type: ignore
    coupling: dict[str, tuple[float, float]] = field(default_factory=dict)
    marker_residual_mm: dict[str, float] = field(default_factory=dict)
    posture: Posture | None = field(default=None, repr=False)
    strict_posture: Posture | None = field(default=None, repr=False)
    frames_not_converged: int | None = None
    clipped_frames: dict[str, int] = field(default_factory=dict)

    @property
    def tip_left_out_grand_mean_mm(self) -> float:
        return float(np.mean([self.tip_left_out[d].mean_mm for d in DIGITS]))

    def to_dict(self) -> dict:
        out = {
            "source": self.source,
            "digits": {d: e.to_dict() for d, e in self.digits.items()},
            "grand_mean_mm": self.grand_mean_mm,
            "grand_mean_fingers_mm": self.grand_mean_fingers_mm,
        }
        if self.tip_left_out:
            means = [self.tip_left_out[d].mean_mm for d in DIGITS]
            out["tip_left_out"] = {
                "digits": {d: e.to_dict() for d, e in self.tip_left_out.items()},
                "grand_mean_mm": float(np.mean(means)),
                "grand_mean_fingers_mm": float(np.mean(means[1:])),
                "coupling": {d: list(ab) for d, ab in self.coupling.items()},
            }
        out["marker_residual_median_mm"] = self.marker_residual_mm
        if self.frames_not_converged is not None:
            out["frames_not_converged"] = self.frames_not_converged
        return out


@dataclass(frozen=True)
class Evaluation:
    """The evaluation of one trial.

    Attributes:
        subject: subject id.
        trial: trial name.
        model, baseline, oracle: the three error summaries (oracle None without a truth).
        baseline_size: how the baseline's hand length and breadth were obtained.
        posture: the evaluated model's all-marker IK posture (what the viewer shows); None
            when the evaluation did not keep the postures (``keep_postures``).
        baseline_params: the Buchholz/SANTOS hand of the baseline row.
        clipped_frames: per joint, frames at a joint limit (the IK's bounds).
    """

    subject: str
    trial: str
    model: ErrorSummary
    baseline: ErrorSummary
    oracle: ErrorSummary | None
    baseline_size: dict
    posture: Posture | None = field(repr=False)
    baseline_params: HandParameters | None = field(default=None, repr=False)
    clipped_frames: dict[str, int] = field(default_factory=dict)

    def to_dict(self) -> dict:
        return {
            "subject": self.subject,
            "trial": self.trial,
            "units": "mm",
            "definitions": {
                "digits": DEFINITION_TEXT["all_markers"],
                "tip_left_out": DEFINITION_TEXT["tip_left_out"],
            },
            "model": self.model.to_dict(),
            "baseline": self.baseline.to_dict(),
            "oracle": None if self.oracle is None else self.oracle.to_dict(),
            "baseline_size": self.baseline_size,
            "clipped_frames": self.clipped_frames,
        }

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2) + "\n"

    def table(self) -> str:
        """The Table 2 layout: digits as columns, models as rows, mean (SD) mm."""
        return format_table(self.to_dict())


def format_table(data: dict) -> str:
    """A text table of an evaluation dict (the JSON shape), mean (SD) mm per digit.

    Rows ``model``, ``baseline``, ``oracle``: all markers in the IK; rows ending in ``*``:
    the fingertip left out of its digit's IK.
    """
    head = f"{'model':<10}" + "".join(f"{d:>14}" for d in DIGITS) + f"{'grand mean':>12}"
    lines = [head]
    for strict in (False, True):
        for row in ("model", "baseline", "oracle"):
            summary = data.get(row)
            if not summary:
                continue
            if strict:
                summary = summary.get("tip_left_out")
                if not summary:
                    continue
            cells = "".join(
                f"{summary['digits'][d]['mean_mm']:>7.2f} ({summary['digits'][d]['sd_mm']:.2f})"
                for d in DIGITS
            )
            name = row + ("*" if strict else "")
            lines.append(f"{name:<10}{cells}{summary['grand_mean_mm']:>12.2f}")
    lines.append(f"rows without *: {DEFINITION_TEXT['all_markers']}")
    if len(lines) > 5:
        lines.append(f"rows with *: {DEFINITION_TEXT['tip_left_out']}")
    return "\n".join(lines)


def missing_markers(trial: MarkerTrial) -> dict[str, tuple[str, ...]]:
    """Per digit, the markers the evaluation needs that the trial lacks.

    A digit is evaluated only with its four markers (base joint, the two next joints and the
    tip: ``anthropometry.digit_markers``): the tip-left-out definition poses it from the
    other three, and with fewer the all-marker IK fits the tip itself, so its residual would
    measure the IK, not the hand.
    """
    have = set(trial.labels)
    out = {}
    for d in DIGITS:
        lacking = tuple(m for m in digit_markers(d) if m not in have)
        if lacking:
            out[d] = lacking
    return out


def missing_markers_text(trial: MarkerTrial, name: str) -> str | None:
    """One sentence naming the digits the evaluation cannot measure on a trial, and why."""
    missing = missing_markers(trial)
    if not missing:
        return None
    which = "; ".join(f"{d}: {', '.join(m)}" for d, m in missing.items())
    ms = getattr(trial.markerset, "name", None)
    how = f" (marker set {ms})" if ms else ""
    return (
        f"{name}{how} lacks markers the fingertip error needs ({which}): each digit is "
        "evaluated from its base, middle and distal joint markers and its tip, so "
        f"{'no digit can' if len(missing) == len(DIGITS) else 'these digits cannot'} be "
        "evaluated (handmodel ik still gives the angles)"
    )


def evaluable(trial: MarkerTrial, name: str) -> str | None:
    """:func:`missing_markers_text`, raised as the error when no digit can be evaluated.

    Raises:
        HandModelError: the trial lacks, for every digit, markers the evaluation needs.
    """
    text = missing_markers_text(trial, name)
    if text and len(missing_markers(trial)) == len(DIGITS):
        raise HandModelError(text)
    return text


def _tip_columns(posture: Posture) -> list[int]:
    return [posture.model_labels.index(digit_markers(d)[3]) for d in DIGITS]


def measured_coupling(posture: Posture) -> dict[str, tuple[float, float]]:
    """Per digit ``(a, b)`` of ``distal = a + b * proximal`` fitted to a posture's angles.

    Least squares over the frames where the digit was measured and the IK converged; a digit
    whose proximal joint barely moves gets the published ratio 2/3 through the origin.
    """
    ok_frames = posture.converged if posture.converged is not None else True
    return _coupling(_coupled_angles(posture), posture.valid & np.asarray(ok_frames)[..., None])


def _coupled_angles(posture: Posture) -> np.ndarray:
    """(T, 5, 2) per digit the distal (coupled) and the proximal (driving) joint angle."""
    out = np.empty((posture.q.shape[0], len(DIGITS), 2))
    for k, d in enumerate(DIGITS):
        j, drv = COUPLED_JOINT["thumb" if d == "thumb" else "finger"]
        names = DIGIT_JOINTS[d]
        out[:, k, 0] = posture.q[:, posture.joint_names.index(names[j])]
        out[:, k, 1] = posture.q[:, posture.joint_names.index(names[drv])]
    return out


def _coupling(angles: np.ndarray, ok_all: np.ndarray) -> dict[str, tuple[float, float]]:
    """:func:`measured_coupling` from (T, 5, 2) coupled angles and (T, 5) usable frames."""
    out = {}
    for k, d in enumerate(DIGITS):
        qd, qp = angles[:, k, 0], angles[:, k, 1]
        ok = ok_all[:, k]
        if ok.sum() < 3 or np.ptp(qp[ok]) < np.radians(10):
            out[d] = (0.0, PUBLISHED_DIP_PIP_RATIO)
            continue
        A = np.stack([np.ones(ok.sum()), qp[ok]], axis=1)
        a, b = np.linalg.lstsq(A, qd[ok], rcond=None)[0]
        out[d] = (float(a), float(b))
    return out


CHUNK_FRAMES = 2048
"""Frames per IK run of an evaluation that does not keep its postures, on a trial longer
than :data:`WHOLE_FRAMES` (a multiple of the IK's 32-frame streams; bounds the memory)."""
WHOLE_FRAMES = 8192
"""A trial of at most this many frames is evaluated in one IK run in any case."""


def _frame_chunks(n_frames: int, keep_postures: bool) -> list[tuple[int, int]]:
    """The frame ranges the IK runs on: the whole trial when the postures are kept or the
    trial is short, else blocks of :data:`CHUNK_FRAMES` (a short last one joins its
    neighbour, so every block has whole streams of 32 frames)."""
    if keep_postures or n_frames <= max(WHOLE_FRAMES, CHUNK_FRAMES):
        return [(0, n_frames)]
    starts = list(range(0, n_frames, CHUNK_FRAMES))
    if n_frames - starts[-1] < CHUNK_FRAMES // 2:
        starts.pop()
    return [(a, b) for a, b in zip(starts, [*starts[1:], n_frames])]


def evaluate_hand(
    trial: MarkerTrial,
    params: HandParameters,
    name: str,
    markers: MarkerModel | None = None,
    coupling: str | float = "measured",
    options: IKOptions | None = None,
    keep_postures: bool = True,
) -> ErrorSummary:
    """Fingertip errors of one hand on a trial, both definitions (module doc).

    Args:
        trial: the markers.
        params: the hand.
        name: the row ("model", "baseline", "oracle").
        markers: its marker model (default: its own).
        coupling: "measured", or a fixed DIP/PIP (IP/MCP) ratio.
        options: IK options (the defaults otherwise).
        keep_postures: keep both IK postures, the predicted tips and the errors per frame in
            the summary. False keeps only the statistics and runs the IK on blocks of
            :data:`CHUNK_FRAMES` frames of a trial longer than :data:`WHOLE_FRAMES` (bounded
            memory); a trial of at most that many frames gives the same numbers either way.
    """
    options = options or IKOptions()
    if not options.coupling:  # fingers their markers leave unseparated (not evaluable either)
        prior, _ = hand_coupling_prior(markers or MarkerModel.from_parameters(params), trial.labels)
        options = dataclasses.replace(options, coupling=prior) if prior else options
    T = trial.n_frames
    chunks = _frame_chunks(T, keep_postures)

    def part(a: int, b: int) -> MarkerTrial:
        return trial if (a, b) == (0, T) else trial.slice_frames(a, b, copy=False)

    err = np.full((T, len(DIGITS)), np.nan)
    valid = np.zeros((T, len(DIGITS)), dtype=bool)
    usable = np.zeros((T, len(DIGITS)), dtype=bool)  # measured and converged
    angles = np.empty((T, len(DIGITS), 2))
    residuals = None
    n_not_converged: int | None = None
    clipped = dict.fromkeys(JOINT_NAMES, 0)
    post = None
    for a, b in chunks:
        post = estimate_posture(part(a, b), params, JOINT_NAMES, options, markers)
        cols = _tip_columns(post)
        if residuals is None:
            labels, residuals = post.model_labels, np.empty((T, len(post.model_labels)))
        err[a:b] = np.where(post.valid, post.residuals_m[:, cols] * 1000.0, np.nan)
        valid[a:b] = post.valid
        ok_frames = post.converged if post.converged is not None else True
        usable[a:b] = post.valid & np.asarray(ok_frames)[..., None]
        angles[a:b] = _coupled_angles(post)
        residuals[a:b] = post.residuals_m
        if post.converged is not None:
            n_not_converged = (n_not_converged or 0) + int((~post.converged).sum())
        for joint, n in post.clipped.items():
            clipped[joint] += n
        if not keep_postures:
            post = None
    if coupling == "measured":
        ab = _coupling(angles, usable)
    else:
        ab = {d: (0.0, float(coupling)) for d in DIGITS}
    del angles, usable
    tips = tuple(digit_markers(d)[3] for d in DIGITS)
    strict_opt = IKOptions(
        loss=options.loss, scale_m=options.scale_m, max_iterations=options.max_iterations,
        tolerance=options.tolerance, cost_tolerance=options.cost_tolerance,
        weights=options.weights, exclude=tuple(options.exclude) + tips, coupling=ab,
        stream_frames=options.stream_frames, stream_iterations=options.stream_iterations,
    )  # fmt: skip
    serr = np.full((T, len(DIGITS)), np.nan)
    strict = None
    for a, b in chunks:
        strict = estimate_posture(part(a, b), params, JOINT_NAMES, strict_opt, markers)
        serr[a:b] = np.where(valid[a:b], strict.residuals_m[:, _tip_columns(strict)] * 1000.0,
                             np.nan)  # fmt: skip
        if not keep_postures:
            strict = None
    digits = {d: DigitError.of(err[:, k]) for k, d in enumerate(DIGITS)}
    means = [digits[d].mean_mm for d in DIGITS]
    residual = {
        lab: float(np.nanmedian(residuals[:, m]) * 1000.0)
        if np.isfinite(residuals[:, m]).any()
        else math.nan
        for m, lab in enumerate(labels)
    }
    return ErrorSummary(
        name=name,
        source=params.source,
        digits=digits,
        grand_mean_mm=float(np.mean(means)),
        grand_mean_fingers_mm=float(np.mean(means[1:])),
        error_mm=err if keep_postures else None,
        predicted_tips_m=None if post is None else post.model_markers_in_palm_m[:, cols],
        tip_left_out={d: DigitError.of(serr[:, k]) for k, d in enumerate(DIGITS)},
        tip_left_out_error_mm=serr if keep_postures else None,
        coupling=ab,
        marker_residual_mm=residual,
        posture=post,
        strict_posture=strict,
        frames_not_converged=n_not_converged,
        clipped_frames={j: n for j, n in clipped.items() if n},
    )


@screened_evaluation  # outlier frames dropped and reported (handmodel.trials.outliers)
def evaluate(
    trial: MarkerTrial,
    params: HandParameters,
    hand_length_m: float | None = None,
    hand_breadth_m: float | None = None,
    truth: HandParameters | None = None,
    trial_name: str | None = None,
    truth_markers: MarkerModel | None = None,
    coupling: str | float = "measured",
    keep_postures: bool = True,
) -> Evaluation:
    """Fingertip error of a hand on a trial, with the baseline and the oracle.

    Args:
        trial: the markers.
        params: the hand to evaluate (a fitted hand).
        hand_length_m, hand_breadth_m: the subject's measured size for the Buchholz/SANTOS
            baseline; when absent, the evaluated hand's size is used.
        truth: the true hand of a simulated trial (the oracle).
        trial_name: shown in reports (default: the trial's file name).
        truth_markers: the simulator's marker model of the truth (default: the truth's own,
            e.g. its explicit ``markers``); see :func:`oracle_markers`.
        coupling: the tip-left-out definition's distal-joint coupling ("measured" or a ratio).
        keep_postures: keep the IK postures (see :func:`evaluate_hand`); False bounds the
            memory of a long trial (the numbers are the same on a trial of at most
            :data:`WHOLE_FRAMES` frames) and leaves ``posture`` None.
    """
    keep = keep_postures
    extra = set(SHAFT_MARKERS) | set(CLUSTER_MARKERS)
    if any(trial.has(m) for m in extra):  # every hand on the same markers: the shaft and
        # cluster protocols' sit on the fitted hand alone (neither the baseline nor the oracle)
        trial = trial.select(tuple(lab for lab in trial.labels if lab not in extra))
    model = evaluate_hand(trial, params, "model", coupling=coupling, keep_postures=keep)
    if hand_length_m is None or hand_breadth_m is None:
        hand_length_m = hand_length_m or params.hand_length_m
        hand_breadth_m = hand_breadth_m or params.hand_breadth_m
        size = {
            "how": "measured from the markers",
            "hand_length_m": hand_length_m,
            "hand_breadth_m": hand_breadth_m,
        }
    else:
        size = {"how": "given", "hand_length_m": hand_length_m, "hand_breadth_m": hand_breadth_m}
    baseline_params = HandParameters.from_buchholz(
        hand_length_m, hand_breadth_m, side=params.side, subject=params.subject
    )
    baseline = evaluate_hand(trial, baseline_params, "baseline", coupling=coupling,
                             keep_postures=keep)  # fmt: skip
    oracle = None
    if truth is not None:
        oracle = evaluate_hand(trial, truth, "oracle", truth_markers, coupling=coupling,
                               keep_postures=keep)  # fmt: skip
    name = trial_name or (trial.source.name if trial.source is not None else "trial")
    return Evaluation(
        subject=params.subject,
        trial=name,
        model=model,
        baseline=baseline,
        oracle=oracle,
        baseline_size=size,
        baseline_params=baseline_params,
        posture=model.posture,
        clipped_frames=model.clipped_frames,
    )


def oracle_markers(sim) -> MarkerModel:
    """The marker model of a simulated trial's truth, the simulator's skin terms included
    (the marker model of :func:`oracle_hand`).

    Args:
        sim: a :class:`handmodel.simulate.synth.SimulatedTrial` (or a MyoHand trial).
    """
    return sim.oracle_hand().markers


def oracle_hand(sim) -> HandParameters:
    """The oracle of a simulated trial: its whole true hand (``sim.oracle_hand()``).

    On our simulator the truth with its marker model and skin terms; on MyoHand its true
    geometry in our model's form, joint centres, lengths, joint axes and markers from MyoHand
    (:func:`handmodel.simulate.myohand.oracle_parameters`). ``synth.write_simulated`` writes
    the same hand into ``truth.json``.
    """
    return sim.oracle_hand()
