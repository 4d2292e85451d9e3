"""Rigid marker clusters on our simulator: a triad on the dorsal shaft of every phalanx and of
the thumb's metacarpal, and the finger metacarpals' shaft markers for the palm (the
``cluster`` marker set, docs/method.md "The cluster protocol").

Each bone's triad sits around the place of that bone's shaft marker
(:mod:`handmodel.simulate.shaft`: the same fraction along the bone, the same height, the same
skin slide, which moves the whole triad along its bone): two markers :data:`CLUSTER_SPREAD_M`
to either side across the bone and one that far along it (and a third of it higher), as on a
small rigid base stuck to the nail-free dorsum of the phalanx. A finger's metacarpal keeps its
single shaft marker, rigid with the palm but for its skin slide. The trial's paper markers are
those of :mod:`handmodel.simulate.synth` unchanged.
"""

from __future__ import annotations

import numpy as np

from ..hand.kinematics import digit_fk
from ..names import (
    CLUSTER_MARKERS,
    DIGIT_JOINTS,
    DIGITS,
    PALM_CLUSTER_MARKERS,
    SHAFT_CHAIN_POSITION,
)
from .shaft import ShaftPlacement, shaft_in_palm, with_shaft_markers
from .synth import SimulatedTrial, SkinArtefacts

CLUSTER_SPREAD_M = 0.006
"""Distance of a triad's markers from its centre (across the bone to either side, and along
it): a base about 12 mm wide, what fits on the dorsum of a middle phalanx."""


def triad(centre, along, lateral, dorsal, spread: float = CLUSTER_SPREAD_M) -> np.ndarray:
    """A cluster's three markers (..., 3, 3) around ``centre`` (..., 3), from the bone's unit
    directions (..., 3): ``spread`` to either side across the bone, one ``spread`` along it and
    ``0.3 spread`` dorsal (so that the three are not in line with the bone's axis)."""
    return np.stack([centre - spread * lateral, centre + spread * lateral,
                     centre + spread * along + 0.3 * spread * dorsal], axis=-2)  # fmt: skip


def cluster_in_palm(truth, q_digits: dict[str, np.ndarray], placement: ShaftPlacement):
    """True cluster-set marker positions (T, 49, 3) in the palm frame:
    :data:`~handmodel.names.PALM_CLUSTER_MARKERS`, then
    :data:`~handmodel.names.CLUSTER_MARKERS`."""
    points = shaft_in_palm(truth, q_digits, placement)  # (T, 19, 3), SHAFT_MARKERS order
    palm, bones, k = [], [], 0
    for d in DIGITS:
        _, frames = digit_fk(d, truth.digit(d), q_digits[d], truth.mirror_sign)
        for i in SHAFT_CHAIN_POSITION[d]:
            if i == 0:  # a finger's metacarpal: its shaft marker, rigid with the palm
                palm.append(points[:, k, None])
            else:
                x, y = frames[:, i - 1, :, 0], frames[:, i - 1, :, 1]
                bones.append(triad(points[:, k], x, y, np.cross(x, y)))
            k += 1
    return np.concatenate(palm + bones, axis=1)


def add_cluster_markers(
    sim: SimulatedTrial, placement: ShaftPlacement, rng: np.random.Generator, skin: SkinArtefacts
) -> SimulatedTrial:
    """Our simulated trial with the subject's clusters, measured like its shaft markers
    (:func:`handmodel.simulate.shaft.with_shaft_markers`); its marker set is ``cluster``."""
    names = list(sim.joint_names)
    q = {d: sim.q[:, [names.index(j) for j in DIGIT_JOINTS[d]]] for d in DIGITS}
    return with_shaft_markers(sim, cluster_in_palm(sim.truth, q, placement), rng, skin,
                              PALM_CLUSTER_MARKERS + CLUSTER_MARKERS, "cluster")  # fmt: skip


__all__ = ["CLUSTER_SPREAD_M", "add_cluster_markers", "cluster_in_palm", "triad"]
