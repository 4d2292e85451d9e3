"""Anatomical bone visuals: MyoHand's 27 hand bones placed on a subject's segments.

The bones are MyoHand's (``myo-sim``, Apache-2.0), which are the Holzbaur/MoBL bones of
OpenSim's arm geometry (CC BY 3.0); ``bone_meshes/NOTICE`` credits both. They were brought
ONCE into a canonical frame per bone by ``tools/build_bone_meshes.py`` and ship inside the
package (:data:`MESH_PACKAGE`) as binary STL files of the RIGHT hand, with the table
``bones.json`` (template lengths, MyoHand's hand breadth). The canonical frames:

- a segment bone (``kind == "segment"``: the phalanges and the thumb metacarpal, one per
  moving link of :data:`handmodel.hand.markermodel.SEGMENT_LINKS`): origin at the proximal joint
  centre (MyoHand's flexion anchor), x toward the distal joint centre (a distal phalanx:
  along its shaft, to the bone's tip), y the flexion axis of the segment's reference joint
  (positive flexion toward the palm; the joint at its proximal end, for the thumb metacarpal
  its MCP) made orthogonal to x, z = x cross y (dorsal). ``length_m``: the template's
  joint-to-joint length (a distal phalanx: joint to bone tip);
- a finger metacarpal (``kind == "metacarpal"``, on the palm link): the ray from the wrist
  centre to the MCP joint, re-anchored at the CMC (MyoHand's metacarpal origins are
  mid-shaft): origin at the CMC, the point of the ray level with the bone's proximal end,
  x along the ray toward the MCP, z the palm's dorsal axis made orthogonal to x, y = z cross x.
  ``length_m``: CMC to MCP, ``ray_length_m``: wrist centre to MCP;
- a carpal (``kind == "carpal"``, on the palm link): MyoHand's palm frame (origin at the wrist
  joint centre, x toward the third MCP, z dorsal); ``length_m``: wrist centre to the third MCP.

Per subject (:func:`bone_visuals`), each bone sits on its link and is scaled along x by the
subject's length over the template's (a segment: its segment length; a metacarpal and the
carpals: the wrist-to-MCP distance of its ray, of the third ray), across (y, z) by the hand
breadth over MyoHand's. A left hand uses mirrored meshes (y -> -y, the triangle winding
reversed so the normals still point outward), never a negative scale. Every scale is positive.

A vertex ``v`` of the side's mesh (:func:`bone_mesh`) sits in its link's frame at::

    p_link = R @ (scale * v) + xyz        # R = rotation_in_link, xyz = xyz_in_link_m

which is exactly a URDF ``<visual><origin xyz rpy/><geometry><mesh scale/>``, a MuJoCo mesh
asset ``scale`` with a geom ``pos``/``quat``, or an OpenSim ``Mesh`` with ``scale_factors`` on
a ``PhysicalOffsetFrame``. :func:`write_bone_meshes` writes the side's meshes (unscaled, or
with the scale applied) into a folder, named ``<name>.stl`` (:attr:`BoneVisual.mesh`).
"""

from __future__ import annotations

import functools
import json
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from ..errors import DependencyError, ModelError
from ..hand.kinematics import digit_fk_axes
from ..hand.parameters import HandParameters
from ..names import DIGIT_JOINTS, FINGERS
from ..output import check_writable, output_set, write_atomic

MESH_PACKAGE = "handmodel.bone_meshes"
"""The package folder holding the canonical meshes, ``bones.json``, NOTICE and LICENSEs."""
TABLE_NAME = "bones.json"
PALM_LINK = "palm"
KINDS = ("segment", "metacarpal", "carpal")

# Per digit, per segment (0-2) the index (DIGIT_JOINTS order) of the joint whose flexion axis
# fixes the bone's roll: the segment's proximal flexion joint; the thumb metacarpal's MCP.
_REFERENCE_JOINT = {"thumb": (3, 3, 5), **{f: (1, 2, 3) for f in FINGERS}}


def _trimesh():
    try:
        import trimesh
    except ImportError:
        raise DependencyError("trimesh", "bone meshes") from None
    return trimesh


