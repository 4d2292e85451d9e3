"""MyoHand trials: a second, independent simulator of marker trials on an anatomical hand.

MyoHand is the MuJoCo model of the right wrist and hand of ``myo-sim`` (MyoSuite's model
library, Apache-2.0), derived from the MoBL and 2nd-Hand OpenSim models: bone meshes and
anatomical joint axes that are neither orthogonal nor aligned with any palm frame (23 joints:
pronation, wrist deviation and flexion, thumb CMC flexion and abduction, MP and IP, and per
finger MCP flexion and abduction, PIP and DIP). Its geometry and skin model share nothing with
:mod:`handmodel.simulate.synth` or with the fitter (nothing here comes from :mod:`handmodel.hand.landmarks`
or :mod:`handmodel.estimate.fit`):

- a subject is MyoHand scaled overall to a hand length of the paper's population, then per
  bone by a few percent, with its own hand breadth and thumb base (offset and orientation);
- a marker over a joint sits over the dorsal bone surface at the joint (the most dorsal mesh
  vertex of the two bones within 1.5 mm of the joint anchor along the distal bone), lifted
  along that bone's dorsal direction until it is a soft-tissue thickness away from every bone
  vertex, and moves with the two bones
  by a blend weight (skinning: it turns by ``w`` times the joint's rotation about MyoHand's own
  axes of that joint; ``w`` is one half without artefacts). The fingertip marker sits on the
  nail, rigidly on the distal phalanx; the WRIST marker on the back of the hand over the
  capitate's head, 15-25 mm from the wrist joint centre;
- skin artefacts: the blend weight varies per marker, the skin slides along the distal bone in
  proportion to the joint's rotation, the tissue is compressed in proportion to it, plus the
  measurement noise, the hand's drift in the lab and the occlusion gaps of our simulator.

The truth is written in our model's form (:class:`~handmodel.hand.parameters.HandParameters` in the
palm frame of DESIGN.md: origin at MyoHand's wrist flexion/deviation anchor, x toward the third
MCP's flexion anchor, y along MCP V -> MCP II, z dorsal), with the true marker placement and
MyoHand's joint angles in the truth arrays. :func:`oracle_parameters` builds the oracle from
them: MyoHand's true hand in our model's form, its skinned markers included (``"blend"``
markers of :mod:`handmodel.hand.markermodel`), and :func:`true_joint_angles` MyoHand's motion in
the oracle's joints.
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import itertools
import math
from dataclasses import dataclass, field

import numpy as np

from .. import anthropometry as anth
from ..errors import DependencyError, HandModelError
from ..hand.parameters import SIDES, DigitParameters, HandParameters
from ..trials.markers import MarkerTrial
from .synth import (
    GraspSpec,
    SimulatedTrial,
    SkinArtefacts,
    _grasp_profile,
    lab_drift,
    measured,
)

# ------------------------------------------------------------------ MyoHand's names
_WRIST_BODY = "lunate_r"  # carries the wrist flexion and deviation joints (one anchor)
_WRIST_JOINT = "flexion_r"
_HAND_BODY = "capitate_r"  # the WRIST marker's bone (rigid with the metacarpals)
_CHAINS: dict[str, tuple[str, str, str, str]] = {
    "thumb": ("trapezium_r", "firstmc_r", "proximal_thumb_r", "distal_thumb_r"),
    "index": ("secondmc_r", "2proxph_r", "midph2_r", "distph2_r"),
    "middle": ("thirdmc_r", "3proxph_r", "midph3_r", "distph3_r"),
    "ring": ("fourthmc_r", "4proxph_r", "midph4_r", "distph4_r"),
    "little": ("fifthmc_r", "5proxph_r", "midph5_r", "distph5_r"),
}
"""Per digit the bones from the one proximal of the base joint to the distal phalanx."""

_JOINTS: dict[str, tuple[tuple[str, ...], tuple[str, ...], tuple[str, ...]]] = {
    "thumb": (("cmc_flexion_r", "cmc_abduction_r"), ("mp_flexion_r",), ("ip_flexion_r",)),
    **{
        f: (
            (f"mcp{k}_flexion_r", f"mcp{k}_abduction_r"),
            (f"pm{k}_flexion_r",),
            (f"md{k}_flexion_r",),
        )
        for k, f in enumerate(anth.FINGERS, start=2)
    },
}
"""Per digit and joint level (MCP, PIP, DIP; thumb CMC, MP, IP) MyoHand's joints, flexion first."""

# Sign that makes a MyoHand flexion angle positive toward the palm (the thumb's MP and IP
# flex with negative angles, and so does its CMC toward the little finger).
_FLEXION_SIGN = {"thumb": -1.0, **{f: 1.0 for f in anth.FINGERS}}


