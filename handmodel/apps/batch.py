"""A cohort: many subjects through fit and evaluation, in parallel, resumable, with a report.

A cohort is a folder (one subfolder, or one file-name prefix, per subject) or a manifest (CSV
or TOML). Each subject is one call of :func:`run_subject`, a pure function of its
:class:`SubjectJob` that writes the subject's outputs into a staging folder; the parent then
moves that folder into ``OUT/subjects/ID`` with a rename, so a subject's outputs appear all
at once or not at all. The same function runs in-process (one worker), in a
``concurrent.futures`` process pool, or on a Dask cluster (``scheduler``).

A subject is skipped when its folder holds a record (``batch.json``) whose key, the SHA-256 of
the input bytes (trials, truth files, marker set), the settings and the handmodel version, is
the key of the inputs now, and whose output files are all there unchanged.
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import hashlib
import io
import json
import math
import os
import re
import shutil
import signal
import sys
import threading
import time
import uuid
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

from .. import anthropometry as anth
from ..errors import DependencyError, HandModelError, TrialError
from ..estimate.fit import LINK_NAMES, FitOptions
from ..output import atomic_path, write_atomic
from ..trials import formats
from ..version import __version__

RECORD = "batch.json"
RECORD_FORMAT = "handmodel.apps.batch.subject"
MARKER = ".handmodel-batch"
SUBJECTS_DIR = "subjects"
STAGING_DIR = ".staging"
MANIFEST_SUFFIXES = (".csv", ".toml")
MANIFEST_COLUMNS = (
    "subject",
    "trials",
    "side",
    "markerset",
    "units",
    "hand_length_m",
    "hand_breadth_m",
)
COHORT_FILES = {
    "report": "report.md",
    "table2": "table2.md",
    "lengths": "lengths.csv",
    "figure": "lengths_vs_buchholz.png",
    "summary": "summary.json",
}
LENGTH_COLUMNS = (
    "subject",
    "side",
    "digit",
    "link",
    "length_m",
    "ci95_low_m",
    "ci95_high_m",
    "sd_over_frames_m",
    "n_frames",
    "constrained",
    "hand_length_m",
    "hand_length_source",
    "buchholz_m",
)
TRIAL_SUFFIXES: tuple[str, ...] = getattr(formats, "READ_SUFFIXES", formats.SUFFIXES)
"""The trial files a cohort folder may hold (those :func:`handmodel.trials.formats.load_trial` reads)."""
_SUBJECT_ID = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]*$")
_BLAS_ENV = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


# ---------------------------------------------------------------------------- inputs
@dataclass(frozen=True)
class SubjectSpec:
    """One subject of a cohort: its trials and what is known about it.

    Attributes:
        subject: subject id (letters, digits, ``.``, ``_``, ``-``; names its output folder).
        trials: the subject's trial files, fitted together; each is evaluated.
        side: "right" or "left" (None: from the file or the markers).
        markerset: a marker-set file mapping the lab's labels (None: the default labels).
        units: "m", "cm" or "mm", overriding the files' units.
        hand_length_m, hand_breadth_m: the measured hand, for the Buchholz/SANTOS baseline
            and the lengths figure (None: measured from the markers by the fit).
    """

    subject: str
    trials: tuple[Path, ...]
    side: str | None = None
    markerset: Path | None = None
    units: str | None = None
    hand_length_m: float | None = None
    hand_breadth_m: float | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.subject, str) or not _SUBJECT_ID.match(self.subject):
            raise HandModelError(
                f"subject id {self.subject!r} cannot name a folder; use letters, digits, "
                "'.', '_' and '-', starting with a letter or digit"
            )
        object.__setattr__(self, "trials", tuple(Path(t) for t in self.trials))
        if not self.trials:
            raise HandModelError(f"subject {self.subject} has no trial file")
        if self.side not in (None, "right", "left"):
            raise HandModelError(f"subject {self.subject}: side must be right or left, "
                                 f"not {self.side!r}")  # fmt: skip
        if self.markerset is not None:
            object.__setattr__(self, "markerset", Path(self.markerset))
        if (self.hand_length_m is None) != (self.hand_breadth_m is None):
            raise HandModelError(
                f"subject {self.subject}: give both hand_length_m and hand_breadth_m, or neither"
            )
        for name in ("hand_length_m", "hand_breadth_m"):
            v = getattr(self, name)
            if v is not None and not (math.isfinite(v) and 0.03 < v < 0.4):
                raise HandModelError(f"subject {self.subject}: {name} {v} is not a hand's size "
                                     "in metres")  # fmt: skip


@dataclass(frozen=True)
class BatchSettings:
    """What every subject of a run is fitted and evaluated with (part of the resume key).

    Attributes:
        options: the estimator's settings.
        viewer: also write a viewer page (standalone HTML) of each subject's first trial.
    """

    options: FitOptions = field(default_factory=FitOptions)
    viewer: bool = False

    def to_dict(self) -> dict:
        return {"fit": dataclasses.asdict(self.options), "viewer": self.viewer}


def _is_trial(path: Path) -> bool:
    return (
        path.is_file() and path.suffix.lower() in TRIAL_SUFFIXES and not path.name.startswith(".")
    )


def _prefix(path: Path) -> str:
    """The subject of a trial file in a flat folder: its name up to the first underscore."""
    return path.stem.split("_", 1)[0]


def discover(
    source: str | Path,
    side: str | None = None,
    markerset: str | Path | None = None,
    units: str | None = None,
    exclude: Path | None = None,
) -> list[SubjectSpec]:
    """The subjects of a cohort folder or manifest, sorted by id.

    In a folder, every subfolder that holds trial files is a subject (named after the
    subfolder), and the trial files directly in the folder are grouped by the part of their
    name before the first underscore (``S01.trc`` and ``S01_cal.trc`` are subject S01).
    ``side``, ``markerset`` and ``units`` apply to every subject unless a manifest row says
    otherwise.

    Raises:
        HandModelError: no such folder or manifest, a malformed manifest (one sentence with
            the file, row and field), no subject, or a subject id given twice.
    """
    source = Path(source)
    if not source.exists():
        raise HandModelError(f"{source}: no such folder or manifest")
    defaults = {"side": side, "markerset": markerset, "units": units}
    if source.is_dir():
        specs = _discover_folder(source, defaults, exclude)
    elif source.suffix.lower() in MANIFEST_SUFFIXES:
        specs = _read_manifest(source, defaults)
    else:
        raise HandModelError(
            f"{source}: expected a cohort folder or a manifest (.csv or .toml), "
            f"not '{source.suffix or source.name}'"
        )
    if not specs:
        raise HandModelError(
            f"{source}: no subject found (trial files are {', '.join(TRIAL_SUFFIXES)})"
        )
    seen: dict[str, SubjectSpec] = {}
    for spec in specs:
        if spec.subject in seen:
            raise HandModelError(f"{source}: subject {spec.subject} is given twice")
        seen[spec.subject] = spec
    return sorted(specs, key=lambda s: s.subject)


def _discover_folder(folder: Path, defaults: dict, exclude: Path | None) -> list[SubjectSpec]:
    groups: dict[str, list[Path]] = {}
    specs = []
    for entry in sorted(folder.iterdir()):
        if entry.name.startswith("."):
            continue
        if entry.is_dir():
            if exclude is not None and entry.resolve() == exclude.resolve():
                continue
            trials = sorted(p for p in entry.iterdir() if _is_trial(p))
            if trials:
                specs.append(SubjectSpec(entry.name, tuple(trials), **defaults))
        elif _is_trial(entry):
            groups.setdefault(_prefix(entry), []).append(entry)
    specs += [SubjectSpec(sid, tuple(paths), **defaults) for sid, paths in groups.items()]
    return specs


def _manifest_value(raw, name: str, where: str, base: Path):
    """One manifest field, converted; None when empty."""
    if raw is None or (isinstance(raw, str) and not raw.strip()):
        return None
    if name in ("hand_length_m", "hand_breadth_m"):
        try:
            return float(raw)
        except (TypeError, ValueError):
            raise HandModelError(f"{where}: {name} {raw!r} is not a number (metres)") from None
    if name == "trials":
        items = raw if isinstance(raw, list) else str(raw).split(";")
        paths = tuple(base / str(t).strip() for t in items if str(t).strip())
        return paths or None
    if name == "markerset":  # a file beside the manifest, or a built-in marker set's name
        path = base / str(raw).strip()
        return path if path.exists() or "/" in str(raw) or "." in str(raw) else Path(raw.strip())
    if not isinstance(raw, str):
        raise HandModelError(f"{where}: {name} must be text, not {raw!r}")
    return raw.strip()


def _spec_from_row(row: dict, where: str, base: Path, defaults: dict) -> SubjectSpec:
    unknown = sorted(set(row) - set(MANIFEST_COLUMNS))
    if unknown:
        raise HandModelError(
            f"{where}: unknown field(s) {', '.join(unknown)}; the fields are "
            f"{', '.join(MANIFEST_COLUMNS)}"
        )
    values = {k: _manifest_value(row.get(k), k, where, base) for k in MANIFEST_COLUMNS}
    if values["subject"] is None:
        raise HandModelError(f"{where}: no subject")
    if values["trials"] is None:
        raise HandModelError(f"{where}: subject {values['subject']} has no trials")
    for k, v in defaults.items():
        if values[k] is None and v is not None:
            values[k] = Path(v) if k == "markerset" else v
    try:
        return SubjectSpec(**values)
    except HandModelError as exc:
        raise HandModelError(f"{where}: {exc}") from None


def _read_manifest(path: Path, defaults: dict) -> list[SubjectSpec]:
    base = path.parent
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise HandModelError(f"{path}: cannot be read ({exc})") from None
    if path.suffix.lower() == ".toml":
        try:
            import tomllib
        except ImportError:  # Python 3.10
            import tomli as tomllib
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise HandModelError(f"{path}: not valid TOML ({exc})") from None
        rows = data.pop("subjects", None)
        if not isinstance(rows, list) or not all(isinstance(r, dict) for r in rows):
            raise HandModelError(f"{path}: expected [[subjects]] tables (subject, trials, ...)")
        top = {k: _manifest_value(v, k, f"{path}", base) for k, v in data.items()
               if k in defaults}  # fmt: skip
        unknown = sorted(set(data) - set(defaults))
        if unknown:
            raise HandModelError(
                f"{path}: unknown top-level key(s) {', '.join(unknown)}; the defaults are "
                f"{', '.join(defaults)}"
            )
        merged = {k: defaults[k] if top.get(k) is None else top[k] for k in defaults}
        return [
            _spec_from_row(row, f"{path}, subject {i + 1}", base, merged)
            for i, row in enumerate(rows)
        ]
    lines = [ln for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
    reader = csv.DictReader(lines)
    if reader.fieldnames is None:
        raise HandModelError(f"{path}: empty manifest")
    specs = []
    for i, row in enumerate(reader):
        if None in row:
            raise HandModelError(f"{path}, row {i + 2}: more cells than columns")
        specs.append(_spec_from_row(row, f"{path}, row {i + 2}", base, defaults))
    return specs


# ---------------------------------------------------------------------------- the key
def _read_input(path: Path) -> bytes:
    try:
        return path.read_bytes()
    except FileNotFoundError:
        raise TrialError("no such file", path) from None
    except IsADirectoryError:
        raise TrialError("is a folder, not a trial file", path) from None
    except OSError as exc:
        raise TrialError(f"cannot be read ({exc.strerror or exc})", path) from None


def subject_inputs(spec: SubjectSpec) -> list[Path]:
    """Every file whose bytes a subject's outputs depend on: trials, truth files, marker set."""
    from ..simulate.synth import truth_paths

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
    """One row per link of every digit: length, interval where present, Buchholz's length."""
    from ..hand.parameters import HandParameters

    params = fit.params
    given = spec.hand_length_m is not None
    hl = spec.hand_length_m if given else params.hand_length_m
    hb = spec.hand_breadth_m if given else params.hand_breadth_m
    buchholz = HandParameters.from_buchholz(hl, hb, side=params.side)
    rows = []
    for d in anth.DIGITS:
        links = fit.digits[d].links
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
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _write_subject(job: SubjectJob, key: str, inputs: list[dict]) -> None:
    """Fit, evaluate and write one subject's outputs into ``job.staging_dir``."""
    from ..estimate.fit import fit_trial
    from ..evaluate.evaluation import evaluate
    from ..export.urdf import urdf_to_mjcf
    from ..hand.template import render_urdf
    from ..simulate import synth
    from ..trials.formats import load_trial

    spec, out = job.spec, job.staging_dir
    sid = spec.subject
    trials = [load_trial(p, markerset=spec.markerset, units=spec.units, side=spec.side)
              for p in spec.trials]  # fmt: skip
    fit = fit_trial(trials, subject=sid, side=spec.side, options=job.settings.options)
    files: dict[str, Path] = {}
    urdf = render_urdf(fit.params)
    files["params"] = fit.params.save(out / f"{sid}.params.json")
    files["urdf"] = write_atomic(out / f"{sid}.urdf", urdf)
    notes = list(fit.warnings)
    try:
        files["mjcf"] = write_atomic(out / f"{sid}.mjcf.xml", urdf_to_mjcf(urdf))
    except DependencyError as exc:  # mujoco is an optional extra
        notes.append(f"no MJCF: {exc}")
    files["fit"] = write_atomic(out / f"{sid}.fit.txt", _fit_text(fit))
    files["lengths"] = write_atomic(out / f"{sid}.lengths.csv", _csv_text(lengths_rows(fit, spec)))
    evaluations = []
    for path, trial in zip(spec.trials, trials):
        truth = synth.load_truth(path)
        ev = evaluate(trial, fit.params, spec.hand_length_m, spec.hand_breadth_m,
                      truth=None if truth is None else truth[0], trial_name=path.name)  # fmt: skip
        evaluations.append((path, trial, ev))
        name = f"evaluation/{path.name}.json"
        files[name] = write_atomic(out / name, ev.to_json())
        if ev.clipped_frames:
            clipped = ", ".join(f"{k} {v}" for k, v in ev.clipped_frames.items())
            notes.append(f"{path.name}: frames clipped to joint limits: {clipped}")
    if job.settings.viewer:
        from ..hand.model import HandModel
        from .study import viewer_data
        from .viewer import write_html

        _, trial, ev = evaluations[0]
        files["viewer"] = write_html(
            HandModel(urdf, fit.params), viewer_data(trial, ev), out / f"{sid}.html",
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
        "evaluations": [f"evaluation/{p.name}.json" for p, _, _ in evaluations],
        "files": {str(p.relative_to(out)): _file_digest(p) for p in files.values()},
        "notes": notes,
    }
    write_atomic(out / RECORD, json.dumps(record, indent=2) + "\n")  # written last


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
        try:
            key, inputs = subject_key(job.spec, job.settings)
            job.staging_dir.mkdir(parents=True, exist_ok=True)
            _write_subject(job, key, inputs)
            status, error = "done", ""
        except HandModelError as exc:
            status, error = "failed", _one_line(exc)
        except Exception as exc:  # a bug must not stop the cohort either; it is reported
            status, error = "failed", _one_line(f"internal error ({type(exc).__name__}: {exc})")
        seconds, cpu = time.perf_counter() - t0, time.process_time() - c0
    return SubjectOutcome(sid, status, error, seconds, cpu, _peak_rss_mb(), where)


