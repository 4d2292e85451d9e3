"""The oracle of a MyoHand trial: MyoHand's true hand in our model's form, its skinned markers
included (:func:`oracle_parameters`), and MyoHand's motion in the oracle's joints
(:func:`true_joint_angles`)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from ...errors import HandModelError
from ...hand.digit import DigitParameters
from ...hand.parameters import HandParameters
from ...names import DIGIT_JOINTS, DIGITS, JOINT_NAMES, WRIST_MARKER, digit_markers
from ..synth import SimulatedTrial
from .model import _FLEXION_SIGN, _JOINTS, _joint_id, _unit
from .placement import MarkerPlacement, _palm_frame, _poses, rest_qpos
from .subject import subject_model
from .truth import _rest_markers, _rpy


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
    names = DIGIT_JOINTS[d]
    (base, mid, dist) = _JOINTS[d]
    if d == "thumb":  # cmc_flex, cmc_abd, (cmc_rot), mcp_flex, (mcp_abd), ip_flex
        return {names[0]: base[0], names[1]: base[1], names[3]: mid[0], names[5]: dist[0]}
    return {names[0]: base[1], names[1]: base[0], names[2]: mid[0], names[3]: dist[0]}


def _build_oracle(model, placements: list[MarkerPlacement], truth: HandParameters) -> _Oracle:
    """:func:`oracle_parameters` for a scaled right-hand MyoHand and its placement."""
    from ...hand import markermodel as mm
    from ...hand.kinematics import digit_fk, joint_segments, standard_axes

    q0 = rest_qpos(model)
    _, _, anchors, axes = (a[0] for a in _poses(model, q0))
    origin, palm = _palm_frame(model, anchors)
    markers = (_rest_markers(model, placements, q0) - origin) @ palm
    by_label = {p.label: i for i, p in enumerate(placements)}
    out = [mm.MarkerPlacement(WRIST_MARKER, "segment", "palm",
                              tuple(markers[by_label[WRIST_MARKER]]))]  # fmt: skip
    digits, joints = {}, {}
    for d in DIGITS:
        labels = digit_markers(d)
        names = DIGIT_JOINTS[d]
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


def _oracle_of(sim: SimulatedTrial) -> tuple[object, _Oracle]:
    if sim.subject_info is None or not sim.placements:
        raise HandModelError("the MyoHand oracle needs a MyoHand trial with its subject")
    model = subject_model(dataclasses.replace(sim.subject_info, side="right"))
    truth = sim.truth if sim.truth.side == "right" else sim.truth.mirrored()
    return model, _build_oracle(model, list(sim.placements), truth)


def oracle_parameters(sim: SimulatedTrial) -> HandParameters:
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


def true_joint_angles(sim: SimulatedTrial, joint_names=JOINT_NAMES) -> np.ndarray:
    """MyoHand's true motion of a trial in the oracle's joints (T, len(joint_names)), radians.

    Each of our joints that MyoHand has is MyoHand's angle from its rest posture, signed by
    our convention; the others (the thumb's CMC axial rotation and MCP abduction, the
    wrist, which the trials keep still) are zero.
    """
    model, oracle = _oracle_of(sim)
    q0 = rest_qpos(model)
    n = sim.q.shape[0]
    out = {name: np.zeros(n) for name in joint_names}
    for d in DIGITS:
        for name, (theirs, sign) in oracle.joints[d].items():
            if name in out:
                a = model.jnt_qposadr[_joint_id(model, theirs)]
                out[name] = sign * (sim.q[:, a] - q0[a])
    return np.stack([out[name] for name in joint_names], axis=1)
