"""What a cohort run is made of: a subject (:class:`SubjectSpec`), the run's settings
(:class:`BatchSettings`), and the names of the files and folders of its output."""

from __future__ import annotations

import dataclasses
import math
import re
from dataclasses import dataclass, field
from pathlib import Path

from ... import ids
from ...errors import HandModelError
from ...estimate.result import FitOptions
from ...trials.fileformat import READ_SUFFIXES

RECORD = "batch.json"
RECORD_FORMAT = "handmodel.batch.subject"  # a file format name: kept when batch.py moved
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
    "estimated_by",
    "hand_length_m",
    "hand_length_source",
    "buchholz_m",
)
TRIAL_SUFFIXES: tuple[str, ...] = READ_SUFFIXES
"""The trial files a cohort folder may hold (those :func:`handmodel.trials.formats.load_trial`
reads)."""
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
        if isinstance(self.subject, str) and len(self.subject) > ids.MAX_LENGTH:
            raise HandModelError(
                f"subject id {ids.shown(self.subject)} has {len(self.subject)} characters; "
                f"an id has at most {ids.MAX_LENGTH}"
            )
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
