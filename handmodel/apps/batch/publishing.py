"""The output folder of a cohort: records, the up-to-date check, the lock, and publishing a
staged subject folder with one rename (all of a subject's outputs appear at once or not at all)."""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import uuid
from collections.abc import Iterator
from pathlib import Path

from ...errors import HandModelError
from ...output import write_atomic
from .spec import MARKER, RECORD, RECORD_FORMAT, STAGING_DIR
from .subject import _file_digest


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
