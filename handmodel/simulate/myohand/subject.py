"""A MyoHand subject: MyoHand scaled to a hand length of the paper's population, then per bone,
with its own hand breadth and thumb base; and its MuJoCo model (:func:`subject_model`)."""

from __future__ import annotations

import copy
import functools
import itertools
import math
from dataclasses import dataclass, field

import numpy as np

from ...errors import HandModelError
from ...hand import anthropometry as anth
from ...hand.parameters import SIDES
from ...names import DIGITS, FINGERS, digit_markers
from ..synth import (
    SkinArtefacts,
)
from .model import (
    _BLEND_RANGE,
    _BLEND_SD,
    _BUCHHOLZ_MIDDLE_SUM,
    _CHAINS,
    _HAND_BODY,
    _LIFT_MEAN_M,
    _LIFT_SD_M,
    _NAIL_LIFT_MEAN_M,
    _NAIL_LIFT_SD_M,
    _WRIST_BODY,
    _WRIST_DEPTH_RANGE_M,
    _body_id,
    _hand_bodies,
    _mujoco,
    _quat_mul,
    _rotvec_quat,
    _unit,
    body_vertices,
    nominal_model,
)


# ------------------------------------------------------------------ subjects
@dataclass(frozen=True)
class MyoHandSubject:
    """One simulated subject: how MyoHand is scaled, and where its markers sit.

    Attributes:
        subject: subject id.
        side: "right" or "left" (a left hand is the mirror image of the right one).
        hand_length_m: the subject's hand length (sets the overall scale).
        scale: overall scale of MyoHand (hand length / MyoHand's).
        breadth_scale: factor on the radio-ulnar offsets of the metacarpals (hand breadth).
        bone_scale: per bone (MyoHand body name) a factor on top of ``scale``.
        thumb_base_scale: factors on the trapezium's offset in the capitate (x, y, z).
        thumb_base_rotvec_rad: rotation of the trapezium (and so of the thumb), a rotation
            vector in the capitate's frame.
        lift_m: per marker label (all but WRIST) the tissue thickness the marker sits above
            the bone (or nail bed), marker radius included.
        wrist_depth_m: the WRIST marker's distance from the wrist joint centre.
        blend_weight: per joint marker label its skinning weight (used with skin artefacts;
            without them every weight is one half).
        excursion_m_per_rad: per joint marker label its skin sliding along the distal bone
            per radian of joint rotation (used with skin artefacts).
    """

    subject: str
    side: str
    hand_length_m: float
    scale: float
    breadth_scale: float = 1.0
    bone_scale: dict = field(default_factory=dict)
    thumb_base_scale: tuple[float, float, float] = (1.0, 1.0, 1.0)
    thumb_base_rotvec_rad: tuple[float, float, float] = (0.0, 0.0, 0.0)
    lift_m: dict = field(default_factory=dict)
    wrist_depth_m: float = 0.020
    blend_weight: dict = field(default_factory=dict)
    excursion_m_per_rad: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.side not in SIDES:
            raise HandModelError(f"MyoHandSubject.side must be 'right' or 'left', got {self.side}")
        factors = [self.scale, self.breadth_scale, *self.bone_scale.values()]
        if not all(math.isfinite(v) and 0.5 < v < 2.0 for v in [*factors, *self.thumb_base_scale]):
            raise HandModelError(f"{self.subject}: MyoHand scale factors must lie in (0.5, 2)")
        if not all(0 <= v < 0.03 for v in self.lift_m.values()):
            raise HandModelError(f"{self.subject}: marker lifts must lie in [0, 30) mm")
        if not all(0 <= v <= 1 for v in self.blend_weight.values()):
            raise HandModelError(f"{self.subject}: blend weights must lie in [0, 1]")
        if not 0.005 < self.wrist_depth_m < 0.04:
            raise HandModelError(f"{self.subject}: the WRIST marker depth must be 5-40 mm")

    @classmethod
    def nominal(cls, subject: str = "myohand", side: str = "right") -> MyoHandSubject:
        """MyoHand unscaled, mean tissue, blend weights of one half, no skin sliding."""
        lifts, blends, slides = {}, {}, {}
        for d in DIGITS:
            labels = digit_markers(d)
            for k in range(3):
                lifts[labels[k]] = _LIFT_MEAN_M["thumb" if d == "thumb" else "finger"][k]
                blends[labels[k]] = 0.5
                slides[labels[k]] = 0.0
            lifts[labels[3]] = _NAIL_LIFT_MEAN_M
        return cls(
            subject,
            side,
            myohand_hand_length_m(),
            1.0,
            lift_m=lifts,
            wrist_depth_m=float(np.mean(_WRIST_DEPTH_RANGE_M)),
            blend_weight=blends,
            excursion_m_per_rad=slides,
        )


@functools.lru_cache(maxsize=1)
def myohand_hand_length_m() -> float:
    """MyoHand's own hand length: wrist centre to the middle fingertip, straight, over the
    Buchholz fraction of the hand length that this chain covers."""
    model = nominal_model()
    mujoco = _mujoco()
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    chain = [_WRIST_BODY, *_CHAINS["middle"][1:]]
    pts = [data.xpos[_body_id(model, b)] for b in chain]
    dist = _body_id(model, chain[-1])
    verts = data.xpos[dist] + body_vertices(model, chain[-1]) @ data.xmat[dist].reshape(3, 3).T
    axis = _unit(pts[-1] - pts[-2])
    pts.append(verts[np.argmax(verts @ axis)])
    length = sum(float(np.linalg.norm(b - a)) for a, b in itertools.pairwise(pts))
    return length / _BUCHHOLZ_MIDDLE_SUM


