"""Exporting a hand as MuJoCo MJCF, converted from its URDF, with a site at every fingertip and
marker frame, and its bones as mesh assets with the subject's own scale."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

from ..errors import DependencyError, ModelError
from ..hand.parameters import HandParameters
from ..hand.template import render_urdf
from ..names import DIGITS
from ..output import check_writable, output_set, write_atomic
from .bones import bone_mesh_files, mesh_folder_of, write_bone_meshes
from .urdf import check_visuals, render_export_urdf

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
        "mesh": (spec.meshes, ("scale",)),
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


def urdf_to_mjcf(urdf_text: str, meshes: dict[str, bytes] | None = None) -> str:
    """Convert a handmodel URDF into MuJoCo MJCF with a site ``<digit>_tip`` at each fingertip
    and a site ``marker_<LABEL>`` at each marker frame.

    The URDF's ``<mujoco><compiler fusestatic="false"/></mujoco>`` keeps the fingertip bodies;
    one site is added at each fingertip body origin. The result is compiled to check it. Mesh
    visuals become MuJoCo mesh assets with the URDF's scale, under the same file names.

    Args:
        urdf_text: URDF XML text (as written by :func:`handmodel.hand.template.render_urdf`
            or :func:`handmodel.export.urdf.render_export_urdf`).
        meshes: the mesh files the URDF names (file name as written in it -> bytes).

    Returns:
        MJCF XML text.

    Raises:
        DependencyError: mujoco is not installed.
        ModelError: MuJoCo rejects the URDF or a fingertip body is missing.
    """
    mujoco = _mujoco()
    try:
        spec = mujoco.MjSpec.from_string(urdf_text, assets=dict(meshes or {}))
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
        mujoco.MjModel.from_xml_string(xml, dict(meshes or {}))
    except Exception as exc:
        raise ModelError(f"MuJoCo cannot compile the hand: {exc}") from None
    return xml


def export_mjcf(
    params: HandParameters, path: str | Path, force: bool = False, visuals: str = "bones"
) -> Path:
    """Render ``params`` to a MuJoCo MJCF file (fingertip sites included), atomically.

    With bones the meshes go to :func:`~handmodel.export.bones.mesh_folder_of` beside it
    (``S01.mjcf.xml``: ``S01_meshes/``, shared with the subject's URDF), each a mesh asset
    with the subject's own scale.

    Args:
        params: the hand.
        path: destination file.
        force: overwrite existing files.
        visuals: ``"bones"`` or ``"capsules"``.

    Raises:
        OutputExistsError: ``path`` (or a mesh file, with other bytes) exists and ``force`` is
            false; nothing is written then.
        DependencyError: mujoco is not installed.
    """
    check_visuals(visuals)
    check_writable(path, force)
    if visuals == "capsules":
        return write_atomic(path, urdf_to_mjcf(render_urdf(params)), force=force)
    folder = mesh_folder_of(path)
    text = render_export_urdf(params, "bones", f"{folder.name}/")
    files = {f"{folder.name}/{n}": b for n, b in bone_mesh_files(params).items()}
    xml = urdf_to_mjcf(text, files)
    with output_set(force):
        write_bone_meshes(params, folder, force=force)
        write_atomic(path, xml, force=force)
    return Path(path)
