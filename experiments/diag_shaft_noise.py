#!/usr/bin/env python
"""How the marker noise limits the shaft protocol: its error against the noise's SD, with more
calibration trials, and split into a systematic part and a spread over noise draws.

Result: docs/results/shaft_noise.md and docs/results/shaft_noise.json.

Usage: python experiments/diag_shaft_noise.py [--subjects 8] [--seed 0]
       [--out docs/results/shaft_noise.md] [--force]

On our simulator the shaft protocol's finger phalanges are 0.53 mm off (grasp + calibration,
default artefacts, docs/results/coverage_shaft.md) and 0.09 mm without any artefact
(docs/results/myohand_shaft.md). This fits the benchmark's trials (right hands, the shaft
marker set, grasp + calibration, default options, no intervals unless stated) with the
marker noise's SD varied, alone (every other artefact off) and with the default artefacts; with
one and with three calibration trials of the same hand (each its own noise draw); and the same
noise-free trials with four independent noise draws added, whose mean error is the
noise's systematic part and whose spread over the draws its random part, beside the SD the
fit's intervals give it ("frames"). MyoHand's rows vary the noise under its default artefacts.
Last, the fit's 0.1 s moving average against a zero-lag Butterworth low-pass (the filter of
gait analysis) at two cutoffs, on both simulators (a diagnostic: it replaces the fit's filter).
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import dataclasses  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402
from unittest import mock  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

import numpy as np  # noqa: E402
from bench_coverage import MARKER_SPEC  # noqa: E402
from benchrun import cohort_study, signed, write_results  # noqa: E402
from benchrun import machine as benchrun_machine  # noqa: E402

from handmodel.estimate import markerfit, shaftfit, uncertainty  # noqa: E402
from handmodel.estimate.fit import fit_trial  # noqa: E402
from handmodel.estimate.result import FitOptions  # noqa: E402
from handmodel.estimate.uncertainty import REPLICATES  # noqa: E402
from handmodel.names import DIGITS, FINGERS, digit_markers, shaft_markers  # noqa: E402
from handmodel.simulate import shaft, studies, synth  # noqa: E402
from handmodel.simulate.synth import SkinArtefacts  # noqa: E402

NOISE_ONLY = dict(sliding_m_per_rad=0.0, sliding_sd_m_per_rad=0.0, compression=0.0, gaps=False,
                  shaft_sliding_m_per_rad=0.0, shaft_sliding_sd_m_per_rad=0.0)  # fmt: skip
"""Every artefact but the noise off."""


def finger_errors_mm(fit, truth) -> np.ndarray:
    """The 12 finger phalanges' errors (4, 3) in mm."""
    return 1e3 * np.array(
        [np.subtract(fit.params.digit(d).lengths_m, truth.digit(d).lengths_m) for d in FINGERS]
    )


def summary(errors: list[np.ndarray]) -> dict:
    e = np.array(errors)  # (subjects, 4, 3)
    return {"rms_mm": float(np.sqrt(np.mean(e**2))),
            "bias_per_segment_mm": e.mean(axis=(0, 1)).round(4).tolist(),
            "pairs": int(e.size)}  # fmt: skip


def noise_rows(simulator: str, noise_mm: float, alone: bool, n: int, seed: int) -> dict:
    """The benchmark's cohort at this noise, every other artefact off (``alone``) or default."""
    skin = SkinArtefacts(noise_m=noise_mm * 1e-3, **(NOISE_ONLY if alone else {}))
    study = studies.simulate_study(n, seed, "right", MARKER_SPEC, skin, True, simulator, "shaft")
    errs = [finger_errors_mm(fit_trial([g.trial, c.trial], options=FitOptions()), g.truth)
            for g, c in study]  # fmt: skip
    return summary(errs)


def butterworth(cutoff_hz: float, order: int = 4):
    """A replacement for ``shaftfit.smoothed``: the same markers, each run between gaps
    filtered forward and backward by a Butterworth low-pass of ``order`` (scipy)."""
    from scipy.signal import butter, sosfiltfilt

    def smoothed(trial, trial_frames=()):
        if shaftfit.shaft_chains(trial, DIGITS) is None:
            return trial
        sos = butter(order, cutoff_hz / (trial.rate_hz / 2.0), output="sos")
        labels = {m for d in shaftfit.FITTED_DIGITS for m in (*digit_markers(d), *shaft_markers(d))}
        frames = list(trial_frames) if sum(trial_frames or ()) == trial.n_frames else [
            trial.n_frames]  # fmt: skip
        x = np.array(trial.positions_m)
        for i, lab in enumerate(trial.labels):
            if lab not in labels:
                continue
            start = 0
            for n in frames:
                col = x[start : start + n, i]  # (n, 3), a view
                ok = np.isfinite(col).all(axis=1)
                edges = np.flatnonzero(np.diff(np.concatenate([[0], ok.astype(int), [0]])))
                for a, b in zip(edges[::2], edges[1::2]):  # each run of frames with the marker
                    if b - a > 3 * (2 * len(sos) + 1):
                        col[a:b] = sosfiltfilt(sos, col[a:b], axis=0)
                start += n
        return dataclasses.replace(trial, positions_m=x)

    return smoothed


