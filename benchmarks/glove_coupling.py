#!/usr/bin/env python
"""The DFKI glove posed with and without the DIP-PIP coupling prior (the README's glove figures).

Result: docs/results/glove_coupling.md and docs/results/glove_coupling.json.

Usage: python benchmarks/glove_coupling.py [--data ../shared/data/real] [--out docs/results]

Scales a hand to the glove as ``handmodel fit --markerset dfki-glove`` does, then runs the IK
over all frames twice, as ``handmodel ik`` does with ``--coupling none`` and with its default
(``handmodel.motion.coupling``): per joint the frames at a limit, per finger the frames with
its PIP within 1 degree of 0 while its DIP is flexed more than 5 degrees beyond 2/3 of the PIP,
and the median marker residual.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

from handmodel.estimate.scaling import scale_hand
from handmodel.motion.coupling import PUBLISHED_DIP_PIP_RATIO, with_coupling_prior
from handmodel.motion.ik import IKOptions, solve
from handmodel.names import FINGERS
from handmodel.trials.formats import load_trial

ROOT = Path(__file__).resolve().parents[1]


def summary(post) -> dict:
    names = list(post.joint_names)
    impossible = {}
    for f in FINGERS:
        pip = post.q[:, names.index(f"{f}_pip_flex")]
        dip = post.q[:, names.index(f"{f}_dip_flex")]
        bad = (pip < np.radians(1.0)) & (dip > PUBLISHED_DIP_PIP_RATIO * pip + np.radians(5.0))
        impossible[f] = int(bad.sum())
    return {
        "frames_at_limit": {j: int(post.clipped[j]) for j in names if post.clipped.get(j)},
        "pip_at_zero_with_dip_flexed": impossible,
        "median_residual_mm": float(np.nanmedian(post.residuals_m) * 1e3),
        "frames_not_converged": int((~post.converged).sum()),
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=ROOT.parent / "shared" / "data" / "real")
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "results")
    args = ap.parse_args(argv)
    path = args.data / "dfki_hand_embodiment" / "recording.tsv"
    t0 = time.perf_counter()
    trial = load_trial(path, markerset="dfki-glove", side="right")
    params = scale_hand(trial, side="right", subject="dfki").params
    free = solve(trial, params, options=IKOptions())
    options, note = with_coupling_prior(IKOptions(), params, trial.labels)
    coupled = solve(trial, params, options=options)
    out = {
        "frames": trial.n_frames,
        "free": summary(free),
        "prior": summary(coupled),
        "prior_note": note,
        "seconds": time.perf_counter() - t0,
        "machine": f"{platform.machine()}, {os.cpu_count()} cores, Python "
        f"{platform.python_version()}, load average {os.getloadavg()[0]:.1f}",
    }
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "glove_coupling.json").write_text(json.dumps(out, indent=2) + "\n")
    joints = sorted(set(out["free"]["frames_at_limit"]) | set(out["prior"]["frames_at_limit"]),
                    key=list(free.joint_names).index)  # fmt: skip
    lines = [
        "# The DFKI glove: the IK with and without the DIP-PIP coupling prior",
        "",
        f"Produced by `python benchmarks/glove_coupling.py` ({out['machine']}; "
        f"{out['seconds']:.0f} s). {trial.n_frames} frames; the hand scaled as `handmodel fit "
        "--markerset dfki-glove` does; the IK as `handmodel ik` runs it with `--coupling none` "
        "(free) and by default (prior).",
        "",
        f"The prior: {note}.",
        "",
        "| joint | frames at a limit, free | with the prior |",
        "|---|---:|---:|",
    ]
    for j in joints:
        a = out["free"]["frames_at_limit"].get(j, 0)
        b = out["prior"]["frames_at_limit"].get(j, 0)
        lines.append(f"| {j} | {a} | {b} |")
    lines += [
        "",
        "| finger | frames with PIP < 1 deg and DIP > 2/3 PIP + 5 deg, free | with the prior |",
        "|---|---:|---:|",
    ]
    for f in FINGERS:
        lines.append(f"| {f} | {out['free']['pip_at_zero_with_dip_flexed'][f]} | "
                     f"{out['prior']['pip_at_zero_with_dip_flexed'][f]} |")  # fmt: skip
    lines += [
        "",
        f"Median marker residual: {out['free']['median_residual_mm']:.2f} mm free, "
        f"{out['prior']['median_residual_mm']:.2f} mm with the prior (the marker offsets were "
        "scaled with the free IK). The thumb is left free (no published IP-MCP coupling).",
    ]
    (args.out / "glove_coupling.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    print(f"wrote {args.out}/glove_coupling.md and glove_coupling.json", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
