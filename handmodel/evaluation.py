"""Evaluation: fingertip prediction error per digit, against the SANTOS baseline and the oracle.

The measurement of the paper's Table 2: postures from the markers, fingertips predicted by
forward kinematics of the subject's URDF (Pinocchio, the ``<digit>_tip`` frames), compared
with the measured fingertip markers in the palm frame. The SANTOS baseline takes the same
postures on a Buchholz-scaled hand; on simulated data the oracle runs the same evaluation with
the true hand, the floor no estimator can go below.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field

import numpy as np

from . import anthropometry as anth
from .markers import MarkerTrial
from .model import HandModel
from .outliers import screened_evaluation
from .parameters import HandParameters
from .posture import Posture, estimate_posture


@dataclass(frozen=True)
class DigitError:
    """Fingertip error of one digit over the frames: mean and SD in millimetres, frame count."""

    mean_mm: float
    sd_mm: float
    n: int

    def to_dict(self) -> dict:
        return {"mean_mm": self.mean_mm, "sd_mm": self.sd_mm, "n": self.n}


@dataclass(frozen=True)
class ErrorSummary:
    """Fingertip errors of one model.

    Attributes:
        name: "model", "baseline" or "oracle".
        source: where the hand came from (e.g. "fit:refined", "buchholz").
        digits: per digit mean (SD) error.
        grand_mean_mm: mean of the five digit means.
        grand_mean_fingers_mm: mean of the digit means of II-V (the paper's grand mean).
        error_mm: (T, 5) error per frame and digit, NaN where the digit was not measured.
        predicted_tips_m: (T, 5, 3) predicted fingertips in the palm frame.
    """

    name: str
    source: str
    digits: dict[str, DigitError]
    grand_mean_mm: float
    grand_mean_fingers_mm: float
    error_mm: np.ndarray = field(repr=False)
    predicted_tips_m: np.ndarray = field(repr=False)

    def to_dict(self) -> dict:
        return {
            "source": self.source,
            "digits": {d: e.to_dict() for d, e in self.digits.items()},
            "grand_mean_mm": self.grand_mean_mm,
            "grand_mean_fingers_mm": self.grand_mean_fingers_mm,
        }


@dataclass(frozen=True)
class Evaluation:
    """The evaluation of one trial.

    Attributes:
        subject: subject id.
        trial: trial name.
        model, baseline, oracle: the three error summaries (oracle None without a truth).
        baseline_size: how the baseline's hand length and breadth were obtained
            ("given" or "measured from the markers") and their values.
        posture: the postures (of the evaluated model) used for model and baseline.
        clipped_frames: frames clipped to joint limits, per joint.
        baseline_params: the Buchholz/SANTOS hand the baseline row used.
    """

    subject: str
    trial: str
    model: ErrorSummary
    baseline: ErrorSummary
    oracle: ErrorSummary | None
    baseline_size: dict
    posture: Posture = field(repr=False)
    baseline_params: HandParameters | None = field(default=None, repr=False)
    clipped_frames: dict[str, int] = field(default_factory=dict)

    def to_dict(self) -> dict:
        return {
            "subject": self.subject,
            "trial": self.trial,
            "units": "mm",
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
    """A text table of an evaluation dict (the JSON shape), mean (SD) mm per digit."""
    head = f"{'model':<10}" + "".join(f"{d:>14}" for d in anth.DIGITS) + f"{'grand mean':>12}"
    lines = [head]
    for row in ("model", "baseline", "oracle"):
        summary = data.get(row)
        if not summary:
            continue
        cells = "".join(
            f"{summary['digits'][d]['mean_mm']:>7.2f} ({summary['digits'][d]['sd_mm']:.2f})"
            for d in anth.DIGITS
        )
        lines.append(f"{row:<10}{cells}{summary['grand_mean_mm']:>12.2f}")
    return "\n".join(lines)


def _summary(name: str, source: str, predicted: np.ndarray, posture: Posture) -> ErrorSummary:
    err = np.linalg.norm(predicted - posture.tips_in_palm_m, axis=-1) * 1000.0
    err = np.where(posture.valid, err, np.nan)
    digits = {}
    for k, d in enumerate(anth.DIGITS):
        e = err[:, k][np.isfinite(err[:, k])]
        digits[d] = DigitError(
            float(e.mean()) if e.size else math.nan,
            float(e.std()) if e.size else math.nan,
            int(e.size),
        )
    means = [digits[d].mean_mm for d in anth.DIGITS]
    return ErrorSummary(
        name=name,
        source=source,
        digits=digits,
        grand_mean_mm=float(np.mean(means)),
        grand_mean_fingers_mm=float(np.mean(means[1:])),
        error_mm=err,
        predicted_tips_m=predicted,
    )


@screened_evaluation  # outlier frames dropped and reported (handmodel.outliers)
def evaluate(
    trial: MarkerTrial,
    params: HandParameters,
    hand_length_m: float | None = None,
    hand_breadth_m: float | None = None,
    truth: HandParameters | None = None,
    trial_name: str | None = None,
) -> Evaluation:
    """Fingertip prediction error of a hand on a trial, with the baseline and the oracle.

    Args:
        trial: the markers.
        params: the hand to evaluate (a fitted hand).
        hand_length_m, hand_breadth_m: the subject's measured size for the Buchholz/SANTOS
            baseline; when absent, the size measured from the markers (the fitted hand's) is used.
        truth: the true hand of a simulated trial (the oracle).
        trial_name: shown in reports (default: the trial's file name).
    """
    model = HandModel.from_parameters(params)
    posture = estimate_posture(trial, params, model.joint_names)
    model_summary = _summary("model", params.source, model.fingertips(posture.q), posture)
    if hand_length_m is None or hand_breadth_m is None:
        # the fitted hand's size, from its Buchholz-consistent link lengths (fit._assemble)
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
    baseline_model = HandModel.from_parameters(baseline_params)
    baseline = _summary("baseline", "buchholz", baseline_model.fingertips(posture.q), posture)
    oracle = None
    if truth is not None:
        truth_model = HandModel.from_parameters(truth)
        truth_posture = estimate_posture(trial, truth, truth_model.joint_names)
        oracle = _summary("oracle", "truth", truth_model.fingertips(truth_posture.q), truth_posture)
    name = trial_name or (trial.source.name if trial.source is not None else "trial")
    return Evaluation(
        subject=params.subject,
        trial=name,
        model=model_summary,
        baseline=baseline,
        oracle=oracle,
        baseline_size=size,
        baseline_params=baseline_params,
        posture=posture,
        clipped_frames=posture.clipped,
    )
