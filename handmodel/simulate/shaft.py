"""Shaft markers on our simulator: one marker on the dorsal shaft of every metacarpal and
phalanx (the ``shaft`` marker set, docs/method.md "The shaft protocol").

A shaft marker is rigid on its bone but for the skin's small slide along it: it sits a
fraction of the bone's length from its proximal joint (0.4-0.6; on the distal phalanx 0.2-0.35,
proximal of the nail), 0.7-0.9 of the marker depth of the bone's distal joint (the DIP for the
distal phalanx) dorsal of the bone's axis, and slides along the bone by
``SkinArtefacts.shaft_sliding_m_per_rad`` per radian of flexion of the joint next to it (toward
the bone's distal joint; on the distal phalanx toward the DIP) beyond the placement posture.
A finger's metacarpal marker is rigid with the palm. The trial's paper markers are those of
:mod:`handmodel.simulate.synth` unchanged (the shaft markers draw from their own generator).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from ..hand.kinematics import digit_fk
from ..hand.parameters import HandParameters
from ..names import DIGIT_JOINTS, DIGITS, SHAFT_CHAIN_POSITION, SHAFT_MARKERS, shaft_markers
from ..trials.markers import MarkerTrial
from ..trials.markerset import MarkerSet
from .synth import _EXTENSION, SimulatedTrial, SkinArtefacts, joint_frames, noise_and_gaps

FRACTION_RANGE = (0.4, 0.6)
"""Where along a metacarpal or a proximal or middle phalanx its shaft marker sits (fraction of
the bone's length from its proximal joint): mid-shaft, placed by eye."""
DISTAL_FRACTION_RANGE = (0.2, 0.35)
"""The same on the distal phalanx, from the DIP (IP) to the nail marker: proximal of the nail."""
HEIGHT_RATIO_RANGE = (0.7, 0.9)
"""Shaft marker height above the bone's axis, as a fraction of the depth of the marker over
the bone's distal joint (DIP for the distal phalanx): the shaft is thinner than the joint."""
GAPPED_SHAFT_MARKERS = 3
"""Shaft markers that carry occlusion gaps (5-25 frames, one or two each) in a trial."""


@dataclass(frozen=True)
class ShaftPlacement:
    """Where one subject's shaft markers sit (our simulator), per digit, in the order of
    :func:`handmodel.names.shaft_markers`.

    Attributes:
        fraction: along the bone from its proximal joint, as a fraction of its length.
        height_m: dorsal of the bone's axis (a finger's metacarpal: of the palm's x-y plane
            through the wrist and MCP centres, along the palm's z).
        sliding_m_per_rad: skin slide along the bone per radian of the adjacent joint's flexion.
    """

    fraction: dict
    height_m: dict
    sliding_m_per_rad: dict


def sample_shaft_placement(
    rng: np.random.Generator, truth: HandParameters, skin: SkinArtefacts
) -> ShaftPlacement:
    """One subject's shaft markers (module doc), drawn from ``rng``."""
    frac, height, slide = {}, {}, {}
    for d in DIGITS:
        pos = np.array(SHAFT_CHAIN_POSITION[d])
        n = pos.size
        f = rng.uniform(*FRACTION_RANGE, n)
        f[pos == 3] = rng.uniform(*DISTAL_FRACTION_RANGE, int(np.sum(pos == 3)))
        depths = np.array(truth.digit(d).marker_depths_m)
        joint = np.minimum(pos, 2)  # the bone's distal joint (the DIP for the distal phalanx)
        h = rng.uniform(*HEIGHT_RATIO_RANGE, n) * depths[joint]
        k = skin.shaft_sliding_m_per_rad + skin.shaft_sliding_sd_m_per_rad * rng.standard_normal(n)
        frac[d], height[d], slide[d] = f, h, k
    return ShaftPlacement(frac, height, slide)


def shaft_in_palm(
    truth: HandParameters, q_digits: dict[str, np.ndarray], placement: ShaftPlacement
) -> np.ndarray:
    """True shaft marker positions (T, 19, 3) in the palm frame, :data:`SHAFT_MARKERS` order."""
    s = truth.mirror_sign
    out = []
    for d in DIGITS:
        p = truth.digit(d)
        centres, frames = digit_fk(d, p, q_digits[d], s)
        _, rest_frames = digit_fk(d, p, np.array(_EXTENSION[d]), s)
        flexion = joint_frames(frames)[2] - joint_frames(rest_frames)[2]  # (T, 3)
        for k, i in enumerate(SHAFT_CHAIN_POSITION[d]):
            f, h, slide = (placement.fraction[d][k], placement.height_m[d][k],
                           placement.sliding_m_per_rad[d][k])  # fmt: skip
            if i == 0:  # a finger's metacarpal: rigid with the palm, from the wrist to the MCP
                base = np.array(p.base_in_palm_m)
                along = np.array([base[0], base[1], 0.0]) / np.linalg.norm(base[:2])
                point = f * base + h * np.array([0.0, 0.0, 1.0])
                out.append(point + (slide * flexion[:, 0])[:, None] * along)
                continue
            seg = i - 1  # the bone runs from chain point i - 1 to i
            x, y = frames[:, seg, :, 0], frames[:, seg, :, 1]
            dorsal = np.cross(x, y)
            length = np.linalg.norm(centres[:, i] - centres[:, seg], axis=-1)[:, None]
            # the skin slides toward the bone's distal joint; on the distal phalanx toward the DIP
            moved = slide * (flexion[:, i] if i < 3 else -flexion[:, 2])
            out.append(centres[:, seg] + (f * length + moved[:, None]) * x + h * dorsal)
    return np.stack(out, axis=1)


def shaft_gaps(markers: np.ndarray, rng: np.random.Generator, skin: SkinArtefacts) -> np.ndarray:
    """Measured shaft markers (T, M, 3): noise and, with ``skin.gaps``, occlusion gaps on
    :data:`GAPPED_SHAFT_MARKERS` of them."""
    return noise_and_gaps(markers, rng, skin, markers.shape[1], GAPPED_SHAFT_MARKERS)


def with_shaft_markers(sim, shaft_in_palm_m: np.ndarray, rng, skin: SkinArtefacts,
                       labels=SHAFT_MARKERS, markerset: str = "shaft"):  # fmt: skip
    """The simulated trial ``sim`` (either simulator) with its shaft markers (T, 19, 3), in its
    palm frame (right-hand coordinates mirrored already), moved into the lab with the trial's
    palm pose, measured (:func:`shaft_gaps`) and appended; its marker set is ``shaft``. Other
    markers rigid on the bones likewise: ``labels`` theirs, ``markerset`` the trial's marker
    set (the ``cluster`` set, :mod:`handmodel.simulate.cluster`)."""
    lab = np.einsum("tij,tmj->tmi", sim.palm_rotation, shaft_in_palm_m)
    lab = lab + sim.palm_origin_m[:, None, :]
    lab = shaft_gaps(lab, rng, skin)
    t = sim.trial
    trial = MarkerTrial(
        np.concatenate([t.positions_m, lab], axis=1), (*t.labels, *labels), t.rate_hz,
        t.side, t.source, t.subject, MarkerSet.from_name(markerset),
    )  # fmt: skip
    return dataclasses.replace(sim, trial=trial)


def add_shaft_markers(
    sim: SimulatedTrial, placement: ShaftPlacement, rng: np.random.Generator, skin: SkinArtefacts
) -> SimulatedTrial:
    """Our simulated trial with the subject's shaft markers (:func:`with_shaft_markers`)."""
    names = list(sim.joint_names)
    q = {d: sim.q[:, [names.index(j) for j in DIGIT_JOINTS[d]]] for d in DIGITS}
    return with_shaft_markers(sim, shaft_in_palm(sim.truth, q, placement), rng, skin)


__all__ = [
    "ShaftPlacement",
    "add_shaft_markers",
    "sample_shaft_placement",
    "shaft_in_palm",
    "shaft_markers",
    "with_shaft_markers",
]
