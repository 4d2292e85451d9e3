"""A study: many subjects through fit, export, evaluation, viewer and the Table 2 report.

``run_demo`` is the paper's experiment on simulated subjects; ``viewer_data`` turns one
evaluation into what the viewer draws.
"""

from __future__ import annotations

import dataclasses
import json
import time
import warnings
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import DependencyError
from ..estimate.fit import fit_trial
from ..estimate.result import FitOptions, FitResult
from ..evaluation import report
from ..evaluation.accuracy import Evaluation, evaluate, missing_markers_text
from ..export.bones import bone_mesh_files, mesh_folder_of, write_bone_meshes
from ..export.mjcf import urdf_to_mjcf
from ..export.urdf import render_export_urdf
from ..hand.landmarks import to_frame
from ..hand.model import HandModel
from ..hand.template import render_urdf
from ..output import check_outputs, output_set, write_atomic
from ..simulate import synth
from ..trials.markers import MarkerTrial


@dataclass(frozen=True)
class SubjectResult:
    """Everything produced for one subject: the fit, the evaluation and the files."""

    subject: str
    fit: FitResult = field(repr=False)
    evaluation: Evaluation = field(repr=False)
    files: dict[str, Path]


@dataclass(frozen=True)
class StudyResult:
    """A whole study: per-subject results and the report files."""

    subjects: list[SubjectResult]
    files: dict[str, Path]
    seconds: float
    summary: dict


def ball_in_palm(truth_arrays, posture) -> tuple[np.ndarray, float] | None:
    """The simulated ball's centre per frame in a posture's (estimated) palm frame, and its
    radius, from a simulated trial's truth arrays (``SimulatedTrial.truth_arrays``, the
    ``.truth.npz``); None without a ball."""
    if not truth_arrays or "ball_centre_in_palm_m" not in truth_arrays:
        return None
    centre = np.asarray(truth_arrays["ball_centre_in_palm_m"], dtype=float)
    radius = float(np.asarray(truth_arrays.get("ball_radius_m", 0.025)))  # older files: 50 mm
    if not (np.isfinite(centre).all() and np.isfinite(radius) and radius > 0):
        return None
    lab = np.einsum("tij,j->ti", truth_arrays["palm_rotation"], centre)
    lab = lab + truth_arrays["palm_origin_m"]
    return to_frame(lab, posture.palm_rotation, posture.palm_origin_m), radius


def viewer_data(
    trial: MarkerTrial, evaluation: Evaluation, title: str | None = None, truth_arrays=None
):
    """The :class:`handmodel.apps.viewer.ViewerData` of an evaluated trial (with the ball of a
    simulated grasp when its ``truth_arrays`` are given): the markers the hand was posed on,
    then the trial's others (a shaft or cluster protocol's), in the posture's palm frame."""
    from .viewer import ViewerData

    post = evaluation.posture
    ball = ball_in_palm(truth_arrays, post)
    base = evaluation.baseline.posture
    column = {n: i for i, n in enumerate(base.joint_names)}
    baseline_q = base.q[:, [column[n] for n in post.joint_names]]  # in the posture's order
    markers, labels = post.markers_in_palm_m, post.marker_labels  # what it was posed on
    extra = [lab for lab in trial.labels if lab not in labels]  # a protocol's shaft, clusters
    if extra and post.q.shape[0] == trial.n_frames:
        lab_m = np.stack([trial.marker(lab) for lab in extra], axis=1)
        in_palm = to_frame(lab_m, post.palm_rotation, post.palm_origin_m)
        markers, labels = np.concatenate([markers, in_palm], axis=1), (*labels, *extra)
    return ViewerData(
        q=post.q,
        joint_names=post.joint_names,
        markers_m=markers,
        marker_labels=labels,
        measured_tips_m=post.tips_in_palm_m,
        predicted_tips_m=evaluation.model.predicted_tips_m,
        rate_hz=trial.rate_hz,
        title=title or f"{evaluation.subject} - {evaluation.trial}",
        error_table=evaluation.to_dict(),
        baseline_q=baseline_q,
        ball_centres_m=None if ball is None else ball[0],
        ball_radius_m=None if ball is None else ball[1],
    )


