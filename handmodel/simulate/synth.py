"""Simulated subjects and ball-grasp trials with known ground truth (the paper's experiment).

A subject is sampled from the paper's population (hand length normal, mean 186 mm, SD 8.2 mm),
with link lengths from the Buchholz coefficients and a few percent of individual variation per
segment. A trial grasps a 50 mm ball at 60 Hz from natural full extension, the wrist still and
the hand drifting slightly in the lab. Skin markers sit over each joint centre at a depth along
the joint bisector, with optional skin sliding that grows linearly with the joint's bend (Zhang,
Lee & Braido 2003), tissue compression, Gaussian measurement noise and occlusion gaps; every
artefact is switchable and every random draw is seeded.

The marker model is the simulator's own (:func:`joint_markers`), written from the true segment
frames of the chain; the fitter's geometry (:mod:`handmodel.hand.landmarks`) is not used, so that a
round trip through the fitter tests the fitter rather than agreeing with itself.
"""

from __future__ import annotations

import dataclasses
import io
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import HandModelError
from ..hand import anthropometry as anth
from ..hand.digit import THUMB_REST_RPY_RIGHT, DigitParameters
from ..hand.kinematics import digit_fk, rot_x, rot_y, rot_z
from ..hand.markermodel import MarkerModel
from ..hand.parameters import HandParameters
from ..names import DIGIT_JOINTS, DIGITS, WRIST_JOINTS, WRIST_MARKER, digit_markers
from ..output import write_atomic
from ..trials.markers import MarkerTrial
from ..trials.markerset import MarkerSet

# Natural full extension and the direction of the grasp synergy (radians), per joint.
_EXTENSION = {
    "thumb": (0.05, 0.25, 0.10, 0.15, 0.0, 0.20),
    "index": (0.06, 0.08, 0.12, 0.08),
    "middle": (0.0, 0.08, 0.12, 0.08),
    "ring": (-0.05, 0.08, 0.12, 0.08),
    "little": (-0.10, 0.08, 0.12, 0.08),
}
_SYNERGY = {
    "thumb": (0.0, 0.40, -0.52, 0.60, 0.0, 0.60),
    "index": (-0.10, 1.10, 1.55, 1.10),
    "middle": (0.00, 1.15, 1.60, 1.10),
    "ring": (0.06, 1.20, 1.60, 1.10),
    "little": (0.14, 1.40, 1.60, 1.10),
}


@dataclass(frozen=True)
class SkinArtefacts:
    """Which artefacts the simulated markers carry, and how large.

    Attributes:
        noise_m: SD of the Gaussian measurement noise per coordinate.
        sliding_m_per_rad: mean skin excursion along the digit per radian of joint bend.
        sliding_sd_m_per_rad: between-joint SD of that coefficient.
        compression: fraction of the depth lost per radian of bend (tissue compression).
        gaps: simulate occlusion gaps.
        shaft_sliding_m_per_rad, shaft_sliding_sd_m_per_rad: a shaft marker's skin slide
            along its bone per radian of the adjacent joint's flexion (the ``shaft`` marker
            set, :mod:`handmodel.simulate.shaft`), mean and between-marker SD: the skin over
            a bone's shaft moves far less than over a joint (markers on a finger segment
            deform by < 5 %, Yang et al. 2002, Tsinghua Univ. J. 42(8)).
        placement_sd_m: SD of each joint marker's offset along the digit from the point over
            its joint's centre where it is stuck (drawn once per subject, the same in all its
            trials). 0 (the default): every marker on that point, the mean of the fit's
            placement prior; the prior's own width (1.5 mm,
            :class:`~handmodel.estimate.uncertainty.PriorWidths`) gives a cohort whose
            placements scatter as the fit assumes.
    """

    noise_m: float = 0.0003
    sliding_m_per_rad: float = 0.0025
    sliding_sd_m_per_rad: float = 0.0008
    compression: float = 0.04
    gaps: bool = True
    shaft_sliding_m_per_rad: float = 0.0003
    shaft_sliding_sd_m_per_rad: float = 0.00015
    placement_sd_m: float = 0.0

    def __post_init__(self) -> None:
        for name in ("noise_m", "sliding_m_per_rad", "sliding_sd_m_per_rad", "compression",
                     "shaft_sliding_m_per_rad", "shaft_sliding_sd_m_per_rad",
                     "placement_sd_m"):  # fmt: skip
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise HandModelError(f"SkinArtefacts.{name} must be finite and >= 0, got {v}")

    @classmethod
    def none(cls) -> SkinArtefacts:
        """No noise, no sliding, no compression, no gaps."""
        return cls(0.0, 0.0, 0.0, 0.0, False, 0.0, 0.0)