def _motion_tables() -> tuple[dict[str, float], dict[str, float]]:
    """Natural full extension (where the markers are placed) and the grasp synergy (the change
    at full grip), in MyoHand's joints (radians; abduction positive radially, as MyoHand's
    axes point; the thumb flexes with negative angles)."""
    rest = {"cmc_flexion_r": 0.40, "cmc_abduction_r": -0.45, "mp_flexion_r": 0.0}
    synergy = {"cmc_flexion_r": -0.50, "cmc_abduction_r": 1.00, "mp_flexion_r": -0.70}
    rest["ip_flexion_r"], synergy["ip_flexion_r"] = -0.10, -1.00
    fingers = {  # abduction at rest and its change, then MCP, PIP, DIP flexion changes
        "index": ((0.06, -0.10), (1.10, 1.35, 1.00)),
        "middle": ((0.0, 0.0), (1.15, 1.40, 1.00)),
        "ring": ((-0.05, 0.06), (1.20, 1.40, 1.00)),
        "little": ((-0.10, 0.14), (1.35, 1.40, 1.00)),
    }
    for f, (abd, flex) in fingers.items():
        (mcp_flex, mcp_abd), (pip,), (dip,) = _JOINTS[f]
        rest.update({mcp_flex: 0.06, mcp_abd: abd[0], pip: 0.12, dip: 0.08})
        synergy.update({mcp_flex: flex[0], mcp_abd: abd[1], pip: flex[1], dip: flex[2]})
    return rest, synergy


_REST_Q, _SYNERGY_Q = _motion_tables()

# Marker placement (metres). Lift: skin and soft tissue over the bone plus the marker radius
# (5 mm markers); the search window runs along the distal bone from the joint anchor.
_LIFT_MEAN_M = {"thumb": (0.0055, 0.0050, 0.0040), "finger": (0.0050, 0.0045, 0.0040)}
_LIFT_SD_M = 0.0006
_NAIL_LIFT_MEAN_M, _NAIL_LIFT_SD_M = 0.0040, 0.0004  # nail bed, nail plate, marker radius
_WRIST_DEPTH_RANGE_M = (0.015, 0.025)  # WRIST marker to the wrist joint centre
_WRIST_WINDOW_M = (0.002, 0.006)  # palm x of the capitate head under the WRIST marker (MyoHand)
_JOINT_WINDOW_M = (-0.0015, 0.0015)  # along the distal bone from the anchor, MyoHand size
_NAIL_WINDOW = (0.55, 0.85)  # fraction of the distal phalanx's length
_BLEND_SD = 0.08
_BLEND_RANGE = (0.3, 0.7)

_BUCHHOLZ_MIDDLE_SUM = sum(anth.BUCHHOLZ_SEGMENT_COEFFS["middle"])  # wrist -> tip / HL
_MCP_SPAN_PER_BREADTH = (
    anth.BUCHHOLZ_JOINT_COEFFS["index"][1] - anth.BUCHHOLZ_JOINT_COEFFS["little"][1]
)


def _mujoco():
    try:
        import mujoco
    except ImportError:
        raise DependencyError("mujoco", "the MyoHand simulator") from None
    return mujoco


@functools.lru_cache(maxsize=1)
def nominal_model():
    """MyoHand as myo-sim builds it (right hand, unscaled), compiled once per process.

    Raises:
        DependencyError: myo-sim (or mujoco) is not installed.
    """
    mujoco = _mujoco()
    try:
        from myo_sim.build import compose
    except ImportError:
        raise DependencyError("myo-sim", "the MyoHand simulator") from None
    model = compose.build_right_hand_from_arm_spec().compile()
    for names in _JOINTS.values():
        for level in names:
            for j in level:
                if mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, j) < 0:
                    raise HandModelError(f"this myo-sim's MyoHand has no joint {j}")
    if model.nq != model.njnt or np.any(model.jnt_type != mujoco.mjtJoint.mjJNT_HINGE):
        raise HandModelError("this myo-sim's MyoHand has joints other than hinges")
    return model


def _body_id(model, name: str) -> int:
    return int(model.body(name).id)


def _joint_id(model, name: str) -> int:
    return int(model.joint(name).id)


def _quat_mat(q) -> np.ndarray:
    mujoco = _mujoco()
    out = np.zeros(9)
    mujoco.mju_quat2Mat(out, np.asarray(q, dtype=float))
    return out.reshape(3, 3)


def _rotvec_quat(v) -> np.ndarray:
    v = np.asarray(v, dtype=float)
    a = float(np.linalg.norm(v))
    if a == 0:
        return np.array([1.0, 0.0, 0.0, 0.0])
    return np.concatenate([[math.cos(a / 2)], math.sin(a / 2) * v / a])


def _quat_mul(a, b) -> np.ndarray:
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return np.array(
        [
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
        ]
    )


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def body_vertices(model, body: str) -> np.ndarray:
    """The mesh vertices (N, 3) of a MyoHand bone in its body frame."""
    mujoco = _mujoco()
    b = _body_id(model, body)
    out = []
    for g in np.nonzero(model.geom_bodyid == b)[0]:
        if model.geom_type[g] != mujoco.mjtGeom.mjGEOM_MESH:
            continue
        m = model.geom_dataid[g]
        v = model.mesh_vert[model.mesh_vertadr[m] : model.mesh_vertadr[m] + model.mesh_vertnum[m]]
        out.append(model.geom_pos[g] + v @ _quat_mat(model.geom_quat[g]).T)
    if not out:
        raise HandModelError(f"MyoHand's {body} has no bone mesh")
    return np.concatenate(out)


