"""Browser view of a trial: the hand model posed per frame, measured and predicted markers.

The scene is a meshcat scene in the palm frame (metres). The hand is drawn as its bones
(:mod:`handmodel.export.bones`; its URDF's capsules under ``handmodel/capsules``, hidden: a
toggle in meshcat's controls, and the key ``b`` on the standalone page) and animated with one
keyframe per trial frame; every measured marker is a small blue sphere, every predicted
fingertip an orange sphere joined by a thin dark rod to its measured fingertip. An optional
translucent ghost shows a baseline hand, and a simulated grasp's ball is drawn where it is.
What is drawn comes from a :class:`~handmodel.apps.viewerdata.ViewerData` (angles mapped onto
each hand by joint name, at most :data:`~handmodel.apps.viewerdata.FRAME_BUDGET` frames).

:func:`write_html` exports a standalone page (opens offline from disk) and :func:`serve` runs a
live meshcat server; both carry the same panel (:func:`panel_html`): title, frames, a time
readout, the colour legend and the per-digit error table with its error definition.
"""

from __future__ import annotations

import contextlib
import html
import io
import itertools
import math
import string
import webbrowser
from collections import Counter
from collections.abc import Mapping
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..errors import DependencyError, HandModelError
from ..names import DIGITS
from ..output import check_writable, write_atomic
from .viewerdata import FRAME_BUDGET, TABLE_ROWS, ViewerData

if TYPE_CHECKING:
    import meshcat

    from ..hand.model import HandModel

MEASURED_COLOR = 0x0A64FF
"""Measured skin markers and measured fingertips (saturated blue)."""
PREDICTED_COLOR = 0xFF7F0E
"""Model-predicted fingertips (saturated orange)."""
ERROR_LINE_COLOR = 0x303030
"""Rod from each predicted fingertip to its measured fingertip."""
GHOST_COLOR = 0x7F8FA6
"""Baseline ghost hand (drawn at :data:`GHOST_OPACITY`)."""
GHOST_OPACITY = 0.3
BALL_COLOR = 0x2CA02C
"""The ball of a simulated grasp (green, drawn at :data:`BALL_OPACITY`)."""
BALL_OPACITY = 0.35
DEFAULT_SKIN_COLOR = 0xE3B599

MARKER_RADIUS_M = 0.0025
MEASURED_TIP_RADIUS_M = 0.0025
PREDICTED_TIP_RADIUS_M = 0.0035
ERROR_LINE_RADIUS_M = 0.0006

_VIEW_DIRECTION = (-0.2, 0.6, 0.8)  # camera seen from the hand: proximal, radial, dorsal
_VIEW_DISTANCE = 1.1  # camera distance / diagonal of the hand's box at the first frame
_TINY = 1e-6
_ROOT = "handmodel"


def _meshcat():
    try:
        import meshcat
        import meshcat.animation
        import meshcat.geometry
        import meshcat.path
    except ImportError:
        raise DependencyError("meshcat", "the viewer") from None
    return meshcat


# ---------------------------------------------------------------------------------- scene
def _rgb_int(rgba: np.ndarray) -> int:
    r, g, b = (round(float(np.clip(c, 0.0, 1.0)) * 255) for c in rgba[:3])
    return (r << 16) | (g << 8) | b