# ---------------------------------------------------------------------------- the folder
def _record(folder: Path) -> dict | None:
    try:
        data = json.loads((folder / RECORD).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) and data.get("format") == RECORD_FORMAT else None


def up_to_date(folder: Path, key: str) -> bool:
    """True when ``folder`` holds complete outputs made from inputs with this key."""
    record = _record(folder)
    if record is None or record.get("key") != key or not isinstance(record.get("files"), dict):
        return False
    for name, digest in record["files"].items():
        path = folder / name
        if not path.is_file() or _file_digest(path) != digest:
            return False
    return True


def _publish(staging: Path, final: Path, trash_root: Path) -> None:
    """Move a finished staging folder to ``final``; an older ``final`` goes away."""
    final.parent.mkdir(parents=True, exist_ok=True)
    old = None
    if final.exists():
        old = trash_root / f"{final.name}.old.{uuid.uuid4().hex[:8]}"
        os.replace(final, old)
    os.replace(staging, final)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


@contextlib.contextmanager
def _locked(out: Path) -> Iterator[None]:
    """One batch at a time per output folder."""
    import fcntl

    staging = out / STAGING_DIR
    staging.mkdir(parents=True, exist_ok=True)
    fh = open(staging / "lock", "w")  # held for the whole run
    try:
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            raise HandModelError(f"{out}: another handmodel batch is writing there") from None
        for stale in staging.iterdir():  # left by a run that was killed
            if stale.name != "lock":
                shutil.rmtree(stale, ignore_errors=True)
        yield
    finally:
        fh.close()


