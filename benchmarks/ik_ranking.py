"""Does the evaluation rank hands honestly? Oracle, fitted and SANTOS on simulated subjects.

Result: docs/results/ik_ranking.json (one entry per configuration: ours / ours-clean /
myohand / myohand-clean, with ``-grasp`` for ``--grasp-only``; each run replaces its own entry;
the README's ranking figures), printed as the markdown rows of the tables of docs/results/ik.md.

Per subject (seed 0) of our simulator or of MyoHand: fit the grasp and the calibration
motion (or the grasp alone), then evaluate on the grasp with both error definitions (all
markers in the IK; the fingertip left out of its digit's IK). The oracle is the true hand
with the simulator's own marker model (:func:`handmodel.evaluation.accuracy.oracle_hand`; on MyoHand
its true geometry and skinned markers in our model's form), and its IK angles are compared
with the true ones (on MyoHand: MyoHand's motion in the oracle's joints). Prints one
markdown row per subject, then the last subject's table.

    .venv/bin/python benchmarks/ik_ranking.py --subjects 5                        # ours, artefacts
    .venv/bin/python benchmarks/ik_ranking.py --subjects 5 --clean                # artefact-free
    .venv/bin/python benchmarks/ik_ranking.py --subjects 5 --simulator myohand    # needs myo-sim
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np

from handmodel.estimate.fit import fit_trial
from handmodel.evaluation.accuracy import evaluate, oracle_hand
from handmodel.simulate import synth
from handmodel.simulate.synth import SkinArtefacts

RESULT = Path(__file__).resolve().parents[1] / "docs" / "results" / "ik_ranking.json"


def config_key(simulator: str, clean: bool, grasp_only: bool) -> str:
    """The JSON key of a configuration: ``ours``, ``myohand-clean``, ``ours-grasp``, ..."""
    return simulator + ("-clean" if clean else "") + ("-grasp" if grasp_only else "")


def summary(rows: list[dict]) -> dict:
    """What the README states of a configuration: worst cases over its subjects (mm, deg)."""
    return {
        "subjects": len(rows),
        "oracle_wins_every_subject": all(r["oracle_wins"] for r in rows),
        "fitted_beats_santos_every_subject": all(r["fitted_beats_santos"] for r in rows),
        "oracle_all_markers_max_mm": max(r["all_markers_mm"]["oracle"] for r in rows),
        "oracle_angle_error_median_max_deg": max(r["oracle_angle_error_median_deg"] for r in rows),
        "rows": rows,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--subjects", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--clean", action="store_true", help="artefact-free trials")
    ap.add_argument("--simulator", choices=("ours", "myohand"), default="ours")
    ap.add_argument("--grasp-only", action="store_true", help="fit the grasp alone")
    ap.add_argument("--json", type=Path, default=RESULT, help="the file this run's entry goes to")
    args = ap.parse_args()
    skin = SkinArtefacts.none() if args.clean else None
    if args.simulator == "myohand":
        from handmodel.simulate import myohand as simulator
    else:
        simulator = synth
    print(f"{args.simulator}, {'artefact-free' if args.clean else 'default artefacts'}, fit on "
          f"{'grasp' if args.grasp_only else 'grasp + calibration'}; load average "
          f"{os.getloadavg()[0]:.1f}")  # fmt: skip
    print("| subject | oracle, all | fitted, all | SANTOS, all | oracle, tip out | fitted, tip out "
          "| SANTOS, tip out | oracle <= fitted + 0.05, both | fitted < SANTOS, both "
          "| oracle IK angle error median / max (deg) |")  # fmt: skip
    print("|---|---:|---:|---:|---:|---:|---:|---|---|---|")
    ev = None
    rows = []
    t0, c0 = time.time(), time.process_time()
    cases = simulator.simulate_study(args.subjects, args.seed, "right", None, skin, True)
    for sim, cal in cases:
        trials = [sim.trial] if args.grasp_only else [sim.trial, cal.trial]
        fit = fit_trial(trials, subject=sim.truth.subject)
        ev = evaluate(sim.trial, fit.params, sim.truth.hand_length_m, sim.truth.hand_breadth_m,
                      truth=oracle_hand(sim))  # fmt: skip
        o, m, b = ev.oracle, ev.model, ev.baseline
        names = o.posture.joint_names
        if args.simulator == "myohand":
            true_q = simulator.true_joint_angles(sim, names)
        else:
            true_q = sim.q[:, [sim.joint_names.index(n) for n in names]]
        q_err = np.degrees(np.abs(o.posture.q - true_q))
        all_ = (o.grand_mean_mm, m.grand_mean_mm, b.grand_mean_mm)
        out = (o.tip_left_out_grand_mean_mm, m.tip_left_out_grand_mean_mm,
               b.tip_left_out_grand_mean_mm)  # fmt: skip
        wins = all_[0] <= all_[1] + 0.05 and out[0] <= out[1] + 0.05
        beats = all_[1] < all_[2] and out[1] < out[2]
        hands = ("oracle", "fitted", "santos")
        rows.append({
            "subject": sim.truth.subject,
            "all_markers_mm": dict(zip(hands, map(float, all_))),
            "tip_left_out_mm": dict(zip(hands, map(float, out))),
            "oracle_wins": bool(wins),
            "fitted_beats_santos": bool(beats),
            "oracle_angle_error_median_deg": float(np.median(q_err)),
            "oracle_angle_error_max_deg": float(q_err.max()),
        })  # fmt: skip
        cells = " | ".join(f"{v:.3f}" for v in (*all_, *out))
        print(f"| {sim.truth.subject} | {cells} | {'yes' if wins else 'NO'} | "
              f"{'yes' if beats else 'NO'} | {np.median(q_err):.2f} / {q_err.max():.2f} |",
              flush=True)  # fmt: skip
    print(f"\nwall {time.time() - t0:.0f} s, CPU {time.process_time() - c0:.0f} s; load average "
          f"{os.getloadavg()[0]:.1f}")  # fmt: skip
    print(ev.table())
    data = json.loads(args.json.read_text(encoding="utf-8")) if args.json.exists() else {}
    data[config_key(args.simulator, args.clean, args.grasp_only)] = {
        "seed": args.seed,
        "load_average": os.getloadavg()[0],
        **summary(rows),
    }
    args.json.write_text(json.dumps(data, indent=2, sort_keys=True) + "\n", encoding="utf-8")


if __name__ == "__main__":
    main()
