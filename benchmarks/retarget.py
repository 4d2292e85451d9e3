"""dex-retargeting drives the subject's own hand: keypoints in, the same keypoints back.

Result: docs/results/retarget.md and retarget.json beside it (the README's retargeting section
quotes the JSON's ``summary``).

A retargeting library is a consumer of our URDF: it loads the subject's hand as its *target*
robot and poses it so that chosen links follow 21 MediaPipe-order keypoints. Given the
subject's own simulated keypoints (the simulator's true joint centres and fingertips, expressed
in the hand's root frame, ``forearm``), position retargeting with scaling 1 must bring every
keypoint back: whatever remains is the consumer's loading of our URDF, our link naming, or the
optimizer's stopping rule. Run per simulator (ours, and MyoHand with its oracle hand, whose
per-joint axes are not the standard ones), right and left hand, artefact-free grasps.

Needs the ``retarget`` extra, which brings torch (several GB, so ``make test`` does not install
it)::

    .venv/bin/pip install -e ".[retarget]"
    .venv/bin/python benchmarks/retarget.py [--seconds 2] [--out docs/results/retarget.md]

(``--out X.md`` also writes ``X.json``.)

The configuration used (stated in the result): ``type="position"``, every joint a target
(the wrist's too), no low-pass filter (``low_pass_alpha=-1``: the filter lags the motion by
design), no pull toward the previous frame (``normal_delta=0``) and a tight stopping rule on
nlopt's SLSQP (``ftol_abs=1e-14``); dex-retargeting's defaults are also measured and reported.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from handmodel.errors import DependencyError
from handmodel.export.urdf import export_urdf
from handmodel.hand.model import HandModel
from handmodel.simulate import myohand, synth

#: The URDF link whose origin is each MediaPipe keypoint (0 wrist; 1-4 thumb CMC, MCP, IP, tip;
#: then index, middle, ring, little: MCP, PIP, DIP, tip). A finger's MCP link is the child of
#: its first MCP joint (abduction first in our chain, flexion first in MyoHand's).
THUMB_LINKS = ("thumb_cmc_flex_link", "thumb_mcp_flex_link", "thumb_distal", "thumb_tip")


def mediapipe_links(params) -> list[str]:
    """The 21 link names, in MediaPipe order, whose origins are the hand's keypoints."""
    links = ["palm", *THUMB_LINKS]
    for f in ("index", "middle", "ring", "little"):
        first = "flex" if params.digit(f).mcp_flexion_first else "abd"
        links += [f"{f}_mcp_{first}_link", f"{f}_middle", f"{f}_distal", f"{f}_tip"]
    return links


def _cases(simulator: str, side: str, seconds: float, seed: int):
    """(hand parameters, true q by joint name (T, 25), true keypoints in the palm (T, 21, 3))."""
    spec = synth.GraspSpec(duration_s=seconds, cycles=1)
    rng = np.random.default_rng(seed)
    skin = synth.SkinArtefacts.none()
    if simulator == "ours":
        truth = synth.sample_subject(rng, "S01", side)
        sim = synth.simulate_grasp(truth, rng, spec, skin)
        params, names, q = truth, sim.joint_names, sim.q
    else:
        subject = myohand.sample_subject(rng, "S01", side)
        sim = myohand.simulate_grasp(subject, rng, spec, skin)
        params = myohand.oracle_parameters(sim)
        from handmodel.names import JOINT_NAMES

        names, q = JOINT_NAMES, myohand.true_joint_angles(sim)
    n = sim.q.shape[0]
    centres = np.concatenate([np.zeros((n, 1, 3)), sim.centres_in_palm_m.reshape(n, 20, 3)], 1)
    return params, tuple(names), np.asarray(q), centres


def _retargeter(urdf: Path, links: list[str], defaults: bool):
    try:
        from dex_retargeting.retargeting_config import RetargetingConfig
    except ImportError as exc:  # torch or dex-retargeting missing
        raise DependencyError(
            f"benchmarks/retarget.py needs dex-retargeting and torch ({exc.name} is missing): "
            'pip install -e ".[retarget]"'
        ) from exc
    extra = {} if defaults else {"low_pass_alpha": -1, "normal_delta": 0.0}
    cfg = RetargetingConfig(
        type="position", urdf_path=str(urdf), target_link_names=links,
        target_link_human_indices=np.arange(len(links)), **extra,
    )  # fmt: skip
    rt = cfg.build()
    if not defaults:
        rt.optimizer.opt.set_ftol_abs(1e-14)
    return rt