def _prepare_out(out: Path, force: bool) -> None:
    if out.exists() and not out.is_dir():
        raise HandModelError(f"{out}: exists and is not a folder")
    if out.exists() and any(out.iterdir()) and not (out / MARKER).exists() and not force:
        raise HandModelError(
            f"{out}: a folder with files that handmodel batch did not write; choose another "
            "--out or pass --force to write into it"
        )
    out.mkdir(parents=True, exist_ok=True)
    if not (out / MARKER).exists():
        write_atomic(out / MARKER, "handmodel batch output folder\n", force=True)


# ---------------------------------------------------------------------------- executors
def _ignore_sigint() -> None:  # pool workers: the parent handles Ctrl-C and stops them
    signal.signal(signal.SIGINT, signal.SIG_IGN)


@contextlib.contextmanager
def _single_threaded_blas_env() -> Iterator[None]:
    """Spawned workers start with one BLAS thread each (two on one core only fight)."""
    saved = {k: os.environ.get(k) for k in _BLAS_ENV}
    for k in _BLAS_ENV:
        os.environ.setdefault(k, "1")
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


class _Runner:
    """Runs jobs one at a time in-process, in a process pool, or on a Dask cluster."""

    def __init__(self, workers: int, scheduler: str | None):
        self.workers, self.scheduler = workers, scheduler
        self.client = self.executor = None
        if scheduler is not None:
            try:
                from distributed import Client
            except ImportError:
                raise DependencyError("dask[distributed]", "--scheduler") from None
            try:
                self.client = Client(scheduler, set_as_default=False)  # dask config: timeout
            except (OSError, TimeoutError, ValueError) as exc:
                raise HandModelError(
                    f"cannot reach the Dask scheduler at {scheduler} ({_one_line(exc)})"
                ) from None
            self.executor = self.client.get_executor(pure=False)
        elif workers > 1:
            import multiprocessing
            from concurrent.futures import ProcessPoolExecutor

            self.executor = ProcessPoolExecutor(
                max_workers=workers,
                mp_context=multiprocessing.get_context("spawn"),
                initializer=_ignore_sigint,
            )

    @property
    def description(self) -> str:
        if self.scheduler is not None:
            return f"Dask scheduler {self.scheduler}"
        return "in-process" if self.executor is None else f"process pool of {self.workers}"

    def run(self, jobs: list[SubjectJob]) -> Iterator[SubjectOutcome]:
        """Outcomes in the order they finish."""
        if self.executor is None:
            for job in jobs:
                yield run_subject(job)
            return
        from concurrent.futures import as_completed

        with _single_threaded_blas_env():
            futures = {self.executor.submit(run_subject, job): job for job in jobs}
        for fut in as_completed(futures):
            job = futures[fut]
            try:
                yield fut.result()
            except Exception as exc:  # a worker that died (killed, out of memory)
                error = _one_line(f"worker lost ({type(exc).__name__}: {exc})")
                yield SubjectOutcome(job.spec.subject, "failed", error)

    def close(self, interrupted: bool) -> None:
        """Stop the workers; when interrupted, without waiting for running subjects."""
        if self.executor is not None:
            procs = list((getattr(self.executor, "_processes", None) or {}).values())
            if interrupted and self.client is None:  # a pool's workers stop now
                for proc in procs:
                    proc.terminate()
            if self.client is None:
                self.executor.shutdown(wait=not interrupted, cancel_futures=True)
            else:  # a ClientExecutor cancels what is left when it does not wait
                self.executor.shutdown(wait=not interrupted)
            for proc in procs:
                proc.join(timeout=5)
        if self.client is not None:
            self.client.close()


