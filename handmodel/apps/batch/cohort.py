"""A whole cohort run (:func:`run_batch`): discover, skip what is up to date, run the rest,
publish each subject, then write the cohort report."""

from __future__ import annotations

import os
import shutil
import sys
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path

from ...errors import HandModelError
from .discovery import discover
from .publishing import _locked, _prepare_out, _publish, up_to_date
from .report import write_cohort_report
from .runner import _Runner, _sigterm_as_interrupt
from .spec import STAGING_DIR, SUBJECTS_DIR, BatchSettings
from .subject import SubjectJob, SubjectOutcome, _one_line, subject_key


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
    # a cluster is reached before --out is made: a wrong address leaves nothing behind
    cluster = _Runner(1, scheduler) if scheduler is not None else None
    try:
        _prepare_out(out, force)
    except BaseException:
        if cluster is not None:
            cluster.close(interrupted=False)
        raise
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
        runner = cluster or (_Runner(n_workers, None) if jobs else None)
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
