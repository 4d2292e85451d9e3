"""Writing output files: checked before any work, atomic, no clobber, all or nothing.

Every file handmodel writes goes through :func:`write_atomic` or :func:`atomic_path`: a
temporary file in the destination folder, renamed onto the destination. Inside an
:func:`output_set` (one per command) the renames wait until every file of the set is written,
so an error or an interruption leaves the previous set of files as it was and no temporary
file behind. :func:`check_outputs` finds, before any work, the outputs that cannot be written:
outside ``--out``, existing without ``--force``, a folder or a special file (device, FIFO,
socket: never replaced, even with ``--force``), a file name too long, a parent that is a file.
"""

from __future__ import annotations

import contextlib
import os
import signal
import stat
import tempfile
import threading
from collections.abc import Iterable, Iterator
from pathlib import Path

from .errors import HandModelError, OutputExistsError

_UMASK = os.umask(0)
os.umask(_UMASK)
_FILE_MODE = 0o666 & ~_UMASK  # mkstemp creates 0600 files; outputs get the usual mode
_TMP_EXTRA = 16  # characters a temporary name adds to the destination's name


class OutputError(HandModelError):
    """An output file cannot be written where it was asked for.

    Attributes:
        path: the output.
    """

    def __init__(self, path: str | Path, message: str):
        self.path = Path(path)
        super().__init__(f"{self.path}: {message}")


def _name_max(folder: Path) -> int:
    while not folder.exists() and folder != folder.parent:
        folder = folder.parent
    try:
        return os.pathconf(folder, "PC_NAME_MAX")
    except (OSError, ValueError):
        return 255


def check_writable(path: str | Path, force: bool = False) -> Path:
    """Return ``path`` as a Path if an output can be written there.

    Raises:
        OutputExistsError: ``path`` exists and ``force`` is false.
        OutputError: ``path`` is a folder or a special file, its name is too long, or a
            parent of it is not a folder.
    """
    path = Path(path)
    if path.name in ("", ".", ".."):
        raise OutputError(path, "is not a file name")
    if len(os.fsencode(path.name)) + _TMP_EXTRA > _name_max(path.parent):
        raise OutputError(path, "the file name is too long")
    for parent in path.parents:  # the nearest existing ancestor must be a folder
        if parent.exists() or parent.is_symlink():
            if not parent.is_dir():
                raise OutputError(path, f"{parent} is not a folder")
            break
    try:
        st = os.stat(path)
    except FileNotFoundError:
        if path.is_symlink():
            raise OutputError(path, "is a dangling symbolic link") from None
        return path
    except NotADirectoryError:
        raise OutputError(path, "a parent of it is not a folder") from None
    if stat.S_ISDIR(st.st_mode):
        raise OutputError(path, "is a folder, not a file")
    if not stat.S_ISREG(st.st_mode):
        raise OutputError(path, "is a special file (device, FIFO or socket); it is never replaced")
    if not force:
        raise OutputExistsError(path)
    return path


def check_inside(path: str | Path, out_dir: str | Path) -> Path:
    """Return ``path`` if, resolved (links followed), it lies inside ``out_dir``.

    Raises:
        OutputError: the path leaves the folder.
    """
    path, root = Path(path), Path(out_dir).resolve()
    resolved = path.resolve()
    if resolved == root or not resolved.is_relative_to(root):
        raise OutputError(path, f"lies outside the output folder {out_dir}")
    return path


def check_outputs(
    paths: Iterable[str | Path], out_dir: str | Path | None = None, force: bool = False
) -> list[Path]:
    """Check every output of a command before any work (see :func:`check_writable`).

    Args:
        paths: the planned outputs.
        out_dir: the command's ``--out``: every path must lie inside it, and it must be a
            folder (or not exist yet).
        force: existing regular files may be replaced.
    """
    if out_dir is not None:
        out = Path(out_dir)
        if out.exists() and not out.is_dir():
            raise OutputError(out, "the output folder is not a folder")
    checked = []
    for p in paths:
        if out_dir is not None:
            check_inside(p, out_dir)
        checked.append(check_writable(p, force))
    return checked


# ---------------------------------------------------------------------------- output sets
class _OutputSet:
    """Files staged under temporary names, renamed into place together by :meth:`commit`."""

    def __init__(self, force: bool):
        self.force = force
        self.staged: dict[Path, Path] = {}  # destination -> temporary file
        self.made_dirs: list[Path] = []

    def mkdir(self, folder: Path) -> None:
        missing = [p for p in (folder, *folder.parents) if not p.exists()]
        folder.mkdir(parents=True, exist_ok=True)
        self.made_dirs.extend(missing)  # deepest first

    def stage(self, path: Path, tmp: Path) -> None:
        old = self.staged.pop(path, None)
        if old is not None and old.exists():
            old.unlink()
        self.staged[path] = tmp

    def commit(self) -> None:
        for path in self.staged:  # re-check: something may have appeared meanwhile
            check_writable(path, self.force)
        backups: list[tuple[Path, Path]] = []
        placed: list[Path] = []
        try:
            for path in self.staged:
                if path.exists():
                    backup = Path(_temp_name(path, ".bak"))
                    os.replace(path, backup)
                    backups.append((path, backup))
            for path, tmp in self.staged.items():
                os.replace(tmp, path)
                placed.append(path)
        except BaseException:
            for path in placed:
                path.unlink(missing_ok=True)
            for path, backup in backups:
                os.replace(backup, path)
            raise
        for _, backup in backups:
            backup.unlink(missing_ok=True)
        self.staged.clear()

    def abort(self) -> None:
        for tmp in self.staged.values():
            with contextlib.suppress(OSError):
                tmp.unlink()
        self.staged.clear()
        for folder in sorted(set(self.made_dirs), key=lambda p: len(p.parts), reverse=True):
            with contextlib.suppress(OSError):
                folder.rmdir()  # only if empty