def mesh_folder_of(path: str | Path) -> Path:
    """The folder of a URDF's or MJCF's bone meshes, beside the file: ``S01_meshes`` for
    ``S01.urdf``, ``S01.xml`` and ``S01.mjcf.xml`` alike (they share the same meshes)."""
    path = Path(path)
    name = path.name
    for suffix in (".xml", ".mjcf", ".urdf"):
        name = name.removesuffix(suffix)
    return path.with_name(f"{name or path.name}_meshes")


def mesh_folder() -> Path:
    """The installed folder of the canonical (right-hand) bone meshes."""
    return Path(str(resources.files(MESH_PACKAGE)))


@functools.lru_cache(maxsize=1)
def template_table() -> dict:
    """``bones.json``: the template (MyoHand) figures and, per bone name, its row.

    A row: ``kind`` (:data:`KINDS`), ``link``, ``digit`` and ``segment`` (segment bones),
    ``mesh`` (file name), ``myohand_mesh`` (the myo-sim mesh it came from), ``length_m``,
    and for a metacarpal ``ray_length_m``.
    """
    path = mesh_folder() / TABLE_NAME
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise ModelError(f"{path}: cannot read the bone table ({exc})") from None


def bone_names() -> tuple[str, ...]:
    """Every bone's name (27), segment bones first, then the metacarpals, then the carpals."""
    rows = template_table()["bones"]
    return tuple(sorted(rows, key=lambda n: (KINDS.index(rows[n]["kind"]), list(rows).index(n))))


def canonical_mesh_path(name: str) -> Path:
    """The shipped canonical (right-hand) STL of one bone.

    Raises:
        ModelError: no such bone.
    """
    rows = template_table()["bones"]
    if name not in rows:
        raise ModelError(f"no bone {name!r}; the bones are {', '.join(rows)}")
    return mesh_folder() / rows[name]["mesh"]


@dataclass(frozen=True)
class BoneVisual:
    """One bone of one subject: which mesh, on which link, where and how scaled.

    Attributes:
        name: the bone (``index_proximal``, ``index_metacarpal``, ``capitate``, ...).
        link: the URDF link (and MJCF body, OpenSim body) that carries it.
        kind: ``segment``, ``metacarpal`` or ``carpal``.
        side: the hand's side; a left hand's mesh is the canonical one mirrored (y -> -y).
        xyz_in_link_m: the mesh frame's origin in the link frame.
        rotation_in_link: the mesh frame's axes in the link frame (3 x 3 rows, proper rotation).
        scale: per-axis scale of the mesh (x along the segment, y and z across), all positive.
        template_length_m: the template length x is scaled from (``bones.json``).
        length_m: the subject's length x is scaled to (``scale[0] * template_length_m``).
    """

    name: str
    link: str
    kind: str
    side: str
    xyz_in_link_m: tuple[float, float, float]
    rotation_in_link: tuple[tuple[float, float, float], ...]
    scale: tuple[float, float, float]
    template_length_m: float
    length_m: float

    @property
    def mesh(self) -> str:
        """File name of the side's mesh as :func:`write_bone_meshes` writes it."""
        return f"{self.name}.stl"

    @property
    def canonical_path(self) -> Path:
        """The shipped right-hand canonical mesh (mirror it for a left hand)."""
        return canonical_mesh_path(self.name)

    @property
    def rpy_rad(self) -> tuple[float, float, float]:
        """``rotation_in_link`` as URDF roll, pitch, yaw (R = Rz(yaw) Ry(pitch) Rx(roll))."""
        from scipy.spatial.transform import Rotation

        return tuple(
            float(v) + 0.0 for v in Rotation.from_matrix(self.rotation_in_link).as_euler("xyz")
        )

    @property
    def quat_wxyz(self) -> tuple[float, float, float, float]:
        """``rotation_in_link`` as a unit quaternion (w, x, y, z), MuJoCo's order."""
        from scipy.spatial.transform import Rotation

        x, y, z, w = Rotation.from_matrix(self.rotation_in_link).as_quat()
        return (float(w), float(x), float(y), float(z))

    def transform_in_link(self) -> np.ndarray:
        """The 4 x 4 map from mesh vertices (unscaled) to the link frame, scale included."""
        t = np.eye(4)
        t[:3, :3] = np.asarray(self.rotation_in_link) * np.asarray(self.scale)
        t[:3, 3] = self.xyz_in_link_m
        return t

    def vertices_in_link(self) -> np.ndarray:
        """The side's mesh vertices (N, 3) placed in the link frame."""
        v = np.asarray(bone_mesh(self.name, self.side).vertices)
        return (v * np.asarray(self.scale)) @ np.asarray(self.rotation_in_link).T + np.asarray(
            self.xyz_in_link_m
        )