@dataclass(frozen=True)
class GraspSpec:
    """The ball-grasp task.

    Attributes:
        duration_s: trial length.
        rate_hz: capture rate.
        ball_diameter_m: the ball (the paper: 50 mm).
        pad_offset_m: fingertip marker (on the nail) to the pad surface touching the ball.
        cycles: grasp-release cycles in the trial.
    """

    duration_s: float = 6.0
    rate_hz: float = 60.0
    ball_diameter_m: float = 0.05
    pad_offset_m: float = 0.015
    cycles: int = 2

    def __post_init__(self) -> None:
        if not (self.duration_s > 0 and self.rate_hz > 0 and self.cycles >= 1):
            raise HandModelError("GraspSpec needs a positive duration, rate and cycle count")


@dataclass(frozen=True)
class SimulatedTrial:
    """A simulated trial and its ground truth.

    Attributes:
        trial: the markers in the lab frame.
        truth: the true hand.
        joint_names: names of the columns of ``q``.
        q: (T, 25) true joint angles.
        centres_in_palm_m: (T, 5, 4, 3) true joint centres per digit (base, 2nd, 3rd, tip).
        palm_rotation: (T, 3, 3) palm axes in the lab; ``palm_origin_m`` (T, 3).
        ball_centre_in_palm_m: centre of the ball in the palm frame (NaN: no ball).
        ball_radius_m: the ball's radius (NaN: no ball).
        grip_frames: indices of frames where the hand holds the ball.
        skin_in_palm: per digit the true skin model: ``compression_m_per_rad``,
            ``excursion_m_per_rad`` and ``bend_ref_rad`` (3 joints each).
    """

    trial: MarkerTrial
    truth: HandParameters
    joint_names: tuple[str, ...]
    q: np.ndarray
    centres_in_palm_m: np.ndarray
    palm_rotation: np.ndarray
    palm_origin_m: np.ndarray
    ball_centre_in_palm_m: np.ndarray
    grip_frames: np.ndarray = field(repr=False)
    skin_in_palm: dict = field(default_factory=dict, repr=False)
    ball_radius_m: float = float("nan")

    def oracle_hand(self) -> HandParameters:
        """The whole true hand: the truth carrying the simulator's own marker model (its skin
        terms included), what the oracle of an evaluation poses and what ``truth.json`` holds."""
        markers = MarkerModel.from_parameters(self.truth)
        if self.skin_in_palm:
            markers = markers.with_skin_terms(self.skin_in_palm)
        return dataclasses.replace(self.truth, markers=markers)

    def truth_arrays(self) -> dict[str, np.ndarray]:
        return {
            "joint_names": np.array(self.joint_names),
            "q": self.q,
            "centres_in_palm_m": self.centres_in_palm_m,
            "palm_rotation": self.palm_rotation,
            "palm_origin_m": self.palm_origin_m,
            "ball_centre_in_palm_m": self.ball_centre_in_palm_m,
            "ball_radius_m": np.float64(self.ball_radius_m),
            "grip_frames": self.grip_frames,
        }


def sample_subject(rng: np.random.Generator, subject: str, side: str = "right") -> HandParameters:
    """A random subject from the paper's population (see module doc)."""
    mean, sd = anth.POPULATION_HAND_LENGTH_M
    hl = float(np.clip(rng.normal(mean, sd), mean - 2.5 * sd, mean + 2.5 * sd))
    hb = hl * anth.HAND_BREADTH_RATIO * float(np.clip(rng.normal(1.0, 0.03), 0.92, 1.08))
    base = HandParameters.from_buchholz(hl, hb, side="right", subject=subject)
    z_mcp = rng.normal(-0.001, 0.001)  # index and little MCP share z (palm-frame definition)
    digits = {}
    for d, p in base.digits.items():
        x, y, _ = p.base_in_palm_m
        if d == "middle":
            b = (x * (1 + rng.normal(0, 0.03)), 0.0, 0.0)
        elif d == "thumb":
            b = (
                x * (1 + rng.normal(0, 0.08)),
                y * (1 + rng.normal(0, 0.06)),
                rng.normal(-0.012, 0.002),
            )
        elif d == "ring":
            b = (
                x * (1 + rng.normal(0, 0.03)),
                y * (1 + rng.normal(0, 0.05)),
                rng.normal(-0.002, 0.001),
            )
        else:
            b = (x * (1 + rng.normal(0, 0.03)), y * (1 + rng.normal(0, 0.05)), z_mcp)
        lengths = tuple(v * (1 + rng.normal(0, 0.045)) for v in p.lengths_m)
        depths = tuple(
            v * float(np.clip(rng.normal(1.0, 0.12), 0.7, 1.3)) for v in p.marker_depths_m
        )
        # the fingertip marker sits on the nail, dorsal of the distal segment's axis
        tip_h = depths[2] * float(rng.uniform(0.55, 0.95))
        rest = p.rest_rpy_rad
        if d == "thumb":
            rest = tuple(r + rng.normal(0, math.radians(4)) for r in THUMB_REST_RPY_RIGHT)
        digits[d] = DigitParameters(b, lengths, depths, rest, tip_h, name=d)
    truth = base.replace(
        wrist_depth_m=anth.NOMINAL_WRIST_DEPTH_M * float(np.clip(rng.normal(1, 0.12), 0.7, 1.3)),
        source="synth",
        **digits,
    )
    if side == "right":
        return truth
    # any other word is refused by HandParameters' own check (it was mirrored into a left hand)
    return truth.mirrored() if side == "left" else truth.replace(side=side)


