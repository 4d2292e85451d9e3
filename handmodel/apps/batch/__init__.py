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

The modules, in the order they import each other: :mod:`~handmodel.apps.batch.spec` (a subject
and the settings), :mod:`~handmodel.apps.batch.manifest` and
:mod:`~handmodel.apps.batch.discovery` (finding the subjects), :mod:`~handmodel.apps.batch.subject`
(the key and one subject's job), :mod:`~handmodel.apps.batch.publishing` (the output folder),
:mod:`~handmodel.apps.batch.runner` (pool, Dask, signals), :mod:`~handmodel.apps.batch.report`
(the cohort report) and :mod:`~handmodel.apps.batch.cohort` (:func:`run_batch`).
"""

from .cohort import BatchResult, default_workers, run_batch
from .discovery import discover
from .report import combine, table2_stats, table2_text, write_cohort_report
from .spec import BatchSettings, SubjectSpec
from .subject import SubjectJob, SubjectOutcome, run_subject, subject_key

__all__ = [
    "BatchResult",
    "BatchSettings",
    "SubjectJob",
    "SubjectOutcome",
    "SubjectSpec",
    "combine",
    "default_workers",
    "discover",
    "run_batch",
    "run_subject",
    "subject_key",
    "table2_stats",
    "table2_text",
    "write_cohort_report",
]
