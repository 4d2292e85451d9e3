"""Vectorized forward kinematics of one digit in the palm frame (numpy, many frames at once).

This mirrors the URDF chain of :mod:`handmodel.template` exactly; the tests check it against
Pinocchio. Pinocchio has no batched FK, and the simulator, the posture solver and the fit
need thousands of frames at once.
"""

from __future__ import annotations

import numpy as np

from .parameters import DigitParameters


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


def rpy_matrix(rpy) -> np.ndarray:
    """URDF roll-pitch-yaw to a rotation matrix: Rz(yaw) Ry(pitch) Rx(roll)."""
    r, p, y = (np.asarray(v, dtype=float) for v in rpy)
    return rot_z(y) @ rot_y(p) @ rot_x(r)


_ROT = {"x": rot_x, "y": rot_y, "z": rot_z}

# Per digit kind: the joint sequence as (axis, mirrored, segment index the joint starts).
# "mirrored" axes (x, z) flip sign for a left hand, as in the template.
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
    """The joint sequence of a digit (see the module constants)."""
    return _THUMB_CHAIN if digit == "thumb" else _FINGER_CHAIN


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
        frames (..., 3, 3, 3): rotation of each segment frame (x along the segment, y the
        flexion axis, z dorsal) in the palm frame.
    """
    q = np.asarray(q, dtype=float)
    spec = chain_spec(digit)
    if q.shape[-1] != len(spec):
        raise ValueError(f"{digit} needs {len(spec)} joint angles, got {q.shape[-1]}")
    batch = q.shape[:-1]
    r, pitch, yaw = p.rest_rpy_rad  # already mirrored for the hand's side
    R = np.broadcast_to(rpy_matrix((r, pitch, yaw)), (*batch, 3, 3))
    pos = np.broadcast_to(np.asarray(p.base_in_palm_m, dtype=float), (*batch, 3))
    centres = [pos]
    frames = []
    seg = 0
    for j, (axis, mirrored, start) in enumerate(spec):
        if start != seg:  # close the current segment: move along its x axis
            frames.append(R)
            pos = pos + R[..., :, 0] * p.lengths_m[seg]
            centres.append(pos)
            seg = start
        angle = q[..., j] * (side_sign if mirrored else 1)
        R = R @ _ROT[axis](angle)
    frames.append(R)
    centres.append(pos + R @ np.asarray(p.tip_in_distal_m, dtype=float))
    return np.stack(centres, axis=-2), np.stack(frames, axis=-3)
