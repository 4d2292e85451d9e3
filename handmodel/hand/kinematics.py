"""Vectorized forward kinematics of one digit in the palm frame (numpy, many frames at once).

This mirrors the URDF chain of :mod:`handmodel.hand.template` exactly; the tests check it against
Pinocchio. Pinocchio has no batched FK, and the simulator, the posture solver and the fit
need thousands of frames at once.

A digit's chain (:func:`digit_chain`) is its joints in the order they turn, proximal first:
each with its axis in its own frame and a fixed rotation before it (a URDF joint's
``<origin rpy>`` and ``<axis>``). The standard chain has the axes of the paper's D-H model
(a finger: MCP abduction about z, then MCP flexion, PIP and DIP about y; the thumb: CMC
flexion, abduction and axial rotation, MCP flexion and abduction, IP) and no fixed rotations;
a hand may carry its own axes, fixed rotations and a finger MCP that flexes before it abducts
(:class:`~handmodel.hand.parameters.DigitParameters`), as an anatomical model such as MyoHand has.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .digit import DigitParameters


def rot_x(a: np.ndarray) -> np.ndarray:
    """Rotation matrices about x for an array of angles (..., 3, 3)."""
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(a), np.zeros_like(a)
    return np.stack([o, z, z, z, c, -s, z, s, c], axis=-1).reshape(*np.shape(a), 3, 3)


def rot_y(a: np.ndarray) -> np.ndarray:
    """Rotation matrices about y."""
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(a), np.zeros_like(a)
    return np.stack([c, z, s, z, o, z, -s, z, c], axis=-1).reshape(*np.shape(a), 3, 3)


def rot_z(a: np.ndarray) -> np.ndarray:
    """Rotation matrices about z."""
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(a), np.zeros_like(a)
    return np.stack([c, -s, z, s, c, z, z, z, o], axis=-1).reshape(*np.shape(a), 3, 3)


def rot_axis(axis, a: np.ndarray) -> np.ndarray:
    """Rotation matrices about a unit axis (3,) for an array of angles (..., 3, 3)."""
    u = np.asarray(axis, dtype=float)
    a = np.asarray(a, dtype=float)
    K = np.array([[0.0, -u[2], u[1]], [u[2], 0.0, -u[0]], [-u[1], u[0], 0.0]])
    s, c1 = np.sin(a)[..., None, None], (1.0 - np.cos(a))[..., None, None]
    return np.eye(3) + s * K + c1 * (K @ K)


def rpy_matrix(rpy) -> np.ndarray:
    """URDF roll-pitch-yaw to a rotation matrix: Rz(yaw) Ry(pitch) Rx(roll)."""
    r, p, y = (np.asarray(v, dtype=float) for v in rpy)
    return rot_z(y) @ rot_y(p) @ rot_x(r)


_ROT = {"x": rot_x, "y": rot_y, "z": rot_z}
_UNIT = {"x": (1.0, 0.0, 0.0), "y": (0.0, 1.0, 0.0), "z": (0.0, 0.0, 1.0)}

# Per digit kind, in the order of DIGIT_JOINTS: (axis, mirrored, segment index the joint
# starts). "mirrored" axes (x, z) flip sign for a left hand, as in the template.
_FINGER_CHAIN = (("z", True, 0), ("y", False, 0), ("y", False, 1), ("y", False, 2))
_THUMB_CHAIN = (
    ("y", False, 0),
    ("z", True, 0),
    ("x", True, 0),
    ("y", False, 1),
    ("z", True, 1),
    ("y", False, 2),
)


def chain_spec(digit: str):
    """The standard joints of a digit in the order of ``DIGIT_JOINTS`` (module constants)."""
    return _THUMB_CHAIN if digit == "thumb" else _FINGER_CHAIN


def joint_segments(digit: str) -> np.ndarray:
    """Per joint (``DIGIT_JOINTS`` order) the segment at whose proximal end it sits (n,)."""
    return np.array([st for _, _, st in chain_spec(digit)], dtype=int)


def standard_axes(digit: str, side_sign: int = 1) -> tuple[tuple[float, float, float], ...]:
    """The standard joint axes of a digit (``DIGIT_JOINTS`` order) in the hand's own
    coordinates: y, or z and x signed by the side."""
    out = []
    for axis, mirrored, _ in chain_spec(digit):
        sign = side_sign if mirrored else 1
        out.append(tuple(sign * v + 0.0 for v in _UNIT[axis]))  # no -0.0
    return tuple(out)


@dataclass(frozen=True)
class ChainJoint:
    """One joint of a digit's chain.

    Attributes:
        index: its place in ``DIGIT_JOINTS[digit]`` (and in a digit's angle vector q).
        axis: unit axis in the joint's frame (the hand's own coordinates).
        origin: the fixed rotation (3, 3) before the joint turns, or None for none.
        segment: the segment (0-2) at whose proximal end it sits.
        name: the standard axis ("x", "y", "z") and sign when the axis is one (fast path).
    """

    index: int
    axis: tuple[float, float, float]
    origin: np.ndarray | None
    segment: int
    name: tuple[str, float] | None


def digit_chain(digit: str, p: DigitParameters, side_sign: int = 1) -> tuple[ChainJoint, ...]:
    """The digit's joints in the order they turn, proximal first (see the module doc)."""
    spec = chain_spec(digit)
    axes = p.joint_axes if p.joint_axes is not None else standard_axes(digit, side_sign)
    rpys = p.joint_rpy_rad
    order = list(range(len(spec)))
    if p.mcp_flexion_first:
        order[0], order[1] = 1, 0
    out = []
    for i in order:
        a = tuple(float(v) for v in axes[i])
        name = None
        for k, u in _UNIT.items():
            for sign in (1.0, -1.0):
                if a == tuple(sign * v for v in u):
                    name = (k, sign)
        origin = None
        if rpys is not None and any(rpys[i]):
            origin = rpy_matrix(rpys[i])
        out.append(ChainJoint(i, a, origin, spec[i][2], name))
    return tuple(out)


