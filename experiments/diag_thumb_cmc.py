#!/usr/bin/env python
"""Can the cluster protocol give the thumb's metacarpal? What its CMC's centre needs, on both
simulators.

Result: docs/results/thumb_cmc.md and docs/results/thumb_cmc.json.

Usage: python experiments/diag_thumb_cmc.py [--subjects 12] [--seed 0]
       [--out docs/results/thumb_cmc.md] [--force]

The fit takes the thumb's metacarpal from the marker fit, not from the clusters
(:mod:`handmodel.estimate.clusterfit`): with the grasp and the calibration motion the CMC's
centre came out millimetres off. Two reasons, each tested here:

* the motion: both simulators' calibration moves the CMC's two axes together (one synergy),
  and so does the grasp, so the metacarpal turns about one axis and SCoRE cannot locate the
  centre along it. The calibration's ``spread`` segment
  (:func:`handmodel.simulate.synth.simulate_calibration`, ``synth --calibration spread``)
  turns each base joint about its other axis (the thumb circles its CMC, the fingers spread).
  Column "CMC rotation SD": the principal SDs of the metacarpal's rotation relative to the
  palm's cluster (median over subjects), the second one what the segment adds; "CMC second
  span": the second largest 1-99 % range of that rotation about its principal axes
  (:func:`handmodel.estimate.clusterfit.cmc_span_deg`), least and most over the subjects:
  the fit takes the metacarpal from the clusters where it is ``clusterfit.CMC_SPAN_DEG`` or
  more (column "mc from clusters": the subjects whose fit did);
* the reference: a direction the data pin less well than the placement prior keeps the
  reference; over the CMC the skin marker is its depth (5-15 mm) dorsal of the centre, and
  with two axes the direction left open has a part along it. Reference "below the base
  marker": the base joint's marker moved by its depth into the digit
  (:func:`handmodel.estimate.clusterfit.reference_centres`; the hinges keep the skin markers,
  whose feet on their axes do not depend on the depth), by the nominal depth, by the marker
  fit's or, as an oracle, by the simulator's true one. "The fit's reference": the skin
  markers, and the CMC below its marker by the nominal depth where its metacarpal is the
  clusters' (:func:`handmodel.estimate.clusterfit.cluster_fit` without depths).

And beside them the fit as it stands on the same trials (``handmodel fit``, no intervals).
Only there does "mc from clusters" decide the metacarpal; the other rows give the clusters'
own metacarpal whatever its span.

Lengths from the clusters alone (no marker fit, no intervals), every digit's three, the
simulators' default artefacts, grasp + calibration.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

import numpy as np  # noqa: E402
from bench_coverage import MARKER_SPEC  # noqa: E402
from benchrun import cohort_study, signed, slashed, write_cohort  # noqa: E402
from benchrun import machine as benchrun_machine  # noqa: E402

from handmodel.estimate import clusterfit  # noqa: E402
from handmodel.estimate.fit import FitOptions, fit_trial  # noqa: E402
from handmodel.estimate.markerfit import combine_trials  # noqa: E402
from handmodel.estimate.uncertainty import PriorWidths  # noqa: E402
from handmodel.hand.anthropometry import NOMINAL_MARKER_DEPTH_M  # noqa: E402
from handmodel.names import DIGITS, cluster_markers  # noqa: E402
from handmodel.simulate import studies  # noqa: E402
from handmodel.simulate.synth import SkinArtefacts  # noqa: E402

FIT = "the fit as it stands (handmodel fit)"
"""``handmodel fit``'s lengths (default options, no intervals): the clusters' phalanges with
the fit's reference; the thumb's metacarpal the clusters' where its CMC turns about two axes
(column "mc from clusters"), the marker fit's elsewhere."""
REFERENCES = ("the fit's reference", "below the base marker",
              "below the base marker, true depths",
              "below the base marker, the marker fit's depths", FIT)  # fmt: skip
"""The clusters' references: the fit's (the skin markers; the CMC below its marker by the
nominal depth where it turns about two axes); every base joint's marker moved by the nominal
depth into the digit; the same by the simulator's true depth (an oracle: what the depth's
error costs); the same by the marker fit's depth. Then the fit as it stands (:data:`FIT`)."""


