"""The distal-joint coupling prior, for fingers whose markers leave PIP and DIP unseparated.

A finger's IK tells its PIP from its DIP flexion only through markers on the segments between
them. With fewer than :data:`MIN_FINGER_MARKERS` markers on a finger (the DFKI glove: one on
the middle phalanx and one at the tip) the two angles trade against each other within the
markers' noise, and the IK lands on postures no hand makes (the PIP at zero with the DIP at
40-60 degrees, in thousands of the glove's frames). Such fingers get a stated prior instead:
the DIP follows the PIP by the published ratio, ``DIP = 2/3 PIP`` (Rijpkema and Girard 1991),
through :attr:`handmodel.motion.ik.IKOptions.coupling`, the mechanism the evaluation's tip-left-out
definition uses; :func:`coupling_prior` names them in a warning. The thumb has no such
published relation between its IP and MCP flexion: a thumb with as few markers is named in the
warning and left free.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable

from ..hand.markermodel import MarkerModel
from ..names import DIGITS, FINGERS

PUBLISHED_DIP_PIP_RATIO = 2.0 / 3.0
"""DIP flexion / PIP flexion of the published coupling (Rijpkema and Girard 1991)."""
MIN_FINGER_MARKERS = 3
"""Markers a finger needs for its IK to separate PIP from DIP (one per phalanx)."""


def digit_marker_counts(model_labels_by_digit: dict[str, Iterable[str]], trial_labels) -> dict:
    """Per digit, how many of its model's markers the trial has."""
    present = {str(label).upper() for label in trial_labels}
    return {
        d: sum(1 for label in model_labels_by_digit.get(d, ()) if label.upper() in present)
        for d in DIGITS
    }


def coupling_prior(
    model_labels_by_digit: dict[str, Iterable[str]], trial_labels
) -> tuple[dict[str, tuple[float, float]], str | None]:
    """The coupling the IK should use for a hand's marker model on a trial, and a warning.

    Args:
        model_labels_by_digit: per digit the labels of the hand's markers on it
            (``MarkerKinematics.labels(d)``).
        trial_labels: the trial's marker labels.

    Returns:
        ``{finger: (0, 2/3)}`` for every finger with fewer than :data:`MIN_FINGER_MARKERS`
        markers in the trial, and a one-line warning naming them (None when there are none).
    """
    counts = digit_marker_counts(model_labels_by_digit, trial_labels)
    coupled = [f for f in FINGERS if 0 < counts[f] < MIN_FINGER_MARKERS]
    thumb = 0 < counts["thumb"] < MIN_FINGER_MARKERS
    if not coupled and not thumb:
        return {}, None
    parts = []
    if coupled:
        names = ", ".join(f"{f} ({counts[f]})" for f in coupled)
        parts.append(
            f"the markers leave PIP and DIP unseparated in {names}: their DIP follows 2/3 of "
            "the PIP (the published coupling prior, Rijpkema and Girard 1991)"
        )
    if thumb:
        parts.append(
            f"the thumb's {counts['thumb']} markers leave its CMC, MCP and IP angles "
            "unseparated (no published coupling: left free, read its angles with care)"
        )
    return {f: (0.0, PUBLISHED_DIP_PIP_RATIO) for f in coupled}, "; ".join(parts)


def with_coupling_prior(options, params, trial_labels):
    """``options`` (``IKOptions``) with the prior for a hand on a trial, and the warning."""
    prior, note = hand_coupling_prior(MarkerModel.from_parameters(params), trial_labels)
    return dataclasses.replace(options, coupling=prior), note


def hand_coupling_prior(markers, trial_labels) -> tuple[dict[str, tuple[float, float]], str | None]:
    """:func:`coupling_prior` for a hand's marker model (a ``MarkerModel``) on a trial."""
    by_digit = {d: [p.label for p in markers.digit_placements(d)] for d in DIGITS}
    return coupling_prior(by_digit, trial_labels)
