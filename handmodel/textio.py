"""Text input shared by the text readers (TRC, CSV, Qualisys TSV, keypoint CSV).

What every text reader needs and must get right the same way:

- the input is a regular file (a FIFO, a device such as ``/dev/zero`` or a socket is refused
  before it is opened for reading, so nothing blocks or grows without bound);
- lines are read one at a time with a length limit, so a file that is one huge line is refused
  after reading at most that limit, and a long trial never sits in memory as text;
- numbers parse strictly: ``1_000``, ``0x10``, ``inf`` or ``١٢`` in a cell are errors naming
  the file, line, frame and marker; ``nan`` and empty cells are gaps;
- raw file content shown in an error is escaped and truncated, so every message is one line.
"""

from __future__ import annotations

import csv
import io
import math
import os
import re
import stat
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import NamedTuple

import numpy as np

from .errors import TrialError

MAX_LINE_CHARS = 1 << 20
"""Longest line (characters) a text reader accepts; longer lines end the read at once."""

_SHOWN_CHARS = 24
_NUMBER = re.compile(r"[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?")
_GAP_WORDS = frozenset({"nan", "+nan", "-nan"})
_CHUNK_ROWS = 4096
_BLOCK_ROWS = 1024


class RawTrial(NamedTuple):
    """What a reader found in a file, before units and the marker set are applied."""

    positions: np.ndarray  # frames x markers x 3, in the file's units, NaN gaps
    labels: list[str]
    rate_hz: float
    units: str | None  # the file's own units as written, None if it has none
    side: str | None = None
    subject: str | None = None
    wild: np.ndarray | None = None  # frames x markers, samples the reader finds implausible


def shown(text: object, limit: int = _SHOWN_CHARS) -> str:
    """A piece of file content as it may appear in a one-line message: quoted, escaped, cut."""
    text = str(text)
    cut = len(text) > limit
    quoted = repr(text[:limit])
    return quoted + ("..." if cut else "")


def check_regular_file(path: str | Path) -> Path:
    """The path of an existing regular file (links are followed).

    Raises:
        TrialError: the path does not exist, is a folder, or is a FIFO, device or socket.
    """
    path = Path(path)
    try:
        info = os.stat(path)
    except FileNotFoundError:
        raise TrialError("no such file", path) from None
    except OSError as exc:
        raise TrialError(f"cannot be read ({exc.strerror or type(exc).__name__})", path) from None
    mode = info.st_mode
    if stat.S_ISDIR(mode):
        raise TrialError("is a folder, not a trial file", path)
    if not stat.S_ISREG(mode):
        kind = (
            "a FIFO (named pipe)"
            if stat.S_ISFIFO(mode)
            else "a device"
            if stat.S_ISCHR(mode) or stat.S_ISBLK(mode)
            else "a socket"
            if stat.S_ISSOCK(mode)
            else "not a regular file"
        )
        raise TrialError(f"is {kind}, not a regular file; give a trial file", path)
    return path


def open_binary(path: Path) -> io.BufferedReader:
    """Open a regular file for reading without ever blocking on a FIFO swapped in for it.

    Raises:
        TrialError: it cannot be opened or is not a regular file once open.
    """
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
    except OSError as exc:
        raise TrialError(f"cannot be read ({exc.strerror or type(exc).__name__})", path) from None
    try:
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            raise TrialError("is not a regular file; give a trial file", path)
        if hasattr(os, "set_blocking"):
            os.set_blocking(fd, True)
        return os.fdopen(fd, "rb")
    except BaseException:
        os.close(fd)
        raise


MAX_INPUT_BYTES = 256 * 2**20
"""Largest non-trial input (a model, parameters, a manifest, a truth file) read whole."""