def _rot_x(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    t = np.eye(4)
    t[1:3, 1:3] = [[c, -s], [s, c]]
    return t


_Y_TO_Z = _rot_x(math.pi / 2)  # meshcat cylinders run along y, URDF (coal) ones along z


class _BoneShape:
    """A bone mesh placed in its link frame (vertices in metres, scale applied)."""

    def __init__(self, vertices: np.ndarray, faces: np.ndarray):
        self.vertices = vertices
        self.faces = faces


class _HandDrawing:
    """The visuals of a HandModel grouped by parent joint, posed in the palm frame.

    ``visuals``: ``"bones"`` draws the bone meshes of :mod:`handmodel.export.bones` (when the
    model's parameters are known; else the URDF's primitives), ``"capsules"`` the URDF's
    capsules and palm box.
    """

    def __init__(self, model: HandModel, visuals: str = "capsules"):
        import pinocchio as pin

        self._pin = pin
        self.model = model
        self.joints: list[int] = []
        self.visuals: list[tuple[int, str, Any, np.ndarray, np.ndarray]] = []
        if visuals == "bones" and model.params is not None:
            self._add_bones(model)
        else:
            self._add_primitives(model)
        self.data = model.model.createData()
        self.palm_frame = model.model.getFrameId("palm")

    def _add(self, j: int, name: str, shape: Any, placement: np.ndarray, rgba) -> None:
        if j not in self.joints:
            self.joints.append(j)
        self.visuals.append((j, name, shape, placement, np.asarray(rgba, dtype=float)))

    def _add_bones(self, model: HandModel) -> None:
        from ..export.bones import bone_mesh, bone_visuals
        from ..export.urdf import BONE_COLOR_RGBA

        for bone in bone_visuals(model.params):
            frame = model.model.frames[model.model.getFrameId(bone.link)]
            faces = np.asarray(bone_mesh(bone.name, bone.side).faces, dtype=np.uint32)
            shape = _BoneShape(bone.vertices_in_link().astype(np.float32), faces)
            self._add(int(frame.parentJoint), f"bone_{bone.name}", shape,
                      frame.placement.homogeneous.copy(), BONE_COLOR_RGBA)  # fmt: skip

    def _add_primitives(self, model: HandModel) -> None:
        pin = self._pin
        urdf = model.urdf
        if model.params is not None and "<mesh " in urdf:  # a bone URDF: its capsules instead
            from ..hand.template import render_urdf

            urdf = render_urdf(model.params)
        try:
            geom = pin.buildGeomFromUrdfString(model.model, urdf, pin.GeometryType.VISUAL)
        except Exception as exc:  # pinocchio raises ValueError/RuntimeError with C++ text
            raise HandModelError(f"the URDF visuals cannot be read: {exc}") from None
        for obj in geom.geometryObjects:
            kind = type(obj.geometry).__name__
            if kind not in ("Cylinder", "Sphere", "Box"):
                continue
            self._add(int(obj.parentJoint), obj.name, obj.geometry,
                      obj.placement.homogeneous.copy(), obj.meshColor.copy())  # fmt: skip

    def joint_names(self) -> list[str]:
        return [self.model.model.names[j] for j in self.joints]

    def poses(self, q: np.ndarray) -> list[np.ndarray]:
        """4x4 placement in the palm frame of every joint that carries visuals."""
        pin = self._pin
        pin.forwardKinematics(self.model.model, self.data, q)
        pin.updateFramePlacements(self.model.model, self.data)
        palm_inv = self.data.oMf[self.palm_frame].inverse()
        return [(palm_inv * self.data.oMi[j]).homogeneous for j in self.joints]

    def draw(self, vis: meshcat.Visualizer, prefix: str, color: int | None, opacity: float):
        """Create the meshcat objects under ``prefix/<joint>/<visual>``."""
        g = _meshcat().geometry
        for j, name, shape, placement, rgba in self.visuals:
            kind = type(shape).__name__
            if kind == "Cylinder":
                geometry = g.Cylinder(2.0 * float(shape.halfLength), float(shape.radius))
                placement = placement @ _Y_TO_Z
            elif kind == "Sphere":
                geometry = g.Sphere(float(shape.radius))
            elif kind == "_BoneShape":
                geometry = g.TriangularMeshGeometry(shape.vertices, shape.faces)
            else:
                geometry = g.Box([2.0 * float(h) for h in shape.halfSide])
            c = _rgb_int(rgba) if color is None else color
            if opacity < 1.0:
                material = g.MeshLambertMaterial(
                    color=c, opacity=opacity, transparent=True, depthWrite=False
                )
            else:
                material = g.MeshLambertMaterial(color=c)
            node = vis[f"{prefix}/{self.model.model.names[j]}/{name}"]
            node.set_object(geometry, material)
            node.set_transform(placement)


def _hand_drawings(model: HandModel) -> list[tuple[str, _HandDrawing]]:
    """The subject's hand as drawn: its bones under ``hand``, its capsules under ``capsules``
    (hidden at first; a model without parameters has its URDF's visuals under ``hand``)."""
    if model.params is None:
        return [(f"{_ROOT}/hand", _HandDrawing(model))]
    return [(f"{_ROOT}/hand", _HandDrawing(model, "bones")),
            (f"{_ROOT}/capsules", _HandDrawing(model))]  # fmt: skip


def _translation(p: np.ndarray) -> np.ndarray:
    t = np.eye(4)
    t[:3, 3] = p
    return t


def _rods(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Transforms (T, 4, 4, without scale) and lengths (T,) of unit y-cylinders from ``a`` to
    ``b`` (each (T, 3)); a rod shorter than 1 nm keeps the identity rotation."""
    d = b - a
    length = np.linalg.norm(d, axis=1)
    t = np.broadcast_to(np.eye(4), (len(a), 4, 4)).copy()
    t[:, :3, 3] = (a + b) / 2.0
    ok = length >= 1e-9
    y = d[ok] / length[ok, None]
    helper = np.where((np.abs(y[:, 0]) < 0.9)[:, None], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0])
    x = np.cross(y, helper)
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    t[ok, :3, :3] = np.stack([x, y, np.cross(x, y)], axis=2)
    return t, np.where(ok, length, 0.0)


def _quaternions_xyzw(rotations: np.ndarray) -> np.ndarray:
    """(T, 4) unit quaternions ``[x, y, z, w]``, ``w >= 0``, of (T, 3, 3) rotations: what
    meshcat's ``js_quaternion`` gives each, for all frames at once."""
    from scipy.spatial.transform import Rotation

    return Rotation.from_matrix(rotations).as_quat(canonical=True)


def _set_tracks(anim: Any, path: str, transforms: np.ndarray, **properties) -> None:
    """One clip of ``anim`` at scene ``path`` with a keyframe per frame: the position and
    quaternion of ``transforms`` (T, 4, 4), then each ``name=(jstype, values)`` in turn, as
    meshcat's ``AnimationFrameVisualizer.set_transform`` and ``set_property`` would make them
    frame by frame (thousands of times slower: a 3x3 eigendecomposition per keyframe)."""
    mc = _meshcat()
    frames = list(range(len(transforms)))
    tracks = {
        "position": ("vector3", transforms[:, :3, 3].tolist()),
        "quaternion": ("quaternion", _quaternions_xyzw(transforms[:, :3, :3]).tolist()),
        **properties,
    }
    clip = mc.animation.AnimationClip(fps=anim.default_framerate)
    for name, (jstype, values) in tracks.items():
        clip.tracks[name] = mc.animation.AnimationTrack(name, jstype, list(frames), list(values))
    anim.clips[mc.path.Path(("meshcat", *path.split("/")))] = clip


def _fill_gaps(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(T, 3) positions with gaps filled from the next valid frame (the last at the end).

    Returns the filled positions and the mask of valid frames.
    """
    valid = np.isfinite(points).all(axis=1)
    out = points.copy()
    if not valid.any():
        return np.zeros_like(points), valid
    idx = np.where(valid)[0]
    nearest = idx[np.clip(np.searchsorted(idx, np.arange(len(points))), 0, len(idx) - 1)]
    out[~valid] = points[nearest[~valid]]
    return out, valid


def marker_paths(labels: tuple[str, ...]) -> list[str]:
    """Scene path of every marker, ``handmodel/markers/<label>`` made safe and unique."""
    out: list[str] = []
    for label in labels:
        safe = "".join(c if c.isalnum() or c in "_-." else "_" for c in label) or "marker"
        path, n = f"{_ROOT}/markers/{safe}", 1
        while path in out:
            n += 1
            path = f"{_ROOT}/markers/{safe}_{n}"
        out.append(path)
    return out


def _check_models(model: HandModel, data: ViewerData, baseline_model: HandModel | None) -> None:
    if model.nq != data.q.shape[1]:
        raise HandModelError(
            f"viewer data: q has {data.q.shape[1]} angles; the hand has {model.nq}"
        )
    if data.baseline_q is not None and baseline_model is None:
        raise HandModelError("viewer data has a baseline posture but no baseline model was given")


def build_animation(
    model: HandModel, data: ViewerData, baseline_model: HandModel | None = None
) -> meshcat.animation.Animation:
    """The meshcat animation of a trial: one keyframe per trial frame at ``data.rate_hz``.

    Args:
        model: the subject's hand.
        data: the trial.
        baseline_model: optional baseline hand, animated as a ghost in posture
            ``data.baseline_q`` (``data.q`` if that is None).

    Returns:
        The animation; clip paths are the scene paths under ``/meshcat/handmodel``.
    """
    mc = _meshcat()
    _check_models(model, data, baseline_model)
    anim = mc.animation.Animation(default_framerate=data.rate_hz / data.frame_step)
    q = data.q_for(model)
    hands = [(prefix, drawing, q) for prefix, drawing in _hand_drawings(model)]
    if baseline_model is not None:
        ghost_q = data.baseline_q_for(baseline_model)
        hands.append((f"{_ROOT}/ghost", _HandDrawing(baseline_model, "bones"), ghost_q))
    for prefix, drawing, qs in hands:
        poses = np.array([drawing.poses(qi) for qi in qs]).reshape(len(qs), -1, 4, 4)
        for k, name in enumerate(drawing.joint_names()):
            _set_tracks(anim, f"{prefix}/{name}", poses[:, k])

    def animate_point(path: str, points: np.ndarray) -> None:
        filled, valid = _fill_gaps(points)
        t = np.broadcast_to(np.eye(4), (len(points), 4, 4)).copy()
        t[:, :3, 3] = filled
        _set_tracks(anim, path, t, visible=("boolean", valid.tolist()))

    for k, path in enumerate(marker_paths(data.marker_labels)):
        animate_point(path, data.markers_m[:, k])
    for k, digit in enumerate(DIGITS):
        animate_point(f"{_ROOT}/tips/measured/{digit}", data.measured_tips_m[:, k])
        animate_point(f"{_ROOT}/tips/predicted/{digit}", data.predicted_tips_m[:, k])
        filled, valid = _fill_gaps(data.measured_tips_m[:, k])
        t, length = _rods(data.predicted_tips_m[:, k], filled)
        scale = [[1.0, y, 1.0] for y in np.maximum(length, _TINY).tolist()]
        _set_tracks(anim, f"{_ROOT}/tips/error/{digit}", t, scale=("vector3", scale),
                    visible=("boolean", (valid & (length > 0)).tolist()))  # fmt: skip
    if data.ball_centres_m is not None:
        animate_point(f"{_ROOT}/ball", data.ball_centres_m)
    return anim


def _first_valid(points: np.ndarray) -> np.ndarray:
    filled, _ = _fill_gaps(points)
    return filled[0]


def hand_box(model: HandModel, data: ViewerData) -> tuple[np.ndarray, np.ndarray]:
    """Bounding box (low, high corners, palm frame) of the hand as the page opens.

    The drawn hand at the first frame (its joint origins and predicted fingertips) and the
    wrist: the markers are left out, because one outlier frame of a noisy recording
    (markerless keypoints) would make the box, and so the view, many times the hand.
    """
    origins = model.joint_origins_in_palm(data.q_for(model)[0])
    pts = np.concatenate(
        [np.array(list(origins.values()), dtype=float).reshape(-1, 3),
         data.predicted_tips_m[0], np.zeros((1, 3))]
    )  # fmt: skip
    pts = pts[np.isfinite(pts).all(axis=1)]
    return pts.min(axis=0), pts.max(axis=0)


def camera_placement(model: HandModel, data: ViewerData) -> tuple[np.ndarray, np.ndarray]:
    """Target and camera offset (palm frame) that frame the hand at the first frame.

    The scene is drawn in the palm frame (z dorsal up), so the view does not depend on the
    capture system's axes (a lab with y up, caliscope's calibration-board frame, ...).
    """
    lo, hi = hand_box(model, data)
    centre = (lo + hi) / 2.0
    size = float(np.clip(np.linalg.norm(hi - lo), 0.08, 0.6))
    offset = np.asarray(_VIEW_DIRECTION, dtype=float)
    offset = offset * (_VIEW_DISTANCE * size / np.linalg.norm(offset))
    if getattr(model.params, "side", "right") == "left":  # the radial side of either hand
        offset[1] = -offset[1]
    return centre, offset


def _set_camera(vis: meshcat.Visualizer, model: HandModel, data: ViewerData) -> None:
    """Orbit about the hand, seen from dorsal, radial and a little proximal, framing it."""
    centre, offset = camera_placement(model, data)
    lo, _ = hand_box(model, data)
    vis["/Cameras/default"].set_transform(_translation(centre))
    # the camera's "rotated" frame is y-up: world (x, y, z) -> (x, z, -y)
    vis["/Cameras/default/rotated/<object>"].set_property(
        "position", [float(offset[0]), float(offset[2]), float(-offset[1])]
    )
    grid = np.diag([0.1, 0.1, 0.1, 1.0])
    grid[2, 3] = float(min(lo[2], -0.05)) - 0.03
    vis["/Grid"].set_transform(grid)
    vis["/Axes"].set_property("visible", False)
    vis["/Background"].set_property("top_color", [1.0, 1.0, 1.0])
    vis["/Background"].set_property("bottom_color", [0.78, 0.8, 0.83])


RENDER_ORDER = {"predicted": 1, "error": 2, "measured": 3}
"""Draw order of the x-ray points (three.js ``renderOrder``, later on top): each measured
marker over the larger predicted fingertip, so that it shows inside an orange ring whichever
is nearer the camera (sorted by depth alone, a predicted tip in front hid its measured one)."""


def _ordered_mesh(geometry: Any, material: Any, order: str) -> Any:
    """A meshcat mesh whose three.js object carries :data:`RENDER_ORDER` ``[order]`` (three's
    ObjectLoader reads it; meshcat's ``set_property`` lower-cases property names, so
    ``renderOrder`` cannot be set that way)."""
    mesh = _meshcat().geometry.Mesh(geometry, material)
    lower = mesh.lower

    def lowered() -> dict:
        data = lower()
        data["object"]["renderOrder"] = RENDER_ORDER[order]
        return data

    mesh.lower = lowered
    return mesh


def build_scene(
    model: HandModel,
    data: ViewerData,
    vis: meshcat.Visualizer | None = None,
    baseline_model: HandModel | None = None,
    play: bool = True,
) -> meshcat.Visualizer:
    """Draw a trial into a meshcat visualizer and start its looping animation.

    Args:
        model: the subject's hand.
        data: the trial.
        vis: the visualizer to draw into; a new one (with its own server on 127.0.0.1) if None.
        baseline_model: optional baseline hand, drawn as a translucent ghost.
        play: start the animation.

    Returns:
        The visualizer.

    Raises:
        DependencyError: meshcat is not installed.
        HandModelError: the data do not fit the model.
    """
    mc = _meshcat()
    g = mc.geometry
    _check_models(model, data, baseline_model)
    anim = build_animation(model, data, baseline_model)
    if vis is None:
        vis = _new_visualizer()
    vis[_ROOT].delete()
    for prefix, hand in _hand_drawings(model):
        hand.draw(vis, prefix, None, 1.0)
        for name, pose in zip(hand.joint_names(), hand.poses(data.q_for(model)[0])):
            vis[f"{prefix}/{name}"].set_transform(pose)
    vis[f"{_ROOT}/capsules"].set_property("visible", False)  # a toggle in meshcat's controls
    if baseline_model is not None:
        ghost = _HandDrawing(baseline_model, "bones")
        ghost.draw(vis, f"{_ROOT}/ghost", GHOST_COLOR, GHOST_OPACITY)
        q0 = data.baseline_q_for(baseline_model)[0]
        for name, pose in zip(ghost.joint_names(), ghost.poses(q0)):
            vis[f"{_ROOT}/ghost/{name}"].set_transform(pose)

    def xray(color: int) -> Any:
        # drawn after the opaque hand and without depth test: markers inside the skin show
        return g.MeshLambertMaterial(
            color=color, transparent=True, opacity=1.0, depthTest=False, depthWrite=False
        )

    def point(path: str, radius: float, color: int, points: np.ndarray, order: str) -> None:
        node = vis[path]
        node.set_object(_ordered_mesh(g.Sphere(radius), xray(color), order))
        node.set_transform(_translation(_first_valid(points)))

    for k, path in enumerate(marker_paths(data.marker_labels)):
        point(path, MARKER_RADIUS_M, MEASURED_COLOR, data.markers_m[:, k], "measured")
    for k, digit in enumerate(DIGITS):
        measured = data.measured_tips_m[:, k]
        point(f"{_ROOT}/tips/measured/{digit}", MEASURED_TIP_RADIUS_M, MEASURED_COLOR, measured,
              "measured")  # fmt: skip
        point(f"{_ROOT}/tips/predicted/{digit}", PREDICTED_TIP_RADIUS_M, PREDICTED_COLOR,
              data.predicted_tips_m[:, k], "predicted")  # fmt: skip
        rod = vis[f"{_ROOT}/tips/error/{digit}"]
        rod.set_object(_ordered_mesh(g.Cylinder(1.0, ERROR_LINE_RADIUS_M),
                                     xray(ERROR_LINE_COLOR), "error"))  # fmt: skip
        t, length = _rods(data.predicted_tips_m[:1, k], _first_valid(measured)[None])
        rod.set_transform(t[0] @ np.diag([1.0, max(float(length[0]), _TINY), 1.0, 1.0]))
    if data.ball_centres_m is not None:
        ball = vis[f"{_ROOT}/ball"]
        ball.set_object(
            g.Sphere(data.ball_radius_m),
            g.MeshLambertMaterial(
                color=BALL_COLOR, opacity=BALL_OPACITY, transparent=True, depthWrite=False
            ),
        )
        ball.set_transform(_translation(_first_valid(data.ball_centres_m)))
    _set_camera(vis, model, data)
    vis.set_animation(anim, play=play, repetitions=1_000_000)
    return vis


# ---------------------------------------------------------------------------------- server
def _new_visualizer(
    host: str = "127.0.0.1", port: int = 0, panel: tuple[str, str] | None = None
) -> meshcat.Visualizer:
    """A visualizer with its own server (:mod:`handmodel.apps.meshcat_server`) on ``host:port``;
    ``panel`` (head, body HTML) is added to the page the server serves."""
    from . import meshcat_server

    mc = _meshcat()
    index = None
    if panel is not None:
        from meshcat.servers.zmqserver import VIEWER_HTML, VIEWER_ROOT

        page = Path(VIEWER_ROOT, VIEWER_HTML).read_text(encoding="utf-8")
        index = insert_panel(page, panel)
    proc, zmq_url, _ = meshcat_server.start(host, port, index_html=index)
    try:
        with contextlib.redirect_stdout(io.StringIO()):  # meshcat prints its URL; we print ours
            window = mc.visualizer.ViewerWindow(zmq_url, start_server=False, server_args=[])
    except BaseException:
        meshcat_server.stop(proc)
        raise
    window.server_proc = proc
    return mc.Visualizer(window=window)


def close(vis: meshcat.Visualizer) -> None:
    """Stop the meshcat server a visualizer started and close its socket.

    meshcat 0.3.2's ``Visualizer.close`` is broken (its window has no ``close``); use this.
    """
    from . import meshcat_server

    window = vis.window
    socket = getattr(window, "zmq_socket", None)
    if socket is not None:
        socket.close(linger=0)
    proc = getattr(window, "server_proc", None)
    if proc is not None:
        meshcat_server.stop(proc)
        for stream in (proc.stdout, proc.stderr):
            if stream is not None:
                stream.close()


def serve(
    model: HandModel,
    data: ViewerData,
    open_browser: bool = True,
    baseline_model: HandModel | None = None,
    host: str = "127.0.0.1",
    port: int = 0,
    max_frames: int | None = FRAME_BUDGET,
) -> meshcat.Visualizer:
    """Start a live meshcat server showing the trial, and print its URL.

    Its page has the standalone page's panel (title, legend, error table, time readout).

    The server runs in a child process that listens on ``host:port`` only (its control
    socket on 127.0.0.1); the caller keeps this process alive and calls :func:`close` at the
    end (the server also stops by itself when this process ends).

    Args:
        model: the subject's hand.
        data: the trial.
        open_browser: open the page in the default browser.
        baseline_model: optional baseline hand, drawn as a translucent ghost.
        host: the address to serve the page on (127.0.0.1: this machine only).
        port: the TCP port; 0 for any free port. A busy port is an error.
        max_frames: the frame budget (:meth:`ViewerData.decimated`); None: every frame.

    Returns:
        The visualizer (``vis.url()`` is the page).

    Raises:
        HandModelError: the port is busy or the address cannot be used.
    """
    _check_models(model, data, baseline_model)
    data = data.decimated(max_frames)
    panel = panel_html(data, _skin_color(model), baseline_model is not None, max_frames)
    vis = _new_visualizer(host, port, panel)
    try:
        build_scene(model, data, vis, baseline_model)
    except BaseException:
        close(vis)
        raise
    print(data.title)
    print(_frames_text(data, max_frames))
    print(format_error_table(data.error_table))
    if data.table_note:
        print(data.table_note)
    print(f"viewer: {vis.url()}")
    if open_browser:
        webbrowser.open(vis.url(), new=2)
    return vis


# ---------------------------------------------------------------------------------- page
def _cell(entry: Mapping | None, digit: str | None) -> str:
    if entry is None:
        return "–"
    if digit is None:
        value = entry.get("grand_mean_mm")
        return "–" if value is None or not math.isfinite(float(value)) else f"{float(value):.1f}"
    d = (entry.get("digits") or {}).get(digit)
    if not d or d.get("mean_mm") is None or not math.isfinite(float(d["mean_mm"])):
        return "–"
    sd = d.get("sd_mm")
    if sd is None or not math.isfinite(float(sd)):
        return f"{float(d['mean_mm']):.1f}"
    return f"{float(d['mean_mm']):.1f} ({float(sd):.1f})"


def _table_columns(table: Mapping) -> list[str]:
    return [k for k in TABLE_ROWS if table.get(k) is not None]


def _table_digits(table: Mapping) -> list[str]:
    found = {d for k in _table_columns(table) for d in (table[k].get("digits") or {})}
    return [d for d in DIGITS if d in found] + sorted(found - set(DIGITS))


def table_caption(table: Mapping) -> str:
    """The table's title: what it shows and which error definition (the evaluation's words)."""
    definition = (table.get("definitions") or {}).get("digits")
    return "fingertip error, mean (SD) mm" + (f": {definition}" if definition else "")


def format_error_table(table: Mapping) -> str:
    """The fingertip error table as plain text, mean (SD) mm per digit and the grand mean."""
    cols = _table_columns(table)
    rows = [["digit", *cols]]
    rows += [[d, *(_cell(table[c], d) for c in cols)] for d in _table_digits(table)]
    rows.append(["grand mean", *(_cell(table[c], None) for c in cols)])
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    lines = [table_caption(table)]
    lines += ["  ".join(v.ljust(w) for v, w in zip(r, widths)).rstrip() for r in rows]
    return "\n".join(lines)


def _table_html(table: Mapping) -> str:
    cols = _table_columns(table)
    e = html.escape
    head = "".join(f"<th>{e(c)}</th>" for c in cols)
    body = []
    for d in _table_digits(table):
        cells = "".join(f"<td>{e(_cell(table[c], d))}</td>" for c in cols)
        body.append(f'<tr><th scope="row">{e(d)}</th>{cells}</tr>')
    cells = "".join(f"<td>{e(_cell(table[c], None))}</td>" for c in cols)
    body.append(f'<tr class="grand"><th scope="row">grand mean</th>{cells}</tr>')
    return (
        f'<table id="hm-errors"><caption>{e(table_caption(table))}</caption>'
        f"<thead><tr><th>digit</th>{head}</tr></thead><tbody>{''.join(body)}</tbody></table>"
    )


def _legend_html(skin: int, ghost: bool, ball: bool = False) -> str:
    items = [
        (MEASURED_COLOR, "measured marker", 1.0),
        (PREDICTED_COLOR, "predicted fingertip", 1.0),
        (skin, "model", 1.0),
    ]
    if ghost:
        items.append((GHOST_COLOR, "baseline ghost", 0.5))
    if ball:
        items.append((BALL_COLOR, "ball (simulated grasp)", 0.5))
    out = []
    for color, label, opacity in items:
        out.append(
            f'<li><span class="hm-swatch" style="background:#{color:06x};'
            f'opacity:{opacity}"></span>{html.escape(label)}</li>'
        )
    return '<ul id="hm-legend">' + "".join(out) + "</ul>"


def _asset(name: str) -> str:
    return resources.files("handmodel.viewer_assets").joinpath(name).read_text(encoding="utf-8")


def _frames_text(data: ViewerData, max_frames: int | None = None) -> str:
    text = f"{data.n_recorded_frames} frames at {data.rate_hz:g} Hz"
    if data.frame_step > 1:
        budget = f", frame budget {max_frames}" if max_frames else ""
        text += f", one in {data.frame_step} drawn ({data.n_frames} frames{budget})"
    return text


def panel_html(
    data: ViewerData,
    skin_color: int = DEFAULT_SKIN_COLOR,
    ghost: bool = False,
    max_frames: int | None = None,
) -> tuple[str, str]:
    """The panel over the scene (title, frames, time readout, legend, error table): the
    ``<head>`` part (style) and the ``<body>`` part (overlay and its script)."""
    overlay = string.Template(_asset("page.html")).substitute(
        title=html.escape(data.title),
        frames=html.escape(_frames_text(data, max_frames)),
        rate=f"{data.rate_hz / data.frame_step:.9g}",
        step=str(data.frame_step),
        recorded=str(data.n_recorded_frames),
        legend=_legend_html(skin_color, ghost, data.ball_centres_m is not None),
        table=_table_html(data.error_table)
        + (f'<p id="hm-note">{html.escape(data.table_note)}</p>' if data.table_note else ""),
    )
    head = f"<style>\n{_asset('style.css')}\n</style>\n"
    script = f"<script>\n{_asset('page.js')}\n</script>\n"
    return head, overlay + script


def insert_panel(page: str, panel: tuple[str, str], title: str | None = None) -> str:
    """A meshcat page with the panel inserted (and its title set)."""
    head, body = panel
    if title is not None:
        page = page.replace("<title>MeshCat</title>", f"<title>{html.escape(title)}</title>", 1)
    i = page.find("</head>")
    if i < 0:
        raise HandModelError("meshcat's page has an unexpected layout (no </head>)")
    page = page[:i] + head + page[i:]
    j = page.rfind("</body>")
    if j < 0:
        raise HandModelError("meshcat's page has an unexpected layout (no </body>)")
    return page[:j] + body + page[j:]


def page_html(
    scene_html: str,
    data: ViewerData,
    skin_color: int = DEFAULT_SKIN_COLOR,
    ghost: bool = False,
    max_frames: int | None = None,
) -> str:
    """Wrap meshcat's standalone scene page with the panel (:func:`panel_html`)."""
    panel = panel_html(data, skin_color, ghost, max_frames)
    return insert_panel(scene_html, panel, data.title)


def _skin_color(model: HandModel) -> int:
    skins = Counter(_rgb_int(v[4]) for v in _hand_drawings(model)[0][1].visuals)
    return skins.most_common(1)[0][0] if skins else DEFAULT_SKIN_COLOR


@contextlib.contextmanager
def _deterministic_uuids():
    """meshcat names every geometry and material with a time-based uuid1; number them instead."""
    import uuid

    import meshcat.geometry as mg

    counter = itertools.count(1)
    original = mg.uuid.uuid1
    mg.uuid.uuid1 = lambda *args, **kwargs: uuid.UUID(int=next(counter))
    try:
        yield
    finally:
        mg.uuid.uuid1 = original


def write_html(
    model: HandModel,
    data: ViewerData,
    path: str | Path,
    baseline_model: HandModel | None = None,
    force: bool = False,
    max_frames: int | None = FRAME_BUDGET,
) -> Path:
    """Write a standalone HTML page of the trial that opens offline from disk.

    A trial longer than ``max_frames`` is drawn every k-th frame (the panel says so).

    A temporary meshcat server (127.0.0.1) renders the scene; it is stopped before returning.

    Args:
        model: the subject's hand.
        data: the trial.
        path: the output file.
        baseline_model: optional baseline hand, drawn as a translucent ghost.
        force: overwrite an existing file.
        max_frames: the frame budget (:meth:`ViewerData.decimated`); None: every frame.

    Returns:
        The written path.

    Raises:
        OutputExistsError: ``path`` exists and ``force`` is false.
        DependencyError: meshcat is not installed.
    """
    check_writable(path, force)
    _meshcat()
    _check_models(model, data, baseline_model)
    data = data.decimated(max_frames)
    vis = _new_visualizer()
    try:
        with _deterministic_uuids():  # the same inputs give the same page
            build_scene(model, data, vis, baseline_model)
        scene = vis.static_html()
    finally:
        close(vis)
    page = page_html(
        scene, data, _skin_color(model), ghost=baseline_model is not None, max_frames=max_frames
    )
    return write_atomic(path, page, force=force)
