#!/usr/bin/env python
"""Which directions should the cluster protocol take from the data? Its lengths under four
rules, at three noise levels, on both simulators.

Result: docs/results/cluster_rules.md and docs/results/cluster_rules.json.

Usage: python experiments/diag_cluster_rules.py [--subjects 10] [--seed 0]
       [--out docs/results/cluster_rules.md] [--force]

The cluster protocol's estimator (:mod:`handmodel.estimate.clusterfit`) leaves to the joint
markers' point every direction of its unknowns the data do not pin. The feasibility study's
rule (``"residual"``: the SD the residuals give a direction, the moving average's frames
counted as one, below the placement prior; SCoRE's first pass keeping singular values above
1e-3 of the largest) assumes the residuals are white noise. They are not: the markers' filter,
the skin under the palm's markers and the clusters' slides leave systematic parts, and the less
noise a trial has the more directions that rule keeps on their account. Rows: that rule; the
same with each hinge's axis (the model's PIP, DIP and thumb IP) left to the reference whatever
the data; a direction kept where its block-bootstrap SD is below the prior, in both passes,
with the hinges; and the package's rule, every direction the data's value and the
reference's weighed by their inverse variances (that SD against the prior), with the hinges
(``clusterfit.SELECTION``). The simulators' default artefacts with 0, 0.1 and 0.3
mm of marker noise, grasp + calibration, lengths from the clusters alone (no marker fit, no
intervals). The rule was chosen for behaving at every noise level (the first rule's lengths
were millimetres off on noise-free trials), not for its figure at the default noise.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import dataclasses  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

import numpy as np  # noqa: E402
from bench_coverage import MARKER_SPEC  # noqa: E402
from benchrun import cohort_study, signed, write_cohort  # noqa: E402
from benchrun import machine as benchrun_machine  # noqa: E402

from handmodel.estimate import clusterfit  # noqa: E402
from handmodel.estimate.markerfit import combine_trials  # noqa: E402
from handmodel.estimate.uncertainty import PriorWidths  # noqa: E402
from handmodel.names import DIGITS  # noqa: E402
from handmodel.simulate import studies  # noqa: E402
from handmodel.simulate.synth import SkinArtefacts  # noqa: E402

RULES = {
    "residual SD (the feasibility study's)": ("residual", {d: () for d in DIGITS}),
    "residual SD, hinges' axes to the reference": ("residual", clusterfit.HINGES),
    "block-bootstrap SD below the prior, hinges' axes to the reference": (
        "bootstrap",
        clusterfit.HINGES,
    ),
    "data and reference weighed by block-bootstrap SD and prior, hinges' axes to the "
    "reference (the package's)": ("weighted", clusterfit.HINGES),
}
"""Each rule: (``clusterfit.SELECTION``, ``clusterfit.HINGES``)."""
NOISE_MM = (0.0, 0.1, 0.3)


def errors_mm(simulator: str, n: int, seed: int, noise_mm: float, rule) -> np.ndarray:
    """(S, 5, 3) the clustered lengths' errors in mm (the thumb's metacarpal included, which
    the fit takes from the marker fit instead)."""
    selection, hinges = rule
    clusterfit.SELECTION, clusterfit.HINGES = selection, hinges
    skin = dataclasses.replace(SkinArtefacts(), noise_m=noise_mm * 1e-3)
    study = studies.simulate_study(n, seed, "right", MARKER_SPEC, skin, True, simulator,
                                   "cluster")  # fmt: skip
    out = []
    for grasp, cal in study:
        trial = combine_trials([grasp.trial, cal.trial])
        frames = (grasp.trial.n_frames, cal.trial.n_frames)
        fits = clusterfit.cluster_fit(trial, PriorWidths().placement_m, frames)
        out.append([1e3 * (fits[d].lengths_m - np.array(grasp.truth.digit(d).lengths_m))
                    if d in fits else np.full(3, np.nan) for d in DIGITS])  # fmt: skip
    return np.array(out)


def main(argv: list[str] | None = None) -> int:
    args, json_path, t0, load = cohort_study(__doc__, 10, "docs/results/cluster_rules.md", argv)
    saved = clusterfit.SELECTION, clusterfit.HINGES
    rows = []
    for simulator in ("ours", "myohand"):
        for name, rule in RULES.items():
            for noise in NOISE_MM:
                e = errors_mm(simulator, args.subjects, args.seed, noise, rule)
                fingers, thumb = e[:, 1:], e[:, 0, 1:]
                rows.append({
                    "simulator": simulator, "rule": name, "noise_mm": noise,
                    "fingers_rms_mm": float(np.sqrt(np.nanmean(fingers**2))),
                    "fingers_bias_per_segment_mm": np.nanmean(fingers, axis=(0, 1)).tolist(),
                    "thumb_phalanges_rms_mm": float(np.sqrt(np.nanmean(thumb**2))),
                    "errors_mm": e.round(4).tolist(),
                })  # fmt: skip
                print(simulator, name, noise, round(rows[-1]["fingers_rms_mm"], 3),
                      file=sys.stderr)  # fmt: skip
    clusterfit.SELECTION, clusterfit.HINGES = saved
    machine = benchrun_machine()
    lines = [
        "# The cluster protocol: which directions to take from the data",
        "",
        f"Produced by `python experiments/diag_cluster_rules.py --subjects {args.subjects} "
        f"--seed {args.seed}` ({machine}, one core, load average {load:.1f}; "
        f"{time.perf_counter() - t0:.0f} s). Right hands, grasp + calibration, the simulators' "
        "default artefacts (gaps included) with the marker noise of the row, the `cluster` "
        "marker set; lengths from the clusters alone (the script's doc). Fingers: the 12 finger "
        "phalanges of each subject; thumb: its proximal and distal phalanges.",
        "",
        "| simulator | rule | noise mm | fingers RMS mm | fingers bias prox / mid / dist mm | "
        "thumb phalanges RMS mm |",
        "|---|---|---:|---:|---|---:|",
    ]
    for r in rows:
        lines.append(f"| {r['simulator']} | {r['rule']} | {r['noise_mm']:.1f} | "
                     f"{r['fingers_rms_mm']:.2f} | {signed(r['fingers_bias_per_segment_mm'])} | "
                     f"{r['thumb_phalanges_rms_mm']:.2f} |")  # fmt: skip
    return write_cohort(args, json_path, lines, rows, machine)


if __name__ == "__main__":
    raise SystemExit(main())