def _min_jerk(s: np.ndarray) -> np.ndarray:
    s = np.clip(s, 0.0, 1.0)
    return s**3 * (10 - 15 * s + 6 * s * s)


def _grasp_profile(t: np.ndarray, spec: GraspSpec, delay_s: float) -> np.ndarray:
    """0 (extension) .. 1 (grip) over time, ``cycles`` close-hold-open cycles."""
    period = spec.duration_s / spec.cycles
    phase = np.mod(t - delay_s, period) / period
    close = _min_jerk((phase - 0.08) / 0.30)
    open_ = _min_jerk((phase - 0.62) / 0.30)
    return close * (1 - open_)


def _contact_scale(digit, p, side_sign, ball, radius) -> float:
    """Smallest synergy scale at which the fingertip marker reaches the contact sphere."""
    ext = np.array(_EXTENSION[digit])
    syn = np.array(_SYNERGY[digit])
    s = np.linspace(0.0, 1.0, 401)
    centres, _ = digit_fk(digit, p, ext + s[:, None] * syn, side_sign)
    dist = np.linalg.norm(centres[:, -1] - ball, axis=-1) - radius
    inside = np.nonzero(dist <= 0)[0]
    if inside.size == 0:
        return float(s[np.argmin(dist)])
    k = inside[0]
    if k == 0:
        return 0.0
    lo, hi = s[k - 1], s[k]
    for _ in range(50):
        mid = 0.5 * (lo + hi)
        c, _ = digit_fk(digit, p, ext + mid * syn, side_sign)
        if np.linalg.norm(c[-1] - ball) - radius > 0:
            lo = mid
        else:
            hi = mid
    return float(hi)


def _closest_approach(digit, p, side_sign, ball) -> tuple[float, np.ndarray]:
    s = np.linspace(0.0, 1.0, 201)
    q = np.array(_EXTENSION[digit]) + s[:, None] * np.array(_SYNERGY[digit])
    tips = digit_fk(digit, p, q, side_sign)[0][:, -1]
    dist = np.linalg.norm(tips - ball, axis=-1)
    k = int(np.argmin(dist))
    return float(dist[k]), tips[k]


def ball_centre(truth: HandParameters, contact_radius_m: float = 0.04) -> np.ndarray:
    """Where the simulated ball sits in the palm frame: every digit's synergy reaches it."""
    hl = truth.hand_length_m
    ball = np.array(
        [0.60 * hl, truth.mirror_sign * 0.05 * truth.hand_breadth_m, -0.055 * hl / 0.186]
    )
    for _ in range(60):
        pull = np.zeros(3)
        count = 0
        for d in DIGITS:
            dist, tip = _closest_approach(d, truth.digit(d), truth.mirror_sign, ball)
            if dist > contact_radius_m - 0.001:  # aim 1 mm inside so that contact happens
                pull += (tip - ball) / dist * (dist - contact_radius_m + 0.0015)
                count += 1
        if count == 0:
            break
        ball = ball + 0.8 * pull / count
    return ball


def skin_excursions(rng: np.random.Generator, skin: SkinArtefacts) -> dict[str, np.ndarray]:
    """One subject's skin excursion coefficients (m/rad) per digit and joint."""
    if skin.sliding_m_per_rad == 0 and skin.sliding_sd_m_per_rad == 0:
        return {d: np.zeros(3) for d in DIGITS}
    return {
        d: skin.sliding_m_per_rad + skin.sliding_sd_m_per_rad * rng.standard_normal(3)
        for d in DIGITS
    }


def marker_placements(rng: np.random.Generator, skin: SkinArtefacts) -> dict[str, np.ndarray]:
    """One subject's joint markers' offsets along the digit (m) per digit and joint
    (:attr:`SkinArtefacts.placement_sd_m`; zeros, drawing nothing from ``rng``, at SD 0)."""
    if skin.placement_sd_m == 0:
        return {d: np.zeros(3) for d in DIGITS}
    return {d: skin.placement_sd_m * rng.standard_normal(3) for d in DIGITS}


