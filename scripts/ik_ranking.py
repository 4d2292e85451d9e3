"""Does the evaluation rank hands honestly? Oracle, fitted and SANTOS on simulated subjects.

Per subject (our simulator, seed 0): fit the grasp and the calibration motion, then evaluate
on the grasp with both error definitions (all markers in the IK; the fingertip left out of
its digit's IK), the oracle with the simulator's own marker model (skin terms included).
Prints one line per subject and the last subject's table.

    .venv/bin/python scripts/ik_ranking.py --subjects 5            # default artefacts
    .venv/bin/python scripts/ik_ranking.py --subjects 5 --clean    # artefact-free
"""

from __future__ import annotations

import argparse

import numpy as np

from handmodel import synth
from handmodel.evaluation import evaluate, oracle_markers
from handmodel.fit import fit_trial
from handmodel.synth import SkinArtefacts


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--subjects", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--clean", action="store_true", help="artefact-free trials")
    args = ap.parse_args()
    skin = SkinArtefacts.none() if args.clean else None
    ev = None
    for sim, cal in synth.simulate_study(args.subjects, args.seed, "right", None, skin, True):
        fit = fit_trial([sim.trial, cal.trial], subject=sim.truth.subject)
        ev = evaluate(sim.trial, fit.params, sim.truth.hand_length_m, sim.truth.hand_breadth_m,
                      truth=sim.truth, truth_markers=oracle_markers(sim))  # fmt: skip
        o, m, b = ev.oracle, ev.model, ev.baseline
        names = o.posture.joint_names
        true_q = sim.q[:, [sim.joint_names.index(n) for n in names]]
        q_err = np.degrees(np.abs(o.posture.q - true_q))
        print(f"{sim.truth.subject}  all markers: oracle {o.grand_mean_mm:.3f} fitted "
              f"{m.grand_mean_mm:.3f} SANTOS {b.grand_mean_mm:.3f} mm | tip left out: oracle "
              f"{o.tip_left_out_grand_mean_mm:.3f} fitted {m.tip_left_out_grand_mean_mm:.3f} "
              f"SANTOS {b.tip_left_out_grand_mean_mm:.3f} mm | oracle IK angle error median "
              f"{np.median(q_err):.3f} max {q_err.max():.2f} deg")  # fmt: skip
    print(ev.table())


if __name__ == "__main__":
    main()