def chain_positions(digit: str, p: DigitParameters) -> np.ndarray:
    """Per joint (``DIGIT_JOINTS`` order) its place in the chain, 0 the most proximal (n,)."""
    chain = digit_chain(digit, p)
    pos = np.empty(len(chain), dtype=int)
    for k, joint in enumerate(chain):
        pos[joint.index] = k
    return pos


def _turn(joint: ChainJoint, angle: np.ndarray) -> np.ndarray:
    if joint.name is not None:
        k, sign = joint.name
        return _ROT[k](sign * angle)
    return rot_axis(joint.axis, angle)


def digit_fk_axes(
    digit: str, p: DigitParameters, q: np.ndarray, side_sign: int = 1
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`digit_fk` plus every joint's axis in the palm frame (..., n, 3), in
    ``DIGIT_JOINTS`` order; the last centre is the distal segment's end at its length
    along x (the fingertip marker only when it sits on that axis)."""
    q = np.asarray(q, dtype=float)
    chain = digit_chain(digit, p, side_sign)
    if q.shape[-1] != len(chain):
        raise ValueError(f"{digit} needs {len(chain)} joint angles, got {q.shape[-1]}")
    batch = q.shape[:-1]
    R = np.broadcast_to(rpy_matrix(p.rest_rpy_rad), (*batch, 3, 3))
    pos = np.broadcast_to(np.asarray(p.base_in_palm_m, dtype=float), (*batch, 3))
    centres, frames = [pos], []
    axes = [None] * len(chain)
    seg = 0
    for joint in chain:
        if joint.segment != seg:  # close the current segment: move along its x axis
            frames.append(R)
            pos = pos + R[..., :, 0] * p.lengths_m[seg]
            centres.append(pos)
            seg = joint.segment
        if joint.origin is not None:
            R = R @ joint.origin
        axes[joint.index] = R @ np.asarray(joint.axis)
        R = R @ _turn(joint, q[..., joint.index])
    frames.append(R)
    centres.append(pos + R[..., :, 0] * p.lengths_m[seg])
    return np.stack(centres, axis=-2), np.stack(frames, axis=-3), np.stack(axes, axis=-2)


def digit_fk(
    digit: str, p: DigitParameters, q: np.ndarray, side_sign: int = 1
) -> tuple[np.ndarray, np.ndarray]:
    """Joint centres and segment frames of one digit in the palm frame.

    Args:
        digit: digit name (the thumb has 6 joints, fingers 4).
        p: the digit's parameters (palm-frame coordinates of its own side).
        q: joint angles (..., n_joints) in the order of ``DIGIT_JOINTS[digit]``.
        side_sign: +1 right hand, -1 left hand.

    Returns:
        centres (..., 4, 3): base joint (MCP/CMC), second and third joint, fingertip marker;
        frames (..., 3, 3, 3): rotation of each segment frame (x along the segment; in the
        standard chain y the flexion axis, z dorsal) in the palm frame.
    """
    centres, frames, _ = digit_fk_axes(digit, p, q, side_sign)
    tip = centres[..., 2, :] + frames[..., 2, :, :] @ np.asarray(p.tip_in_distal_m, dtype=float)
    return np.concatenate([centres[..., :3, :], tip[..., None, :]], axis=-2), frames


def body_fixed_xyz(R: np.ndarray) -> np.ndarray:
    """Body-fixed X-Y-Z angles (..., 3) of rotations R = Rx(a) Ry(b) Rz(c) (..., 3, 3).

    OpenSim's orientation of an offset frame and its free joint's rotations use this order.
    """
    R = np.asarray(R, dtype=float)
    b = np.arcsin(np.clip(R[..., 0, 2], -1.0, 1.0))
    a = np.arctan2(-R[..., 1, 2], R[..., 2, 2])
    c = np.arctan2(-R[..., 0, 1], R[..., 0, 0])
    return np.stack([a, b, c], axis=-1)


def palm_coordinates(palm_rotation: np.ndarray, palm_origin_m: np.ndarray) -> np.ndarray:
    """The palm pose in the lab (T, 6) as :data:`handmodel.names.PALM_COORDINATES` (radians,
    metres), frame by frame, the angles unwrapped over time (no jump of 2 pi between frames).

    Args:
        palm_rotation: (T, 3, 3) the palm frame's axes in the lab.
        palm_origin_m: (T, 3) the palm origin (wrist centre) in the lab.
    """
    angles = np.unwrap(body_fixed_xyz(palm_rotation), axis=0)
    return np.column_stack([angles, np.asarray(palm_origin_m, dtype=float)])
