"""Exceptions of handmodel: one base class, subclasses that carry their context."""

from __future__ import annotations

from pathlib import Path


class HandModelError(Exception):
    """Base class of every error handmodel raises on purpose.

    The message is one sentence that names the problem; the CLI prints it as is.
    """


class ParameterError(HandModelError, ValueError):
    """A hand parameter is invalid.

    Attributes:
        field: dotted name of the offending field, e.g. ``index.lengths_m``.
    """

    def __init__(self, field: str, message: str):
        self.field = field
        super().__init__(f"{field}: {message}")


class TrialError(HandModelError, ValueError):
    """A marker trial file is unreadable or its content is unusable.

    Attributes:
        path: the trial file, or None for in-memory data.
    """

    def __init__(self, message: str, path: str | Path | None = None):
        self.path = None if path is None else Path(path)
        prefix = f"{self.path}: " if self.path is not None else ""
        super().__init__(prefix + message)


class MissingMarkerError(TrialError):
    """Required markers are absent from a trial.

    Attributes:
        missing: the required labels that were not found.
        available: the labels the trial has.
    """

    def __init__(self, missing, available, path: str | Path | None = None):
        self.missing = tuple(missing)
        self.available = tuple(available)
        shown = ", ".join(self.available[:40]) + (" ..." if len(self.available) > 40 else "")
        super().__init__(
            f"missing marker(s) {', '.join(self.missing)}; the trial has {shown or 'no markers'}",
            path,
        )


class UnitsError(TrialError):
    """The units of a trial are unknown or its coordinates are implausible for a hand."""


class TrialWarning(UserWarning):
    """Part of a trial file was ignored or is doubtful; the message names the file.

    Attributes:
        path: the trial file, or None.
    """

    def __init__(self, message: str, path: str | Path | None = None):
        self.path = None if path is None else Path(path)
        prefix = f"{self.path}: " if self.path is not None else ""
        super().__init__(prefix + message)


class ModelError(HandModelError):
    """A URDF or kinematic model is unusable (missing joint or frame, wrong structure)."""


class FitError(HandModelError):
    """Link-length estimation cannot run on the given data."""


class PlacementError(HandModelError, ValueError):
    """A placements file (or rows) that cannot be used; the file and marker are named."""


class OutputExistsError(HandModelError, FileExistsError):
    """An output file exists and overwriting was not allowed.

    Attributes:
        path: the existing file.
    """

    def __init__(self, path: str | Path):
        self.path = Path(path)
        super().__init__(f"{self.path} exists; pass --force to overwrite it")


class DependencyError(HandModelError, ImportError):
    """An optional dependency is not installed.

    Attributes:
        package: the pip package that provides it.
    """

    def __init__(self, package: str, purpose: str):
        self.package = package
        super().__init__(
            f"{purpose} needs the '{package}' package; install it with "
            f"`pip install {package}` or `pip install handmodel[all]`"
        )
