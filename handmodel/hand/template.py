"""Rendering HandParameters into a URDF through the xacro template shipped with the package."""

from __future__ import annotations

import contextlib
import io
import json
import re
from importlib import resources
from pathlib import Path
from xml.dom import minidom

from ..errors import HandModelError, ModelError
from . import anthropometry as anth
from .kinematics import standard_axes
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
    return " ".join(format(float(v) + 0.0, ".10g") for v in values)  # + 0.0: no "-0"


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
        axes = p.joint_axes if p.joint_axes is not None else standard_axes(d, s)
        rpys = p.joint_rpy_rad or [(0.0, 0.0, 0.0)] * len(axes)
        mappings[f"{d}_axes"] = _fmt([v for a, b, c in axes for v in (s * a, b, s * c)])
        mappings[f"{d}_joint_rpy"] = _fmt([v for a, b, c in rpys for v in (s * a, b, s * c)])
        if d != "thumb":
            mappings[f"{d}_mcp_flexion_first"] = "true" if p.mcp_flexion_first else "false"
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


PLACEHOLDERS = (
    "a kinematic model: the forearm stub's 0.5 kg and inertia and every joint's effort (10 N m) "
    "and velocity (10 rad/s) limits are placeholders, not measured"
)
"""What the URDF header says about the numbers no measurement gave (simulators need them)."""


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
            f" ({params.side}); units m, rad, kg; frames: docs/method.md (REP-103); {PLACEHOLDERS} "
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
    return _embedded_parameters(*_read_urdf(urdf))


def _embedded_parameters(text: str, where: str) -> HandParameters:
    m = re.search(re.escape(PARAMETERS_COMMENT) + r"\s*(\{.*?\})\s*-->", text, re.S)
    if m is None:
        raise ModelError(f"{where}: carries no handmodel parameters (was it written by handmodel?)")
    try:
        data = json.loads(m.group(1))
    except (ValueError, RecursionError):  # not JSON, a number past the digit limit, too deep
        raise ModelError(f"{where}: carries corrupt handmodel parameters") from None
    try:
        return HandParameters.from_dict(data)
    except HandModelError as exc:
        raise ModelError(f"{where}: its embedded parameters are invalid ({exc})") from None
    except (KeyError, TypeError, ValueError):
        raise ModelError(f"{where}: carries corrupt handmodel parameters") from None


def _read_urdf(urdf: str | Path) -> tuple[str, str]:
    if isinstance(urdf, Path) or (isinstance(urdf, str) and "<" not in urdf):
        path = Path(urdf)
        from ..textio import read_regular_file

        try:
            return read_regular_file(path).decode("utf-8"), str(path)
        except FileNotFoundError:
            raise ModelError(f"{path}: no such file") from None
        except (OSError, ValueError) as exc:
            why = exc.strerror if isinstance(exc, OSError) and exc.strerror else exc
            raise ModelError(f"{path}: cannot read the URDF ({why})") from None
    return str(urdf), "the URDF text"


# ---------------------------------------------------------------------------- reading a model
_LENGTH_TOL_M = 1e-6
_ANGLE_TOL_RAD = 1e-6


def _joints(text: str, where: str) -> dict[str, dict]:
    """The joints of a URDF: name -> type, parent, child, origin, axis, limits."""
    import xml.etree.ElementTree as ET

    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        line = getattr(exc, "position", (None,))[0]
        at = f" (line {line})" if line else ""
        raise ModelError(f"{where}: is not a well-formed URDF{at}") from None
    if root.tag != "robot":
        raise ModelError(f"{where}: is not a URDF (its root element is <{root.tag[:40]}>)")
    joints = {}
    for el in root.iter("joint"):
        name = el.get("name", "")

        def numbers(tag: str, attr: str, default: str, el=el, name=name) -> tuple[float, ...]:
            child = el.find(tag)
            raw = default if child is None else child.get(attr, default)
            try:
                return tuple(float(v) for v in raw.split())
            except ValueError:
                raise ModelError(f"{where}: joint {name[:64]!r}: <{tag} {attr}> is not numeric"
                                 ) from None  # fmt: skip

        parent, child = el.find("parent"), el.find("child")
        joints[name] = {
            "type": el.get("type"),
            "parent": None if parent is None else parent.get("link"),
            "child": None if child is None else child.get("link"),
            "xyz": numbers("origin", "xyz", "0 0 0"),
            "rpy": numbers("origin", "rpy", "0 0 0"),
            "axis": numbers("axis", "xyz", "1 0 0"),
            "lower": numbers("limit", "lower", "0"),
            "upper": numbers("limit", "upper", "0"),
        }
    return joints


def check_urdf(text: str, params: HandParameters, where: str = "the URDF") -> None:
    """Check that a URDF's joints are the ones its parameters render.

    Raises:
        ModelError: the URDF does not parse, misses a joint of the hand, or a joint (its
            type, links, origin, axis or limits) disagrees with the parameters, naming it.
    """
    have = _joints(text, where)
    want = _joints(render_urdf(params), "the rendered URDF")
    missing = [n for n in want if n not in have]
    if missing:
        shown = ", ".join(missing[:5]) + (" ..." if len(missing) > 5 else "")
        raise ModelError(f"{where}: misses joint(s) {shown} of the hand")
    for name, w in want.items():
        h = have[name]
        for key in ("type", "parent", "child"):
            if h[key] != w[key]:
                raise ModelError(
                    f"{where}: joint {name}: its {key} is {str(h[key])[:40]!r}, the embedded "
                    f"parameters say {w[key]!r}"
                )
        for key, tol, unit, scale in (
            ("xyz", _LENGTH_TOL_M, "mm", 1e3),
            ("rpy", _ANGLE_TOL_RAD, "rad", 1.0),
            ("axis", 1e-9, "", 1.0),
            ("lower", _ANGLE_TOL_RAD, "rad", 1.0),
            ("upper", _ANGLE_TOL_RAD, "rad", 1.0),
        ):
            a, b = h[key], w[key]
            if len(a) != len(b) or max((abs(x - y) for x, y in zip(a, b)), default=0.0) > tol:
                fmt = ", ".join(f"{v * scale:.3f}" for v in a[:3])
                exp = ", ".join(f"{v * scale:.3f}" for v in b)
                u = f" {unit}" if unit else ""  # an axis has no unit
                raise ModelError(
                    f"{where}: joint {name} disagrees with the URDF's embedded parameters "
                    f"({key} {fmt}{u}, the parameters give {exp}{u})"
                )


def load_model_urdf(path: str | Path) -> tuple[HandParameters, str]:
    """The parameters and text of a handmodel URDF file, checked against each other.

    Raises:
        ModelError: unreadable, not well-formed, without parameters, or inconsistent (see
            :func:`check_urdf`).
    """
    text, where = _read_urdf(Path(path))
    _joints(text, where)  # a broken file says so before its comment is looked at
    params = _embedded_parameters(text, where)
    check_urdf(text, params, where)
    return params, text