def trial_view(trial: MarkerTrial, params, urdf: str | None, path: Path, baseline: bool):
    """What ``handmodel view`` shows: the hand, the viewer data and the baseline ghost (or None).

    The trial is evaluated (the panel's table); a simulated trial's truth file adds its ball;
    a trial without the markers the evaluation needs says why under the table.
    """
    ev = evaluate(trial, params, trial_name=path.name)
    truth = synth.load_truth(path)
    data = viewer_data(trial, ev, truth_arrays=None if truth is None else truth[1])
    if lacking := missing_markers_text(trial, path.name):
        data = dataclasses.replace(data, table_note=lacking)
    if not baseline:  # no ghost hand, no ghost posture
        data = dataclasses.replace(data, baseline_q=None)
    model = HandModel(urdf, params) if urdf is not None else HandModel.from_parameters(params)
    return model, data, HandModel.from_parameters(ev.baseline_params) if baseline else None


def write_subject_outputs(
    trial: MarkerTrial,
    fit: FitResult,
    evaluation: Evaluation,
    out_dir: Path,
    force: bool,
    viewer: bool = True,
    truth_arrays: dict | None = None,
) -> dict[str, Path]:
    """Parameters, URDF, MJCF, evaluation JSON and viewer page of one subject."""
    sid = fit.params.subject
    urdf = render_urdf(fit.params)
    paths = subject_paths(out_dir, sid)
    files = {k: paths[k] for k in ("params", "urdf", "mjcf", "evaluation")}
    fit.params.save(files["params"], force=force)
    meshes = mesh_folder_of(files["urdf"])  # the bones, beside the URDF and the MJCF
    boned = render_export_urdf(fit.params, "bones", f"{meshes.name}/")
    write_bone_meshes(fit.params, meshes, force=force)
    write_atomic(files["urdf"], boned, force=force)
    try:
        assets = {f"{meshes.name}/{n}": b for n, b in bone_mesh_files(fit.params).items()}
        write_atomic(files["mjcf"], urdf_to_mjcf(boned, assets), force=force)
    except DependencyError as exc:  # mujoco is an optional extra
        warnings.warn(f"no MJCF for {sid}: {exc}", stacklevel=2)
        del files["mjcf"]
    write_atomic(files["evaluation"], evaluation.to_json(), force=force)
    if viewer:
        from .viewer import write_html

        files["viewer"] = paths["viewer"]
        baseline = HandModel.from_parameters(evaluation.baseline_params)
        write_html(
            HandModel(urdf, fit.params),
            viewer_data(trial, evaluation, truth_arrays=truth_arrays),
            files["viewer"],
            baseline_model=baseline,
            force=force,
        )
    return files


REPORT_FILES = ("table2.md", "table2.png", "error_over_time.png", "summary.json")


def subject_paths(out_dir: Path, sid: str) -> dict[str, Path]:
    """Where the demo writes one subject's files."""
    return {
        "trial": out_dir / "trials" / f"{sid}.trc",
        "calibration_trial": out_dir / "trials" / f"{sid}_cal.trc",
        "params": out_dir / "models" / f"{sid}.params.json",
        "urdf": out_dir / "models" / f"{sid}.urdf",
        "mjcf": out_dir / "models" / f"{sid}.mjcf.xml",
        "evaluation": out_dir / "evaluation" / f"{sid}.json",
        "viewer": out_dir / "viewer" / f"{sid}.html",
    }


def _planned(out_dir: Path, subjects: Iterable[str], viewer: bool, calibration: bool) -> list[Path]:
    paths = [out_dir / name for name in REPORT_FILES]
    for sid in subjects:
        for key, path in subject_paths(out_dir, sid).items():
            if (key != "viewer" or viewer) and (key != "calibration_trial" or calibration):
                paths.append(path)
    return paths


def run_demo(
    out_dir: str | Path = "out/demo",
    n_subjects: int = 5,
    seed: int = 0,
    force: bool = False,
    viewer: bool = True,
    options: FitOptions | None = None,
    progress: bool = True,
    calibration: bool = True,
) -> StudyResult:
    """The paper's experiment on simulated subjects, end to end.

    Simulates ``n_subjects`` ball-grasp trials (50 mm ball, 60 Hz) and, with ``calibration``,
    a joint-by-joint calibration motion per subject; fits each subject (on both trials),
    writes its parameters, URDF, MJCF and viewer page, evaluates it on the grasp against the
    SANTOS baseline and the oracle, and writes the Table 2 reproduction (Markdown, figures).

    All files are written together at the end (an interruption leaves the previous set).

    Raises:
        OutputExistsError: an output exists and ``force`` is false (checked before any work).
        OutputError: an output cannot be written (a folder or special file in the way).
    """

    t0 = time.perf_counter()
    out_dir = Path(out_dir)
    ids = [f"S{i + 1:02d}" for i in range(n_subjects)]
    check_outputs(_planned(out_dir, ids, viewer, calibration), out_dir, force)
    with output_set(force):  # every file appears at the end, or none does
        return _run_demo(out_dir, n_subjects, seed, force, viewer, options, progress,
                         calibration, t0)  # fmt: skip