def _hand_bodies(model) -> list[int]:
    """The wrist bone and every body distal of it."""
    root = _body_id(model, _WRIST_BODY)
    out = [root]
    for b in range(model.nbody):
        p = b
        while p > 0 and p != root:
            p = int(model.body_parentid[p])
        if p == root and b != root:
            out.append(b)
    return out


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
        for d in anth.DIGITS:
            labels = anth.digit_markers(d)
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
    axis and its orientation by 4 degrees per axis (as :func:`handmodel.simulate.synth.sample_subject`).
    Every random number is drawn whatever the artefacts, so that one seed gives one subject.
    """
    mean, sd = anth.POPULATION_HAND_LENGTH_M
    hl = float(np.clip(rng.normal(mean, sd), mean - 2.5 * sd, mean + 2.5 * sd))
    breadth = float(np.clip(rng.normal(1.0, 0.03), 0.92, 1.08))
    bone_scale = {}
    for d in anth.DIGITS:
        for k, b in enumerate(_CHAINS[d][1:]):
            sd_b = 0.03 if (k == 0 and d != "thumb") else 0.045
            bone_scale[b] = float(np.clip(1 + rng.normal(0, sd_b), 0.85, 1.15))
    thumb_scale = tuple(float(np.clip(1 + rng.normal(0, 0.06), 0.85, 1.15)) for _ in range(3))
    thumb_rot = tuple(float(rng.normal(0, math.radians(4.0))) for _ in range(3))
    lifts, blends, slides = {}, {}, {}
    for d in anth.DIGITS:
        labels = anth.digit_markers(d)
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
    metacarpals = {_body_id(base, _CHAINS[f][0]) for f in anth.FINGERS}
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


# ------------------------------------------------------------------ kinematics and placement
def _poses(model, qpos: np.ndarray):
    """Body poses and joint anchors/axes for configurations (T, nq), by mj_kinematics."""
    mujoco = _mujoco()
    data = mujoco.MjData(model)
    qpos = np.atleast_2d(qpos)
    n = qpos.shape[0]
    xpos = np.empty((n, model.nbody, 3))
    xmat = np.empty((n, model.nbody, 3, 3))
    xanchor = np.empty((n, model.njnt, 3))
    xaxis = np.empty((n, model.njnt, 3))
    for t in range(n):
        data.qpos[:] = qpos[t]
        mujoco.mj_kinematics(model, data)
        xpos[t] = data.xpos
        xmat[t] = data.xmat.reshape(-1, 3, 3)
        xanchor[t] = data.xanchor
        xaxis[t] = data.xaxis
    return xpos, xmat, xanchor, xaxis


def _palm_frame(model, xanchor: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Palm origin (..., 3) and axes (..., 3, 3) (columns x, y, z) in MyoHand's world."""
    a = {
        k: xanchor[..., _joint_id(model, j), :]
        for k, j in (
            ("wrist", _WRIST_JOINT),
            ("mcp2", _JOINTS["index"][0][0]),
            ("mcp3", _JOINTS["middle"][0][0]),
            ("mcp5", _JOINTS["little"][0][0]),
        )
    }
    x = _unit(a["mcp3"] - a["wrist"])
    yv = a["mcp2"] - a["mcp5"]
    y = _unit(yv - np.sum(yv * x, axis=-1, keepdims=True) * x)
    return a["wrist"], np.stack([x, y, np.cross(x, y)], axis=-1)


def rest_qpos(model) -> np.ndarray:
    """MyoHand's natural full extension (the posture the markers are placed in), (nq,)."""
    q = np.zeros(model.nq)
    for name, v in _REST_Q.items():
        q[model.jnt_qposadr[_joint_id(model, name)]] = v
    return q


@dataclass(frozen=True)
class MarkerPlacement:
    """Where one marker sits on a MyoHand subject (the truth an oracle needs).

    At frame t a marker over a joint is at ``x_B + R_B (offset + slide + squeeze)``, where
    ``x_B, R_B`` is the pose ``body`` would have with the joints of ``joints`` at
    ``rest + blend_weight * (q - rest)`` (the other joints as they are); ``slide`` moves it
    along ``slide_in_body`` by ``excursion_m_per_rad`` per radian of the joint's rotation from
    rest, ``squeeze`` toward the bone along ``lift_in_body`` by ``compression`` times
    ``depth_m`` per radian. A marker without joints is rigid on ``body``.

    Attributes:
        label: marker label.
        body: the MyoHand body it is attached to (the distal bone of its joint).
        parent: the bone proximal of its joint ("" for rigid markers).
        joints: MyoHand joints it sits over (flexion first), empty for rigid markers.
        offset_in_body_m: the marker in ``body``'s frame at the rest posture.
        surface_in_body_m: the bone surface point under it (a mesh vertex), same frame.
        lift_in_body: unit direction from the surface point to the marker, same frame.
        slide_in_body: unit direction of the skin sliding (along the distal bone), same frame.
        lift_m: tissue thickness between the bone surface and the marker centre.
        depth_m: marker to its joint anchor at rest (WRIST: to the wrist joint centre).
        blend_weight: skinning weight (1 for rigid markers).
        excursion_m_per_rad: skin sliding per radian of joint rotation.
        compression: depth lost per radian of joint rotation, as a fraction of ``depth_m``.
    """

    label: str
    body: str
    parent: str
    joints: tuple[str, ...]
    offset_in_body_m: np.ndarray
    surface_in_body_m: np.ndarray
    lift_in_body: np.ndarray
    slide_in_body: np.ndarray
    lift_m: float
    depth_m: float
    blend_weight: float = 1.0
    excursion_m_per_rad: float = 0.0
    compression: float = 0.0


