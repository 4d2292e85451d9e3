"""Shaft markers on MyoHand (the ``shaft`` marker set): one marker on the dorsal skin over the
shaft of every metacarpal and phalanx, placed on MyoHand's own bone meshes like its joint
markers.

A bone's marker starts on the most dorsal vertex of that bone's mesh within a window along its
long axis (:data:`handmodel.simulate.shaft.FRACTION_RANGE` of the span of its vertices; the
distal phalanx :data:`~handmodel.simulate.shaft.DISTAL_FRACTION_RANGE`, proximal of the nail),
lifted along the bone's dorsal direction until it is a soft-tissue thickness
(:data:`LIFT_MEAN_M` +- :data:`LIFT_SD_M`) away from every bone vertex, and is rigid on that
bone but for the skin's slide along it (``SkinArtefacts.shaft_sliding_m_per_rad`` per radian
of the rotation from rest of the joint next to it: the bone's distal joint, the DIP (IP) for
the distal phalanx). It imports nothing of the fitter's geometry.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...names import DIGITS, SHAFT_CHAIN_POSITION, shaft_markers
from ..shaft import DISTAL_FRACTION_RANGE, FRACTION_RANGE, with_shaft_markers
from ..synth import SkinArtefacts
from .model import (
    _CHAINS,
    _FLEXION_SIGN,
    _JOINTS,
    _WRIST_JOINT,
    _body_id,
    _joint_id,
    _unit,
    body_vertices,
)
from .placement import _lift, _palm_frame, _poses, _rotation_angle, rest_qpos
from .subject import subject_model

LIFT_MEAN_M, LIFT_SD_M = 0.0040, 0.0005
"""Skin and tissue over a bone's dorsal shaft plus the marker radius (5 mm markers): thinner
than over a joint (MyoHand's joint markers: 4-5.5 mm)."""


@dataclass(frozen=True)
class ShaftMarker:
    """One shaft marker on a MyoHand subject: rigid on ``body`` at ``offset_in_body_m`` (rest),
    sliding along ``slide_in_body`` by ``sliding_m_per_rad`` per radian of the rotation of
    ``child`` relative to ``parent`` from rest."""

    label: str
    body: str
    offset_in_body_m: np.ndarray
    slide_in_body: np.ndarray
    parent: str
    child: str
    sliding_m_per_rad: float


def place_shaft_markers(model, rng: np.random.Generator, skin: SkinArtefacts) -> list[ShaftMarker]:
    """The subject's shaft markers on its scaled MyoHand (``model``), drawn from ``rng``."""
    q0 = rest_qpos(model)
    xpos, xmat, xanchor, xaxis = (a[0] for a in _poses(model, q0))

    def world_verts(body: str) -> np.ndarray:
        b = _body_id(model, body)
        return xpos[b] + body_vertices(model, body) @ xmat[b].T

    all_verts = np.concatenate([world_verts(b) for chain in _CHAINS.values() for b in chain])
    wrist = xanchor[_joint_id(model, _WRIST_JOINT)]
    out = []
    for d in DIGITS:
        chain = _CHAINS[d]
        anchors = [xanchor[_joint_id(model, _JOINTS[d][k][0])] for k in range(3)]
        axes = [_FLEXION_SIGN[d] * xaxis[_joint_id(model, _JOINTS[d][k][0])] for k in range(3)]
        for label, i in zip(shaft_markers(d), SHAFT_CHAIN_POSITION[d]):
            body = chain[i]
            start = wrist if i == 0 else anchors[i - 1]
            verts = world_verts(body)
            end = anchors[i] if i < 3 else None
            along = _unit((end if end is not None else verts.mean(axis=0)) - start)
            if end is None:  # the distal phalanx: toward its farthest vertex
                along = _unit(verts[np.argmax((verts - start) @ along)] - start)
            dorsal = _unit(np.cross(along, axes[max(i - 1, 0)]))
            s = (verts - start) @ along
            lo, hi = DISTAL_FRACTION_RANGE if i == 3 else FRACTION_RANGE
            frac = rng.uniform(lo, hi)
            s0 = s.min() + frac * (s.max() - s.min())
            near = verts[np.abs(s - s0) <= 0.05 * (s.max() - s.min()) + 5e-4]
            top = near[np.argmax(near @ dorsal)]
            lift = max(LIFT_MEAN_M + LIFT_SD_M * rng.standard_normal(), 0.002)
            marker, _ = _lift(top, dorsal, lift, all_verts)
            b = _body_id(model, body)
            parent, child = (chain[2], chain[3]) if i == 3 else (chain[i], chain[i + 1])
            sign = -1.0 if i == 3 else 1.0  # the skin slides toward the adjacent joint
            k = skin.shaft_sliding_m_per_rad
            k += skin.shaft_sliding_sd_m_per_rad * rng.standard_normal()
            offset, slide = xmat[b].T @ (marker - xpos[b]), sign * (xmat[b].T @ along)
            out.append(ShaftMarker(label, body, offset, slide, parent, child, float(k)))
    return out


def shaft_world(model, markers: list[ShaftMarker], qpos: np.ndarray) -> np.ndarray:
    """Shaft marker positions (T, M, 3) in MyoHand's world at configurations ``qpos``."""
    xpos, xmat, _, _ = _poses(model, qpos)
    _, rest_mat, _, _ = (a[0] for a in _poses(model, rest_qpos(model)))
    out = np.empty((qpos.shape[0], len(markers), 3))
    for m, sm in enumerate(markers):
        b, p, c = (_body_id(model, n) for n in (sm.body, sm.parent, sm.child))
        rel = np.einsum("tji,tjk->tik", xmat[:, p], xmat[:, c])
        bend = _rotation_angle(np.einsum("tij,kj->tik", rel, rest_mat[p].T @ rest_mat[c]))
        offset = sm.offset_in_body_m + (sm.sliding_m_per_rad * bend)[:, None] * sm.slide_in_body
        out[:, m] = xpos[:, b] + np.einsum("tij,tj->ti", xmat[:, b], offset)
    return out


_MIRROR = np.diag([1.0, -1.0, 1.0])


def markers_in_palm(sim, markers: list[ShaftMarker], model=None) -> np.ndarray:
    """Markers rigid on MyoHand's bones (T, M, 3) over a trial's configurations, in its palm
    frame, a left hand mirrored into right-hand coordinates (what
    :func:`handmodel.simulate.shaft.with_shaft_markers` takes)."""
    model = model if model is not None else subject_model(sim.subject_info)
    world = shaft_world(model, markers, sim.q)
    _, _, xanchor, _ = _poses(model, sim.q)
    origin, palm = _palm_frame(model, xanchor)
    in_palm = np.einsum("tji,tmj->tmi", palm, world - origin[:, None, :])
    return in_palm @ _MIRROR if sim.subject_info.side == "left" else in_palm


def add_shaft_markers(sim, markers: list[ShaftMarker], rng: np.random.Generator,
                      skin: SkinArtefacts, model=None):  # fmt: skip
    """A MyoHand trial with the subject's shaft markers, in the lab like its other markers
    (:func:`handmodel.simulate.shaft.with_shaft_markers`)."""
    return with_shaft_markers(sim, markers_in_palm(sim, markers, model), rng, skin)


__all__ = [
    "ShaftMarker",
    "add_shaft_markers",
    "markers_in_palm",
    "place_shaft_markers",
    "shaft_world",
]
