"""What a meshcat page draws, decoded from the page itself (independent of handmodel.viewer).

A standalone meshcat page embeds its scene as base64 msgpack commands (``set_object``,
``set_transform``, ``set_property``, ``set_animation``, see ``meshcat.servers.zmqserver``);
the live server sends the same commands as binary websocket messages. :class:`Scene` replays
them: the static transform of every node, the animation's position / quaternion / visible
tracks, and composes a node's pose in the scene at a frame the way three.js does (parent
transforms times the node's own, the animated values replacing the static ones).

:func:`drawn_fingertips` reads, from the URDF text alone (ElementTree), where each digit's
fingertip marker sits on its distal link, and places it with the page's decoded pose of that
link: the fingertip the user sees on the drawn hand.
"""

from __future__ import annotations

import base64
import re
import xml.etree.ElementTree as ET
from collections.abc import Iterable

import numpy as np
import umsgpack

_BLOB = re.compile(r"data:application/octet-binary;base64,([A-Za-z0-9+/=]+)")
DISTAL_JOINT = {
    "thumb": "thumb_ip_flex",
    **{f: f"{f}_dip_flex" for f in ("index", "middle", "ring", "little")},
}
DIGITS = ("thumb", "index", "middle", "ring", "little")


def page_commands(page_html: str) -> list[dict]:
    """The meshcat commands a standalone page embeds, in order."""
    return [umsgpack.unpackb(base64.b64decode(b)) for b in _BLOB.findall(page_html)]


def live_commands(url: str, settle_s: float = 1.5) -> list[dict]:
    """The commands a live meshcat server sends a new websocket client (its whole scene)."""
    import asyncio

    from tornado.websocket import websocket_connect

    ws_url = url.replace("http://", "ws://").split("/static")[0] + "/"

    async def read() -> list[bytes]:
        conn = await websocket_connect(ws_url)
        out: list[bytes] = []
        loop = asyncio.get_running_loop()
        end = loop.time() + settle_s
        while True:
            left = end - loop.time()
            if left <= 0:
                break
            try:
                msg = await asyncio.wait_for(conn.read_message(), timeout=left)
            except asyncio.TimeoutError:
                break
            if msg is None:
                break
            out.append(msg)
            end = loop.time() + 0.5  # messages keep coming: wait until they stop
        conn.close()
        return out

    return [umsgpack.unpackb(m) for m in asyncio.run(read()) if isinstance(m, bytes)]


def _quat_matrix(xyzw: Iterable[float]) -> np.ndarray:
    x, y, z, w = (float(v) for v in xyzw)
    n = np.sqrt(x * x + y * y + z * z + w * w)
    x, y, z, w = x / n, y / n, z / n, w / n
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


class Scene:
    """A meshcat scene replayed from its commands."""

    def __init__(self, commands: list[dict]):
        self.static: dict[str, np.ndarray] = {}
        self.objects: dict[str, dict] = {}
        self.tracks: dict[str, dict[str, dict[float, list]]] = {}
        self.fps = None
        for c in commands:
            kind = c.get("type")
            path = c.get("path", "").rstrip("/").lower()
            if kind == "set_transform":
                self.static[path] = np.array(c["matrix"], dtype=float).reshape(4, 4).T
            elif kind == "set_object":
                self.objects[path] = c["object"]
            elif kind == "delete":
                for d in (self.static, self.objects, self.tracks):
                    for p in [p for p in d if p == path or p.startswith(path + "/")]:
                        del d[p]
            elif kind == "set_animation":
                for a in c["animations"]:
                    p = a["path"].rstrip("/").lower()
                    clip = a["clip"]
                    self.fps = clip["fps"]
                    self.tracks[p] = {
                        t["name"].lstrip("."): {float(k["time"]): k["value"] for k in t["keys"]}
                        for t in clip["tracks"]
                    }

    @property
    def n_frames(self) -> int:
        return max(len(v) for tr in self.tracks.values() for v in tr.values())

    def local(self, path: str, frame: int) -> np.ndarray:
        """A node's own transform at a frame (the animation's, else the static one)."""
        t = self.static.get(path, np.eye(4)).copy()
        tr = self.tracks.get(path)
        if tr:
            if "position" in tr:
                t[:3, 3] = tr["position"][float(frame)]
            if "quaternion" in tr:
                t[:3, :3] = _quat_matrix(tr["quaternion"][float(frame)])
        return t

    def visible(self, path: str, frame: int) -> bool:
        tr = self.tracks.get(path, {})
        return bool(tr.get("visible", {}).get(float(frame), True))

    def world(self, path: str, frame: int) -> np.ndarray:
        """A node's pose in the scene: the product of its ancestors' transforms and its own."""
        parts = path.strip("/").split("/")
        t = np.eye(4)
        for i in range(1, len(parts) + 1):
            t = t @ self.local("/" + "/".join(parts[:i]), frame)
        return t


def tip_offsets_in_distal(urdf: str) -> dict[str, np.ndarray]:
    """Per digit, where the URDF puts the fingertip marker in its distal link's frame."""
    root = ET.fromstring(urdf)
    child_joint = {j.find("child").get("link"): j for j in root.iter("joint")}
    parent_of = {j.get("name"): j.find("parent").get("link") for j in root.iter("joint")}
    by_name = {j.get("name"): j for j in root.iter("joint")}
    out = {}
    for d in DIGITS:
        link, offset = f"marker_{d.upper()}_TIP", np.zeros(3)
        rotation = np.eye(3)
        distal = by_name[DISTAL_JOINT[d]].find("child").get("link")
        while link != distal:  # up the fixed joints to the distal link
            j = child_joint[link]
            assert j.get("type") == "fixed", (d, link)
            o = j.find("origin")
            xyz = np.array([float(v) for v in (o.get("xyz") or "0 0 0").split()])
            rpy = [float(v) for v in (o.get("rpy") or "0 0 0").split()]
            assert np.allclose(rpy, 0.0), (d, link)  # a marker frame is not turned
            offset = rotation @ offset + xyz
            link = parent_of[j.get("name")]
        out[d] = offset
    return out


def drawn_fingertips(scene: Scene, urdf: str, prefix: str = "/meshcat/handmodel/hand"):
    """(T, 5, 3) fingertip markers on the drawn hand, placed by the page's own poses."""
    offsets = tip_offsets_in_distal(urdf)
    n = scene.n_frames
    out = np.empty((n, 5, 3))
    for k, d in enumerate(DIGITS):
        path = f"{prefix}/{DISTAL_JOINT[d]}"
        assert path in scene.tracks, f"the page does not animate {path}"
        for i in range(n):
            out[i, k] = (scene.world(path, i) @ np.append(offsets[d], 1.0))[:3]
    return out


def drawn_points(scene: Scene, path: str) -> tuple[np.ndarray, np.ndarray]:
    """(T, 3) positions of an animated point (e.g. a predicted fingertip) and its visibility."""
    n = scene.n_frames
    pos = np.array([scene.world(path, i)[:3, 3] for i in range(n)])
    vis = np.array([scene.visible(path, i) for i in range(n)])
    return pos, vis