@contextlib.contextmanager
def _sigterm_as_interrupt() -> Iterator[None]:
    """SIGTERM stops the run like Ctrl-C (in the main thread only)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, frame):
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


# ---------------------------------------------------------------------------- the run
@dataclass(frozen=True)
class BatchResult:
    """A run of :func:`run_batch`.

    Attributes:
        outcomes: per subject (sorted by id) what became of it in this run.
        files: the cohort's report files.
        seconds: wall time.
        runner: how the subjects ran.
        pooled: the pooled fingertip error, mean mm per row ("model", "baseline", "oracle").
    """

    outcomes: list[SubjectOutcome]
    files: dict[str, Path]
    seconds: float
    runner: str
    pooled: dict = field(default_factory=dict)

    def count(self, status: str) -> int:
        return sum(o.status == status for o in self.outcomes)

    @property
    def failed(self) -> list[SubjectOutcome]:
        return [o for o in self.outcomes if o.status == "failed"]


def default_workers() -> int:
    """The cores this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def run_batch(
    source: str | Path,
    out: str | Path,
    settings: BatchSettings | None = None,
    workers: int | None = None,
    scheduler: str | None = None,
    force: bool = False,
    progress: bool = True,
    side: str | None = None,
    markerset: str | Path | None = None,
    units: str | None = None,
) -> BatchResult:
    """Fit and evaluate every subject of a cohort, then write the cohort report.

    Args:
        source: a cohort folder or a manifest (.csv, .toml); see :func:`discover`.
        out: the output folder: ``subjects/ID/`` per subject, the report files at the top.
        settings: the fit and output settings.
        workers: processes of the local pool (default: the usable cores; 1 runs in-process).
        scheduler: address of a Dask scheduler; the subjects then run on its workers, which
            must see ``source`` and ``out`` on a shared file system.
        force: redo subjects whose outputs are up to date; write into a non-empty folder that
            is not a batch folder.
        progress: a progress bar over subjects on stderr.
        side, markerset, units: defaults for every subject (a manifest row overrides them).

    Raises:
        HandModelError: bad source or manifest, an output folder that is not a batch folder,
            an unreachable scheduler. A bad subject does not raise: it is a failed outcome.
        KeyboardInterrupt: on Ctrl-C or SIGTERM, after the workers are stopped; subjects
            finished so far are kept, none is half-written.
    """
    from tqdm import tqdm

    t0 = time.perf_counter()
    settings = settings or BatchSettings()
    out = Path(out)
    specs = discover(source, side=side, markerset=markerset, units=units, exclude=out)
    if workers is not None and workers < 1:
        raise HandModelError("--workers must be at least 1")
    _prepare_out(out, force)
    outcomes: dict[str, SubjectOutcome] = {}
    with _locked(out), _sigterm_as_interrupt():
        staging_root = out / STAGING_DIR
        jobs = []
        for spec in specs:
            final = out / SUBJECTS_DIR / spec.subject
            try:
                key, _ = subject_key(spec, settings)
            except HandModelError as exc:
                outcomes[spec.subject] = SubjectOutcome(spec.subject, "failed", _one_line(exc))
                continue
            if not force and up_to_date(final, key):
                outcomes[spec.subject] = SubjectOutcome(spec.subject, "skipped")
                continue
            staging = staging_root / f"{spec.subject}.{uuid.uuid4().hex[:12]}"
            jobs.append(SubjectJob(spec, settings, staging))
        n_workers = min(workers or default_workers(), max(1, len(jobs)))
        runner = _Runner(n_workers, scheduler) if jobs else None
        bar = tqdm(total=len(specs), initial=len(specs) - len(jobs), desc="subjects",
                   unit="subject", disable=not progress, file=sys.stderr, leave=False)  # fmt: skip
        interrupted = True
        try:
            by_subject = {job.spec.subject: job for job in jobs}
            for outcome in runner.run(jobs) if runner else ():
                job = by_subject[outcome.subject]
                if outcome.status == "done":
                    _publish(job.staging_dir, out / SUBJECTS_DIR / outcome.subject, staging_root)
                else:
                    shutil.rmtree(job.staging_dir, ignore_errors=True)
                outcomes[outcome.subject] = outcome
                bar.set_postfix_str(f"{outcome.subject} {outcome.status}")
                bar.update(1)
            interrupted = False
        finally:
            bar.close()
            if runner is not None:
                runner.close(interrupted)
            if interrupted:
                for job in jobs:
                    shutil.rmtree(job.staging_dir, ignore_errors=True)
                done = sum(o.status != "failed" for o in outcomes.values())
                print(f"handmodel batch: stopped with {done} of {len(specs)} subjects done; "
                      "run the same command again to finish", file=sys.stderr)  # fmt: skip
        ordered = [outcomes[s.subject] for s in specs]
        files, pooled = write_cohort_report(out, ordered)
    return BatchResult(ordered, files, time.perf_counter() - t0,
                       runner.description if runner else "nothing to run", pooled)  # fmt: skip


