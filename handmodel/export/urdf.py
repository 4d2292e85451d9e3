"""Exporting a hand as URDF (the rendered xacro template, :mod:`handmodel.hand.template`), with
its bone meshes (:mod:`handmodel.export.bones`) as the visuals by default."""

from __future__ import annotations

from pathlib import Path
from xml.dom import minidom

from ..errors import ModelError
from ..hand.parameters import HandParameters
from ..hand.template import render_urdf
from ..output import check_writable, output_set, write_atomic
from .bones import bone_visuals, mesh_folder_of, write_bone_meshes

VISUALS = ("bones", "capsules")
"""What an export draws: the bone meshes (default) or the template's capsules and palm box."""
BONE_COLOR_RGBA = (0.91, 0.87, 0.78, 1.0)


def _fmt(values) -> str:
    return " ".join(format(float(v) + 0.0, ".10g") for v in values)  # as the template prints


def check_visuals(visuals: str) -> None:
    """Raises ModelError unless ``visuals`` is one of :data:`VISUALS`."""
    if visuals not in VISUALS:
        raise ModelError(f"visuals must be one of {', '.join(VISUALS)}, got {visuals!r}")


def _drop_blank_text(node) -> None:
    for child in list(node.childNodes):
        if child.nodeType == child.TEXT_NODE and not child.data.strip():
            node.removeChild(child)
        else:
            _drop_blank_text(child)


def render_export_urdf(
    params: HandParameters, visuals: str = "bones", mesh_uri: str = "meshes/"
) -> str:
    """The URDF text of an export.

    With bones every link's visuals are its bone meshes (the collision capsules and the
    inertias stay the template's), each ``<mesh filename="{mesh_uri}<bone>.stl" scale>`` at
    its :class:`~handmodel.export.bones.BoneVisual` pose; with capsules the template's URDF.

    Args:
        params: the hand.
        visuals: ``"bones"`` or ``"capsules"``.
        mesh_uri: the prefix of each mesh file: a folder relative to the URDF
            (``"S01_meshes/"``) or ``"package://NAME/meshes/"``.
    """
    check_visuals(visuals)
    text = render_urdf(params)
    if visuals == "capsules":
        return text
    doc = minidom.parseString(text)
    _drop_blank_text(doc)
    robot = doc.documentElement
    material = doc.createElement("material")
    material.setAttribute("name", "bone")
    color = doc.createElement("color")
    color.setAttribute("rgba", _fmt(BONE_COLOR_RGBA))
    material.appendChild(color)
    robot.insertBefore(material, robot.getElementsByTagName("link")[0])
    links = {el.getAttribute("name"): el for el in robot.getElementsByTagName("link")}
    for link in links.values():
        for visual in [c for c in link.childNodes if getattr(c, "tagName", "") == "visual"]:
            link.removeChild(visual)
    for bone in bone_visuals(params):
        link = links[bone.link]
        visual = doc.createElement("visual")
        origin = doc.createElement("origin")
        origin.setAttribute("xyz", _fmt(bone.xyz_in_link_m))
        origin.setAttribute("rpy", _fmt(bone.rpy_rad))
        geometry = doc.createElement("geometry")
        mesh = doc.createElement("mesh")
        mesh.setAttribute("filename", mesh_uri + bone.mesh)
        mesh.setAttribute("scale", _fmt(bone.scale))
        geometry.appendChild(mesh)
        mat = doc.createElement("material")
        mat.setAttribute("name", "bone")
        for child in (origin, geometry, mat):
            visual.appendChild(child)
        # before the link's collision and inertial elements, where xacro writes its visuals
        anchor = next((c for c in link.childNodes if getattr(c, "tagName", "") in
                       ("collision", "inertial")), None)  # fmt: skip
        link.insertBefore(visual, anchor)
    out = doc.toprettyxml(indent="  ")
    return "\n".join(line for line in out.splitlines() if line.strip()) + "\n"


def export_urdf(
    params: HandParameters, path: str | Path, force: bool = False, visuals: str = "bones"
) -> Path:
    """Render ``params`` to a URDF file, atomically, with its bone meshes beside it.

    With bones the meshes go to :func:`~handmodel.export.bones.mesh_folder_of` (``S01.urdf``:
    ``S01_meshes/``) with their credits, referenced by relative path
    (``S01_meshes/index_proximal.stl``), which yourdfpy, MuJoCo and PyBullet resolve against
    the URDF's folder (Pinocchio against its ``package_dirs``: pass that folder).

    Args:
        params: the hand.
        path: destination file.
        force: overwrite existing files.
        visuals: ``"bones"`` or ``"capsules"`` (no mesh files).

    Raises:
        OutputExistsError: ``path`` (or a mesh file, with other bytes) exists and ``force`` is
            false; nothing is written then.
    """
    check_visuals(visuals)
    check_writable(path, force)
    if visuals == "capsules":
        return write_atomic(path, render_urdf(params), force=force)
    meshes = mesh_folder_of(path)
    text = render_export_urdf(params, "bones", f"{meshes.name}/")
    with output_set(force):
        write_bone_meshes(params, meshes, force=force)
        write_atomic(path, text, force=force)
    return Path(path)