def _clean_skin(skin: SkinArtefacts) -> bool:
    """True when the skin itself does not move: no sliding, no compression (weights 1/2)."""
    return skin.sliding_m_per_rad == 0 and skin.sliding_sd_m_per_rad == 0 and skin.compression == 0


def _lift(point: np.ndarray, direction: np.ndarray, clearance: float, verts: np.ndarray):
    """The marker ``clearance`` away from the nearest bone vertex, moving from ``point`` (a
    vertex) along ``direction``; returns the marker and that nearest vertex."""
    near = verts[np.linalg.norm(verts - point, axis=1) < clearance + 0.01]

    def gap(t: float) -> float:
        return float(np.min(np.linalg.norm(near - (point + t * direction), axis=1))) - clearance

    lo, hi = 0.0, 3 * clearance + 0.005
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if gap(mid) < 0 else (lo, mid)
    marker = point + hi * direction
    return marker, near[np.argmin(np.linalg.norm(near - marker, axis=1))]


def place_markers(model, subject: MyoHandSubject, skin: SkinArtefacts) -> list[MarkerPlacement]:
    """The subject's markers on its scaled MyoHand, in the order of the default labels.

    A marker's lift (``lift_m``) is its distance from the nearest vertex of any bone of the
    hand at the rest posture: the tissue between the bone surface and the marker centre.
    """
    q0 = rest_qpos(model)
    xpos, xmat, xanchor, xaxis = (a[0] for a in _poses(model, q0))
    clean = _clean_skin(skin)

    def world_verts(body: str) -> np.ndarray:
        b = _body_id(model, body)
        return xpos[b] + body_vertices(model, body) @ xmat[b].T

    def local(body: str, p: np.ndarray, direction: bool = False) -> np.ndarray:
        b = _body_id(model, body)
        return xmat[b].T @ (p if direction else p - xpos[b])

    bones = {model.body(b).name: b for b in _hand_bodies(model)}
    all_verts = np.concatenate(
        [world_verts(b) for b in bones if np.any(model.geom_bodyid == bones[b])]
    )

    def placement(label, body, parent, joints, marker, surface, lift_dir, slide_dir, anchor):
        skinned = bool(joints)
        return MarkerPlacement(
            label,
            body,
            parent,
            tuple(joints),
            local(body, marker),
            local(body, surface),
            local(body, lift_dir, True),
            local(body, slide_dir, True),
            float(np.linalg.norm(marker - surface)),
            float(np.linalg.norm(marker - anchor)),
            (0.5 if clean else subject.blend_weight[label]) if skinned else 1.0,
            (0.0 if clean else subject.excursion_m_per_rad[label]) if skinned else 0.0,
            skin.compression if skinned else 0.0,
        )

    origin, palm = _palm_frame(model, xanchor)
    # WRIST: over the most dorsal point of the proximal capitate, lifted along the palm's z to
    # its stated distance from the wrist joint centre
    verts = world_verts(_HAND_BODY)
    x = (verts - origin) @ palm[:, 0]
    lo, hi = (w * subject.scale for w in _WRIST_WINDOW_M)
    near = verts[(x >= lo) & (x <= hi)]
    top = near[np.argmax(near @ palm[:, 2])]
    r = top - origin
    rz = float(r @ palm[:, 2])
    marker = (
        top + (-rz + math.sqrt(max(rz * rz - r @ r + subject.wrist_depth_m**2, 0.0))) * palm[:, 2]
    )
    dist = np.linalg.norm(all_verts - marker, axis=1)
    if dist.min() < 0.002:
        raise HandModelError(
            f"{subject.subject}: a WRIST marker {subject.wrist_depth_m * 1e3:.1f} mm from the "
            "wrist joint centre would lie within 2 mm of the bones"
        )
    out = [
        placement(
            anth.WRIST_MARKER,
            _HAND_BODY,
            "",
            (),
            marker,
            all_verts[np.argmin(dist)],
            palm[:, 2],
            palm[:, 0],
            origin,
        )
    ]
    for d in anth.DIGITS:
        chain = _CHAINS[d]
        labels = anth.digit_markers(d)
        anchors = [xanchor[_joint_id(model, _JOINTS[d][k][0])] for k in range(3)]
        flex_axes = [_FLEXION_SIGN[d] * xaxis[_joint_id(model, _JOINTS[d][k][0])] for k in range(3)]
        if d == "thumb":  # the CMC's saddle axes are far from the thumb's flexion plane
            flex_axes[0] = flex_axes[1]
        dist_verts = world_verts(chain[3])
        tip_point = dist_verts[np.argmax(dist_verts @ _unit(anchors[2] - anchors[1]))]
        ends = [*anchors[1:], tip_point]
        for k in range(3):
            parent, body = chain[k], chain[k + 1]
            along = _unit(ends[k] - anchors[k])  # the distal bone's long axis
            dorsal = _unit(np.cross(along, flex_axes[k]))
            verts = np.concatenate([world_verts(parent), world_verts(body)])
            s = (verts - anchors[k]) @ along
            lo, hi = (w * subject.scale for w in _JOINT_WINDOW_M)
            near = verts[(s >= lo) & (s <= hi)]
            top = near[np.argmax(near @ dorsal)]
            marker, surface = _lift(top, dorsal, subject.lift_m[labels[k]], all_verts)
            out.append(
                placement(
                    labels[k],
                    body,
                    parent,
                    _JOINTS[d][k],
                    marker,
                    surface,
                    dorsal,
                    along,
                    anchors[k],
                )
            )
        # the fingertip marker on the nail: dorsal of the distal phalanx's tuft
        along = _unit(tip_point - anchors[2])
        dorsal = _unit(np.cross(along, flex_axes[2]))
        s = (dist_verts - anchors[2]) @ along / float((tip_point - anchors[2]) @ along)
        near = dist_verts[(s >= _NAIL_WINDOW[0]) & (s <= _NAIL_WINDOW[1])]
        top = near[np.argmax(near @ dorsal)]
        marker, surface = _lift(top, dorsal, subject.lift_m[labels[3]], all_verts)
        out.append(
            placement(labels[3], chain[3], "", (), marker, surface, dorsal, along, anchors[2])
        )
    return out