def run_case(simulator: str, side: str, seconds: float, seed: int, defaults: bool) -> dict:
    """Retarget one artefact-free grasp; keypoint errors (mm) and the keypoints' own check."""
    import pinocchio as pin

    params, names, q_true, centres = _cases(simulator, side, seconds, seed)
    links = mediapipe_links(params)
    with tempfile.TemporaryDirectory() as tmp:
        urdf = export_urdf(params, Path(tmp) / "S01.urdf")
        model = HandModel.from_urdf(urdf)
        ids = [model.model.getFrameId(n) for n in links]
        palm = model.model.getFrameId("palm")

        def keypoints(q: np.ndarray) -> np.ndarray:
            pin.framesForwardKinematics(model.model, model.data, q)
            return np.array([model.data.oMf[i].translation for i in ids])

        rt = _retargeter(urdf, links, defaults)
        order = [rt.joint_names.index(n) for n in model.joint_names]
        gap, errs, t0 = [], [], time.perf_counter()
        for t in range(q_true.shape[0]):
            q = model.as_q(dict(zip(names, q_true[t])))
            pin.framesForwardKinematics(model.model, model.data, q)
            pose = model.data.oMf[palm]
            target = centres[t] @ pose.rotation.T + pose.translation
            gap.append(np.linalg.norm(keypoints(q) - target, axis=1))
            qr = np.asarray(rt.retarget(target), dtype=float)[order]
            errs.append(np.linalg.norm(keypoints(qr) - target, axis=1))
        seconds_taken = time.perf_counter() - t0
    e, g = 1000 * np.array(errs), 1000 * np.array(gap)
    return {
        "simulator": simulator, "side": side, "frames": int(e.shape[0]),
        "truth_gap_max_mm": float(g.max()), "median_mm": float(np.median(e)),
        "p95_mm": float(np.percentile(e, 95)), "max_mm": float(e.max()),
        "ms_per_frame": 1000 * seconds_taken / e.shape[0],
    }  # fmt: skip


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=2.0, help="grasp length (s) at 60 Hz")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=None, help="write the result table (markdown)")
    args = ap.parse_args()
    try:
        rows = [
            run_case(sim, side, args.seconds, args.seed, defaults)
            for defaults in (False, True)
            for sim in ("ours", "myohand")
            for side in ("right", "left")
        ]
    except DependencyError as exc:
        print(f"retarget: {exc}", file=sys.stderr)
        return 2
    load = os.getloadavg()
    lines = [
        "# dex-retargeting on the subject's own hand",
        "",
        "`python benchmarks/retarget.py` (dex-retargeting 0.5.0, position retargeting of the 21",
        "MediaPipe-order keypoints, scaling 1, every joint a target). Keypoints: the simulator's",
        "true joint centres and fingertips of an artefact-free grasp, in the URDF's root frame;",
        "MyoHand's are its own joint anchors, posed on its oracle hand (per-joint axes). 'truth",
        "gap' is how far our URDF's links sit from those keypoints at the true angles (the",
        "keypoints' own check); 'error' how far the retargeted hand's links sit from them.",
        "",
        "| configuration | simulator | side | frames | truth gap max (mm) | error median / 95th /"
        " max (mm) | ms per frame |",
        "|---|---|---|---|---|---|---|",
    ]
    for i, r in enumerate(rows):
        cfg = "defaults" if i >= len(rows) // 2 else "no filter, ftol 1e-14"
        lines.append(
            f"| {cfg} | {r['simulator']} | {r['side']} | {r['frames']} | "
            f"{r['truth_gap_max_mm']:.4f} | {r['median_mm']:.4f} / {r['p95_mm']:.4f} / "
            f"{r['max_mm']:.4f} | {r['ms_per_frame']:.1f} |"
        )
    lines += [
        "",
        "With its defaults dex-retargeting low-pass filters the result (alpha 0.1), pulls each",
        "frame toward the previous one and stops SLSQP at ftol 1e-5 on its Huber loss: fine for",
        "teleoperation, millimetres off for a kinematic check. The first configuration removes",
        "those three and nothing else.",
        "",
        f"Machine: {platform.machine()}, {os.cpu_count()} cores, Python"
        f" {platform.python_version()}, load average {load[0]:.1f}.",
    ]
    text = "\n".join(lines) + "\n"
    print(text)
    if args.out:
        half = len(rows) // 2
        tuned, defaults = rows[:half], rows[half:]
        summary = {
            "tuned_median_mm": max(r["median_mm"] for r in tuned),
            "tuned_max_mm": max(r["max_mm"] for r in tuned),
            "defaults_median_mm": max(r["median_mm"] for r in defaults),
        }
        args.out.write_text(text)
        args.out.with_suffix(".json").write_text(
            json.dumps({"summary": summary, "tuned": tuned, "defaults": defaults}, indent=1) + "\n"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