def study_rows(simulator: str, n: int, seed: int, spread: bool) -> list[dict]:
    """One row per reference for the simulator and calibration."""
    study = studies.simulate_study(n, seed, "right", MARKER_SPEC, SkinArtefacts(), True,
                                   simulator, "cluster", spread)  # fmt: skip
    nominal = {d: NOMINAL_MARKER_DEPTH_M[d] for d in DIGITS}
    errors = {r: [] for r in REFERENCES}
    sds, spans, from_clusters, thumb_mc = [], [], 0, cluster_markers("thumb")[0]
    for grasp, cal in study:
        trial = combine_trials([grasp.trial, cal.trial])
        frames = (grasp.trial.n_frames, cal.trial.n_frames)
        smooth = clusterfit.smoothed(trial, frames)
        palm = clusterfit._points(smooth, clusterfit.PALM_LABELS)
        mc = clusterfit._points(smooth, thumb_mc)
        sds.append(clusterfit.rotation_sd_deg(palm, mc))
        spans.append(clusterfit.cmc_span_deg(clusterfit.cluster_poses(palm)[0],
                                             clusterfit.cluster_poses(mc)[0]))  # fmt: skip
        true = {d: grasp.truth.digit(d).marker_depths_m for d in DIGITS}
        fit = fit_trial([grasp.trial, cal.trial], options=FitOptions(seed=seed, bootstrap=0))
        from_clusters += 1 in fit.clusters.links("thumb")
        fitted = {d: fit.params.digit(d).marker_depths_m for d in DIGITS}
        truth = np.array([grasp.truth.digit(d).lengths_m for d in DIGITS])
        errors[FIT].append(1e3 * (np.array([fit.params.digit(d).lengths_m for d in DIGITS])
                                  - truth))  # fmt: skip
        for ref, depths in zip(REFERENCES, (None, nominal, true, fitted), strict=False):
            fits = clusterfit.cluster_fit(trial, PriorWidths().placement_m, frames, depths)
            errors[ref].append([1e3 * (fits[d].lengths_m - truth[k]) if d in fits
                                else np.full(3, np.nan) for k, d in enumerate(DIGITS)])  # fmt: skip
    rows = []
    for ref, e in errors.items():
        e = np.array(e)
        rows.append({
            "simulator": simulator, "calibration": "levels + spread" if spread else "levels",
            "reference": ref,
            "cmc_rotation_sd_deg": np.median(sds, axis=0).round(2).tolist(),
            "cmc_second_span_deg": [round(min(spans), 2), round(max(spans), 2)],
            "metacarpal_from_clusters": int(from_clusters),
            "rms_mm": float(np.sqrt(np.nanmean(e**2))),
            "bias_per_segment_mm": np.nanmean(e, axis=(0, 1)).tolist(),
            "fingers_rms_mm": float(np.sqrt(np.nanmean(e[:, 1:] ** 2))),
            "thumb_bias_mm": np.nanmean(e[:, 0], axis=0).tolist(),
            "thumb_rms_mm": np.sqrt(np.nanmean(e[:, 0] ** 2, axis=0)).tolist(),
            "errors_mm": e.round(4).tolist(),
        })  # fmt: skip
        print(simulator, spread, ref, round(rows[-1]["rms_mm"], 3), file=sys.stderr)
    return rows


def main(argv: list[str] | None = None) -> int:
    args, json_path, t0, load = cohort_study(__doc__, 12, "docs/results/thumb_cmc.md", argv)
    rows = [r for simulator in ("ours", "myohand") for spread in (False, True)
            for r in study_rows(simulator, args.subjects, args.seed, spread)]  # fmt: skip
    machine = benchrun_machine()
    lines = [
        "# The thumb's metacarpal from the clusters: what its CMC's centre needs",
        "",
        f"Produced by `python experiments/diag_thumb_cmc.py --subjects {args.subjects} "
        f"--seed {args.seed}` ({machine}, one core, load average {load:.1f}; "
        f"{time.perf_counter() - t0:.0f} s). Right hands, grasp + calibration (without and with "
        "the calibration's spread segment), the simulators' default artefacts, the `cluster` "
        "marker set, every digit's three lengths from the clusters alone (the script's doc). "
        "All: the 15 lengths of each subject; bias per segment over the five digits (the "
        "thumb's metacarpal counted as a proximal segment).",
        "",
        "| simulator | calibration | reference | CMC rotation SD deg | CMC second span deg | mc "
        "from clusters | all RMS mm | bias prox / mid / dist mm | fingers RMS mm | thumb bias mc "
        "/ prox / dist mm | thumb RMS mc / prox / dist mm |",
        "|---|---|---|---|---|---:|---:|---|---:|---|---|",
    ]
    for r in rows:
        lines.append(f"| {r['simulator']} | {r['calibration']} | {r['reference']} | "
                     f"{slashed(r['cmc_rotation_sd_deg'], '.1f')} | "
                     f"{r['cmc_second_span_deg'][0]:.0f}-{r['cmc_second_span_deg'][1]:.0f} | "
                     f"{r['metacarpal_from_clusters']} | {r['rms_mm']:.2f} | "
                     f"{signed(r['bias_per_segment_mm'])} | {r['fingers_rms_mm']:.2f} | "
                     f"{signed(r['thumb_bias_mm'])} | {slashed(r['thumb_rms_mm'])} |")  # fmt: skip
    return write_cohort(args, json_path, lines, rows, machine)


if __name__ == "__main__":
    raise SystemExit(main())