def _rotation_angle(r: np.ndarray) -> np.ndarray:
    tr = np.trace(r, axis1=-2, axis2=-1)
    return np.arccos(np.clip((tr - 1) / 2, -1.0, 1.0))


_LEVEL_OF_JOINT = {j: k for levels in _JOINTS.values() for k, js in enumerate(levels) for j in js}


def _markers_world(model, placements: list[MarkerPlacement], qpos: np.ndarray):
    """Marker positions (T, M, 3) in MyoHand's world, and the true anchors (T, njnt, 3).

    One mj_kinematics pass with the true angles, then one per joint level with that level's
    joints blended toward the rest posture (their proximal bones do not depend on them).
    """
    q0 = rest_qpos(model)
    xpos, xmat, xanchor, _ = _poses(model, qpos)
    _, rest_mat, _, _ = (a[0] for a in _poses(model, q0))
    out = np.empty((qpos.shape[0], len(placements), 3))
    levels: dict[int, list[int]] = {}
    for i, p in enumerate(placements):
        if p.joints:
            levels.setdefault(_LEVEL_OF_JOINT[p.joints[0]], []).append(i)
        else:
            b = _body_id(model, p.body)
            out[:, i] = xpos[:, b] + np.einsum("tij,j->ti", xmat[:, b], p.offset_in_body_m)
    for _, idx in sorted(levels.items()):
        qb = qpos.copy()
        for i in idx:
            p = placements[i]
            for j in p.joints:
                a = model.jnt_qposadr[_joint_id(model, j)]
                qb[:, a] = q0[a] + p.blend_weight * (qpos[:, a] - q0[a])
        bpos, bmat, _, _ = _poses(model, qb)
        for i in idx:
            p = placements[i]
            b, parent = _body_id(model, p.body), _body_id(model, p.parent)
            rel = np.einsum("tji,tjk->tik", xmat[:, parent], xmat[:, b])
            rest_rel = rest_mat[parent].T @ rest_mat[b]
            bend = _rotation_angle(np.einsum("tij,kj->tik", rel, rest_rel))
            offset = (
                p.offset_in_body_m
                + (p.excursion_m_per_rad * bend)[:, None] * p.slide_in_body
                - (p.compression * p.depth_m * bend)[:, None] * p.lift_in_body
            )
            out[:, i] = bpos[:, b] + np.einsum("tij,tj->ti", bmat[:, b], offset)
    return out, xanchor


# ------------------------------------------------------------------ the truth in our model's form
def _rpy(r: np.ndarray) -> tuple[float, float, float]:
    """URDF roll, pitch, yaw of a rotation matrix (R = Rz(yaw) Ry(pitch) Rx(roll))."""
    pitch = math.asin(float(np.clip(-r[2, 0], -1.0, 1.0)))
    return (math.atan2(r[2, 1], r[2, 2]), pitch, math.atan2(r[1, 0], r[0, 0]))


def _rest_markers(model, placements: list[MarkerPlacement], q: np.ndarray) -> np.ndarray:
    xpos, xmat, _, _ = (a[0] for a in _poses(model, q))
    return np.stack(
        [
            xpos[_body_id(model, p.body)] + xmat[_body_id(model, p.body)] @ p.offset_in_body_m
            for p in placements
        ]
    )


