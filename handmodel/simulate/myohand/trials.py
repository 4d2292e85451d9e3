"""MyoHand trials: a ball grasp, a joint-by-joint calibration motion, any motion, and a study of
subjects (the same protocol and skin artefacts as :mod:`handmodel.simulate.synth`)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from ...errors import HandModelError
from ...hand.parameters import SIDES, HandParameters
from ...names import DIGITS, FINGERS, digit_markers
from ...trials.markers import MarkerTrial
from .. import synth
from ..synth import (
    GraspSpec,
    SimulatedTrial,
    SkinArtefacts,
    _grasp_profile,
    lab_drift,
    measured,
)
from .model import _FLEXION_SIGN, _JOINTS, _REST_Q, _SYNERGY_Q, _body_id, _hand_bodies, _joint_id
from .oracle import oracle_parameters
from .placement import (
    MarkerPlacement,
    _markers_world,
    _palm_frame,
    _poses,
    place_markers,
    rest_qpos,
)
from .subject import MyoHandSubject, sample_subject, subject_model
from .truth import true_parameters


# ------------------------------------------------------------------ trials
@dataclass(frozen=True)
class MyoHandTrial(SimulatedTrial):
    """A :class:`~handmodel.simulate.synth.SimulatedTrial` of MyoHand, with MyoHand's own truth.

    ``joint_names`` and ``q`` are MyoHand's joints and angles. Besides the fields of a
    SimulatedTrial it carries the subject, the marker placement and the scaled model's body
    offsets, all written into the truth arrays (``marker_*``, ``model_body_*``, ``rest_q``) by
    :func:`handmodel.simulate.synth.write_simulated`. The placement is in the right hand's MyoHand
    frames; a left hand's markers are its mirror image (palm y -> -y).
    """

    subject_info: MyoHandSubject | None = field(default=None, repr=False)
    placements: tuple[MarkerPlacement, ...] = field(default=(), repr=False)
    extra_arrays: dict = field(default_factory=dict, repr=False)

    def oracle_hand(self) -> HandParameters:
        """The whole true hand in our model's form (:func:`.oracle.oracle_parameters`)."""
        return oracle_parameters(self)

    def truth_arrays(self) -> dict[str, np.ndarray]:
        out = super().truth_arrays()
        out.update(self.extra_arrays)
        return out


@dataclass(frozen=True)
class _Hand:
    """One subject's scaled MyoHand with its markers and truth (built once per subject)."""

    subject: MyoHandSubject
    model: object
    placements: tuple[MarkerPlacement, ...]
    truth: HandParameters

    @classmethod
    def build(cls, subject: MyoHandSubject, skin: SkinArtefacts) -> _Hand:
        model = subject_model(subject)
        placements = place_markers(model, subject, skin)
        return cls(subject, model, tuple(placements), true_parameters(model, subject, placements))

    def arrays(self) -> dict[str, np.ndarray]:
        """The placement and the scaled model as truth arrays (see :class:`MyoHandTrial`)."""
        model, pl = self.model, self.placements
        hand = _hand_bodies(model)
        try:
            from importlib.metadata import version

            myo_version = version("myo-sim")
        except Exception:  # pragma: no cover - metadata missing in odd installs
            myo_version = "unknown"
        return {
            "simulator": np.array("myohand"),
            "myo_sim_version": np.array(myo_version),
            "rest_q": rest_qpos(model),
            "marker_labels": np.array([p.label for p in pl]),
            "marker_body": np.array([p.body for p in pl]),
            "marker_parent": np.array([p.parent for p in pl]),
            "marker_joints": np.array([",".join(p.joints) for p in pl]),
            "marker_offset_in_body_m": np.stack([p.offset_in_body_m for p in pl]),
            "marker_surface_in_body_m": np.stack([p.surface_in_body_m for p in pl]),
            "marker_lift_in_body": np.stack([p.lift_in_body for p in pl]),
            "marker_slide_in_body": np.stack([p.slide_in_body for p in pl]),
            "marker_lift_m": np.array([p.lift_m for p in pl]),
            "marker_depth_m": np.array([p.depth_m for p in pl]),
            "marker_blend_weight": np.array([p.blend_weight for p in pl]),
            "marker_excursion_m_per_rad": np.array([p.excursion_m_per_rad for p in pl]),
            "marker_compression_per_rad": np.array([p.compression for p in pl]),
            "model_body_names": np.array([model.body(b).name for b in hand]),
            "model_body_pos_m": model.body_pos[hand].copy(),
            "model_body_quat": model.body_quat[hand].copy(),
        }


def _digit_joint_names(digit: str) -> list[str]:
    return [j for level in _JOINTS[digit] for j in level]


