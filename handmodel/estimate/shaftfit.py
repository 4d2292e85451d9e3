"""The shaft protocol's terms of the marker fit: a marker rigid on a bone's shaft keeps its
distance to the bone's two joint centres (docs/method.md, "The shaft protocol").

A joint marker placed ``s`` along the digit from the joint's bisector moves the estimated
centre by ``s`` in the joint's half-angle frame, which turns by half the bend relative to each
bone: the centre's distance to a marker on the shaft of either bone then changes with the
bend, to first order in ``s sin(bend / 2)`` (the joint marker alone sees ``s`` only through
``s (1 - cos(bend / 2))``). The refined method with the shaft markers therefore fits each joint
marker's offset along the digit (under the placement prior, :data:`ALONG_PRIOR_SD_M`) with the
variation of these distances over the frames added to cost (1), weighted like the lengths; no
shaft marker's own position is assumed (each distance's mean is free, as a length's is).

The skin under a shaft marker slides too, a little: each shaft marker may move along its bone
in proportion to the bend of each adjacent joint (one coefficient per marker and joint, under
:data:`SHAFT_SLIDE_PRIOR_SD`). Such a slide changes the marker's distances to the centres at
both ends of its bone with the bend, as a misplaced joint marker changes one of them; the
centre at the other end tells them apart, given motions that bend neighbouring joints apart
(the calibration motion).

Each finger joint's flexion axis is fitted too: two tilt angles per joint
(:func:`handmodel.hand.landmarks.tilted_axes`: the axis leaning toward its proximal bone, and
turned about it) from the digit's one axis, under :data:`AXIS_TILT_PRIOR_SD_RAD`. Real finger
axes are oblique to the bones and not parallel from joint to joint (the thumb's IP axis follows
its crease, not perpendicular to the phalanx: Hollister et al. 1995, Clin Orthop 320:188; the
fingers' likewise, Brand & Hollister, Clinical Mechanics of the Hand); with one axis per digit
a joint's bisector, and with it the centre, is off by the marker's depth times the tilt, which
the fitted offsets then absorb (MyoHand's fingers, docs/results/myohand_shaft.md). The prior's
width is a round anatomical figure, not fitted to either simulator.

A cost that minimises the variation of a distance over noisy frames is biased toward the
parameters that amplify the markers' noise least (the centres are the markers moved along
directions taken from the neighbouring markers): at 0.3 mm of white noise that bias moved
the fitted offsets by up to 1.5 mm on our simulator's otherwise exact trials. A trial with
shaft markers is therefore low-pass filtered before it is fitted (:func:`smoothed`, a centred
moving average of :data:`SMOOTH_WINDOW_S`, each trial on its own, gaps kept as gaps), which
divides the noise's variance by the window's frames; a hand's voluntary motion lies below
5 Hz, the filter's first zero is at 10 Hz.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..names import DIGITS, FINGERS, SHAFT_CHAIN_POSITION, digit_markers, shaft_markers
from ..trials.markers import MarkerTrial

SHAFT_SLIDE_PRIOR_SD = 0.001
"""Prior SD (m/rad) of a shaft marker's skin slide along its bone per radian of bend of an
adjacent joint: a third of the joint markers' (``markerfit.PRIOR_SLIDE_SD``, 3 mm/rad), the
skin over a shaft moving far less than over a joint (module doc)."""

ALONG_PRIOR_SD_M = 0.0015
"""Prior SD of a joint marker's offset along the digit when the shaft markers estimate it: the
placement prior of the intervals (``uncertainty.PriorWidths.placement_m``, docs/method.md)."""

N_TILT = 6
"""Axis tilts the shaft protocol fits per digit: two angles per joint
(:func:`handmodel.hand.landmarks.tilted_axes`)."""

AXIS_TILT_PRIOR_SD_RAD = float(np.radians(10.0))
"""Prior SD of each joint's flexion axis tilt from the digit's axis, per angle: 10 degrees, of
the order of finger axes' obliquity to their bones (module doc); 20 degrees changed MyoHand's
finger RMSE by 0.03 mm (three subjects). In the intervals their share is the "axis" source's,
which the other protocols' intervals hold at the digit's one axis under the same width
(:class:`handmodel.estimate.uncertainty.PriorWidths`)."""

AXIS_TILT_BOUND_RAD = float(np.radians(35.0))
"""Bound of each axis tilt angle."""

SMOOTH_WINDOW_S = 0.1
"""Width of the moving average a shaft-protocol trial is filtered with (module doc)."""


def smoothed(trial: MarkerTrial, trial_frames=()) -> MarkerTrial:
    """A trial with shaft markers, the markers of the digits whose shaft markers the fit uses
    (:data:`FITTED_DIGITS`: their joint, tip and shaft markers) each a centred moving average
    over :data:`SMOOTH_WINDOW_S` (an odd number of frames, at least 3) within each of the
    trials put together in it (``trial_frames``, their frame counts; default: one trial), gaps
    kept as gaps (a frame next to one averages the frames it has); the other markers, and any
    other trial, as they are."""
    if shaft_chains(trial, DIGITS) is None:
        return trial
    labels = {m for d in FITTED_DIGITS for m in (*digit_markers(d), *shaft_markers(d))}
    return moving_average(trial, labels, trial_frames)


def smoothing_frames(rate_hz: float) -> int:
    """Frames of the moving average of :data:`SMOOTH_WINDOW_S` at ``rate_hz`` (odd, >= 3)."""
    return max(3, round(rate_hz * SMOOTH_WINDOW_S) | 1)


def moving_average(trial: MarkerTrial, labels, trial_frames=()) -> MarkerTrial:
    """The trial with the markers ``labels`` each a centred moving average of
    :func:`smoothing_frames` within each of the trials put together in it (``trial_frames``),
    gaps kept as gaps (a frame next to one averages the frames it has)."""
    from scipy.ndimage import uniform_filter1d

    w = smoothing_frames(trial.rate_hz)
    wanted = set(labels)
    cols = [i for i, lab in enumerate(trial.labels) if lab in wanted]
    x = trial.positions_m[:, cols]
    ok = np.isfinite(x)
    out = np.full_like(x, np.nan)
    frames = list(trial_frames) if sum(trial_frames or ()) == trial.n_frames else [trial.n_frames]
    start = 0
    for n in frames:
        sl = slice(start, start + n)
        num = uniform_filter1d(np.where(ok[sl], x[sl], 0.0), w, axis=0, mode="nearest")
        den = uniform_filter1d(ok[sl].astype(float), w, axis=0, mode="nearest")
        out[sl] = np.where(ok[sl], num / np.maximum(den, 1e-12), np.nan)
        start += n
    positions = np.array(trial.positions_m)
    positions[:, cols] = out
    return dataclasses.replace(trial, positions_m=positions)


FITTED_DIGITS: tuple[str, ...] = FINGERS
"""The digits whose shaft markers the fit uses. Not the thumb: its CMC is a saddle joint the
bisector model of its marker does not describe, and on MyoHand (whose thumb joint markers sit
2-4 mm off the fit's bisectors) its offsets along the digit ran to their 4 mm bounds with the
shaft terms (thumb metacarpal 3.3 mm RMS against 1.5 mm without, grasp + calibration, four
subjects): the thumb keeps the paper's fit and its placement prior."""


def shaft_chains(trial: MarkerTrial, digits=FITTED_DIGITS) -> dict[str, np.ndarray] | None:
    """Per digit of ``digits`` its shaft markers (T, n, 3) (:func:`handmodel.names.shaft_markers`
    order), for those whose shaft markers the trial has, or None when it has none (the paper's
    marker set)."""
    out = {}
    for d in digits:
        labels = shaft_markers(d)
        if all(trial.has(lab) for lab in labels):
            out[d] = np.stack([trial.marker(lab) for lab in labels], axis=1)
    return out or None


def pairs(digit: str) -> tuple[tuple[int, int], ...]:
    """(shaft marker, chain point) pairs whose distance is constant: each shaft marker with the
    points at both ends of its bone, ``-1`` the wrist centre (a finger's metacarpal, rigid with
    the palm), 0-2 the joint centres, 3 the tip marker (rigid on the distal phalanx). The two
    rigid ends see only the shaft marker's own slide, which they tell apart from a misplaced
    joint marker.

    Not the thumb's CMC: a saddle joint of two or three axes, which the bisector model of its
    marker does not describe (on our simulator's exact trials the modelled CMC centre moves
    by 0.5 mm against the metacarpal's shaft marker at the true parameters; on MyoHand's it
    wanders by 2.4 mm, docs/method.md): that distance would pull the fit to a wrong centre."""
    out = []
    for m, i in enumerate(SHAFT_CHAIN_POSITION[digit]):
        out += [(m, e) for e in (i - 1, i) if not (digit == "thumb" and e == 0)]
    return tuple(out)


class ShaftTerms:
    """The shaft distances of one digit over the frames of a cost.

    Args:
        digit: the digit.
        markers: (T, n, 3) its shaft markers on the cost's frames (NaN in a gap).
    """

    def __init__(self, digit: str, markers: np.ndarray, bend: np.ndarray, wrist_centre):
        self.digit = digit
        self.markers = np.asarray(markers, dtype=float)
        self.bend = np.asarray(bend, dtype=float)  # (T, 3) the joints' bends (the cost's)
        self.wc = np.asarray(wrist_centre, dtype=float)  # (T, 3)
        p = pairs(digit)
        self.marker_index = np.array([m for m, _ in p])
        self.point_index = np.array([e for _, e in p])
        # the slide coefficients: per shaft marker one per adjacent joint
        self.slides = tuple(
            (m, j)
            for m, i in enumerate(SHAFT_CHAIN_POSITION[digit])
            for j in (i - 1, i)
            if 0 <= j <= 2
        )

    @property
    def n_params(self) -> int:
        """Slide coefficients the terms add to the digit's parameters."""
        return len(self.slides)

    def rows(self, rows: np.ndarray) -> ShaftTerms:
        """The same terms on a subset of the frames."""
        return ShaftTerms(self.digit, self.markers[rows], self.bend[rows], self.wc[rows])

    def distances(self, centres: np.ndarray, slide: np.ndarray | None = None) -> np.ndarray:
        """Distances (P, T, K) of every pair, from centres (P, T, 4, 3) and the slide
        coefficients (P, n_params) (default none); NaN in a gap."""
        s = np.broadcast_to(self.markers[None], (centres.shape[0], *self.markers.shape))
        if slide is not None and np.any(slide):
            pos = SHAFT_CHAIN_POSITION[self.digit]
            wc = np.broadcast_to(self.wc[None, :, None], (*centres.shape[:2], 1, 3))
            pts = np.concatenate([wc, centres], axis=-2)  # wrist centre, then the chain
            ends = np.array(pos) + 1
            bone = pts[..., ends, :] - pts[..., ends - 1, :]  # (P, T, n, 3)
            bone = bone / np.maximum(np.linalg.norm(bone, axis=-1, keepdims=True), 1e-12)
            move = np.zeros(bone.shape[:-1])
            for k, (m, j) in enumerate(self.slides):
                move[..., m] += slide[:, None, k] * self.bend[None, :, j]
            s = s - move[..., None] * bone
        wc = np.broadcast_to(self.wc[None, :, None], (*centres.shape[:2], 1, 3))
        c = np.concatenate([wc, centres], axis=-2)[..., self.point_index + 1, :]
        return np.linalg.norm(s[:, :, self.marker_index] - c, axis=-1)

    def residuals(self, centres: np.ndarray, noise_m: float, slide=None) -> np.ndarray:
        """Each distance's change from its mean over the frames, over ``noise_m``, as a
        residual vector (P, T * K); a frame in a gap contributes nothing."""
        d = self.distances(centres, slide)
        ok = np.isfinite(d)
        n = np.maximum(ok.sum(axis=1, keepdims=True), 1)
        mean = np.where(ok, d, 0.0).sum(axis=1, keepdims=True) / n
        r = np.where(ok, d - mean, 0.0) / noise_m
        return r.reshape(r.shape[0], -1)

    def filled(self, centres: np.ndarray, slide=None) -> np.ndarray:
        """Distances (P, T, K) with a gap's frames at the mean of the pair's other frames (the
        linearised intervals then see no change there)."""
        d = self.distances(centres, slide)
        ok = np.isfinite(d)
        mean = np.where(ok, d, 0.0).sum(axis=1, keepdims=True) / np.maximum(
            ok.sum(axis=1, keepdims=True), 1
        )
        return np.where(ok, d, mean)


def fitted_offsets(fits: dict) -> tuple[tuple[str, float, float], ...]:
    """Placement rows (label, offset along the digit, 0) of the joint markers whose offsets
    the shaft protocol fitted (a digit fit's parameters 9-11), for
    :func:`handmodel.hand.placements.with_marker_offsets`."""
    return tuple(
        (label, float(fits[d].x[9 + j]), 0.0)
        for d in FITTED_DIGITS
        if d in fits and fits[d].x.size > 9
        for j, label in enumerate(digit_markers(d)[:3])
    )


def with_shaft_markers(params, trial: MarkerTrial):
    """The fitted hand with its shaft markers in its marker model, rigid on their links
    (:func:`with_rigid_markers`). The hand as it is when the trial has no shaft markers."""
    if shaft_chains(trial, DIGITS) is None:
        return params
    from ..trials.markersets import SHAFT_LINKS

    rigid = [
        (label, d, i, link)
        for d in DIGITS
        for label, i, link in zip(shaft_markers(d), SHAFT_CHAIN_POSITION[d], SHAFT_LINKS[d])
    ]
    return with_rigid_markers(params, trial, rigid)  # fmt: skip


def with_rigid_markers(params, trial: MarkerTrial, rigid):
    """The fitted hand with markers rigid on its links in its marker model (``"segment"``
    markers, :mod:`handmodel.hand.markermodel`): each at the median over the frames of its
    position in its link's frame, the hand posed by the IK on the paper's markers.

    Args:
        params: the fitted hand.
        trial: the trial with those markers.
        rigid: per marker (label, digit, chain position ``i``, URDF link): the marker sits on
            the bone from the digit's chain point ``i - 1`` to ``i`` (0: rigid with the palm,
            ``handmodel.names.SHAFT_CHAIN_POSITION``).
    """
    from ..hand.kinematics import digit_fk
    from ..hand.markermodel import MarkerModel, MarkerPlacement, derived_marker_model
    from ..motion.ik import solve
    from ..names import DIGIT_JOINTS, REQUIRED_MARKERS

    posture = solve(trial.select(REQUIRED_MARKERS), params)
    names = list(posture.joint_names)
    s = params.mirror_sign
    labels = list(trial.labels)
    base = params.markers or derived_marker_model(params)
    extra = []
    palm = np.einsum("tji,tmj->tmi", posture.palm_rotation,
                     trial.positions_m - posture.palm_origin_m[:, None])  # fmt: skip
    chains = {}
    for label, d, i, link in rigid:
        if d not in chains:
            q = posture.q[:, [names.index(j) for j in DIGIT_JOINTS[d]]]
            chains[d] = digit_fk(d, params.digit(d), q, s)
        centres, frames = chains[d]
        m = palm[:, labels.index(label)]
        if i == 0:  # rigid with the palm
            local = m
        else:
            seg = i - 1
            local = np.einsum("tji,tj->ti", frames[:, seg], m - centres[:, seg])
        ok = np.isfinite(local).all(axis=1) & posture.converged
        if ok.sum() < 3:
            continue
        offset = tuple(float(v) for v in np.median(local[ok], axis=0))
        extra.append(MarkerPlacement(label, "segment", link, offset))
    return params.replace(markers=MarkerModel((*base.placements, *extra), base.back_normal))
