"""Rendering HandParameters into a URDF through the xacro template shipped with the package."""

from __future__ import annotations

import contextlib
import io
import json
import re
from importlib import resources
from pathlib import Path
from xml.dom import minidom

from . import anthropometry as anth
from .errors import ModelError
from .parameters import HandParameters

TEMPLATE_PACKAGE = "handmodel.urdf_templates"
TEMPLATE_NAME = "hand.urdf.xacro"
PARAMETERS_COMMENT = "handmodel-parameters:"
_NUMERIC_ATTRIBUTES = {
    "xyz", "rpy", "lower", "upper", "effort", "velocity", "radius", "length", "size",
    "value", "ixx", "ixy", "ixz", "iyy", "iyz", "izz", "rgba",
}  # fmt: skip


def template_path() -> Path:
    """Path of ``hand.urdf.xacro`` inside the installed package."""
    return Path(str(resources.files(TEMPLATE_PACKAGE).joinpath(TEMPLATE_NAME)))


def _fmt(values) -> str:
    return " ".join(format(float(v), ".10g") for v in values)


def xacro_mappings(params: HandParameters) -> dict[str, str]:
    """The xacro args (all strings) that render ``params``, in right-hand coordinates."""
    s = params.mirror_sign
    hb = params.hand_breadth_m
    mappings = {
        "side": params.side,
        "hand_breadth": _fmt([hb]),
        "tissue_density": _fmt([anth.TISSUE_DENSITY_KG_M3]),
        "joint_limits": " ".join(
            f"{name} {_fmt(lim)}" for name, lim in anth.JOINT_LIMITS_RAD.items()
        ),
    }
    for d, p in params.digits.items():
        x, y, z = p.base_in_palm_m
        r, pitch, yaw = p.rest_rpy_rad
        mappings[f"{d}_base"] = _fmt([x, s * y, z])
        mappings[f"{d}_rest"] = _fmt([s * r, pitch, s * yaw])
        mappings[f"{d}_lengths"] = _fmt(p.lengths_m)
        mappings[f"{d}_tip_height"] = _fmt([p.tip_height_m])
        mappings[f"{d}_radii"] = _fmt([c * hb for c in anth.SEGMENT_RADIUS_RATIO[d]])
    mappings["markers"] = " ".join(
        f"{label} {link} {_fmt([x, s * y, z])}"
        for label, (link, (x, y, z)) in marker_frames(params)
    )
    return mappings


def marker_frames(params: HandParameters) -> list[tuple[str, tuple[str, tuple]]]:
    """(label, (link, xyz)) of every marker frame of a hand, in the hand's own coordinates."""
    from .markermodel import MarkerKinematics

    frames = MarkerKinematics(params).rest_in_links().items()
    # round-off below 1e-15 m is printed as zero, so that the text stays readable
    return [(lab, (link, tuple(0.0 if abs(v) < 1e-15 else v for v in xyz))) for lab, (link, xyz)
            in frames]  # fmt: skip


def _format_numbers(doc: minidom.Document) -> None:
    for el in doc.getElementsByTagName("*"):
        for name, value in list(el.attributes.items()):
            if name not in _NUMERIC_ATTRIBUTES:
                continue
            try:
                el.setAttribute(name, _fmt(value.split()))
            except ValueError:
                pass


def render_urdf(params: HandParameters) -> str:
    """Render the URDF of a hand.

    The output is deterministic: the same parameters give byte-identical text, with numbers
    printed to 10 significant digits. The parameters themselves are embedded as a JSON comment
    so that :func:`parameters_from_urdf` can recover marker depths and hand size.

    Args:
        params: the hand.

    Returns:
        URDF XML text.
    """
    import xacro  # heavy import, kept local

    sink = io.StringIO()
    try:
        with contextlib.redirect_stdout(sink), contextlib.redirect_stderr(sink):
            doc = xacro.process_file(str(template_path()), mappings=xacro_mappings(params))
    except Exception as exc:  # xacro raises many kinds
        raise ModelError(f"the URDF template failed to render: {exc}") from None
    robot = doc.documentElement
    for node in list(doc.childNodes):  # xacro's banner names the template's absolute path
        if node.nodeType == node.COMMENT_NODE:
            doc.removeChild(node)
    robot.setAttribute("name", "handmodel_" + re.sub(r"[^A-Za-z0-9_]", "_", params.subject))
    _format_numbers(doc)
    payload = json.dumps(params.to_dict(), separators=(",", ":")).replace("--", "-\\u002d")
    robot.insertBefore(doc.createComment(f" {PARAMETERS_COMMENT} {payload} "), robot.firstChild)
    robot.insertBefore(
        doc.createComment(
            f" handmodel hand of subject {json.dumps(params.subject)[1:-1].replace('--', '- -')}"
            f" ({params.side}); units m, rad, kg; frames: DESIGN.md (REP-103) "
        ),
        robot.firstChild,
    )
    text = doc.toprettyxml(indent="  ")
    # minidom writes blank lines between elements after xacro; drop them for stable output
    return "\n".join(line for line in text.splitlines() if line.strip()) + "\n"


def parameters_from_urdf(urdf: str | Path) -> HandParameters:
    """Recover the HandParameters embedded in a URDF written by :func:`render_urdf`.

    Args:
        urdf: URDF text or a path to a URDF file.

    Raises:
        ModelError: the file is not a handmodel URDF.
    """
    text, where = _read_urdf(urdf)
    m = re.search(re.escape(PARAMETERS_COMMENT) + r"\s*(\{.*?\})\s*-->", text, re.S)
    if m is None:
        raise ModelError(f"{where} carries no handmodel parameters (was it written by handmodel?)")
    try:
        data = json.loads(m.group(1))
    except json.JSONDecodeError:
        raise ModelError(f"{where} carries corrupt handmodel parameters") from None
    return HandParameters.from_dict(data)


def _read_urdf(urdf: str | Path) -> tuple[str, str]:
    if isinstance(urdf, Path) or (isinstance(urdf, str) and "<" not in urdf):
        path = Path(urdf)
        try:
            return path.read_text(encoding="utf-8"), str(path)
        except FileNotFoundError:
            raise ModelError(f"{path}: no such file") from None
        except (OSError, UnicodeDecodeError) as exc:
            raise ModelError(f"{path}: cannot read the URDF ({exc})") from None
    return str(urdf), "the URDF text"
