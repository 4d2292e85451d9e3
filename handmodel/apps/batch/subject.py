"""One subject of a cohort: the key of its inputs (SHA-256 of the input bytes, the settings
and the version), and :func:`run_subject`, a pure function of its :class:`SubjectJob` that writes
the subject's outputs into a staging folder."""

from __future__ import annotations

import csv
import hashlib
import io
import json
import math
import os
import threading
import time
import warnings
from dataclasses import dataclass
from pathlib import Path

from ...errors import DependencyError, HandModelError, TrialError, TrialWarning
from ...estimate.result import LINK_NAMES
from ...names import DIGITS
from ...output import write_atomic
from ...version import __version__
from .spec import LENGTH_COLUMNS, RECORD, RECORD_FORMAT, BatchSettings, SubjectSpec


# ---------------------------------------------------------------------------- the key
def _read_input(path: Path) -> bytes:
    from ...textio import read_regular_file

    try:
        return read_regular_file(path, max_bytes=None)
    except ValueError as exc:
        raise TrialError(str(exc), path) from None
    except FileNotFoundError:
        raise TrialError("no such file", path) from None
    except IsADirectoryError:
        raise TrialError("is a folder, not a trial file", path) from None
    except OSError as exc:
        raise TrialError(f"cannot be read ({exc.strerror or exc})", path) from None


def subject_inputs(spec: SubjectSpec) -> list[Path]:
    """Every file whose bytes a subject's outputs depend on: trials, truth files, marker set."""
    from ...simulate.synth import truth_paths

    files = []
    for trial in spec.trials:
        files.append(trial)
        truth = truth_paths(trial)[0]
        if truth.exists():
            files.append(truth)
    if spec.markerset is not None and spec.markerset.is_file():  # else a built-in name
        files.append(spec.markerset)
    return files


def subject_key(spec: SubjectSpec, settings: BatchSettings) -> tuple[str, list[dict]]:
    """The resume key of a subject (SHA-256, hex) and the inputs it covers (path, sha256).

    Raises:
        TrialError: an input file is missing or unreadable.
    """
    h = hashlib.sha256()

    def feed(tag: str, data: bytes) -> None:
        h.update(tag.encode() + b"\0" + len(data).to_bytes(8, "little") + data)

    described = {
        "subject": spec.subject,
        "side": spec.side,
        "units": spec.units,
        "hand_length_m": spec.hand_length_m,
        "hand_breadth_m": spec.hand_breadth_m,
        "trials": [t.name for t in spec.trials],
        "markerset": None if spec.markerset is None else spec.markerset.name,
    }
    feed("handmodel", __version__.encode())
    feed("settings", json.dumps(settings.to_dict(), sort_keys=True).encode())
    feed("subject", json.dumps(described, sort_keys=True).encode())
    inputs = []
    for path in subject_inputs(spec):
        data = _read_input(path)
        feed(path.name, data)
        inputs.append({"path": str(path), "sha256": hashlib.sha256(data).hexdigest()})
    return h.hexdigest(), inputs


# ---------------------------------------------------------------------------- one subject
@dataclass(frozen=True)
class SubjectJob:
    """Everything one worker needs for one subject; no state is shared between jobs."""

    spec: SubjectSpec
    settings: BatchSettings
    staging_dir: Path


@dataclass(frozen=True)
class SubjectOutcome:
    """What became of one subject.

    Attributes:
        subject: subject id.
        status: "done" (fitted in this run), "skipped" (outputs up to date) or "failed".
        error: one line naming the problem (failed only).
        seconds: wall time of the worker.
        cpu_seconds: CPU time of the worker's process meanwhile (less than ``seconds`` when
            other programs share the cores).
        peak_rss_mb: peak resident memory of the worker's process (MiB).
        worker: where it ran (host:pid).
    """

    subject: str
    status: str
    error: str = ""
    seconds: float = 0.0
    cpu_seconds: float = 0.0
    peak_rss_mb: float = 0.0
    worker: str = ""
    notes: tuple[str, ...] = ()


def _peak_rss_mb() -> float:
    try:
        import resource

        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # KiB on Linux
    except (ImportError, OSError):  # pragma: no cover - not POSIX
        return math.nan


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


def _interval_of(digit_params, i: int) -> tuple[float, float] | None:
    """The 95 % interval of link ``i`` of a digit, where the fit gives one.

    Read from ``DigitParameters.links_ci95_m`` (four (low, high) pairs: palm origin to the
    base joint, then the three segments), which the fit fills when it bootstraps.
    """
    intervals = getattr(digit_params, "links_ci95_m", None)
    if not intervals:
        return None
    low, high = intervals[i]
    return float(low), float(high)


