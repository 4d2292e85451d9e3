"""Exporting a hand as URDF (the rendered xacro template, :mod:`handmodel.hand.template`)."""

from __future__ import annotations

from pathlib import Path

from ..hand.parameters import HandParameters
from ..hand.template import render_urdf
from ..output import check_writable, write_atomic


def export_urdf(params: HandParameters, path: str | Path, force: bool = False) -> Path:
    """Render ``params`` to a URDF file, atomically.

    Args:
        params: the hand.
        path: destination file.
        force: overwrite an existing file.

    Raises:
        OutputExistsError: ``path`` exists and ``force`` is false.
    """
    check_writable(path, force)
    return write_atomic(path, render_urdf(params), force=force)