def read_regular_file(path: Path, max_bytes: int | None = MAX_INPUT_BYTES) -> bytes:
    """The bytes of a regular file of at most ``max_bytes`` (None: no bound), opened without
    blocking on a FIFO and refused when it is a device (``/dev/zero``), FIFO or socket.

    Raises:
        OSError: it cannot be opened or read (``FileNotFoundError`` when it does not exist).
        ValueError: it is not a regular file, or larger than ``max_bytes``.
    """
    fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
    try:
        st = os.fstat(fd)
        if stat.S_ISDIR(st.st_mode):
            raise IsADirectoryError(21, "is a folder, not a file", str(path))
        if not stat.S_ISREG(st.st_mode):
            raise ValueError("is not a regular file (a device, FIFO or socket)")
        if max_bytes is not None and st.st_size > max_bytes:
            raise ValueError(
                f"is {st.st_size / 2**20:.0f} MiB, more than the {max_bytes / 2**20:.0f} MiB "
                "such a file may have"
            )
        if hasattr(os, "set_blocking"):
            os.set_blocking(fd, True)
        with os.fdopen(fd, "rb") as fh:
            fd = -1
            data = fh.read() if max_bytes is None else fh.read(max_bytes + 1)
    finally:
        if fd >= 0:
            os.close(fd)
    if max_bytes is not None and len(data) > max_bytes:  # it grew while read
        raise ValueError(f"is more than the {max_bytes / 2**20:.0f} MiB such a file may have")
    return data


def decode_label(text: str) -> str:
    """A header field read as latin-1, re-read as UTF-8 where it is valid UTF-8."""
    try:
        return text.encode("latin-1").decode("utf-8")
    except UnicodeError:
        return text


class LineReader:
    """The lines of a text file, one at a time, numbered from 1, with a length limit.

    Lines are decoded as latin-1 (numbers are ASCII; use :func:`decode_label` for names) with
    universal newlines; a UTF-8 byte-order mark is dropped.

    Raises (while iterating):
        TrialError: a line longer than ``max_chars`` or containing NUL bytes.
    """

    def __init__(self, path: Path, max_chars: int = MAX_LINE_CHARS):
        self.path = path
        self.max_chars = max_chars
        self.line_no = 0
        self.ended_with_newline = True
        self._file = io.TextIOWrapper(open_binary(path), encoding="latin-1", newline=None)

    def __enter__(self) -> LineReader:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        """Close the file."""
        self._file.close()

    def readline(self) -> str | None:
        """The next line without its newline, or None at the end of the file."""
        try:
            line = self._file.readline(self.max_chars + 1)
        except OSError as exc:
            raise TrialError(
                f"cannot be read ({exc.strerror or type(exc).__name__})", self.path
            ) from None
        if not line:
            return None
        self.line_no += 1
        if len(line) > self.max_chars:
            raise TrialError(
                f"line {self.line_no} is longer than {self.max_chars} characters; this is not a "
                "marker file or it has lost its line breaks",
                self.path,
            )
        if self.line_no == 1 and line.startswith("\xef\xbb\xbf"):
            line = line[3:]
        if "\x00" in line:
            raise TrialError(
                f"is not a text file (line {self.line_no} contains NUL bytes)", self.path
            )
        self.ended_with_newline = line.endswith("\n")
        return line[:-1] if self.ended_with_newline else line

    def __iter__(self) -> Iterator[str]:
        while (line := self.readline()) is not None:
            yield line


def parse_cell(text: str, where: Callable[[], str], path: Path) -> float:
    """One cell as a float, strictly: a decimal number, or a gap (empty or ``nan``).

    Args:
        text: the cell.
        where: says where the cell is (line, frame, marker), only called for an error.
        path: the file, for the error.

    Raises:
        TrialError: anything else (``1_000``, ``0x10``, ``inf``, ``1e999``, words).
    """
    cell = text.strip()
    if not cell or cell.lower() in _GAP_WORDS:
        return math.nan
    if cell.isascii() and _NUMBER.fullmatch(cell):
        value = float(cell)
        if math.isfinite(value):
            return value
        raise TrialError(f"{where()}: {shown(cell)} is out of the range of a number", path)
    if cell.lower().lstrip("+-") in ("inf", "infinity"):
        raise TrialError(f"{where()}: {shown(cell)} is infinite, not a coordinate", path)
    raise TrialError(f"{where()}: {shown(cell)} is not a number", path)


