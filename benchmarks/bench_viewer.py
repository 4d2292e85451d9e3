#!/usr/bin/env python
"""Benchmark: how long the viewer takes to write a standalone page of a trial.

Result: docs/results/viewer_speed.md and docs/results/viewer_speed.json.

Usage: python benchmarks/bench_viewer.py [--repeats 3] [--out docs/results/viewer_speed.md]
       [--force]

Per row a trial of a Buchholz hand (hand length 190 mm, breadth 85 mm) at 60 Hz whose
fingers flex and extend, with a baseline ghost, markers over the joints (the paper's 21, or 70
as many as the cluster marker set has) with a gap, and measured tips 3.5 mm off the predicted
ones: the CPU and wall time of ``viewer.build_animation`` (the keyframes) and of
``viewer.write_html`` (the whole page: the keyframes, the scene through a meshcat server on
127.0.0.1, the page), the median of ``--repeats`` runs, and the page's size. A trial longer
than the frame budget (1000) is drawn every k-th frame, as the page does by default. Runs on
one core with BLAS threads pinned to one (set before numpy loads).
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import statistics  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
from benchrun import machine, start, write_results  # noqa: E402

from handmodel import viewer  # noqa: E402
from handmodel.hand.model import HandModel  # noqa: E402
from handmodel.hand.parameters import HandParameters  # noqa: E402
from handmodel.names import DIGITS, FINGERS  # noqa: E402

ROWS = ((600, 21), (600, 70), (1000, 21), (2500, 21))  # (frames, markers)


def trial(model: HandModel, n: int, n_markers: int) -> viewer.ViewerData:
    """The benchmark's trial of ``n`` frames (module doc)."""
    s = 0.5 - 0.5 * np.cos(np.linspace(0.0, 6.0 * np.pi, n))  # three grasps
    q = np.zeros((n, model.nq))
    for f in FINGERS:
        for joint, gain in (("mcp_flex", 1.0), ("pip_flex", 1.2), ("dip_flex", 0.7)):
            q[:, model.q_index(f"{f}_{joint}")] = gain * s
    q[:, model.q_index("thumb_mcp_flex")] = 0.5 * s
    q[:, model.q_index("thumb_ip_flex")] = 0.6 * s
    predicted = model.fingertips(q)
    origins = np.array([list(model.joint_origins_in_palm(qi).values()) for qi in q])
    pick = np.arange(n_markers) % origins.shape[1]
    markers = origins[:, pick] + 0.011 * np.array([0.0, 0.0, 1.0])
    markers = markers + 0.002 * (np.arange(n_markers) // origins.shape[1])[None, :, None]
    markers[n // 3 : n // 3 + 20, 1] = np.nan  # a gap
    cell = {"mean_mm": 3.5, "sd_mm": 0.0, "n": n}
    return viewer.ViewerData(
        q=q,
        joint_names=model.joint_names,
        markers_m=markers,
        marker_labels=tuple(f"M{k:02d}" for k in range(n_markers)),
        measured_tips_m=predicted + np.array([0.002, -0.0015, 0.0025]),
        predicted_tips_m=predicted,
        rate_hz=60.0,
        title="benchmark",
        error_table={"model": {"digits": dict.fromkeys(DIGITS, cell), "grand_mean_mm": 3.5}},
        baseline_q=0.8 * q,
    )


def timed(fn, *args, **kwargs) -> tuple[float, float]:
    """(CPU s, wall s) of ``fn(*args, **kwargs)``."""
    c, w = time.process_time(), time.perf_counter()
    fn(*args, **kwargs)
    return time.process_time() - c, time.perf_counter() - w


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    args, json_path, load = start(ap, "docs/results/viewer_speed.md", argv)
    hand = HandModel.from_parameters(HandParameters.from_buchholz(0.19, 0.085))
    ghost = HandModel.from_parameters(HandParameters.from_buchholz(0.18, 0.08))
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        page = Path(tmp) / "page.html"
        viewer.write_html(hand, trial(hand, 60, 21), page, baseline_model=ghost, force=True)
        for n, n_markers in ROWS:
            data = trial(hand, n, n_markers)
            drawn = data.decimated(viewer.FRAME_BUDGET)
            anim = [timed(viewer.build_animation, hand, drawn, ghost) for _ in range(args.repeats)]
            page_t = [timed(viewer.write_html, hand, data, page, ghost, force=True)
                      for _ in range(args.repeats)]  # fmt: skip
            rows.append({
                "frames": n, "markers": n_markers, "frames_drawn": drawn.n_frames,
                "animation_cpu_s": statistics.median(c for c, _ in anim),
                "page_cpu_s": statistics.median(c for c, _ in page_t),
                "page_wall_s": statistics.median(w for _, w in page_t),
                "page_mb": page.stat().st_size / 1e6,
            })  # fmt: skip
            print(rows[-1], flush=True)
    lines = [
        "# How long the viewer takes to write a page",
        "",
        f"`python benchmarks/bench_viewer.py --repeats {args.repeats}` ({machine()}, one core, "
        f"load average {load:.1f} before, {os.getloadavg()[0]:.1f} after). The trial and what "
        "is timed: the script's doc; the median of its runs.",
        "",
        "| frames (drawn) | markers | keyframes: CPU s | page: CPU s | page: wall s | page MB |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        lines.append(f"| {r['frames']} ({r['frames_drawn']}) | {r['markers']} | "
                     f"{r['animation_cpu_s']:.2f} | {r['page_cpu_s']:.2f} | "
                     f"{r['page_wall_s']:.2f} | {r['page_mb']:.1f} |")  # fmt: skip
    data = {"rows": rows, "machine": machine(), "load_average_1min": load,
            "args": {"repeats": args.repeats}}  # fmt: skip
    return write_results(args.out, json_path, "\n".join(lines) + "\n", data, args.force)


if __name__ == "__main__":
    raise SystemExit(main())
