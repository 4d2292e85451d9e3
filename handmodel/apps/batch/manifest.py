"""A cohort manifest (CSV or TOML): one row per subject, its trials and settings, checked
with one sentence per bad value."""

from __future__ import annotations

import csv
from pathlib import Path

from ...errors import HandModelError
from .spec import MANIFEST_COLUMNS, SubjectSpec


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
    from ...textio import read_regular_file

    try:
        text = read_regular_file(path).decode("utf-8-sig")  # a UTF-8 BOM is no field name
    except (OSError, ValueError) as exc:
        why = exc.strerror if isinstance(exc, OSError) and exc.strerror else exc
        raise HandModelError(f"{path}: cannot be read ({why})") from None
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