def simulate_grasp(
    truth: HandParameters,
    rng: np.random.Generator,
    spec: GraspSpec | None = None,
    skin: SkinArtefacts | None = None,
    excursions: dict[str, np.ndarray] | None = None,
    placements: dict[str, np.ndarray] | None = None,
) -> SimulatedTrial:
    """Simulate one ball-grasp trial of a hand.

    Args:
        truth: the hand.
        rng: the random generator (the only source of randomness).
        spec: the task (defaults: 6 s at 60 Hz, 50 mm ball).
        skin: the marker artefacts (defaults: 0.3 mm noise, sliding, compression, gaps).
        excursions: the subject's skin excursion coefficients (default: drawn from ``rng``).
        placements: the subject's joint markers' offsets along the digit
            (:func:`marker_placements`; default: drawn from ``rng``).
    """
    spec = spec or GraspSpec()
    skin = skin or SkinArtefacts()
    if excursions is None:
        excursions = skin_excursions(rng, skin)
    if placements is None:
        placements = marker_placements(rng, skin)
    s = truth.mirror_sign
    n = round(spec.duration_s * spec.rate_hz)
    t = np.arange(n) / spec.rate_hz
    radius = spec.ball_diameter_m / 2 + spec.pad_offset_m
    ball = ball_centre(truth, radius)

    q_digits: dict[str, np.ndarray] = {}
    grip = np.ones(n, dtype=bool)
    for k, d in enumerate(DIGITS):
        p = truth.digit(d)
        scale = _contact_scale(d, p, s, ball, radius)
        delay = rng.uniform(0.0, 0.06) + (0.03 * k if d != "thumb" else 0.0)
        # the joints of a digit do not move in lockstep: each has its own onset (+-0.1 s)
        njoints = len(_SYNERGY[d])
        prof = np.stack(
            [_grasp_profile(t, spec, delay + rng.uniform(-0.1, 0.1)) for _ in range(njoints)],
            axis=1,
        )
        grip &= (prof > 1 - 1e-9).all(axis=1)
        q_digits[d] = np.array(_EXTENSION[d]) + scale * prof * np.array(_SYNERGY[d])
    sim = _simulate_markers(truth, q_digits, rng, spec.rate_hz, skin, excursions, placements)
    return dataclasses.replace(
        sim, ball_centre_in_palm_m=ball, ball_radius_m=spec.ball_diameter_m / 2,
        grip_frames=np.nonzero(grip)[0],
    )  # fmt: skip


SPREAD: dict[str, float] = {"index": 0.18, "middle": 0.15, "ring": -0.15, "little": -0.15}
"""The calibration's ``spread`` segment for the fingers: per finger the change (rad) of its MCP
abduction from natural extension, away from the middle finger (the middle radially), within
both simulators' joint limits. The thumb circles (:data:`CIRCUMDUCTION_RAD`)."""

CIRCUMDUCTION_RAD: tuple[float, float] = (0.28, 0.70)
"""The ``spread`` segment's thumb circumduction, the same in both simulators: its CMC's flexion
swings +-0.28 rad (16 degrees, across the palm and back beyond extension) while its abduction
rises 0.70 rad (40 degrees) and falls again, a quarter cycle apart (:func:`circumduction`), so
that its metacarpal turns about two axes by tens of degrees each, what the cluster protocol
needs to place the CMC's centre (docs/method.md, "The cluster protocol"). Within both
simulators' joint limits; about 60 and 95 % of the thumb CMC's flexion-extension and
abduction-adduction ranges in vivo (53 and 42 degrees, Cooney et al. 1981, J Bone Joint Surg
Am 63:1371)."""


def circumduction(t: np.ndarray, seconds: float, rng: np.random.Generator):
    """The ``spread`` segment's thumb circle: the change (rad) of the CMC's flexion
    (``a sin 2 pi phase``) and abduction (``b (1 - cos 2 pi phase) / 2``) over ``seconds`` from
    the segment's start jittered by up to 0.1 s (:func:`_segment_phase`), with
    ``(a, b)`` :data:`CIRCUMDUCTION_RAD`; zero outside the segment."""
    phase, inside = _segment_phase(t, 3, seconds, rng)
    turn = 2 * np.pi * phase
    a, b = CIRCUMDUCTION_RAD
    flexion = np.where(inside, a * np.sin(turn), 0.0)
    return flexion, np.where(inside, b * (1 - np.cos(turn)) / 2, 0.0)


def calibration_times(rate_hz: float, seconds_per_joint: float, spread: bool) -> np.ndarray:
    """The calibration's frame times (s): its three segments, the ``spread`` segment if asked,
    then 0.3 s of rest (both simulators')."""
    n = (4 if spread else 3) * round(seconds_per_joint * rate_hz) + round(0.3 * rate_hz)
    return np.arange(n) / rate_hz


