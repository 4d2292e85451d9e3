"""Exporting a hand as MuJoCo MJCF, converted from its URDF, with a site at every fingertip and
marker frame."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

from ..errors import DependencyError, ModelError
from ..hand.parameters import HandParameters
from ..hand.template import render_urdf
from ..names import DIGITS
from ..output import check_writable, write_atomic

# MjSpec.to_xml prints 6 significant digits; the kinematic attributes are written again at
# full precision so that the MJCF agrees with the URDF to far better than a micrometre.
_PRECISION = ".12g"


def _mujoco():
    try:
        import mujoco
    except ImportError:
        raise DependencyError("mujoco", "MJCF export") from None
    return mujoco


def _fmt(values) -> str:
    return " ".join(format(float(v), _PRECISION) for v in values)


def _restore_precision(xml: str, spec) -> str:
    """Rewrite body pos/quat, joint axis/range and site pos of ``xml`` from ``spec``."""
    root = ET.fromstring(xml)
    # element tag -> (the spec's items of that kind, attributes to rewrite)
    kinds = {
        "body": (spec.bodies, ("pos", "quat")),
        "joint": (spec.joints, ("axis", "range")),
        "site": (spec.sites, ("pos",)),
    }
    for tag, (items, attributes) in kinds.items():
        by_name = {item.name: item for item in items if item.name}
        for el in root.iter(tag):
            item = by_name.get(el.get("name", ""))
            if item is None:
                continue
            for attr in attributes:
                if attr in el.attrib:
                    el.set(attr, _fmt(getattr(item, attr)))
    ET.indent(root, space="  ")
    return ET.tostring(root, encoding="unicode") + "\n"


def urdf_to_mjcf(urdf_text: str) -> str:
    """Convert a handmodel URDF into MuJoCo MJCF with a site ``<digit>_tip`` at each fingertip
    and a site ``marker_<LABEL>`` at each marker frame.

    The URDF's ``<mujoco><compiler fusestatic="false"/></mujoco>`` keeps the fingertip bodies;
    one site is added at each fingertip body origin. The result is compiled to check it.

    Args:
        urdf_text: URDF XML text (as written by :func:`handmodel.hand.template.render_urdf`).

    Returns:
        MJCF XML text.

    Raises:
        DependencyError: mujoco is not installed.
        ModelError: MuJoCo rejects the URDF or a fingertip body is missing.
    """
    mujoco = _mujoco()
    try:
        spec = mujoco.MjSpec.from_string(urdf_text)
    except Exception as exc:  # mujoco raises ValueError with its parser's text
        raise ModelError(f"MuJoCo cannot read the URDF: {exc}") from None
    for d in DIGITS:
        body = spec.body(f"{d}_tip")
        if body is None:
            raise ModelError(f"the URDF has no fingertip body {d}_tip for MuJoCo")
        body.add_site(name=f"{d}_tip", pos=[0.0, 0.0, 0.0], size=[0.002, 0.002, 0.002])
    for body in list(spec.bodies):  # a site at every marker frame (URDF marker_<LABEL>)
        if body.name.startswith("marker_"):
            body.add_site(name=body.name, pos=[0.0, 0.0, 0.0], size=[0.0025, 0.0025, 0.0025])
    try:
        spec.compile()
        xml = _restore_precision(spec.to_xml(), spec)
        mujoco.MjModel.from_xml_string(xml)
    except Exception as exc:
        raise ModelError(f"MuJoCo cannot compile the hand: {exc}") from None
    return xml


def export_mjcf(params: HandParameters, path: str | Path, force: bool = False) -> Path:
    """Render ``params`` to a MuJoCo MJCF file (fingertip sites included), atomically.

    Args:
        params: the hand.
        path: destination file.
        force: overwrite an existing file.

    Raises:
        OutputExistsError: ``path`` exists and ``force`` is false.
        DependencyError: mujoco is not installed.
    """
    check_writable(path, force)
    return write_atomic(path, urdf_to_mjcf(render_urdf(params)), force=force)