_ACTIVE: list[_OutputSet] = []


@contextlib.contextmanager
def output_set(force: bool = False) -> Iterator[None]:
    """All files written inside this block appear together at its end, or none do.

    Nested blocks join the outermost one. On an exception (including KeyboardInterrupt) the
    temporary files are removed and the previous files stay as they were.
    """
    if _ACTIVE:
        yield
        return
    oset = _OutputSet(force)
    _ACTIVE.append(oset)
    try:
        yield
        _ACTIVE.pop()
        with _signals_deferred():  # the renames are one step: never half a set
            oset.commit()
            COMMITTED.append(len(COMMITTED))
    except BaseException:
        if _ACTIVE and _ACTIVE[-1] is oset:
            _ACTIVE.pop()
        oset.abort()
        raise


_DEFERRED = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
COMMITTED: list[int] = []
"""One entry per output set placed in this process (a command that is interrupted after its
set is in place has finished its work)."""
DEFERRED_SIGNALS: list[int] = []
"""Signals that arrived while an output set was being placed (:func:`_signals_deferred`); each
was raised again once the set was complete."""


@contextlib.contextmanager
def _signals_deferred() -> Iterator[None]:
    """SIGINT, SIGTERM and SIGHUP deferred to the end of the block (main thread): one that
    arrives meanwhile goes to :data:`DEFERRED_SIGNALS` and is raised again once the block is
    done, to the handlers that were in place before it.
    The Python-level handlers are swapped (not the thread's signal mask): a signal sent to
    the process may be taken by any thread, but its Python handler runs in the main one."""
    arrived = []

    def record(signum, frame):
        DEFERRED_SIGNALS.append(signum)
        arrived.append(signum)

    with signal_handlers(_DEFERRED, record):
        yield
    if arrived:  # deferred, not dropped: a caller with more work to do (batch) stops now
        signal.raise_signal(arrived[0])


@contextlib.contextmanager
def signal_handlers(signums: Iterable[int], handler) -> Iterator[None]:
    """``handler`` for each of ``signums`` over the block, the previous handlers back after
    it. Only in the main thread (Python runs signal handlers there; elsewhere the block runs
    as it is); a signal ignored when the block starts (nohup's SIGHUP) stays ignored."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = {}
    try:
        for signum in signums:
            if signal.getsignal(signum) is not signal.SIG_IGN:
                old[signum] = signal.signal(signum, handler)
        yield
    finally:
        for signum, previous in old.items():
            signal.signal(signum, previous)


def _temp_name(path: Path, suffix: str = ".tmp") -> str:
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name[:200]}.", suffix=suffix, dir=path.parent)
    os.close(fd)
    return tmp


def _mkdir(folder: Path) -> None:
    if _ACTIVE:
        _ACTIVE[-1].mkdir(folder)
    else:
        folder.mkdir(parents=True, exist_ok=True)


def _place(tmp: Path, path: Path, force: bool) -> None:
    os.chmod(tmp, _FILE_MODE)
    if _ACTIVE:
        _ACTIVE[-1].stage(path, tmp)
    else:
        check_writable(path, force)
        os.replace(tmp, path)


def write_atomic(path: str | Path, data: str | bytes, force: bool = False) -> Path:
    """Write ``data`` to ``path`` through a temporary file and a rename.

    A reader never sees a half-written file, and a failure leaves no file behind. Inside an
    :func:`output_set` the rename waits for the end of the set.

    Args:
        path: destination file; its folder is created if needed.
        data: text (written as UTF-8) or bytes.
        force: overwrite an existing regular file.

    Returns:
        The destination path.

    Raises:
        OutputExistsError: ``path`` exists and ``force`` is false.
        OutputError: ``path`` cannot be an output (see :func:`check_writable`).
    """
    path = check_writable(path, force)
    _mkdir(path.parent)
    raw = data.encode("utf-8") if isinstance(data, str) else data
    tmp = Path(_temp_name(path))
    try:
        try:
            with open(tmp, "wb") as fh:
                fh.write(raw)
        except OSError as exc:  # a full disk: say which output did not fit
            if exc.filename is None:
                raise OSError(exc.errno, exc.strerror, str(path)) from None
            raise
        _place(tmp, path, force)
    except BaseException:
        if tmp.exists() and not (_ACTIVE and _ACTIVE[-1].staged.get(path) == tmp):
            tmp.unlink()
        raise
    return path


def atomic_path(path: str | Path, force: bool = False):
    """Context manager giving a temporary path to write; renamed onto ``path`` on success.

    For writers that insist on a file name (ezc3d, matplotlib).
    """
    return _AtomicPath(check_writable(path, force), force)


class _AtomicPath:
    def __init__(self, path: Path, force: bool):
        self.path = path
        self.force = force
        self.tmp: Path | None = None

    def __enter__(self) -> Path:
        _mkdir(self.path.parent)
        self.tmp = Path(_temp_name(self.path, self.path.suffix))
        return self.tmp

    def __exit__(self, exc_type, exc, tb):
        assert self.tmp is not None
        if exc_type is None:
            try:
                _place(self.tmp, self.path, self.force)
            except BaseException:
                self.tmp.unlink(missing_ok=True)
                raise
        elif self.tmp.exists():
            self.tmp.unlink()
        return False