def true_parameters(
    model, subject: MyoHandSubject, placements: list[MarkerPlacement]
) -> HandParameters:
    """The subject's hand in our model's form (right-hand coordinates; mirrored for a left).

    Per digit: the base joint at the MCP flexion anchor (thumb: CMC flexion anchor), the
    lengths between consecutive flexion anchors and from the DIP (IP) anchor to the fingertip
    marker, the marker depths (marker to anchor at rest). The thumb's rest orientation is
    that of its metacarpal at MyoHand's zero posture: x from the CMC to the MP anchor, y
    MyoHand's MP flexion axis (signed so that flexion is positive) made orthogonal to x.
    """
    q0 = rest_qpos(model)
    _, _, anchors, _ = (a[0] for a in _poses(model, q0))
    origin, palm = _palm_frame(model, anchors)
    markers = (_rest_markers(model, placements, q0) - origin) @ palm
    by_label = {p.label: i for i, p in enumerate(placements)}
    _, _, zero_anchor, zero_axis = (a[0] for a in _poses(model, np.zeros(model.nq)))
    z_origin, z_palm = _palm_frame(model, zero_anchor)
    digits = {}
    for d in anth.DIGITS:
        labels = anth.digit_markers(d)
        pts = [(anchors[_joint_id(model, _JOINTS[d][k][0])] - origin) @ palm for k in range(3)]
        pts.append(markers[by_label[labels[3]]])
        lengths = tuple(float(np.linalg.norm(pts[k + 1] - pts[k])) for k in range(3))
        depths = tuple(placements[by_label[labels[k]]].depth_m for k in range(3))
        rest = (0.0, 0.0, 0.0)
        if d == "thumb":
            a = [
                (zero_anchor[_joint_id(model, _JOINTS[d][k][0])] - z_origin) @ z_palm
                for k in (0, 1)
            ]
            x = _unit(a[1] - a[0])
            y = _FLEXION_SIGN[d] * zero_axis[_joint_id(model, _JOINTS[d][1][0])] @ z_palm
            y = _unit(y - (y @ x) * x)
            rest = _rpy(np.stack([x, y, np.cross(x, y)], axis=1))
        digits[d] = DigitParameters(tuple(pts[0]), lengths, depths, rest, name=d)
    mcp_span = abs(digits["index"].base_in_palm_m[1] - digits["little"].base_in_palm_m[1])
    truth = HandParameters(
        subject=subject.subject,
        side="right",
        hand_length_m=subject.hand_length_m,
        hand_breadth_m=mcp_span / _MCP_SPAN_PER_BREADTH,
        wrist_depth_m=placements[by_label[anth.WRIST_MARKER]].depth_m,
        source="synth:myohand",
        **digits,
    )
    return truth if subject.side == "right" else truth.mirrored()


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
    for d in anth.DIGITS:
        p = by_label[anth.digit_markers(d)[3]]
        b = _body_id(model, p.body)
        w = xpos[:, b] + np.einsum("tij,j->ti", xmat[:, b], p.offset_in_body_m)
        out.append(np.einsum("tji,tj->ti", palm, w - origin))
    return np.stack(out, axis=1)


def _synergy_qpos(hand: _Hand, s: np.ndarray) -> np.ndarray:
    """Every digit at synergy scale ``s`` (N,) from the rest posture, (N, nq)."""
    names = [j for d in anth.DIGITS for j in _digit_joint_names(d)]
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
    k = anth.DIGITS.index(digit)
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
    for k, d in enumerate(anth.DIGITS):
        for level in range(3):
            a = xanchor[:, _joint_id(model, _JOINTS[d][level][0])]
            centres[:, k, level] = np.einsum("tji,tj->ti", palm, a - origin)
        centres[:, k, 3] = markers[:, labels.index(anth.digit_markers(d)[3])]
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
    for k, d in enumerate(anth.DIGITS):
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
    return dataclasses.replace(sim, ball_centre_in_palm_m=ball, grip_frames=np.nonzero(grip)[0])


def _calibration(
    hand: _Hand,
    rng: np.random.Generator,
    rate_hz: float,
    seconds_per_joint: float,
    skin: SkinArtefacts,
) -> MyoHandTrial:
    n_seg = round(seconds_per_joint * rate_hz)
    n = 3 * n_seg + round(0.3 * rate_hz)
    t = np.arange(n) / rate_hz
    q_by_name: dict[str, np.ndarray] = {}
    for d in anth.DIGITS:
        for level, joints in enumerate(_JOINTS[d]):
            phase = (t - level * seconds_per_joint - rng.uniform(0.0, 0.1)) / seconds_per_joint
            bump = np.where((phase > 0) & (phase < 1), np.sin(np.pi * np.clip(phase, 0, 1)) ** 2, 0)
            moving = joints if (d == "thumb" or level > 0) else joints[:1]  # MCP: flexion only
            for j in joints:
                gain = 0.85 * _SYNERGY_Q[j] if j in moving else 0.0
                q_by_name[j] = _REST_Q[j] + gain * bump
    return _simulate(hand, q_by_name, rng, rate_hz, skin)


