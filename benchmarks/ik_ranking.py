"""Does the evaluation rank hands honestly? Oracle, fitted and SANTOS on simulated subjects.

Result: the ranking tables of docs/results/ik.md and the README's oracle / fitted / SANTOS
ranking (printed).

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
import os
import time

import numpy as np

from handmodel.estimate.fit import fit_trial
from handmodel.evaluation.accuracy import evaluate, oracle_hand
from handmodel.simulate import synth
from handmodel.simulate.synth import SkinArtefacts


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--subjects", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--clean", action="store_true", help="artefact-free trials")
    ap.add_argument("--simulator", choices=("ours", "myohand"), default="ours")
    ap.add_argument("--grasp-only", action="store_true", help="fit the grasp alone")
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
        cells = " | ".join(f"{v:.3f}" for v in (*all_, *out))
        print(f"| {sim.truth.subject} | {cells} | {'yes' if wins else 'NO'} | "
              f"{'yes' if beats else 'NO'} | {np.median(q_err):.2f} / {q_err.max():.2f} |",
              flush=True)  # fmt: skip
    print(f"\nwall {time.time() - t0:.0f} s, CPU {time.process_time() - c0:.0f} s; load average "
          f"{os.getloadavg()[0]:.1f}")  # fmt: skip
    print(ev.table())


if __name__ == "__main__":
    main()