# ---------------------------------------------------------------------------- the report
def combine(stats: list[tuple[float, float, int]]) -> tuple[float, float, int]:
    """Mean, SD (population) and count of the union of groups given by (mean, SD, count)."""
    n = sum(k for _, _, k in stats)
    if n == 0:
        return math.nan, math.nan, 0
    mean = sum(m * k for m, _, k in stats if k) / n
    second = sum((s * s + m * m) * k for m, s, k in stats if k) / n
    return mean, math.sqrt(max(second - mean * mean, 0.0)), n


def table2_stats(evaluations: list[dict]) -> dict[str, dict[str, tuple[float, float, int]]]:
    """Per row ("model", "baseline", "oracle") and digit: mean, SD (mm) and frames, pooled
    over all frames of the given evaluation JSON documents (a row missing in one is dropped).
    """
    out = {}
    for row in ("model", "baseline", "oracle"):
        if not evaluations or any(not ev.get(row) for ev in evaluations):
            continue
        out[row] = {
            d: combine([
                (ev[row]["digits"][d]["mean_mm"], ev[row]["digits"][d]["sd_mm"],
                 ev[row]["digits"][d]["n"]) for ev in evaluations
            ])
            for d in anth.DIGITS
        }  # fmt: skip
    return out


def _grand(stats: dict[str, tuple[float, float, int]]) -> tuple[float, float]:
    means = [stats[d][0] for d in anth.DIGITS]
    return sum(means[1:]) / 4, sum(means) / 5