def _qpos(model, q_by_name: dict[str, np.ndarray], n: int) -> np.ndarray:
    """Configurations (n, nq) from the rest posture and the given joint trajectories, clipped
    to MyoHand's joint ranges."""
    q = np.tile(rest_qpos(model), (n, 1))
    for name, v in q_by_name.items():
        j = _joint_id(model, name)
        lo, hi = model.jnt_range[j]
        q[:, model.jnt_qposadr[j]] = np.clip(v, lo, hi)
    return q


def _tips_in_palm(hand: _Hand, qpos: np.ndarray) -> np.ndarray:
    """Fingertip markers (T, 5, 3) in the palm frame (right-hand coordinates)."""
    model = hand.model
    xpos, xmat, xanchor, _ = _poses(model, qpos)
    origin, palm = _palm_frame(model, xanchor)
    by_label = {p.label: p for p in hand.placements}
    out = []
    for d in DIGITS:
        p = by_label[digit_markers(d)[3]]
        b = _body_id(model, p.body)
        w = xpos[:, b] + np.einsum("tij,j->ti", xmat[:, b], p.offset_in_body_m)
        out.append(np.einsum("tji,tj->ti", palm, w - origin))
    return np.stack(out, axis=1)


def _synergy_qpos(hand: _Hand, s: np.ndarray) -> np.ndarray:
    """Every digit at synergy scale ``s`` (N,) from the rest posture, (N, nq)."""
    names = [j for d in DIGITS for j in _digit_joint_names(d)]
    return _qpos(hand.model, {j: _REST_Q[j] + s * _SYNERGY_Q[j] for j in names}, len(s))


_PATH_S = np.linspace(0.0, 1.0, 401)  # synergy scales at which the fingertip paths are sampled


def _ball_centre(hand: _Hand, radius: float, paths: np.ndarray) -> np.ndarray:
    """Where the ball sits in the palm frame (right-hand coordinates): every digit's synergy
    path (``paths``, (S, 5, 3) at ``_PATH_S``) comes within ``radius`` of it (1.5 mm inside,
    so that contact happens)."""
    hl, hb = hand.truth.hand_length_m, hand.truth.hand_breadth_m
    ball = np.array([0.60 * hl, 0.05 * hb, -0.055 * hl / 0.186])
    for _ in range(60):
        dist = np.linalg.norm(paths - ball, axis=-1)  # (S, 5)
        k = np.argmin(dist, axis=0)
        closest = dist[k, range(5)]
        far = closest > radius - 0.001
        if not far.any():
            break
        tips = paths[k, range(5)]
        pull = ((tips - ball) / closest[:, None] * (closest - radius + 0.0015)[:, None])[far]
        ball = ball + 0.8 * pull.sum(axis=0) / far.sum()
    return ball


def _contact_scale(
    hand: _Hand, digit: str, ball: np.ndarray, radius: float, paths: np.ndarray
) -> float:
    """Smallest synergy scale at which the digit's fingertip marker reaches the contact sphere
    (the closest approach when it never does)."""
    k = DIGITS.index(digit)
    s = _PATH_S
    dist = np.linalg.norm(paths[:, k] - ball, axis=-1)
    inside = np.nonzero(dist <= radius)[0]
    if inside.size == 0:
        return float(s[np.argmin(dist)])
    if inside[0] == 0:
        return 0.0
    lo, hi = s[inside[0] - 1], s[inside[0]]
    for _ in range(20):
        mid = 0.5 * (lo + hi)
        tip = _tips_in_palm(hand, _synergy_qpos(hand, np.array([mid])))[0, k]
        lo, hi = (mid, hi) if np.linalg.norm(tip - ball) > radius else (lo, mid)
    return float(hi)


_MIRROR = np.diag([1.0, -1.0, 1.0])