def filter_rows(simulator: str, cutoff_hz: float, n: int, seed: int) -> dict:
    """The default artefacts with a Butterworth at ``cutoff_hz`` instead of the fit's filter
    (the fit's own is the first table's default row at 0.3 mm)."""
    f = butterworth(cutoff_hz)
    with mock.patch.object(markerfit, "smoothed", f), mock.patch.object(uncertainty, "smoothed", f):
        return noise_rows(simulator, SkinArtefacts().noise_m * 1e3, False, n, seed)


def calibration_rows(n: int, seed: int, counts=(1, 3)) -> dict[int, dict]:
    """Our simulator, default artefacts: the grasp with 1 or 3 calibration trials of the same
    hand (same skin, same shaft markers, each trial its own motion timing and noise)."""
    skin = SkinArtefacts()
    out = {k: [] for k in counts}
    for i, child in enumerate(np.random.SeedSequence(seed).spawn(n)):
        grasp_seed, _ = child.spawn(2)
        rng = np.random.default_rng(grasp_seed)  # as synth.simulate_study draws a subject
        truth = synth.sample_subject(rng, f"S{i + 1:02d}", "right")
        excursions = synth.skin_excursions(rng, skin)
        grasp = synth.simulate_grasp(truth, rng, MARKER_SPEC, skin, excursions)
        placement = shaft.sample_shaft_placement(np.random.default_rng([seed, i, 0]), truth, skin)
        trials = [shaft.add_shaft_markers(grasp, placement, np.random.default_rng([seed, i, 1]),
                                          skin).trial]  # fmt: skip
        for k in range(max(counts)):
            cal = synth.simulate_calibration(truth, np.random.default_rng([seed, i, 10 + k]),
                                             MARKER_SPEC.rate_hz, skin=skin,
                                             excursions=excursions)  # fmt: skip
            trials.append(shaft.add_shaft_markers(cal, placement,
                                                  np.random.default_rng([seed, i, 20 + k]),
                                                  skin).trial)  # fmt: skip
        for k in counts:
            out[k].append(finger_errors_mm(fit_trial(trials[: 1 + k], options=FitOptions()),
                                           truth))  # fmt: skip
    return {k: summary(v) for k, v in out.items()}


def draw_rows(n: int, seed: int, noise_mm: float = 0.3, draws: int = 4) -> dict:
    """Noise-free trials of our simulator with ``draws`` noise draws added: the mean error over
    the draws (the noise's systematic part) and the SD over them (its random part), against
    the SD the intervals give the lengths for frame noise (the fit's ``frames`` source)."""
    study = studies.simulate_study(n, seed, "right", MARKER_SPEC, SkinArtefacts.none(), True,
                                   "ours", "shaft")  # fmt: skip
    rng = np.random.default_rng([seed, 7])
    means, sds, frames = [], [], []
    for g, c in study:
        errs = []
        for k in range(draws):
            trials = [dataclasses.replace(s.trial, positions_m=s.trial.positions_m
                                          + rng.normal(0.0, noise_mm * 1e-3,
                                                       s.trial.positions_m.shape))
                      for s in (g, c)]  # fmt: skip
            opts = FitOptions(bootstrap=REPLICATES if k == 0 else 0, seed=k)
            fit = fit_trial(trials, options=opts)
            errs.append(finger_errors_mm(fit, g.truth))
            if k == 0:
                by = [fit.params.digit(d).links_sd_by_source_m for d in FINGERS]
                frames.append([1e3 * np.array(b["frames"][1:]) for b in by])
        e = np.array(errs)
        means.append(e.mean(axis=0))
        sds.append(e.std(axis=0, ddof=1))
    m, s, f = np.array(means), np.array(sds), np.array(frames)
    return {
        "noise_mm": noise_mm,
        "draws": draws,
        "subjects": n,
        "systematic_rms_mm": float(np.sqrt(np.mean(m**2))),
        "systematic_bias_per_segment_mm": m.mean(axis=(0, 1)).round(4).tolist(),
        "spread_rms_mm": float(np.sqrt(np.mean(s**2))),
        "frames_source_rms_mm": float(np.sqrt(np.mean(f**2))),
    }


