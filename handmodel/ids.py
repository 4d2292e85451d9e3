"""Subject ids: the one rule an id must follow before it names a file.

An id is 1 to 64 characters among letters, digits, ``-``, ``_`` and ``.``, and does not start
with ``.``. It is used as a file-name stem (``<id>.urdf``), so the rule keeps every output inside
its folder: no ``/``, no ``..``, no hidden files, no control characters. An id given by the user
(``--subject``) that breaks the rule is refused; an id read from a file (a C3D's
``SUBJECTS:NAMES``, a label prefix) is sanitized and the caller tells the user.
"""

from __future__ import annotations

import re

from .errors import HandModelError

MAX_LENGTH = 64
"""Longest subject id (characters)."""
_VALID = re.compile(rf"[A-Za-z0-9_\-][A-Za-z0-9_.\-]{{0,{MAX_LENGTH - 1}}}")
_BAD_RUN = re.compile(r"[^A-Za-z0-9_.\-]+")


class SubjectIdError(HandModelError, ValueError):
    """A subject id breaks the rule of :mod:`handmodel.ids`."""


def is_valid(subject: str) -> bool:
    """True when ``subject`` follows the id rule."""
    return isinstance(subject, str) and _VALID.fullmatch(subject) is not None


def shown(text: str, limit: int = 40) -> str:
    """``text`` quoted for a one-line message: control characters escaped, long text cut."""
    r = repr(str(text)[: limit + 1])
    return r if len(text) <= limit else r[:-1] + "...'"


def check(subject: str, what: str = "--subject") -> str:
    """Return ``subject`` if it follows the rule.

    Raises:
        SubjectIdError: naming ``what`` and the rule.
    """
    if is_valid(subject):
        return subject
    raise SubjectIdError(
        f"{what} {shown(subject)} is not a valid subject id (1 to {MAX_LENGTH} letters, digits, "
        "'-', '_' or '.', not starting with '.')"
    )


def sanitize(subject: str) -> str:
    """The nearest valid id: runs of other characters become ``_``; leading dots and ``_`` go.

    Returns ``"subject"`` when nothing usable is left. A valid id is returned unchanged.
    """
    if is_valid(subject):
        return subject
    text = _BAD_RUN.sub("_", str(subject)).lstrip("._").rstrip("_")
    text = text[:MAX_LENGTH]
    return text if is_valid(text) else "subject"
