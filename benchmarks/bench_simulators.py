#!/usr/bin/env python
"""Cross-simulator benchmark: the fit on our simulator and on the anatomical MyoHand one.

Result: docs/results/simulators.md and, beside it, simulators.json (the README's
per-simulator table; tests/test_readme_figures.py checks the README against the JSON).

Usage: python benchmarks/bench_simulators.py [--subjects 5] [--seed 0] [--markdown PATH]
       python benchmarks/bench_simulators.py --from-md   # the JSON again from the md's table

Rows: simulator (ours, MyoHand) x motion (grasp, grasp + calibration) x artefacts (none,
default, default + a skin wobble that neither simulator models). Columns: phalanx length RMS
error of the refined method, the ESM and the Buchholz regression (given the true hand length
and breadth), the mean signed error per segment of the refined fit (proximal / middle /
distal: the bias), the fingertip grand mean error of the fitted hand, SANTOS and the oracle
(`handmodel.evaluate` on the grasp), and the median fit time. Needs the `myohand` extra.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
from bench_artefacts import wobble  # noqa: E402

from handmodel.estimate.fit import fit_trial  # noqa: E402
from handmodel.evaluation.accuracy import evaluate, oracle_hand  # noqa: E402
from handmodel.hand.parameters import HandParameters  # noqa: E402
from handmodel.names import DIGITS  # noqa: E402
from handmodel.simulate import myohand, synth  # noqa: E402
from handmodel.simulate.synth import SkinArtefacts  # noqa: E402

SIMULATORS = {"ours": synth, "MyoHand": myohand}
ARTEFACTS = {
    "none": (SkinArtefacts.none(), False),
    "default": (SkinArtefacts(), False),
    "default + wobble": (SkinArtefacts(), True),
}


def phalanx_errors_mm(params: HandParameters, truth: HandParameters) -> np.ndarray:
    """(5 digits, 3 segments) signed length errors in millimetres."""
    return 1e3 * np.array(
        [np.subtract(params.digit(d).lengths_m, truth.digit(d).lengths_m) for d in DIGITS]
    )


def run_row(sim_module, skin, add_wobble: bool, with_cal: bool, n: int, seed: int) -> dict:
    study = sim_module.simulate_study(n, seed, "right", None, skin, True)
    err = {"refined": [], "esm": [], "buchholz": []}
    tips = {"model": [], "baseline": [], "oracle": []}
    strict = {"model": [], "baseline": [], "oracle": []}
    seconds = []
    for i, (grasp, cal) in enumerate(study):
        rng = np.random.default_rng(seed * 100 + i)
        trials = [grasp.trial] + ([cal.trial] if with_cal else [])
        if add_wobble:
            trials = [wobble(t, rng) for t in trials]
        t0 = time.perf_counter()
        result = fit_trial(trials)
        seconds.append(time.perf_counter() - t0)
        truth = grasp.truth
        err["refined"].append(phalanx_errors_mm(result.params, truth))
        err["esm"].append(phalanx_errors_mm(result.esm.params, truth))
        santos = HandParameters.from_buchholz(truth.hand_length_m, truth.hand_breadth_m)
        err["buchholz"].append(phalanx_errors_mm(santos, truth))
        # the oracle: the true hand with the simulator's own marker model in our model's form
        # (ours: skin terms included; MyoHand: its geometry and skinned markers)
        ev = evaluate(trials[0], result.params, truth=oracle_hand(grasp))
        for row in tips:
            summary = getattr(ev, row)
            tips[row].append(summary.grand_mean_mm if summary else np.nan)
            strict[row].append(summary.tip_left_out_grand_mean_mm if summary else np.nan)
    e = {k: np.array(v) for k, v in err.items()}
    return {
        "rmse": {k: float(np.sqrt(np.mean(v**2))) for k, v in e.items()},
        "bias": e["refined"].mean(axis=(0, 1)),
        "tips": {k: float(np.mean(v)) for k, v in tips.items()},
        "strict": {k: float(np.mean(v)) for k, v in strict.items()},
        "seconds": float(np.median(seconds)),
    }


def row_key(sim_name: str, motion: str, art: str) -> str:
    """The JSON key of a row: ``ours_grasp+calibration_default`` (no dots or spaces)."""
    return "_".join(x.replace(" ", "") for x in (sim_name, motion, art))


def row_record(r: dict) -> dict:
    """A row of run_row as plain JSON, the figures the md shows (mm, s)."""
    return {
        "rmse_mm": dict(r["rmse"]),
        "bias_mm": dict(zip(("proximal", "middle", "distal"), map(float, r["bias"]))),
        "fingertip_mm": dict(r["tips"]),
        "tip_left_out_mm": dict(r["strict"]),
        "fit_seconds": float(r["seconds"]),
    }


def rows_from_markdown(text: str) -> dict:
    """The rows of a simulators.md table, as run_row records (the md's own rounding)."""
    rows = {}
    for line in text.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) != 10 or cells[0] not in SIMULATORS:
            continue
        sim_name, motion, art, refined, esm, buch, bias, tips, strict, secs = cells
        three = lambda cell: [float(v) for v in cell.split(" / ")]  # noqa: E731
        rows[row_key(sim_name, motion, art)] = row_record(
            {
                "rmse": {"refined": float(refined), "esm": float(esm), "buchholz": float(buch)},
                "bias": three(bias),
                "tips": dict(zip(("model", "baseline", "oracle"), three(tips))),
                "strict": dict(zip(("model", "baseline", "oracle"), three(strict))),
                "seconds": float(secs),
            }
        )
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--subjects", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--markdown", type=Path, default=Path("docs/results/simulators.md"))
    ap.add_argument(
        "--from-md", action="store_true", help="only write the JSON from --markdown's table"
    )
    args = ap.parse_args(argv)
    json_path = args.markdown.with_suffix(".json")
    if args.from_md:
        rows = rows_from_markdown(args.markdown.read_text(encoding="utf-8"))
        record = {"source": f"{args.markdown.name} (--from-md)", "rows": rows}
        json_path.write_text(json.dumps(record, indent=2) + "\n", encoding="utf-8")
        print(f"{json_path}: {len(rows)} rows")
        return 0
    lines = [
        "| simulator | motion | artefacts | refined | ESM | Buchholz | bias prox / mid / dist "
        "(refined) | fingertip fitted / SANTOS / oracle | tip left out: fitted / SANTOS / "
        "oracle | fit s |",
        "|---|---|---|---:|---:|---:|---|---|---|---:|",
    ]
    rows = {}
    t_start = time.time()
    for sim_name, module in SIMULATORS.items():
        for motion, with_cal in (("grasp", False), ("grasp + calibration", True)):
            for art, (skin, add_wobble) in ARTEFACTS.items():
                r = run_row(module, skin, add_wobble, with_cal, args.subjects, args.seed)
                rows[row_key(sim_name, motion, art)] = row_record(r)
                bias = " / ".join(f"{v:+.2f}" for v in r["bias"])
                tips = " / ".join(f"{r['tips'][k]:.2f}" for k in ("model", "baseline", "oracle"))
                out = " / ".join(f"{r['strict'][k]:.2f}" for k in ("model", "baseline", "oracle"))
                lines.append(
                    f"| {sim_name} | {motion} | {art} | {r['rmse']['refined']:.2f} | "
                    f"{r['rmse']['esm']:.2f} | {r['rmse']['buchholz']:.2f} | {bias} | {tips} | "
                    f"{out} | {r['seconds']:.2f} |"
                )
                print(lines[-1], flush=True)
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    text = (
        "# The fit on two simulators\n\n"
        "Produced by `python benchmarks/bench_simulators.py` "
        f"({args.subjects} right-hand subjects per row, seed {args.seed}). Phalanx length RMS "
        "error in mm over the 15 phalanges of every subject; bias: mean signed error per "
        "segment; fingertip: grand mean error (mm) of `handmodel.evaluate` on the grasp (IK "
        "postures; all markers, and each tip left out of its digit's IK). The oracle is the "
        "true hand with the simulator's own markers in our model's form "
        "(`handmodel.evaluation.accuracy.oracle_hand`). Why the fit is biased on MyoHand, "
        "assumption "
        "by assumption, and what the data can identify: "
        "[myohand_geometry.md](myohand_geometry.md).\n\n"
        + "\n".join(lines)
        + "\n\nTargets (docs/method.md, quality targets): artefact-free grasp <= 0.2 mm; "
        "default artefacts grasp + calibration <= 0.4 mm, grasp alone <= 0.8 mm; bias within "
        "+-0.2 mm; on both simulators.\n\n"
        f"Machine: {platform.machine()}, {os.cpu_count()} cores, Python "
        f"{platform.python_version()}; load average {load:.1f} during the run "
        f"({time.time() - t_start:.0f} s in all; fit times are wall time under that load).\n"
    )
    args.markdown.parent.mkdir(parents=True, exist_ok=True)
    args.markdown.write_text(text)
    record = {"subjects": args.subjects, "seed": args.seed, "load_average": load, "rows": rows}
    json_path.write_text(json.dumps(record, indent=2) + "\n", encoding="utf-8")
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
