"""How far is MyoHand's true hand in our model's form from MyoHand? One joint level at a time.

Result: the oracle-structure table of docs/results/ik.md (printed; an investigation of what our
joint structure can represent of MyoHand).

Per MyoHand subject (seed 0, artefact-free), one trial per motion: each joint level of every
digit alone sweeps from the rest posture to the grasp synergy's full grip and back (1 s at
60 Hz), and the whole grasp. For the oracle (:func:`handmodel.simulate.myohand.oracle_parameters`)
it prints the largest marker error at MyoHand's true motion in the oracle's joints
(:func:`handmodel.simulate.myohand.true_joint_angles`), the largest residual of its IK (the best
our structure can do) and the largest IK angle error, each the maximum over the subjects.

    .venv/bin/python experiments/oracle_structure.py --subjects 5
"""

from __future__ import annotations

import argparse

import numpy as np

from handmodel.hand.markermodel import MarkerKinematics
from handmodel.motion.ik import solve
from handmodel.names import DIGIT_JOINTS, DIGITS, JOINT_NAMES
from handmodel.simulate import myohand
from handmodel.simulate.synth import SkinArtefacts

NONE = SkinArtefacts.none()
FINGER_LEVELS = {"finger MCP flexion": "mcp{k}_flexion_r", "finger MCP abduction":
                 "mcp{k}_abduction_r", "finger PIP": "pm{k}_flexion_r",
                 "finger DIP": "md{k}_flexion_r"}  # fmt: skip
THUMB_LEVELS = {"thumb CMC flexion": "cmc_flexion_r", "thumb CMC abduction": "cmc_abduction_r",
                "thumb MP": "mp_flexion_r", "thumb IP": "ip_flexion_r"}  # fmt: skip


def errors(sim) -> tuple[float, float, float, str]:
    """Largest forward error, IK residual (mm) and IK angle error (deg, with its joint)."""
    hand = myohand.oracle_parameters(sim)
    q = myohand.true_joint_angles(sim)
    kin = MarkerKinematics(hand)
    labels, pos = kin.positions(
        {d: q[:, [JOINT_NAMES.index(n) for n in DIGIT_JOINTS[d]]] for d in DIGITS}
    )
    idx = [sim.trial.labels.index(lab) for lab in labels]
    rel = sim.trial.positions_m[:, idx] - sim.palm_origin_m[:, None]
    truth = np.einsum("tji,tmj->tmi", sim.palm_rotation, rel)
    forward = float(np.linalg.norm(pos - truth, axis=-1).max()) * 1e3
    post = solve(sim.trial, hand)
    q_err = np.degrees(np.abs(post.q - myohand.true_joint_angles(sim, post.joint_names)))
    worst = post.joint_names[int(np.argmax(q_err.max(axis=0)))]
    return forward, float(np.nanmax(post.residuals_m)) * 1e3, float(q_err.max()), worst


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--subjects", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    rest, synergy = myohand.model._REST_Q, myohand.model._SYNERGY_Q
    t = np.arange(60) / 60.0
    bump = np.sin(np.pi * t) ** 2
    motions = {"rest posture": ["mcp2_flexion_r"]}
    motions.update({k: [v.format(k=i) for i in range(2, 6)] for k, v in FINGER_LEVELS.items()})
    motions.update({k: [v] for k, v in THUMB_LEVELS.items()})
    rows = {name: [] for name in [*motions, "whole grasp"]}
    study = myohand.simulate_study(args.subjects, args.seed, "right", None, NONE, False)
    for grasp, _ in study:
        subject = grasp.subject_info
        rng = np.random.default_rng(args.seed)
        for name, joints in motions.items():
            # the amplitude: the synergy's at full grip (abduction, which it barely uses:
            # 0.15 rad), none for the rest posture
            amp = {j: 0.15 if name == "finger MCP abduction" else synergy[j] for j in joints}
            gain = 0.0 if name == "rest posture" else 1.0
            q = {j: rest[j] + gain * amp[j] * bump for j in joints}
            rows[name].append(errors(myohand.simulate_motion(subject, q, rng, 60.0, NONE)))
        rows["whole grasp"].append(errors(grasp))
    print(f"MyoHand, artefact-free, {args.subjects} subjects (maximum over them)\n")
    print("| motion | marker error at the true motion (mm) | IK residual (mm) "
          "| IK angle error (deg) |")  # fmt: skip
    print("|---|---:|---:|---|")
    for name, vals in rows.items():
        f, r, a = (max(v[i] for v in vals) for i in range(3))
        worst = max(vals, key=lambda v: v[2])[3]
        print(f"| {name} | {f:.3f} | {r:.3f} | {a:.2f} ({worst}) |")


if __name__ == "__main__":
    main()