def _simulate(
    hand: _Hand,
    q_by_name: dict[str, np.ndarray],
    rng: np.random.Generator,
    rate_hz: float,
    skin: SkinArtefacts,
) -> MyoHandTrial:
    """Markers in the lab for given MyoHand joint trajectories (the shared part of trials)."""
    model = hand.model
    n = next(iter(q_by_name.values())).shape[0]
    t = np.arange(n) / rate_hz
    qpos = _qpos(model, q_by_name, n)
    world, xanchor = _markers_world(model, list(hand.placements), qpos)
    origin, palm = _palm_frame(model, xanchor)
    markers = np.einsum("tji,tmj->tmi", palm, world - origin[:, None, :])
    labels = [p.label for p in hand.placements]
    centres = np.empty((n, 5, 4, 3))
    for k, d in enumerate(DIGITS):
        for level in range(3):
            a = xanchor[:, _joint_id(model, _JOINTS[d][level][0])]
            centres[:, k, level] = np.einsum("tji,tj->ti", palm, a - origin)
        centres[:, k, 3] = markers[:, labels.index(digit_markers(d)[3])]
    if hand.subject.side == "left":
        markers, centres = markers @ _MIRROR, centres @ _MIRROR
    R, lab_origin = lab_drift(rng, t)
    if skin == SkinArtefacts.none():  # no artefacts: the hand holds still in the lab too
        R, lab_origin = np.repeat(R[:1], n, axis=0), np.repeat(lab_origin[:1], n, axis=0)
    lab = np.einsum("tij,tmj->tmi", R, markers) + lab_origin[:, None, :]
    lab = measured(lab, labels, rng, skin)
    trial = MarkerTrial(
        positions_m=lab,
        labels=tuple(labels),
        rate_hz=rate_hz,
        side=hand.subject.side,
        source=None,
        subject=hand.subject.subject,
    )
    return MyoHandTrial(
        trial=trial,
        truth=hand.truth,
        joint_names=tuple(model.joint(j).name for j in range(model.njnt)),
        q=qpos,
        centres_in_palm_m=centres,
        palm_rotation=R,
        palm_origin_m=lab_origin,
        ball_centre_in_palm_m=np.full(3, np.nan),
        grip_frames=np.zeros(0, dtype=int),
        subject_info=hand.subject,
        placements=hand.placements,
        extra_arrays=hand.arrays(),
    )


def _grasp(
    hand: _Hand, rng: np.random.Generator, spec: GraspSpec, skin: SkinArtefacts
) -> MyoHandTrial:
    n = round(spec.duration_s * spec.rate_hz)
    t = np.arange(n) / spec.rate_hz
    radius = spec.ball_diameter_m / 2 + spec.pad_offset_m
    paths = _tips_in_palm(hand, _synergy_qpos(hand, _PATH_S))
    ball = _ball_centre(hand, radius, paths)
    q_by_name: dict[str, np.ndarray] = {}
    grip = np.ones(n, dtype=bool)
    for k, d in enumerate(DIGITS):
        scale = _contact_scale(hand, d, ball, radius, paths)
        delay = rng.uniform(0.0, 0.06) + (0.03 * k if d != "thumb" else 0.0)
        names = _digit_joint_names(d)
        prof = np.stack(
            [_grasp_profile(t, spec, delay + rng.uniform(-0.1, 0.1)) for _ in names], axis=1
        )
        grip &= (prof > 1 - 1e-9).all(axis=1)
        for c, j in enumerate(names):
            q_by_name[j] = _REST_Q[j] + scale * prof[:, c] * _SYNERGY_Q[j]
    sim = _simulate(hand, q_by_name, rng, spec.rate_hz, skin)
    if hand.subject.side == "left":
        ball = ball @ _MIRROR
    return dataclasses.replace(
        sim, ball_centre_in_palm_m=ball, ball_radius_m=spec.ball_diameter_m / 2,
        grip_frames=np.nonzero(grip)[0],
    )  # fmt: skip


MYOHAND_SPREAD: dict[str, tuple[str, float]] = {f: (_JOINTS[f][0][1], synth.SPREAD[f])
                                                 for f in FINGERS}  # fmt: skip
"""The calibration's ``spread`` segment on MyoHand for the fingers (our simulator's
:data:`handmodel.simulate.synth.SPREAD`): per finger MyoHand's MCP abduction joint and its
change (rad). The thumb circles its CMC as in ours (:func:`handmodel.simulate.synth.circumduction`:
flexion negative toward the little finger, abduction positive radially)."""


def _calibration(
    hand: _Hand,
    rng: np.random.Generator,
    rate_hz: float,
    seconds_per_joint: float,
    skin: SkinArtefacts,
    spread: bool = False,
) -> MyoHandTrial:
    t = synth.calibration_times(rate_hz, seconds_per_joint, spread)
    q_by_name: dict[str, np.ndarray] = {}
    for d in DIGITS:
        for level, joints in enumerate(_JOINTS[d]):
            bump = synth._bump(t, level, seconds_per_joint, rng)
            moving = joints if (d == "thumb" or level > 0) else joints[:1]  # MCP: flexion only
            for j in joints:
                gain = 0.85 * _SYNERGY_Q[j] if j in moving else 0.0
                q_by_name[j] = _REST_Q[j] + gain * bump
        if spread and d == "thumb":  # the CMC's flexion and abduction
            flex, abd = synth.circumduction(t, seconds_per_joint, rng)
            cmc_flexion, cmc_abduction = _JOINTS[d][0]
            q_by_name[cmc_flexion] = q_by_name[cmc_flexion] + _FLEXION_SIGN[d] * flex
            q_by_name[cmc_abduction] = q_by_name[cmc_abduction] + abd
        elif spread:
            joint, change = MYOHAND_SPREAD[d]
            q_by_name[joint] = q_by_name[joint] + change * synth._bump(t, 3, seconds_per_joint, rng)
    return _simulate(hand, q_by_name, rng, rate_hz, skin)