def main(argv: list[str] | None = None) -> int:
    args, json_path, t0, load = cohort_study(__doc__, 8, "docs/results/shaft_noise.md", argv)
    n, seed = args.subjects, args.seed
    rows = []
    for simulator, alone, levels in (("ours", True, (0.0, 0.15, 0.3, 0.6)),
                                     ("ours", False, (0.0, 0.15, 0.3)),
                                     ("myohand", False, (0.0, 0.15, 0.3))):  # fmt: skip
        for noise in levels:
            r = noise_rows(simulator, noise, alone, n, seed)
            rows.append({"simulator": simulator, "artefacts": "noise only" if alone else "default",
                         "noise_mm": noise, **r})  # fmt: skip
            print(rows[-1], file=sys.stderr)
    cal = calibration_rows(n, seed)
    print(cal, file=sys.stderr)
    draws = draw_rows(max(2, n // 2), seed)
    print(draws, file=sys.stderr)
    filters = []
    default_noise_mm = SkinArtefacts().noise_m * 1e3
    for simulator in ("ours", "myohand"):
        (fits,) = [{k: r[k] for k in ("rms_mm", "bias_per_segment_mm", "pairs")} for r in rows
                   if r["simulator"] == simulator and r["artefacts"] == "default"
                   and np.isclose(r["noise_mm"], default_noise_mm)]  # fmt: skip
        for cutoff in (None, 4.0, 6.0):
            r = fits if cutoff is None else filter_rows(simulator, cutoff, n, seed)
            name = "moving average 0.1 s (the fit's)" if cutoff is None else (
                f"Butterworth 4th order, {cutoff:g} Hz, zero lag")  # fmt: skip
            filters.append({"simulator": simulator, "filter": name, "cutoff_hz": cutoff, **r})
            print(filters[-1], file=sys.stderr)
    machine = benchrun_machine()
    seg = signed

    lines = [
        "# How the marker noise limits the shaft protocol",
        "",
        f"Produced by `python experiments/diag_shaft_noise.py --subjects {n} --seed {seed}` "
        f"({machine}, one core, load average {load:.1f}; {time.perf_counter() - t0:.0f} s). "
        "The coverage benchmark's trials (its first subjects, right hands, the `shaft` marker "
        "set, the 10 s grasp at 60 Hz with the 3.9 s calibration motion), every fit with the "
        "default options (the trials filtered by the fit's 0.1 s moving average, "
        "docs/method.md) and no intervals; the 12 finger phalanges of every subject, the ones "
        "the shaft markers identify. Noise: white, per coordinate, SD as given.",
        "",
        "## The error against the noise",
        "",
        "| simulator | other artefacts | noise SD mm | pairs | RMS error mm | bias prox / mid / "
        "dist mm |",
        "|---|---|---:|---:|---:|---|",
    ]
    for r in rows:
        other = "off" if r["artefacts"] == "noise only" else "default"
        lines.append(f"| {r['simulator']} | {other} | {r['noise_mm']:.2f} | {r['pairs']} | "
                     f"{r['rms_mm']:.3f} | {seg(r['bias_per_segment_mm'])} |")  # fmt: skip
    lines += [
        "",
        "## More calibration trials (ours, default artefacts, 0.3 mm)",
        "",
        "The grasp with one or three calibration trials of the same hand (same skin and shaft "
        "markers; each trial its own timing and noise). The shaft markers are drawn apart from "
        "the benchmark's (`calibration_rows`), so the one-trial row differs from the first "
        "table's by sampling alone.",
        "",
        "| calibration trials | pairs | RMS error mm | bias prox / mid / dist mm |",
        "|---:|---:|---:|---|",
    ]
    for k, r in cal.items():
        lines.append(f"| {k} | {r['pairs']} | {r['rms_mm']:.3f} | "
                     f"{seg(r['bias_per_segment_mm'])} |")  # fmt: skip
    d = draws
    lines += [
        "",
        f"## Systematic and random parts (ours, {d['noise_mm']:.1f} mm of noise alone)",
        "",
        f"{d['subjects']} noise-free grasp + calibration pairs, each with {d['draws']} noise "
        "draws added. Systematic: the error's mean over the draws (it still holds a "
        f"1/sqrt({d['draws']}) share of the random part); random: its SD over the draws; "
        "frames: the SD the fit's intervals give each length for frame noise (first draw).",
        "",
        "| systematic RMS mm | systematic bias prox / mid / dist mm | random RMS mm | "
        "intervals' frames SD (RMS) mm |",
        "|---:|---|---:|---:|",
        f"| {d['systematic_rms_mm']:.3f} | {seg(d['systematic_bias_per_segment_mm'])} | "
        f"{d['spread_rms_mm']:.3f} | {d['frames_source_rms_mm']:.3f} |",
        "",
        "## The filter (default artefacts, 0.3 mm)",
        "",
        "| simulator | filter | pairs | RMS error mm | bias prox / mid / dist mm |",
        "|---|---|---:|---:|---|",
    ]
    for r in filters:
        lines.append(f"| {r['simulator']} | {r['filter']} | {r['pairs']} | {r['rms_mm']:.3f} | "
                     f"{seg(r['bias_per_segment_mm'])} |")  # fmt: skip
    lines.append("")
    data = {"machine": machine, "subjects": n, "seed": seed, "rows": rows,
            "calibrations": {str(k): v for k, v in cal.items()}, "draws": draws,
            "filters": filters}  # fmt: skip
    return write_results(args.out, json_path, "\n".join(lines), data, args.force)


if __name__ == "__main__":
    raise SystemExit(main())