def _cells(stats) -> str:
    return " | ".join(f"{stats[d][0]:.1f} ({stats[d][1]:.1f})" for d in anth.DIGITS)


def table2_text(pooled: dict, per_subject: dict[str, dict], n_frames_note: str = "") -> str:
    """The cohort's Table 2 in Markdown: pooled rows with the paper's, then per subject."""
    from ..evaluate.report import PAPER_TABLE2, ROW_LABELS

    head = "| " + " | ".join(anth.DIGITS) + " | grand mean II-V | grand mean I-V |"
    lines = [
        f"## Pooled over {len(per_subject)} subject(s)",
        "",
        "| hand model " + head,
        "|---|" + "---:|" * (len(anth.DIGITS) + 2),
    ]
    for row, stats in pooled.items():
        g4, g5 = _grand(stats)
        lines.append(f"| {ROW_LABELS[row]} | {_cells(stats)} | {g4:.2f} | {g5:.2f} |")
    for name, row in PAPER_TABLE2.items():
        cells = " | ".join(
            "n/a" if d == "thumb" else f"{row[d][0]:.1f} ({row[d][1]:.1f})" for d in anth.DIGITS
        )
        lines.append(f"| {name} | {cells} | {row['grand']:.1f} | n/a |")
    lines += [
        "",
        "## Per subject",
        "",
        "| subject | hand model " + head,
        "|---|---|" + "---:|" * (len(anth.DIGITS) + 2),
    ]
    for sid, rows in per_subject.items():
        for row, stats in rows.items():
            g4, g5 = _grand(stats)
            lines.append(f"| {sid} | {ROW_LABELS[row]} | {_cells(stats)} | {g4:.2f} | {g5:.2f} |")
    lines += [
        "",
        "Fingertip position prediction error, mean (SD) in mm over all frames of every "
        "evaluated trial (pooled: of every subject). Grand means are means of the digit means "
        "(the paper's II-V, and with the thumb)." + (f" {n_frames_note}" if n_frames_note else ""),
    ]
    return "\n".join(lines) + "\n"