def sample_subject(rng: np.random.Generator, subject: str, side: str = "right") -> MyoHandSubject:
    """A random MyoHand subject: hand length of the paper's population, per-bone variation.

    Hand length N(186, 8.2) mm (clipped at 2.5 SD) sets the overall scale; hand breadth varies
    by 3 %, each metacarpal by 3 %, each phalanx by 4.5 %, the thumb base offset by 6 % per
    axis and its orientation by 4 degrees per axis (as
    :func:`handmodel.simulate.synth.sample_subject`).
    Every random number is drawn whatever the artefacts, so that one seed gives one subject.
    """
    mean, sd = anth.POPULATION_HAND_LENGTH_M
    hl = float(np.clip(rng.normal(mean, sd), mean - 2.5 * sd, mean + 2.5 * sd))
    breadth = float(np.clip(rng.normal(1.0, 0.03), 0.92, 1.08))
    bone_scale = {}
    for d in DIGITS:
        for k, b in enumerate(_CHAINS[d][1:]):
            sd_b = 0.03 if (k == 0 and d != "thumb") else 0.045
            bone_scale[b] = float(np.clip(1 + rng.normal(0, sd_b), 0.85, 1.15))
    thumb_scale = tuple(float(np.clip(1 + rng.normal(0, 0.06), 0.85, 1.15)) for _ in range(3))
    thumb_rot = tuple(float(rng.normal(0, math.radians(4.0))) for _ in range(3))
    lifts, blends, slides = {}, {}, {}
    for d in DIGITS:
        labels = digit_markers(d)
        means = _LIFT_MEAN_M["thumb" if d == "thumb" else "finger"]
        for k in range(3):
            lifts[labels[k]] = float(means[k] + _LIFT_SD_M * np.clip(rng.standard_normal(), -2, 2))
            blends[labels[k]] = float(np.clip(rng.normal(0.5, _BLEND_SD), *_BLEND_RANGE))
            slides[labels[k]] = float(
                SkinArtefacts.sliding_m_per_rad
                + SkinArtefacts.sliding_sd_m_per_rad * rng.standard_normal()
            )
        lifts[labels[3]] = float(
            _NAIL_LIFT_MEAN_M + _NAIL_LIFT_SD_M * np.clip(rng.standard_normal(), -2, 2)
        )
    return MyoHandSubject(
        subject=subject,
        side=side,
        hand_length_m=hl,
        scale=hl / myohand_hand_length_m(),
        breadth_scale=breadth,
        bone_scale=bone_scale,
        thumb_base_scale=thumb_scale,
        thumb_base_rotvec_rad=thumb_rot,
        lift_m=lifts,
        wrist_depth_m=float(rng.uniform(*_WRIST_DEPTH_RANGE_M)),
        blend_weight=blends,
        excursion_m_per_rad=slides,
    )


def subject_model(subject: MyoHandSubject):
    """MyoHand scaled to a subject (a new ``mujoco.MjModel``; always the right hand).

    Every bone from the wrist on is scaled about its own origin (its proximal joint anchor) by
    ``scale`` times its ``bone_scale``: its meshes and the offsets of its children. On top,
    the radio-ulnar (body x) offsets of the metacarpals and the trapezium are scaled by
    ``breadth_scale``, the trapezium's offset by ``thumb_base_scale`` and its orientation
    turned by ``thumb_base_rotvec_rad``.
    """
    base = nominal_model()
    model = copy.deepcopy(base)
    hand = _hand_bodies(base)
    capitate = _body_id(base, _HAND_BODY)
    trapezium = _body_id(base, _CHAINS["thumb"][0])
    metacarpals = {_body_id(base, _CHAINS[f][0]) for f in FINGERS}
    for b in hand:
        name = base.body(b).name
        f = subject.scale * subject.bone_scale.get(name, 1.0)
        for g in np.nonzero(base.geom_bodyid == b)[0]:
            model.geom_pos[g] = base.geom_pos[g] * f
            if base.geom_type[g] == _mujoco().mjtGeom.mjGEOM_MESH:
                m = base.geom_dataid[g]
                sl = slice(base.mesh_vertadr[m], base.mesh_vertadr[m] + base.mesh_vertnum[m])
                model.mesh_vert[sl] = base.mesh_vert[sl] * f
            else:
                model.geom_size[g] = base.geom_size[g] * f
        for c in np.nonzero(base.body_parentid == b)[0]:
            pos = base.body_pos[c] * f
            if b == capitate or b in metacarpals:
                pos[0] *= subject.breadth_scale
            if c == trapezium:
                pos = pos * np.asarray(subject.thumb_base_scale)
            model.body_pos[c] = pos
        for s in np.nonzero(base.site_bodyid == b)[0]:
            model.site_pos[s] = base.site_pos[s] * f
    model.body_quat[trapezium] = _quat_mul(
        base.body_quat[trapezium], _rotvec_quat(subject.thumb_base_rotvec_rad)
    )
    return model