@functools.lru_cache(maxsize=64)
def _mesh(name: str, side: str):
    trimesh = _trimesh()
    path = canonical_mesh_path(name)
    try:
        # STL repeats each triangle's corners: merge them (the same triangles, shared corners)
        mesh = trimesh.load_mesh(str(path), file_type="stl", process=False)
        mesh.merge_vertices()
    except Exception as exc:  # trimesh raises many kinds
        raise ModelError(f"{path}: cannot read the bone mesh ({exc})") from None
    if side == "left":
        mesh.vertices = mesh.vertices * np.array([1.0, -1.0, 1.0])
        mesh.faces = mesh.faces[:, ::-1]  # a mirror turns the winding: turn it back
    mesh.vertices.flags.writeable = False
    mesh.faces.flags.writeable = False
    return mesh


def bone_mesh(name: str, side: str = "right"):
    """The canonical mesh of one bone for a side (a copy; a left hand's is mirrored y -> -y
    with its triangle winding reversed, so its normals point outward).

    Returns:
        trimesh.Trimesh, in metres, in the bone's canonical frame.

    Raises:
        ModelError: no such bone or side, or the shipped mesh cannot be read.
        DependencyError: trimesh is not installed.
    """
    if side not in ("right", "left"):
        raise ModelError(f"side must be 'right' or 'left', got {side!r}")
    return _mesh(name, side).copy()


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def _frame_x_y(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Rotation with columns x, y (made orthogonal to x), x cross y."""
    x = _unit(x)
    y = _unit(y - (y @ x) * x)
    return np.stack([x, y, np.cross(x, y)], axis=1)


def _frame_x_z(x: np.ndarray, z: np.ndarray) -> np.ndarray:
    """Rotation with columns x, z cross x, z (made orthogonal to x)."""
    x = _unit(x)
    z = _unit(z - (z @ x) * x)
    return np.stack([x, np.cross(z, x), z], axis=1)


def _tuple3(m: np.ndarray) -> tuple:
    return tuple(tuple(float(v) + 0.0 for v in row) for row in np.asarray(m))


def breadth_ratio(params: HandParameters) -> float:
    """The subject's hand breadth over MyoHand's: the bones' scale across their long axis."""
    return params.hand_breadth_m / float(template_table()["template"]["hand_breadth_m"])


def bone_visuals(params: HandParameters) -> tuple[BoneVisual, ...]:
    """Every bone of a subject (27), placed and scaled on its link (see the module doc).

    Args:
        params: the hand (either side).

    Returns:
        One :class:`BoneVisual` per bone, in :func:`bone_names` order: at least one on every
        moving segment link and the rest on ``palm``.
    """
    table = template_table()
    rows = table["bones"]
    b = breadth_ratio(params)
    s = params.mirror_sign
    segment_frames = {}
    for d, p in params.digits.items():
        _, frames, axes = digit_fk_axes(d, p, np.zeros(len(DIGIT_JOINTS[d])), s)
        segment_frames[d] = (frames, axes)
    middle_ray = float(np.linalg.norm(params.middle.base_in_palm_m))
    out = []
    for name in bone_names():
        row = rows[name]
        kind, length_t = row["kind"], float(row["length_m"])
        if kind == "segment":
            d, k = row["digit"], int(row["segment"])
            frames, axes = segment_frames[d]
            flex_in_link = frames[k].T @ axes[_REFERENCE_JOINT[d][k]]
            rot = _frame_x_y(np.array([1.0, 0.0, 0.0]), flex_in_link)
            xyz = np.zeros(3)
            length = params.digit(d).lengths_m[k]
        elif kind == "metacarpal":
            base = np.asarray(params.digit(row["digit"]).base_in_palm_m, dtype=float)
            ray = float(np.linalg.norm(base))
            k_along = ray / float(row["ray_length_m"])
            rot = _frame_x_z(base, np.array([0.0, 0.0, 1.0]))
            length = k_along * length_t
            xyz = base - rot[:, 0] * length  # the CMC: the MCP moved back along the ray
        else:
            rot = np.eye(3)
            xyz = np.zeros(3)
            length = middle_ray / float(table["template"]["palm_length_m"]) * length_t
        out.append(
            BoneVisual(
                name=name,
                link=row["link"],
                kind=kind,
                side=params.side,
                xyz_in_link_m=tuple(float(v) + 0.0 for v in xyz),
                rotation_in_link=_tuple3(rot),
                scale=(length / length_t, b, b),
                template_length_m=length_t,
                length_m=float(length),
            )
        )
    return tuple(out)


def bone_mesh_files(params: HandParameters, scaled: bool = False) -> dict[str, bytes]:
    """A subject's bone meshes as binary STL bytes, by file name (:attr:`BoneVisual.mesh`).

    Args:
        params: the hand; a left hand gets the mirrored meshes.
        scaled: apply each bone's :attr:`BoneVisual.scale` to the vertices (see
            :func:`write_bone_meshes`).
    """
    out = {}
    for v in bone_visuals(params):
        mesh = bone_mesh(v.name, params.side)
        if scaled:
            mesh.vertices = np.asarray(mesh.vertices) * np.asarray(v.scale)
        out[v.mesh] = mesh.export(file_type="stl")
    return out


LICENSE_FILES = ("NOTICE", "LICENSE-Apache-2.0", "LICENSE-CC-BY-3.0")
"""The credits that travel with the meshes (copied beside them by :func:`write_bone_meshes`)."""


def write_bone_meshes(
    params: HandParameters,
    folder: str | Path,
    scaled: bool = False,
    force: bool = False,
    notice: bool = True,
) -> dict[str, Path]:
    """Write a subject's bone meshes (binary STL, metres) into ``folder``.

    Inside an :func:`handmodel.output.output_set` the files appear with the rest of the set.
    A file that exists with the very same bytes is left as it is (not an overwrite).

    Args:
        params: the hand; a left hand gets the mirrored meshes.
        folder: destination folder (created if missing); files are ``<name>.stl``.
        scaled: apply each bone's :attr:`BoneVisual.scale` to the vertices (then place the
            mesh with scale 1); False: the side's canonical meshes, to be scaled by the
            consumer (URDF ``<mesh scale>``, MuJoCo asset ``scale``, OpenSim
            ``scale_factors``).
        force: overwrite existing files.
        notice: also copy :data:`LICENSE_FILES` (the meshes' credits) into the folder.

    Returns:
        Bone name -> written path (the credits are not listed).

    Raises:
        OutputExistsError: a file exists with other bytes and ``force`` is false (nothing is
            written then).
    """
    folder = Path(folder)
    names = {v.mesh: v.name for v in bone_visuals(params)}
    data = bone_mesh_files(params, scaled)
    if notice:
        data.update({n: (mesh_folder() / n).read_bytes() for n in LICENSE_FILES})
    todo = {}
    for file, raw in data.items():
        path = folder / file
        if path.is_file() and path.read_bytes() == raw:
            continue
        todo[check_writable(path, force)] = raw
    with output_set(force=force):  # all files or none (joins an enclosing export's set)
        for path, raw in todo.items():
            write_atomic(path, raw, force=force)
    return {names[file]: folder / file for file in data if file in names}


__all__ = [
    "LICENSE_FILES",
    "MESH_PACKAGE",
    "BoneVisual",
    "bone_mesh",
    "bone_mesh_files",
    "bone_names",
    "bone_visuals",
    "breadth_ratio",
    "canonical_mesh_path",
    "mesh_folder",
    "mesh_folder_of",
    "template_table",
    "write_bone_meshes",
]