def _segment_phase(t: np.ndarray, level: int, seconds: float, rng: np.random.Generator):
    """Where in the calibration's ``level``-th segment of ``seconds`` each time is: its phase
    (0-1, clipped) and whether it is inside, from a start jittered by up to 0.1 s (one draw
    of ``rng``)."""
    phase = (t - level * seconds - rng.uniform(0.0, 0.1)) / seconds
    return np.clip(phase, 0, 1), (phase > 0) & (phase < 1)


def _bump(t: np.ndarray, level: int, seconds: float, rng: np.random.Generator) -> np.ndarray:
    """The calibration's ``level``-th segment: 0 to 1 and back (sin^2) over ``seconds``
    (:func:`_segment_phase`)."""
    phase, inside = _segment_phase(t, level, seconds, rng)
    return np.where(inside, np.sin(np.pi * phase) ** 2, 0)


def simulate_calibration(
    truth: HandParameters,
    rng: np.random.Generator,
    rate_hz: float = 60.0,
    seconds_per_joint: float = 1.2,
    skin: SkinArtefacts | None = None,
    excursions: dict[str, np.ndarray] | None = None,
    spread: bool = False,
    placements: dict[str, np.ndarray] | None = None,
) -> SimulatedTrial:
    """A calibration trial: from natural extension, each joint level flexes and extends alone.

    First the MCP joints of all digits (thumb: CMC), then the PIP (thumb: MCP), then the DIP
    (thumb: IP), each through most of the grasp's range while the others stay extended. Fitted
    together with a grasp it separates marker depth from skin sliding (docs/method.md). With
    ``spread`` a fourth segment moves each base joint about its other axis: the fingers spread
    and close again (:data:`SPREAD`), the thumb circles its CMC (:func:`circumduction`), so
    that the base joints turn about two axes (what locates their centres, docs/method.md "The
    cluster protocol"). ``excursions`` and ``placements`` as for :func:`simulate_grasp`.
    """
    skin = skin or SkinArtefacts()
    if excursions is None:
        excursions = skin_excursions(rng, skin)
    if placements is None:
        placements = marker_placements(rng, skin)
    t = calibration_times(rate_hz, seconds_per_joint, spread)
    groups = {  # joint indices per level, per digit kind
        "thumb": ((0, 1, 2), (3,), (5,)),
        "finger": ((1,), (2,), (3,)),
    }
    q_digits = {}
    for d in DIGITS:
        ext = np.array(_EXTENSION[d])
        syn = np.array(_SYNERGY[d])
        q = np.tile(ext, (t.size, 1))
        for level, joints in enumerate(groups["thumb" if d == "thumb" else "finger"]):
            bump = _bump(t, level, seconds_per_joint, rng)
            for j in joints:
                q[:, j] = ext[j] + 0.85 * syn[j] * bump
        if spread and d == "thumb":  # the CMC's flexion and abduction
            flex, abd = circumduction(t, seconds_per_joint, rng)
            q[:, 0], q[:, 1] = q[:, 0] + flex, q[:, 1] + abd
        elif spread:
            q[:, 0] = ext[0] + SPREAD[d] * _bump(t, 3, seconds_per_joint, rng)
        q_digits[d] = q
    return _simulate_markers(truth, q_digits, rng, rate_hz, skin, excursions, placements)


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def joint_frames(frames: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each joint's hinge: its axis, its proximal side and its signed flexion (the true chain).

    A joint's axis is the flexion axis (y) of the segment it moves; its distal side is that
    segment's direction (x); its proximal side is the previous segment's direction, or for the
    base joint (MCP, thumb CMC) the back of the metacarpals: the direction perpendicular to
    the axis and to the palm's dorsal z, pointing distally. The flexion is the signed angle
    from the proximal to the distal side about the axis (positive toward the palm).

    Args:
        frames: (..., 3, 3, 3) segment frames in the palm frame (:func:`digit_fk`).

    Returns:
        axes (..., 3, 3), proximal sides (..., 3, 3), flexion (..., 3) radians; one row per
        joint (base, second, third).
    """
    axes = frames[..., :, :, 1]
    distal = frames[..., :, :, 0]
    metacarpals = np.cross(axes[..., 0, :], [0.0, 0.0, 1.0])
    proximal = np.concatenate([metacarpals[..., None, :], distal[..., :-1, :]], axis=-2)
    # in the hinge's plane (a no-op for a planar chain)
    proximal = _unit(proximal - np.sum(proximal * axes, axis=-1, keepdims=True) * axes)
    sin = np.sum(np.cross(proximal, distal) * axes, axis=-1)
    cos = np.sum(proximal * distal, axis=-1)
    return axes, proximal, np.arctan2(sin, cos)


def joint_markers(
    centres: np.ndarray,
    frames: np.ndarray,
    depths_m: np.ndarray,
    flexion_ref_rad: np.ndarray,
    excursion_m_per_rad: np.ndarray,
    compression_per_rad: float,
    placement_m: np.ndarray | float = 0.0,
) -> np.ndarray:
    """Skin markers (..., 3, 3) over the three joints of a digit (the simulator's marker model).

    A joint's marker is a point fixed in the joint's half-angle frame: the proximal side's
    frame turned about the joint's axis by half the flexion, so that its x runs along the
    bisector of the two segment directions and its z (x cross axis) points dorsally. The
    marker sits at ``depth (1 - compression * f)`` along that z and ``placement + excursion *
    f`` along that x, with ``f`` the flexion beyond ``flexion_ref_rad`` (the posture in which
    the markers were placed): the skin slides distally and the tissue compresses as the joint
    flexes.

    Args:
        centres: (..., 4, 3) joint centres and tip (:func:`digit_fk`).
        frames: (..., 3, 3, 3) segment frames.
        depths_m: (3,) marker depths at the placement posture.
        flexion_ref_rad: (3,) flexion of the placement posture.
        excursion_m_per_rad: (3,) skin excursion per radian of flexion.
        compression_per_rad: fraction of the depth lost per radian of flexion.
        placement_m: (3,) offsets along the digit where the markers were stuck.
    """
    axes, proximal, flexion = joint_frames(frames)
    half = 0.5 * flexion[..., None]
    # Rodrigues: the proximal side (perpendicular to the axis) turned by half the flexion
    x = np.cos(half) * proximal + np.sin(half) * np.cross(axes, proximal)
    z = np.cross(x, axes)
    f = flexion - flexion_ref_rad
    depth = np.asarray(depths_m) * (1 - compression_per_rad * f)
    slide = np.asarray(placement_m) + np.asarray(excursion_m_per_rad) * f
    return centres[..., :3, :] + slide[..., None] * x + depth[..., None] * z


def wrist_marker(
    index_mcp: np.ndarray,
    middle_mcp: np.ndarray,
    little_mcp: np.ndarray,
    depth_m: float,
    side_sign: int,
) -> np.ndarray:
    """The dorsal wrist marker (3,), ``depth_m`` above the wrist centre (the palm origin).

    It lies on the back-of-hand normal n, which is perpendicular to the index-little MCP line
    and to the line from the marker to the middle MCP: n . (middle - depth n) = 0, so
    n . middle = depth; in the plane perpendicular to the MCP line n is the middle MCP's
    direction turned dorsally by acos(depth / |middle|) (closed form).
    """
    radial = _unit(side_sign * (np.asarray(index_mcp) - np.asarray(little_mcp)))
    m = np.asarray(middle_mcp) - np.dot(middle_mcp, radial) * radial
    e1 = _unit(m)
    cos = depth_m / np.linalg.norm(m)
    n = cos * e1 + math.sqrt(1.0 - cos * cos) * np.cross(e1, radial)
    return depth_m * n


def lab_drift(rng: np.random.Generator, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The palm's pose in the lab over time ``t`` (s): a random placement plus a slow drift.

    The hand drifts by a few mm and a few degrees over the trial. Returns the palm axes in the
    lab (T, 3, 3) and the palm origin (T, 3).
    """
    duration = max(t[-1], 1.0)
    w = 2 * np.pi / duration
    ph = rng.uniform(0, 2 * np.pi, 6)
    drift = 0.003 * np.stack([np.sin(w * t + ph[i]) for i in range(3)], axis=-1)
    ang = np.radians(2.0) * np.stack([np.sin(w * t + ph[3 + i]) for i in range(3)], axis=-1)
    base_rot = rot_z(rng.uniform(-np.pi, np.pi)) @ rot_x(np.pi / 2 * rng.uniform(-0.2, 0.2))
    R = base_rot @ rot_z(ang[:, 2]) @ rot_y(ang[:, 1]) @ rot_x(ang[:, 0])
    return R, np.array([0.35, 0.10, 0.95]) + drift


def measured(
    markers_lab: np.ndarray, labels: list[str], rng: np.random.Generator, skin: SkinArtefacts
) -> np.ndarray:
    """True marker positions (T, M, 3) as a camera system reports them: noise and gaps.

    Gaps (NaN) fall on four of the fingertip and thumb markers, one or two each.
    """
    candidates = [i for i, lab in enumerate(labels) if lab.endswith("_TIP") or "THUMB" in lab]
    return noise_and_gaps(markers_lab, rng, skin, candidates, 4)


def noise_and_gaps(
    markers: np.ndarray,
    rng: np.random.Generator,
    skin: SkinArtefacts,
    gap_columns: list[int] | int,
    n_gapped: int,
) -> np.ndarray:
    """Markers (T, M, 3) with the camera's white noise and, with ``skin.gaps``, one or two
    occlusion gaps (NaN, 5-24 frames) on each of ``n_gapped`` of ``gap_columns`` (indices, or
    a count meaning all)."""
    n = markers.shape[0]
    if skin.noise_m > 0:
        markers = markers + rng.normal(0.0, skin.noise_m, markers.shape)
    else:
        markers = markers.copy()
    if skin.gaps:
        for i in rng.choice(gap_columns, size=n_gapped, replace=False):
            for _ in range(int(rng.integers(1, 3))):
                length = int(rng.integers(5, 25))
                start = int(rng.integers(0, max(1, n - length)))
                markers[start : start + length, i] = np.nan
    return markers


def _simulate_markers(
    truth: HandParameters,
    q_digits: dict[str, np.ndarray],
    rng: np.random.Generator,
    rate_hz: float,
    skin: SkinArtefacts,
    excursions: dict[str, np.ndarray],
    placements: dict[str, np.ndarray],
) -> SimulatedTrial:
    """Markers in the lab for given digit motions (the shared part of every trial)."""
    s = truth.mirror_sign
    n = next(iter(q_digits.values())).shape[0]
    t = np.arange(n) / rate_hz
    q_by_joint: dict[str, np.ndarray] = {}
    centres = np.zeros((n, 5, 4, 3))
    frames = np.zeros((n, 5, 3, 3, 3))
    for k, d in enumerate(DIGITS):
        for j, name in enumerate(DIGIT_JOINTS[d]):
            q_by_joint[name] = q_digits[d][:, j]
        centres[:, k], frames[:, k] = digit_fk(d, truth.digit(d), q_digits[d], s)

    R, origin = lab_drift(rng, t)

    mcp = {d: np.array(truth.digit(d).base_in_palm_m) for d in ("index", "middle", "little")}
    wrist = wrist_marker(mcp["index"], mcp["middle"], mcp["little"], truth.wrist_depth_m, s)
    labels = [WRIST_MARKER]
    pts = [np.broadcast_to(wrist, (n, 3))]
    skin_truth: dict[str, dict[str, np.ndarray]] = {}
    for k, d in enumerate(DIGITS):
        p = truth.digit(d)
        # Skin excursion and compression grow with the flexion away from the posture in which
        # the markers were placed (natural full extension), where both are zero.
        _, rest_frames = digit_fk(d, p, np.array(_EXTENSION[d]), s)
        flexion_ref = joint_frames(rest_frames)[2]
        m = joint_markers(centres[:, k], frames[:, k], np.array(p.marker_depths_m), flexion_ref,
                          excursions[d], skin.compression, placements[d])  # fmt: skip
        skin_truth[d] = {
            "compression_m_per_rad": -skin.compression * np.array(p.marker_depths_m),
            "excursion_m_per_rad": excursions[d],
            "bend_ref_rad": np.abs(flexion_ref),
        }
        if np.any(placements[d]):
            skin_truth[d]["placement_m"] = np.asarray(placements[d], dtype=float)
        for j, lab in enumerate(digit_markers(d)[:3]):
            labels.append(lab)
            pts.append(m[:, j])
        labels.append(digit_markers(d)[3])
        pts.append(centres[:, k, 3])
    markers_palm = np.stack(pts, axis=1)
    markers_lab = np.einsum("tij,tmj->tmi", R, markers_palm) + origin[:, None, :]
    markers_lab = measured(markers_lab, labels, rng, skin)
    trial = MarkerTrial(
        positions_m=markers_lab,
        labels=tuple(labels),
        rate_hz=rate_hz,
        side=truth.side,
        source=None,
        subject=truth.subject,
    )
    names = WRIST_JOINTS + tuple(j for d in DIGITS for j in DIGIT_JOINTS[d])
    q = np.stack([q_by_joint.get(j, np.zeros(n)) for j in names], axis=1)
    return SimulatedTrial(
        trial=trial,
        truth=truth,
        joint_names=names,
        q=q,
        centres_in_palm_m=centres,
        palm_rotation=R,
        palm_origin_m=origin,
        ball_centre_in_palm_m=np.full(3, np.nan),
        grip_frames=np.zeros(0, dtype=int),
        skin_in_palm=skin_truth,
    )


def simulate_cohort(
    n_subjects: int = 5,
    seed: int = 0,
    side: str = "right",
    spec: GraspSpec | None = None,
    skin: SkinArtefacts | None = None,
) -> list[SimulatedTrial]:
    """A seeded cohort of simulated subjects, one ball-grasp trial each (ids S01, S02, ...)."""
    return [grasp for grasp, _ in simulate_study(n_subjects, seed, side, spec, skin, False)]


def simulate_study(
    n_subjects: int = 5,
    seed: int = 0,
    side: str = "right",
    spec: GraspSpec | None = None,
    skin: SkinArtefacts | None = None,
    calibration: bool = True,
    spread: bool = False,
) -> list[tuple[SimulatedTrial, SimulatedTrial | None]]:
    """Per subject a ball grasp and (optionally) a calibration trial with the same skin (with
    ``spread``, its base joints' second segment, :func:`simulate_calibration`).

    The grasps are identical to :func:`simulate_cohort`'s for the same seed.
    """
    if n_subjects < 1:
        raise HandModelError(f"the cohort needs at least one subject, got {n_subjects}")
    skin = skin or SkinArtefacts()
    out = []
    for i, child in enumerate(np.random.SeedSequence(seed).spawn(n_subjects)):
        grasp_seed, cal_seed = child.spawn(2)
        rng = np.random.default_rng(grasp_seed)
        truth = sample_subject(rng, f"S{i + 1:02d}", side)
        excursions = skin_excursions(rng, skin)
        placements = marker_placements(rng, skin)
        grasp = simulate_grasp(truth, rng, spec, skin, excursions, placements)
        cal = None
        if calibration:
            rate = (spec or GraspSpec()).rate_hz
            cal_rng = np.random.default_rng(cal_seed)
            cal = simulate_calibration(truth, cal_rng, rate, skin=skin, excursions=excursions,
                                       spread=spread, placements=placements)  # fmt: skip
        out.append((grasp, cal))
    return out


def truth_paths(trial_path: str | Path) -> tuple[Path, Path]:
    """The ground-truth files beside a trial: ``<stem>.truth.json`` and ``<stem>.truth.npz``."""
    p = Path(trial_path)
    return p.with_name(p.stem + ".truth.json"), p.with_name(p.stem + ".truth.npz")


def write_simulated(sim: SimulatedTrial, path: str | Path, force: bool = False) -> list[Path]:
    """Write the trial and its ground truth beside it; returns the written paths.

    ``<stem>.truth.json`` is the whole true hand (:meth:`SimulatedTrial.oracle_hand`: lengths,
    centres, per-joint axes and fixed rotations, the simulator's marker model), so an
    evaluation from the files alone poses the same oracle as one in memory.
    """
    from ..trials.formats import write_trial

    path = Path(path)
    json_path, npz_path = truth_paths(path)
    trial = dataclasses.replace(sim.trial, source=path)
    buf = io.BytesIO()
    np.savez(buf, **sim.truth_arrays())
    for p in (path, json_path, npz_path):
        if p.exists() and not force:
            from ..errors import OutputExistsError

            raise OutputExistsError(p)
    write_trial(trial, path, force=force)
    write_atomic(json_path, sim.oracle_hand().to_json(), force=force)  # the whole true hand
    write_atomic(npz_path, buf.getvalue(), force=force)
    return [path, json_path, npz_path]


def load_truth(
    trial_path: str | Path, arrays: bool = True
) -> tuple[HandParameters, dict[str, np.ndarray]] | None:
    """The ground truth beside a trial, or None when there is none; ``arrays=False`` leaves
    the per-frame arrays of the ``.npz`` unread (an empty dict)."""
    json_path, npz_path = truth_paths(trial_path)
    if not json_path.exists():
        return None
    truth = HandParameters.load(json_path)
    if not arrays:
        return truth, {}
    data: dict[str, np.ndarray] = {}
    if npz_path.exists():
        import io

        from ..textio import read_regular_file

        try:
            raw = read_regular_file(npz_path, max_bytes=None)
        except (OSError, ValueError) as exc:
            raise HandModelError(f"{npz_path}: cannot be read ({exc})") from None
        with np.load(io.BytesIO(raw)) as z:
            data = {k: z[k] for k in z.files}
    return truth, data


def keypoint_trial(sim: SimulatedTrial, noise_m: float = 0.0, seed: int = 0) -> MarkerTrial:
    """The true joint centres of a simulated trial as a keypoint trial (default labels).

    WRIST is the palm origin (the wrist joint centre), each digit's four points its true base,
    second and third joint centres and tip, in the lab frame of ``sim``, with isotropic
    Gaussian noise of SD ``noise_m`` per coordinate (seeded), as markerless capture gives;
    its marker set is the built-in ``keypoints`` (joint centres).
    """
    c = np.concatenate(
        [np.zeros((sim.q.shape[0], 1, 3)), sim.centres_in_palm_m.reshape(-1, 20, 3)], axis=1
    )
    lab = np.einsum("tij,tmj->tmi", sim.palm_rotation, c) + sim.palm_origin_m[:, None, :]
    if noise_m > 0:
        lab = lab + np.random.default_rng(seed).normal(0.0, noise_m, lab.shape)
    labels = (WRIST_MARKER, *(m for d in DIGITS for m in digit_markers(d)))
    t = sim.trial
    return MarkerTrial(
        lab, labels, t.rate_hz, t.side, None, t.subject, MarkerSet.from_name("keypoints")
    )