def _fast_floats(fields: list[str]) -> list[float] | None:
    """Floats of cells that plainly are decimal numbers or nan, else None (take the slow path)."""
    try:
        return [float(f) for f in fields]
    except ValueError:
        return None


def plain_line(line: str) -> bool:
    """Whether a line can only hold decimal numbers, nan and separators (no ``_``, no inf)."""
    return line.isascii() and "_" not in line and "i" not in line and "I" not in line


class RowSink:
    """Rows of numbers collected in fixed-size numpy chunks (memory = the numbers, not text).

    The first ``lead`` columns of each row (frame number, time) are kept apart from the
    rest, so that :meth:`split` hands back the rest as one C-contiguous array (the positions
    of a trial, reshaped to frames x markers x 3 without a copy).

    Args:
        n_values: numbers per row.
        path: the file, for errors.
        describe: ``describe(column, line_no, row_index)`` says where a cell is.
        capacity_hint: rows to expect (a header's frame count), used for the first chunk only.
        lead: leading columns kept apart (see above).
    """

    def __init__(
        self,
        n_values: int,
        path: Path,
        describe: Callable[[int, int, int], str],
        capacity_hint: int | None = None,
        lead: int = 0,
    ):
        self.n_values = n_values
        self.path = path
        self.describe = describe
        self.lead = max(0, min(int(lead), n_values))
        # The whole declared length at once (no copy when the rows are put together), but no
        # more than 256 MB for a header that lies (np.empty costs no memory until written).
        most = max(_CHUNK_ROWS, (1 << 28) // (8 * max(1, n_values)))
        first = _CHUNK_ROWS if not capacity_hint else max(1, min(capacity_hint, most))
        self._heads: list[np.ndarray] = []  # chunks of the leading columns
        self._chunks: list[np.ndarray] = []  # chunks of the other columns
        self._lines: list[np.ndarray] = []
        self._new_chunk(first)
        self._fill = 0
        self._rows = 0
        self._block: list[str] = []
        self._block_lines: list[int] = []
        self._block_sep: str | None = None

    def _new_chunk(self, rows: int) -> None:
        self._heads.append(np.empty((rows, self.lead)))
        self._chunks.append(np.empty((rows, self.n_values - self.lead)))
        self._lines.append(np.empty(rows, dtype=np.int64))

    @property
    def n_rows(self) -> int:
        """Rows added so far (parsed or queued)."""
        return self._rows + len(self._block)

    def add_line(self, line: str, sep: str | None, line_no: int) -> None:
        """Queue a plain line of exactly ``n_values`` non-empty cells, parsed in blocks.

        Args:
            line: the line; :func:`plain_line` must hold for it.
            sep: its separator (None: runs of whitespace).
            line_no: its line number.
        """
        if self._block and sep != self._block_sep:
            self._flush()
        self._block.append(line)
        self._block_lines.append(line_no)
        self._block_sep = sep
        if len(self._block) >= _BLOCK_ROWS:
            self._flush()

    def _flush(self) -> None:
        block, numbers, sep = self._block, self._block_lines, self._block_sep
        if not block:
            return
        self._block, self._block_lines = [], []
        try:
            values = np.loadtxt(block, delimiter=sep, ndmin=2, comments=None, dtype=np.float64)
            ok = values.shape == (len(block), self.n_values) and not np.isinf(values).any()
        except ValueError:
            ok = False
        if not ok:  # one line at a time, for the exact error
            for line, line_no in zip(block, numbers):
                self._add(line.split(sep), line_no, False)
            return
        start, lead = 0, self.lead
        while start < len(values):
            self._room()
            fill = self._fill
            take = min(len(values) - start, len(self._chunks[-1]) - fill)
            self._heads[-1][fill : fill + take] = values[start : start + take, :lead]
            self._chunks[-1][fill : fill + take] = values[start : start + take, lead:]
            self._lines[-1][fill : fill + take] = numbers[start : start + take]
            self._fill += take
            self._rows += take
            start += take

    def _room(self) -> None:
        if self._fill == len(self._chunks[-1]):
            self._new_chunk(max(_CHUNK_ROWS, len(self._chunks[-1])))
            self._fill = 0

    def add(self, fields: list[str], line_no: int, plain: bool) -> None:
        """Parse one row's cells (exactly ``n_values`` of them) and store it."""
        self._flush()
        self._add(fields, line_no, plain)

    def _add(self, fields: list[str], line_no: int, plain: bool) -> None:
        values = _fast_floats(fields) if plain and all(fields) else None
        if values is None:
            row = self._rows
            values = [
                parse_cell(
                    text,
                    lambda c=col: self.describe(c, line_no, row),
                    self.path,
                )
                for col, text in enumerate(fields)
            ]
        row_values = np.array(values, dtype=np.float64)
        if np.isinf(row_values).any():  # 1e999 or 400 digits parse to inf
            col = int(np.flatnonzero(np.isinf(row_values))[0])
            where = self.describe(col, line_no, self._rows)
            raise TrialError(
                f"{where}: {shown(fields[col])} is out of the range of a number", self.path
            )
        self._room()
        self._heads[-1][self._fill] = row_values[: self.lead]
        self._chunks[-1][self._fill] = row_values[self.lead :]
        self._lines[-1][self._fill] = line_no
        self._fill += 1
        self._rows += 1

    def split(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The leading columns (rows x lead), the other columns (rows x (n_values - lead), one
        C-contiguous array) and the line number of each row; frees the chunks.

        The rows are put together without holding them twice: the result is allocated empty
        (its pages cost memory only once written) and each chunk is freed once copied.
        """
        self._flush()
        parts = []
        for chunks in (self._heads, self._chunks, self._lines):
            chunks[-1] = chunks[-1][: self._fill]
            if len(chunks) == 1:
                parts.append(chunks.pop())
                continue
            out = np.empty((sum(len(c) for c in chunks), *chunks[0].shape[1:]), chunks[0].dtype)
            at = 0
            while chunks:
                chunk = chunks.pop(0)
                out[at : at + len(chunk)] = chunk
                at += len(chunk)
                del chunk
            parts.append(out)
        return parts[0], parts[1], parts[2]

    def array(self) -> tuple[np.ndarray, np.ndarray]:
        """All rows (rows x n_values) and the line number of each row; frees the chunks."""
        head, rest, lines = self.split()
        data = np.concatenate([head, rest], axis=1) if self.lead else rest
        return data, lines


def xyz_describer(
    labels: list[str], first_xyz_column: int, leading: tuple[str, ...]
) -> Callable[[int, int, int], str]:
    """``describe`` for a row of leading columns then X, Y, Z per marker.

    Args:
        labels: marker labels, in column order.
        first_xyz_column: index of the first X column.
        leading: names of the columns before it (e.g. ``("Frame#", "Time")``).
    """

    def describe(col: int, line_no: int, row: int) -> str:
        head = f"line {line_no} (frame index {row}, 0-based)"
        if col < first_xyz_column:
            name = leading[col] if col < len(leading) else f"column {col + 1}"
            return f"{head}, the {name} column"
        k, axis = divmod(col - first_xyz_column, 3)
        label = labels[k] if k < len(labels) else f"column {col + 1}"
        return f"{head}, marker {shown(label, 40)} {'XYZ'[axis]}"

    return describe


def check_labels(labels: list[str], path: Path, where: str) -> None:
    """Refuse marker labels with control characters (they would break messages and files).

    Raises:
        TrialError: naming the label (escaped) and where it was found.
    """
    for label in labels:
        if any(ord(c) < 32 or ord(c) == 127 for c in label):
            raise TrialError(
                f"{where} has a marker label with a control character, {shown(label, 40)}", path
            )


def csv_records(lines: LineReader, path: Path) -> Iterator[tuple[int, list[str]]]:
    """Non-blank CSV records with the number of the line each ends on."""
    reader = csv.reader(line + "\n" for line in lines)
    while True:
        try:
            row = next(reader)
        except StopIteration:
            return
        except csv.Error as exc:
            raise TrialError(
                f"is not a valid CSV file (line {reader.line_num}: {shown(exc, 60)})", path
            ) from None
        if any(f.strip() for f in row):
            yield reader.line_num, row