def lengths_rows(fit, spec: SubjectSpec) -> list[dict]:
    """One row per link of every digit: length, interval where present, the estimator it
    comes from (``DigitParameters.links_estimated_by``), Buchholz's length."""
    from ...hand.parameters import HandParameters

    params = fit.params
    given = spec.hand_length_m is not None
    hl = spec.hand_length_m if given else params.hand_length_m
    hb = spec.hand_breadth_m if given else params.hand_breadth_m
    buchholz = HandParameters.from_buchholz(hl, hb, side=params.side)
    rows = []
    for d in DIGITS:
        links = fit.digits[d].links
        came = params.digit(d).links_estimated_by or ("",) * 4
        for i, (name, length) in enumerate(zip(LINK_NAMES[d], params.digit(d).links_m)):
            interval = _interval_of(params.digit(d), i)
            rows.append({
                "subject": params.subject,
                "side": params.side,
                "digit": d,
                "link": name,
                "length_m": f"{length:.9f}",
                "ci95_low_m": "" if interval is None else f"{interval[0]:.9f}",
                "ci95_high_m": "" if interval is None else f"{interval[1]:.9f}",
                "sd_over_frames_m": f"{links[i].sd_m:.9f}",
                "n_frames": links[i].n_frames,
                "constrained": "yes" if links[i].constrained else "no",
                "estimated_by": came[i],
                "hand_length_m": f"{hl:.9f}",
                "hand_length_source": "given" if given else "fit",
                "buchholz_m": f"{buchholz.digit(d).links_m[i]:.9f}",
            })  # fmt: skip
    return rows


def _csv_text(rows: list[dict], columns=LENGTH_COLUMNS) -> str:
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(columns), lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    return buf.getvalue()


def _fit_text(fit) -> str:
    """What ``handmodel fit`` prints: the per-link table, the ESM comparison, the warnings."""
    lines = [f"subject {fit.params.subject} ({fit.params.side} hand), method {fit.method}",
             fit.table()]  # fmt: skip
    if fit.esm is not None:
        lines.append("paper's ESM (method='esm') for comparison:")
        for d, dfit in fit.esm.digits.items():
            lines.append(f"  {d:<7} " + "  ".join(
                f"{lk.name} {lk.length_m * 1e3:.2f}" for lk in dfit.links[1:]))  # fmt: skip
    lines += [f"warning: {w}" for w in fit.warnings]
    return "\n".join(lines) + "\n"


def _file_digest(path: Path) -> str:
    return hashlib.sha256(_read_input(path)).hexdigest()


def _evaluation_names(trials) -> list[str]:
    """One evaluation file name per trial: its file name, made unique by its folder (two
    sessions' ``grasp.c3d``) and, failing that, by its place in the list."""
    names = [p.name for p in trials]
    if len(set(names)) < len(names):
        names = [f"{p.parent.name}-{p.name}" for p in trials]
    if len(set(names)) < len(names):
        names = [f"{i + 1}-{p.name}" for i, p in enumerate(trials)]
    return names


def _check_side(spec, trials) -> None:
    """A side the manifest (or --side) gives must be the side the markers show."""
    from ...estimate.result import infer_side

    if spec.side is None:
        return
    for path, trial in zip(spec.trials, trials):
        try:
            looks = infer_side(trial)
        except HandModelError:
            continue
        if looks != spec.side:
            raise HandModelError(
                f"{path}: the markers look like a {looks} hand but the side given for "
                f"{spec.subject} is {spec.side}; correct the manifest's side (or --side)"
            )


