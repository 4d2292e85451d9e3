"""A simulated study on either simulator with either marker protocol: per subject a grasp and
(optionally) a calibration trial, the paper's markers, the ``shaft`` or the ``cluster`` marker
set.

With ``markerset="shaft"`` every trial carries, besides the paper's 21 markers (the same ones,
drawn the same way, as with ``"paper"``), one marker on the dorsal shaft of each metacarpal and
phalanx (:mod:`handmodel.simulate.shaft`, :mod:`handmodel.simulate.myohand.shaft`); a subject's
shaft markers sit where they sit in both its trials, drawn from a generator of their own.
With ``markerset="cluster"`` each phalanx (and the thumb's metacarpal) carries a rigid triad
around the place its shaft marker would have, drawn from the same generators
(:mod:`handmodel.simulate.cluster`, :mod:`handmodel.simulate.myohand.cluster`).
"""

from __future__ import annotations

import numpy as np

from ..errors import HandModelError
from . import cluster, shaft, synth

SIMULATORS: tuple[str, ...] = ("ours", "myohand")
MARKERSETS: tuple[str, ...] = ("paper", "shaft", "cluster")


def _shaft_generators(seed: int, n: int) -> list[tuple[np.random.Generator, ...]]:
    """Per subject the generators of its shaft placement, its grasp's and its calibration's
    shaft noise: a third child of the subject's seed (the first two are its trials')."""
    out = []
    for child in np.random.SeedSequence(seed).spawn(n):
        placement, grasp, cal = child.spawn(3)[2].spawn(3)
        out.append(tuple(np.random.default_rng(s) for s in (placement, grasp, cal)))
    return out


def simulate_study(
    n_subjects: int = 5,
    seed: int = 0,
    side: str = "right",
    spec: synth.GraspSpec | None = None,
    skin: synth.SkinArtefacts | None = None,
    calibration: bool = True,
    simulator: str = "ours",
    markerset: str = "paper",
    spread: bool = False,
) -> list[tuple]:
    """Per subject a grasp and (optionally) a calibration trial (the simulators'
    ``simulate_study``), with the marker set ``markerset`` (:data:`MARKERSETS`).

    Raises:
        HandModelError: an unknown simulator or marker set, or a placement scatter
            (``SkinArtefacts.placement_sd_m``) asked of MyoHand, which places its markers on
            its bone meshes.
    """
    if simulator not in SIMULATORS or markerset not in MARKERSETS:
        raise HandModelError(
            f"simulator must be one of {', '.join(SIMULATORS)} and markerset one of "
            f"{', '.join(MARKERSETS)} (got {simulator!r}, {markerset!r})"
        )
    skin = skin or synth.SkinArtefacts()
    if skin.placement_sd_m and simulator != "ours":
        raise HandModelError("a placement scatter (--placement-sd-mm) is our simulator's only: "
                             "MyoHand places its markers on its bone meshes")  # fmt: skip
    if simulator == "ours":
        study = synth.simulate_study(n_subjects, seed, side, spec, skin, calibration, spread)
    else:
        from . import myohand  # the myohand extra (myo-sim, mujoco)

        study = myohand.simulate_study(n_subjects, seed, side, spec, skin, calibration, spread)
    if markerset == "paper":
        return study
    out = []
    for (grasp, cal), (rng_place, rng_g, rng_c) in zip(study, _shaft_generators(seed, len(study))):
        if simulator == "ours":
            placement = shaft.sample_shaft_placement(rng_place, grasp.truth, skin)

            def add(sim, rng, placement=placement):
                if markerset == "cluster":
                    return cluster.add_cluster_markers(sim, placement, rng, skin)
                return shaft.add_shaft_markers(sim, placement, rng, skin)
        else:
            from .myohand import cluster as myocluster
            from .myohand import shaft as myoshaft
            from .myohand.subject import subject_model

            model = subject_model(grasp.subject_info)
            markers = myoshaft.place_shaft_markers(model, rng_place, skin)

            def add(sim, rng, markers=markers, model=model):
                if markerset == "cluster":
                    return myocluster.add_cluster_markers(sim, markers, rng, skin, model)
                return myoshaft.add_shaft_markers(sim, markers, rng, skin, model)

        out.append((add(grasp, rng_g), None if cal is None else add(cal, rng_c)))
    return out
