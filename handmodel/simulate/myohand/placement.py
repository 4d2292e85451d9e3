"""Where the markers sit on a MyoHand subject (over the dorsal bone surface at each joint, lifted
by the soft tissue, skinned by a blend weight) and where they are at a posture."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ...errors import HandModelError
from ...names import DIGITS, WRIST_MARKER, digit_markers
from ..synth import (
    SkinArtefacts,
)
from .model import (
    _CHAINS,
    _FLEXION_SIGN,
    _HAND_BODY,
    _JOINT_WINDOW_M,
    _JOINTS,
    _NAIL_WINDOW,
    _REST_Q,
    _WRIST_JOINT,
    _WRIST_WINDOW_M,
    _body_id,
    _hand_bodies,
    _joint_id,
    _mujoco,
    _unit,
    body_vertices,
)
from .subject import MyoHandSubject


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
            WRIST_MARKER,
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
    for d in DIGITS:
        chain = _CHAINS[d]
        labels = digit_markers(d)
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