def _load_subject(folder: Path) -> tuple[dict, list[dict], list[dict]]:
    """The record, evaluation documents and lengths rows of a finished subject."""
    record = _record(folder)
    if record is None:
        raise HandModelError(f"{folder / RECORD}: missing or unreadable")
    evaluations = [json.loads((folder / name).read_text(encoding="utf-8"))
                   for name in record["evaluations"]]  # fmt: skip
    sid = record["subject"]
    with open(folder / f"{sid}.lengths.csv", encoding="utf-8", newline="") as fh:
        rows = list(csv.DictReader(fh))
    return record, evaluations, rows


def lengths_figure(rows: list[dict], path: Path) -> Path:
    """The cohort's phalanx lengths against hand length, with Buchholz's regression line."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 5, figsize=(15, 8.5), sharex=True)
    hls = [float(r["hand_length_m"]) * 1e3 for r in rows] or [186.0]
    lo, hi = min(hls) - 5, max(hls) + 5
    for col, d in enumerate(anth.DIGITS):
        for seg in range(3):
            ax = axes[seg, col]
            name = LINK_NAMES[d][seg + 1]
            coeff = anth.BUCHHOLZ_SEGMENT_COEFFS[d][seg + 1]
            ax.plot([lo, hi], [coeff * lo, coeff * hi], color="#d62728", lw=1.2,
                    label="Buchholz et al. (1992): coefficient x hand length")  # fmt: skip
            mine = [r for r in rows if r["digit"] == d and r["link"] == name]
            for source, marker, face in (("given", "o", None), ("fit", "o", "none")):
                sel = [r for r in mine if r["hand_length_source"] == source]
                if not sel:
                    continue
                x = [float(r["hand_length_m"]) * 1e3 for r in sel]
                y = [float(r["length_m"]) * 1e3 for r in sel]
                err = None
                if all(r["ci95_low_m"] and r["ci95_high_m"] for r in sel):
                    length = [float(r["length_m"]) for r in sel]
                    err = [
                        [(v - float(r["ci95_low_m"])) * 1e3 for v, r in zip(length, sel)],
                        [(float(r["ci95_high_m"]) - v) * 1e3 for v, r in zip(length, sel)],
                    ]
                label = ("fitted, hand length measured" if source == "given"
                         else "fitted, hand length from the fit")  # fmt: skip
                ax.errorbar(x, y, yerr=err, fmt=marker, ms=4, color="#1f77b4",
                            mfc=face or "#1f77b4", capsize=2, lw=0.8, label=label)  # fmt: skip
            ax.set_title(f"{d} {name} (Buchholz {coeff:.3f} x HL)", fontsize=9)
            ax.grid(alpha=0.3)
            if col == 0:
                ax.set_ylabel("length (mm)")
            if seg == 2:
                ax.set_xlabel("hand length (mm)")
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=3, fontsize=9, frameon=False)
    n = len({r["subject"] for r in rows})
    fig.suptitle(f"Phalanx lengths of {n} subject(s) against Buchholz et al. (1992)")
    fig.tight_layout(rect=(0, 0.04, 1, 0.97))
    with atomic_path(path, force=True) as tmp:
        fig.savefig(tmp, dpi=100, format="png")
    plt.close(fig)
    return path


def _write_if_changed(path: Path, text: str) -> Path:
    """Write ``text`` atomically unless the file holds it already (a rerun touches nothing)."""
    try:
        if path.read_text(encoding="utf-8") == text:
            return path
    except (OSError, UnicodeDecodeError):
        pass
    return write_atomic(path, text, force=True)


def write_cohort_report(out: Path, outcomes: list[SubjectOutcome]) -> tuple[dict, dict]:
    """Table 2, the lengths CSV, the figure, report.md and summary.json of the cohort.

    Built from the subjects' folders (so skipped subjects count as well). Contains no
    timings: the same inputs give the same files.
    """
    per_subject, all_evals, all_rows, failures = {}, [], [], []
    for o in outcomes:
        if o.status == "failed":
            failures.append((o.subject, o.error))
            continue
        try:
            _, evaluations, rows = _load_subject(out / SUBJECTS_DIR / o.subject)
        except (OSError, ValueError, KeyError, HandModelError) as exc:
            failures.append((o.subject, _one_line(f"outputs unreadable ({exc})")))
            continue
        per_subject[o.subject] = table2_stats(evaluations)
        all_evals += evaluations
        all_rows += rows
    pooled = table2_stats(all_evals)
    files: dict[str, Path] = {}
    table = table2_text(pooled, per_subject)
    files["table2"] = _write_if_changed(out / COHORT_FILES["table2"],
                                        "# Table 2 of the cohort\n\n" + table)  # fmt: skip
    lengths_text = _csv_text(all_rows)
    figure = out / COHORT_FILES["figure"]
    unchanged = (
        (out / COHORT_FILES["lengths"]).is_file()
        and figure.is_file()
        and ((out / COHORT_FILES["lengths"]).read_text(encoding="utf-8") == lengths_text)
    )
    files["lengths"] = _write_if_changed(out / COHORT_FILES["lengths"], lengths_text)
    if all_rows:  # the figure of the same lengths is the same figure: not drawn again
        files["figure"] = figure if unchanged else lengths_figure(all_rows, figure)
    n_ok = len(per_subject)
    lines = [
        "# Cohort report",
        "",
        f"{len(outcomes)} subject(s): {n_ok} with outputs, {len(failures)} failed.",
        "",
    ]
    if failures:
        lines += ["## Failed", ""] + [f"- {sid}: {err}" for sid, err in failures] + [""]
    lines += [
        "## Files",
        "",
        f"- per subject: `{SUBJECTS_DIR}/ID/` (parameters, URDF, MJCF, fit table, lengths, "
        "evaluation per trial, record `batch.json`)",
        f"- every length: `{COHORT_FILES['lengths']}`"
        + (f"; figure: `{COHORT_FILES['figure']}`" if "figure" in files else ""),
        "",
        table,
    ]
    files["report"] = _write_if_changed(out / COHORT_FILES["report"], "\n".join(lines))
    summary = {
        "subjects": {
            o.subject: ({"status": "failed", "error": dict(failures)[o.subject]}
                        if o.subject in dict(failures) else {"status": "ok"})
            for o in outcomes
        },
        "pooled_fingertip_error_mm": {
            row: {d: {"mean_mm": m, "sd_mm": s, "n": n} for d, (m, s, n) in stats.items()}
            for row, stats in pooled.items()
        },
        "per_subject_fingertip_error_mm": {
            sid: {row: {d: {"mean_mm": m, "sd_mm": s, "n": n} for d, (m, s, n) in st.items()}
                  for row, st in rows.items()}
            for sid, rows in per_subject.items()
        },
        "handmodel": __version__,
    }  # fmt: skip
    files["summary"] = _write_if_changed(out / COHORT_FILES["summary"],
                                         json.dumps(summary, indent=2) + "\n")  # fmt: skip
    grand = {row: _grand(stats)[1] for row, stats in pooled.items()}
    return files, grand