def simulate_grasp(
    subject: MyoHandSubject,
    rng: np.random.Generator,
    spec: GraspSpec | None = None,
    skin: SkinArtefacts | None = None,
) -> MyoHandTrial:
    """One ball-grasp trial of a MyoHand subject (as :func:`handmodel.simulate.synth.simulate_grasp`
    does for ours).

    Args:
        subject: the subject (:func:`sample_subject` or :meth:`MyoHandSubject.nominal`).
        rng: the random generator (the only source of randomness).
        spec: the task (defaults: 6 s at 60 Hz, 50 mm ball).
        skin: the artefacts (default: our simulator's). Without sliding and compression the
            blend weights are one half; :meth:`SkinArtefacts.none` also stops the drift.
    """
    skin = skin or SkinArtefacts()
    return _grasp(_Hand.build(subject, skin), rng, spec or GraspSpec(), skin)


def simulate_calibration(
    subject: MyoHandSubject,
    rng: np.random.Generator,
    rate_hz: float = 60.0,
    seconds_per_joint: float = 1.2,
    skin: SkinArtefacts | None = None,
    spread: bool = False,
) -> MyoHandTrial:
    """A calibration trial: each joint level flexes and extends alone, as in our simulator
    (MCP flexion of every finger and the thumb's CMC, then PIP and MP, then DIP and IP); with
    ``spread`` then each base joint about its other axis (the fingers :data:`MYOHAND_SPREAD`,
    the thumb's circumduction)."""
    skin = skin or SkinArtefacts()
    return _calibration(_Hand.build(subject, skin), rng, rate_hz, seconds_per_joint, skin, spread)


def simulate_study(
    n_subjects: int = 5,
    seed: int = 0,
    side: str = "right",
    spec: GraspSpec | None = None,
    skin: SkinArtefacts | None = None,
    calibration: bool = True,
    spread: bool = False,
) -> list[tuple[MyoHandTrial, MyoHandTrial | None]]:
    """Per MyoHand subject a ball grasp and (optionally) a calibration trial with the same skin.

    The arguments are those of :func:`handmodel.simulate.synth.simulate_study`; subject ids S01,
    S02, ... One seed gives the same subjects and motions whatever the artefacts.
    """
    if n_subjects < 1:
        raise HandModelError(f"the cohort needs at least one subject, got {n_subjects}")
    if side not in SIDES:
        raise HandModelError(f"side must be 'right' or 'left', got {side!r}")
    skin = skin or SkinArtefacts()
    spec = spec or GraspSpec()
    out = []
    for i, child in enumerate(np.random.SeedSequence(seed).spawn(n_subjects)):
        grasp_seed, cal_seed = child.spawn(2)
        rng = np.random.default_rng(grasp_seed)
        hand = _Hand.build(sample_subject(rng, f"S{i + 1:02d}", side), skin)
        grasp = _grasp(hand, rng, spec, skin)
        cal = None
        if calibration:
            cal = _calibration(hand, np.random.default_rng(cal_seed), spec.rate_hz, 1.2, skin,
                               spread)  # fmt: skip
        out.append((grasp, cal))
    return out


def simulate_motion(
    subject: MyoHandSubject,
    q_by_name: dict[str, np.ndarray],
    rng: np.random.Generator,
    rate_hz: float = 60.0,
    skin: SkinArtefacts | None = None,
) -> MyoHandTrial:
    """A trial of given MyoHand joint trajectories (name -> (T,) radians); every other joint
    at the rest posture, every angle clipped to MyoHand's range.

    Raises:
        HandModelError: no trajectory, or one of unequal length or of an unknown joint.
    """
    skin = skin or SkinArtefacts()
    lengths = {np.shape(v) for v in q_by_name.values()}
    if not q_by_name or len(lengths) != 1 or len(next(iter(lengths))) != 1:
        raise HandModelError("simulate_motion needs joint trajectories of one length (T,)")
    known = {j for d in DIGITS for j in _digit_joint_names(d)}
    unknown = sorted(set(q_by_name) - known)
    if unknown:
        raise HandModelError(f"MyoHand has no digit joint {unknown[0]!r}")
    return _simulate(_Hand.build(subject, skin), q_by_name, rng, rate_hz, skin)
