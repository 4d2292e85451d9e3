"""A MyoHand subject's true hand in our model's form: the
:class:`~handmodel.hand.parameters.HandParameters` in the palm frame of docs/method.md, with
the true marker placement."""

from __future__ import annotations

import math

import numpy as np

from ...hand.digit import DigitParameters
from ...hand.parameters import HandParameters
from ...names import DIGITS, WRIST_MARKER, digit_markers
from .model import _FLEXION_SIGN, _JOINTS, _MCP_SPAN_PER_BREADTH, _body_id, _joint_id, _unit
from .placement import MarkerPlacement, _palm_frame, _poses, rest_qpos
from .subject import MyoHandSubject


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
    for d in DIGITS:
        labels = digit_markers(d)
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
        wrist_depth_m=placements[by_label[WRIST_MARKER]].depth_m,
        source="synth:myohand",
        **digits,
    )
    return truth if subject.side == "right" else truth.mirrored()