def _run_demo(out_dir, n_subjects, seed, force, viewer, options, progress, calibration, t0):
    from tqdm import tqdm

    options = options or FitOptions(seed=seed)
    study = synth.simulate_study(n_subjects, seed, calibration=calibration)
    sims = [grasp for grasp, _ in study]
    results: list[SubjectResult] = []
    bar = tqdm(study, desc="subjects", unit="subject", disable=not progress, leave=False)
    for sim, cal in bar:
        sid = sim.truth.subject
        bar.set_postfix_str(f"{sid}: simulate")
        paths = subject_paths(out_dir, sid)
        trial_path = paths["trial"]
        files = {
            "trial": trial_path,
            **dict(zip(("truth", "truth_arrays"), synth.truth_paths(trial_path))),
        }
        synth.write_simulated(sim, trial_path, force=force)
        fit_trials = [sim.trial]
        if cal is not None:
            files["calibration_trial"] = paths["calibration_trial"]
            synth.write_simulated(cal, files["calibration_trial"], force=force)
            fit_trials.append(cal.trial)
        bar.set_postfix_str(f"{sid}: fit")
        fit = fit_trial(fit_trials, subject=sid, options=options)
        bar.set_postfix_str(f"{sid}: evaluate")
        ev = evaluate(
            sim.trial,
            fit.params,
            sim.truth.hand_length_m,
            sim.truth.hand_breadth_m,
            truth=sim.oracle_hand(),  # the whole true hand, as truth.json and the benchmarks
            trial_name=trial_path.name,
        )
        bar.set_postfix_str(f"{sid}: write model and viewer")
        files.update(
            write_subject_outputs(
                sim.trial, fit, ev, out_dir, force, viewer, truth_arrays=sim.truth_arrays()
            )
        )
        results.append(SubjectResult(sid, fit, ev, files))
    bar.close()
    evaluations = [r.evaluation for r in results]
    files = {
        "table2_md": report.write_markdown(
            report.table2_markdown(
                evaluations, f"# Table 2, reproduced on {n_subjects} simulated subjects"
            ),
            out_dir / "table2.md",
            force=force,
        ),
        "table2_png": report.table2_figure(evaluations, out_dir / "table2.png", force=force),
        "error_over_time_png": report.error_over_time_figure(
            evaluations[0], sims[0].trial.rate_hz, out_dir / "error_over_time.png", force=force
        ),
    }
    summary = study_summary(results, sims)
    files["summary"] = write_atomic(  # no timings in the file: the same seed, the same files
        out_dir / "summary.json", json.dumps(summary, indent=2) + "\n", force=force
    )
    seconds = time.perf_counter() - t0
    summary["fit_seconds_per_subject"] = float(np.mean([r.fit.seconds for r in results]))
    summary["seconds"] = round(seconds, 2)
    return StudyResult(results, files, seconds, summary)


def study_summary(results: list[SubjectResult], sims: list[synth.SimulatedTrial]) -> dict:
    """Accuracy of lengths and fingertips over a simulated cohort (mm), both methods."""
    from ..names import DIGITS

    def length_rms(getter) -> float:
        errs = [
            getter(r).digit(d).lengths_m[i] - s.truth.digit(d).lengths_m[i]
            for r, s in zip(results, sims)
            for d in DIGITS
            for i in range(3)
        ]
        return float(np.sqrt(np.mean(np.square(errs))) * 1000)

    evaluations = [r.evaluation for r in results]
    grand = {  # Table 2's grand mean I-V: the mean of the digit means pooled over all frames
        row: float(np.mean([m for m, _, _ in report.pooled(evaluations, row).values()]))
        for row in ("model", "baseline", "oracle")
    }
    out = {
        "subjects": [r.subject for r in results],
        "method": results[0].fit.method,
        "phalanx_length_rms_mm": {"default": length_rms(lambda r: r.fit.params)},
        "fingertip_grand_mean_mm": grand,
        "model_to_oracle_ratio": grand["model"] / grand["oracle"],
    }
    if results[0].fit.esm is not None:
        out["phalanx_length_rms_mm"]["esm"] = length_rms(lambda r: r.fit.esm.params)
    return out
