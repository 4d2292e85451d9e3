"""Finding a cohort's subjects: one subfolder or one file-name prefix per subject of a folder,
or the rows of a manifest (:mod:`handmodel.apps.batch.manifest`)."""

from __future__ import annotations

from pathlib import Path

from ...errors import HandModelError
from .manifest import _read_manifest
from .spec import MANIFEST_SUFFIXES, TRIAL_SUFFIXES, SubjectSpec


def _is_trial(path: Path) -> bool:
    from ...trials.formats import looks_like_trial

    return (
        path.is_file()
        and path.suffix.lower() in TRIAL_SUFFIXES
        and not path.name.startswith(".")
        and looks_like_trial(path)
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