def simulate_grasp(
    subject: MyoHandSubject,
    rng: np.random.Generator,
    spec: GraspSpec | None = None,
    skin: SkinArtefacts | None = None,
) -> MyoHandTrial:
    """One ball-grasp trial of a MyoHand subject (as :func:`handmodel.simulate.synth.simulate_grasp`).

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
) -> MyoHandTrial:
    """A calibration trial: each joint level flexes and extends alone, as in our simulator
    (MCP flexion of every finger and the thumb's CMC, then PIP and MP, then DIP and IP)."""
    skin = skin or SkinArtefacts()
    return _calibration(_Hand.build(subject, skin), rng, rate_hz, seconds_per_joint, skin)


def simulate_study(
    n_subjects: int = 5,
    seed: int = 0,
    side: str = "right",
    spec: GraspSpec | None = None,
    skin: SkinArtefacts | None = None,
    calibration: bool = True,
) -> list[tuple[MyoHandTrial, MyoHandTrial | None]]:
    """Per MyoHand subject a ball grasp and (optionally) a calibration trial with the same skin.

    The arguments are those of :func:`handmodel.simulate.synth.simulate_study`; subject ids S01, S02,
    ... One seed gives the same subjects and motions whatever the artefacts.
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
            cal = _calibration(hand, np.random.default_rng(cal_seed), spec.rate_hz, 1.2, skin)
        out.append((grasp, cal))
    return out


# ------------------------------------------------------------------ the oracle in our model's form
def _frame(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Columns x, y (made orthogonal to x), z = x cross y."""
    x = _unit(x)
    y = _unit(y - (y @ x) * x)
    return np.stack([x, y, np.cross(x, y)], axis=1)


@dataclass(frozen=True)
class _Oracle:
    """The oracle of one subject (right hand) and how its joints map to MyoHand's."""

    hand: HandParameters
    # per our joint name: (MyoHand joint, sign), our angle = sign * (MyoHand's - rest); our
    # joints that MyoHand lacks (the thumb's CMC axial rotation and MCP abduction) are absent
    joints: dict


def _ours_of_myohand(d: str) -> dict[str, str]:
    """Our joint name -> MyoHand's, for the joints MyoHand has."""
    names = anth.DIGIT_JOINTS[d]
    (base, mid, dist) = _JOINTS[d]
    if d == "thumb":  # cmc_flex, cmc_abd, (cmc_rot), mcp_flex, (mcp_abd), ip_flex
        return {names[0]: base[0], names[1]: base[1], names[3]: mid[0], names[5]: dist[0]}
    return {names[0]: base[1], names[1]: base[0], names[2]: mid[0], names[3]: dist[0]}


def _build_oracle(model, placements: list[MarkerPlacement], truth: HandParameters) -> _Oracle:
    """:func:`oracle_parameters` for a scaled right-hand MyoHand and its placement."""
    from ..hand import markermodel as mm
    from ..hand.kinematics import digit_fk, joint_segments, standard_axes

    q0 = rest_qpos(model)
    _, _, anchors, axes = (a[0] for a in _poses(model, q0))
    origin, palm = _palm_frame(model, anchors)
    markers = (_rest_markers(model, placements, q0) - origin) @ palm
    by_label = {p.label: i for i, p in enumerate(placements)}
    out = [mm.MarkerPlacement(anth.WRIST_MARKER, "segment", "palm",
                              tuple(markers[by_label[anth.WRIST_MARKER]]))]  # fmt: skip
    digits, joints = {}, {}
    for d in anth.DIGITS:
        labels = anth.digit_markers(d)
        names = anth.DIGIT_JOINTS[d]
        A = [(anchors[_joint_id(model, _JOINTS[d][k][0])] - origin) @ palm for k in range(3)]
        A.append(markers[by_label[labels[3]]])  # the fingertip marker ends the distal link
        # each segment's frame at MyoHand's rest (our q = 0): x to the next centre, y its
        # flexion axis made square to x (signed: flexion toward the palm is positive)
        flex = [_FLEXION_SIGN[d] * axes[_joint_id(model, _JOINTS[d][k][0])] @ palm
                for k in range(3)]  # fmt: skip
        F = [_frame(A[k + 1] - A[k], flex[k]) for k in range(3)]
        lengths = tuple(float(np.linalg.norm(A[k + 1] - A[k])) for k in range(3))
        segments = list(joint_segments(d))
        standard = standard_axes(d)
        mine = _ours_of_myohand(d)
        own_axes, rpys, signs = [], [], {}
        for i, name in enumerate(names):
            k = segments[i]
            # the first joint of a segment turns its frame from the one before it
            first = k > 0 and segments.index(k) == i
            rpys.append(_rpy(F[k - 1].T @ F[k]) if first else (0.0, 0.0, 0.0))
            if name in mine:
                w = axes[_joint_id(model, mine[name])] @ palm
                local = F[k].T @ w
                # the sign that makes our convention hold: flexion toward the palm, and
                # otherwise the standard axis's direction
                sign = (
                    _FLEXION_SIGN[d]
                    if "flex" in name
                    else float(np.sign(local @ np.array(standard[i])) or 1.0)
                )
                own_axes.append(tuple(sign * local))
                signs[name] = (mine[name], sign)
            else:  # a joint MyoHand lacks: the standard axis, truly at zero
                own_axes.append(standard[i])
        p = DigitParameters(
            tuple(A[0]), lengths,
            tuple(placements[by_label[labels[k]]].depth_m for k in range(3)),
            _rpy(F[0]), name=d, joint_axes=tuple(own_axes), joint_rpy_rad=tuple(rpys),
            mcp_flexion_first=d != "thumb",
        )  # fmt: skip
        c, fr = digit_fk(d, p, np.zeros(len(names)))
        for k in range(3):  # our zero is MyoHand's rest: blend weights act from there
            w = placements[by_label[labels[k]]].blend_weight
            offset = fr[k].T @ (markers[by_label[labels[k]]] - c[k])
            out.append(mm.MarkerPlacement(labels[k], "blend", mm.SEGMENT_LINKS[d][k],
                                          tuple(offset), w))  # fmt: skip
        out.append(mm.MarkerPlacement(labels[3], "segment", mm.SEGMENT_LINKS[d][2],
                                      tuple(fr[2].T @ (A[3] - c[2]))))  # fmt: skip
        digits[d], joints[d] = p, signs
    hand = HandParameters(
        subject=truth.subject,
        side="right",
        hand_length_m=truth.hand_length_m,
        hand_breadth_m=truth.hand_breadth_m,
        wrist_depth_m=truth.wrist_depth_m,
        source="synth:myohand:oracle",
        markers=mm.MarkerModel(tuple(out)),
        **digits,
    )
    return _Oracle(hand, joints)


def _oracle_of(sim: MyoHandTrial) -> tuple[object, _Oracle]:
    if sim.subject_info is None or not sim.placements:
        raise HandModelError("the MyoHand oracle needs a MyoHand trial with its subject")
    model = subject_model(dataclasses.replace(sim.subject_info, side="right"))
    truth = sim.truth if sim.truth.side == "right" else sim.truth.mirrored()
    return model, _build_oracle(model, list(sim.placements), truth)


def oracle_parameters(sim: MyoHandTrial) -> HandParameters:
    """The true hand of a MyoHand trial in our model's form, markers included (the oracle).

    Built from MyoHand alone (the subject's scaled model, its joint anchors and axes at the
    rest posture, the recorded marker placement), nothing from the fitter. Per digit: the
    joint centres at MyoHand's anchors (MCP or thumb CMC, PIP or MP, DIP or IP), the distal
    link ending at the fingertip marker; each segment's frame at our q = 0 is its bone at
    MyoHand's rest posture (x to the next centre, y its flexion axis made square to x), so
    our zero is MyoHand's rest; every joint MyoHand has turns about MyoHand's own axis
    (``DigitParameters.joint_axes``, with the fixed rotations between the segments' frames,
    ``joint_rpy_rad``), a finger's MCP flexing before it abducts as in MyoHand
    (``mcp_flexion_first``); our joints MyoHand lacks (the thumb's CMC axial rotation and
    MCP abduction) keep their standard axes and are truly at zero. Markers: WRIST rigid on
    the palm and each fingertip marker rigid on its distal segment, at their true rest
    positions; each joint marker a ``"blend"`` marker (:mod:`handmodel.hand.markermodel`) with
    its recorded blend weight, at its true position at the rest posture. Skin sliding and
    compression (artefact trials) are not in the oracle's marker model.
    """
    hand = _oracle_of(sim)[1].hand
    return hand if sim.subject_info.side == "right" else hand.mirrored()


def true_joint_angles(sim: MyoHandTrial, joint_names=anth.JOINT_NAMES) -> np.ndarray:
    """MyoHand's true motion of a trial in the oracle's joints (T, len(joint_names)), radians.

    Each of our joints that MyoHand has is MyoHand's angle from its rest posture, signed by
    our convention; the others (the thumb's CMC axial rotation and MCP abduction, the
    wrist, which the trials keep still) are zero.
    """
    model, oracle = _oracle_of(sim)
    q0 = rest_qpos(model)
    n = sim.q.shape[0]
    out = {name: np.zeros(n) for name in joint_names}
    for d in anth.DIGITS:
        for name, (theirs, sign) in oracle.joints[d].items():
            if name in out:
                a = model.jnt_qposadr[_joint_id(model, theirs)]
                out[name] = sign * (sim.q[:, a] - q0[a])
    return np.stack([out[name] for name in joint_names], axis=1)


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
    known = {j for d in anth.DIGITS for j in _digit_joint_names(d)}
    unknown = sorted(set(q_by_name) - known)
    if unknown:
        raise HandModelError(f"MyoHand has no digit joint {unknown[0]!r}")
    return _simulate(_Hand.build(subject, skin), q_by_name, rng, rate_hz, skin)
