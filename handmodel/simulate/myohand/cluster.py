"""Rigid marker clusters on MyoHand (the ``cluster`` marker set): each bone's triad around the
place of its shaft marker on MyoHand's bone meshes (:mod:`handmodel.simulate.myohand.shaft`),
across and along the bone as on our simulator (:func:`handmodel.simulate.cluster.triad`),
sliding with the shaft marker's skin; a finger's metacarpal keeps its single shaft marker.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ...names import CLUSTER_MARKERS, DIGITS, PALM_CLUSTER_MARKERS, SHAFT_CHAIN_POSITION
from ..cluster import triad
from ..shaft import with_shaft_markers
from ..synth import SkinArtefacts
from .shaft import ShaftMarker, markers_in_palm


def cluster_markers_on_bones(shaft: list[ShaftMarker]) -> list[ShaftMarker]:
    """The subject's cluster markers (:data:`~handmodel.names.PALM_CLUSTER_MARKERS`, then
    :data:`~handmodel.names.CLUSTER_MARKERS`) from its shaft markers (``place_shaft_markers``
    order), each rigid on its bone and sliding with its shaft marker's skin."""
    palm, bones = [], []
    positions = [i for d in DIGITS for i in SHAFT_CHAIN_POSITION[d]]
    for sm, i in zip(shaft, positions, strict=True):
        if i == 0:
            palm.append(sm)
            continue
        along = sm.slide_in_body / np.linalg.norm(sm.slide_in_body)
        off = sm.offset_in_body_m
        dorsal = off - (off @ along) * along  # the bone's origin lies on its axis
        dorsal /= np.linalg.norm(dorsal)
        for p in triad(off, along, np.cross(along, dorsal), dorsal):
            bones.append(dataclasses.replace(sm, offset_in_body_m=p))
    labels = PALM_CLUSTER_MARKERS + CLUSTER_MARKERS
    return [dataclasses.replace(m, label=lab) for m, lab in zip(palm + bones, labels, strict=True)]


def add_cluster_markers(sim, shaft: list[ShaftMarker], rng: np.random.Generator,
                        skin: SkinArtefacts, model=None):  # fmt: skip
    """A MyoHand trial with the subject's clusters, in the lab like its other markers
    (:func:`handmodel.simulate.shaft.with_shaft_markers`); its marker set is ``cluster``."""
    markers = cluster_markers_on_bones(shaft)
    return with_shaft_markers(sim, markers_in_palm(sim, markers, model), rng, skin,
                              tuple(m.label for m in markers), "cluster")  # fmt: skip


__all__ = ["add_cluster_markers", "cluster_markers_on_bones"]