def _write_subject(job: SubjectJob, key: str, inputs: list[dict]) -> tuple[str, ...]:
    """Fit, evaluate and write one subject's outputs into ``job.staging_dir``; returns the
    warnings of the fit and the evaluation."""
    from ...estimate.fit import fit_trial
    from ...evaluation.accuracy import evaluate
    from ...export.bones import bone_mesh_files, mesh_folder_of, write_bone_meshes
    from ...export.mjcf import urdf_to_mjcf
    from ...export.urdf import render_export_urdf
    from ...hand.template import render_urdf
    from ...simulate import synth
    from ...trials.formats import load_trial

    spec, out = job.spec, job.staging_dir
    sid = spec.subject
    with warnings.catch_warnings(record=True) as read_notes:  # kept with the fit's
        warnings.simplefilter("always")
        trials = [load_trial(p, markerset=spec.markerset, units=spec.units, side=spec.side)
                  for p in spec.trials]  # fmt: skip
    _check_side(spec, trials)
    fit = fit_trial(trials, subject=sid, side=spec.side, options=job.settings.options)
    files: dict[str, Path] = {}
    urdf = render_urdf(fit.params)
    files["params"] = fit.params.save(out / f"{sid}.params.json")
    meshes = mesh_folder_of(out / f"{sid}.urdf")  # the bones, beside the URDF and the MJCF
    boned = render_export_urdf(fit.params, "bones", f"{meshes.name}/")
    for name, path in write_bone_meshes(fit.params, meshes).items():
        files[f"mesh:{name}"] = path
    files["urdf"] = write_atomic(out / f"{sid}.urdf", boned)
    notes = [str(w.message) for w in read_notes if issubclass(w.category, TrialWarning)]
    notes += list(fit.warnings)
    try:
        assets = {f"{meshes.name}/{n}": b for n, b in bone_mesh_files(fit.params).items()}
        files["mjcf"] = write_atomic(out / f"{sid}.mjcf.xml", urdf_to_mjcf(boned, assets))
    except DependencyError as exc:  # mujoco is an optional extra
        notes.append(f"no MJCF: {exc}")
    files["fit"] = write_atomic(out / f"{sid}.fit.txt", _fit_text(fit))
    files["lengths"] = write_atomic(out / f"{sid}.lengths.csv", _csv_text(lengths_rows(fit, spec)))
    evaluations = []
    for path, trial, ev_name in zip(spec.trials, trials, _evaluation_names(spec.trials)):
        truth = synth.load_truth(path)
        ev = evaluate(trial, fit.params, spec.hand_length_m, spec.hand_breadth_m,
                      truth=None if truth is None else truth[0], trial_name=path.name)  # fmt: skip
        evaluations.append((path, trial, ev, None if truth is None else truth[1]))
        name = f"evaluation/{ev_name}.json"
        files[name] = write_atomic(out / name, ev.to_json())
        if ev.clipped_frames:
            clipped = ", ".join(f"{k} {v}" for k, v in ev.clipped_frames.items())
            notes.append(f"{ev_name}: frames clipped to joint limits: {clipped}")
    if job.settings.viewer:
        from ...hand.model import HandModel
        from ..study import viewer_data
        from ..viewer import write_html

        _, trial, ev, arrays = evaluations[0]
        files["viewer"] = write_html(
            HandModel(urdf, fit.params), viewer_data(trial, ev, truth_arrays=arrays),
            out / f"{sid}.html",
            baseline_model=HandModel.from_parameters(ev.baseline_params),
        )  # fmt: skip
    record = {
        "format": RECORD_FORMAT,
        "version": 1,
        "handmodel": __version__,
        "subject": sid,
        "key": key,
        "side": fit.params.side,
        "method": fit.method,
        "hand_length_m": spec.hand_length_m,
        "hand_breadth_m": spec.hand_breadth_m,
        "inputs": inputs,
        "settings": job.settings.to_dict(),
        "evaluations": [f"evaluation/{n}.json" for n in _evaluation_names(spec.trials)],
        "files": {str(p.relative_to(out)): _file_digest(p) for p in files.values()},
        "notes": notes,
    }
    write_atomic(out / RECORD, json.dumps(record, indent=2) + "\n")  # written last
    return tuple(notes)


# URDF rendering (xacro's module state, redirected stdout) is not thread-safe: the subjects
# of one process run one at a time; parallelism comes from processes.
_ONE_SUBJECT_PER_PROCESS = threading.Lock()


def run_subject(job: SubjectJob) -> SubjectOutcome:
    """Fit and evaluate one subject into ``job.staging_dir``; never raises for bad input.

    Thread-safe: the subjects of one process (a Dask worker with several threads) run one at
    a time.

    Returns:
        A "done" outcome, or a "failed" one whose ``error`` is one line naming the problem
        (for bad input, the file, marker and frame where the error says them).
    """
    import socket

    sid = job.spec.subject
    where = f"{socket.gethostname()}:{os.getpid()}"
    with _ONE_SUBJECT_PER_PROCESS:
        t0, c0 = time.perf_counter(), time.process_time()
        notes: tuple[str, ...] = ()
        try:
            key, inputs = subject_key(job.spec, job.settings)
            job.staging_dir.mkdir(parents=True, exist_ok=True)
            notes = _write_subject(job, key, inputs)
            status, error = "done", ""
        except HandModelError as exc:
            status, error = "failed", _one_line(exc)
        except Exception as exc:  # a bug must not stop the cohort either; it is reported
            status, error = "failed", _one_line(f"internal error ({type(exc).__name__}: {exc})")
        seconds, cpu = time.perf_counter() - t0, time.process_time() - c0
    return SubjectOutcome(sid, status, error, seconds, cpu, _peak_rss_mb(), where, notes)
