"""The marker model: where each marker sits relative to the skeleton (one owner of that fact).

A :class:`MarkerPlacement` puts one marker on one URDF link. Four kinds:

* ``"segment"``: rigid on its link, at ``offset_m`` in the link frame (the fingertip marker on
  the distal phalanx, the ``WRIST`` marker on the palm);
* ``"centre"``: a joint centre or keypoint, rigid on its link (usually at its origin);
* ``"skin"``: a skin marker over the joint at the origin of its link (the distal segment of
  that joint), which follows a fraction ``blend`` of the joint's bend: its offset is taken in
  the link's flexion frame (x along the segment, y the digit's flexion axis, z dorsal),
  rotated back about the flexion axis by ``(1 - blend)`` times the angle between the two
  segments' dorsal normals. ``blend = 0.5`` is the bisector model of
  :mod:`handmodel.landmarks` (a marker ``depth`` over the joint centre along the bisector),
  which is exactly what :func:`landmarks.centres_from_markers` inverts, optional bend-linear
  skin terms included (depth change and excursion along the digit per radian of bend beyond
  ``bend_ref_rad``, the fit's ``skin=`` model). At the base joint (MCP, thumb CMC) the
  proximal side is the back of the hand, whose dorsal normal :attr:`MarkerModel.back_normal`
  the model carries;
* ``"blend"``: a skin marker over the joint(s) at the origin of its link, skinned to the two
  segments in joint space: it sits at ``offset_m`` in the frame the link would have with the
  angles of those joints at ``blend`` times their value (the proximal joints as they are),
  i.e. it turns by ``blend`` of the joint's rotation about the joint's own axes (the linear
  blend skinning of an anatomical simulator such as :mod:`handmodel.myohand`).

The flexion axis of a digit is that of :mod:`handmodel.landmarks`: for a finger
``unit(z_palm x u1)`` (the MCP flexion axis), for the thumb the y axis of its proximal phalanx
(its MCP and IP flexion axis). :func:`MarkerModel.from_parameters` derives today's geometry
from :class:`~handmodel.parameters.HandParameters`; a hand may carry an explicit model instead
(``HandParameters.markers``). :class:`MarkerKinematics` evaluates the model for many frames at
once (numpy); the URDF carries each marker as a fixed frame ``marker_<LABEL>`` at its
rest-posture position (q = 0), exact for rigid markers and the rest-posture approximation for
skin markers (whose position also depends on the bend).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from . import anthropometry as anth
from .errors import ParameterError
from .kinematics import _ROT, chain_spec, digit_fk, rpy_matrix
from .landmarks import back_normal, cross, unit

KINDS = ("skin", "segment", "centre", "blend")

SEGMENT_LINKS: dict[str, tuple[str, str, str]] = {
    d: (
        ("thumb_metacarpal", "thumb_proximal", "thumb_distal")
        if d == "thumb"
        else (f"{d}_proximal", f"{d}_middle", f"{d}_distal")
    )
    for d in anth.DIGITS
}
"""Per digit the URDF links of its three segments, proximal to distal."""

LINKS: tuple[str, ...] = ("palm", *(lk for d in anth.DIGITS for lk in SEGMENT_LINKS[d]))
_LINK_DIGIT = {lk: (d, i) for d in anth.DIGITS for i, lk in enumerate(SEGMENT_LINKS[d])}


def link_digit(link: str) -> tuple[str, int] | None:
    """The digit and segment index (0-2) of a link, or None for the palm."""
    return _LINK_DIGIT.get(link)


def _triple(value: Any, name: str) -> tuple[float, float, float]:
    try:
        out = tuple(float(v) for v in value)
    except (TypeError, ValueError):
        raise ParameterError(name, f"expected 3 numbers, got {value!r}") from None
    if len(out) != 3 or not all(math.isfinite(v) for v in out):
        raise ParameterError(name, f"expected 3 finite numbers, got {value!r}")
    return out  # type: ignore[return-value]


@dataclass(frozen=True)
class MarkerPlacement:
    """Where one marker sits on the skeleton.

    Attributes:
        label: canonical marker label (e.g. ``INDEX_PIP``).
        kind: ``"skin"``, ``"segment"``, ``"centre"`` or ``"blend"`` (module doc).
        link: the URDF link carrying it (for a skin marker: the distal segment of its joint).
        offset_m: position in that link's frame at q = 0 (a skin marker: in the link's flexion
            frame, before the blend rotation), in the hand's own coordinates.
        blend: for a skin marker, the fraction of the joint's bend it follows (0.5 bisector,
            1.0 rigid on the link); for a blend marker the fraction of its joints' angles;
            1.0 for the other kinds.
        depth_m_per_rad: skin marker: change of its depth per radian of bend beyond
            ``bend_ref_rad`` (negative: tissue compression).
        excursion_m_per_rad: skin marker: excursion along the digit per radian of bend.
        bend_ref_rad: the bend at which the skin terms vanish (where the marker was placed).
    """

    label: str
    kind: str
    link: str
    offset_m: tuple[float, float, float]
    blend: float = 1.0
    depth_m_per_rad: float = 0.0
    excursion_m_per_rad: float = 0.0
    bend_ref_rad: float = 0.0

    def __post_init__(self) -> None:
        label = str(self.label).strip().upper()
        if not label:
            raise ParameterError("markers.label", "a marker label is empty")
        object.__setattr__(self, "label", label)
        where = f"markers.{label}"
        if self.kind not in KINDS:
            raise ParameterError(f"{where}.kind", f"must be one of {KINDS}, got {self.kind!r}")
        if self.link not in LINKS:
            raise ParameterError(f"{where}.link", f"unknown link {self.link!r}; one of {LINKS}")
        object.__setattr__(self, "offset_m", _triple(self.offset_m, f"{where}.offset_m"))
        if max(abs(v) for v in self.offset_m) > 0.2:
            raise ParameterError(f"{where}.offset_m", "is more than 200 mm from its link (metres?)")
        for name in ("blend", "depth_m_per_rad", "excursion_m_per_rad", "bend_ref_rad"):
            v = float(getattr(self, name))
            if not math.isfinite(v):
                raise ParameterError(f"{where}.{name}", f"must be finite, got {v}")
            object.__setattr__(self, name, v)
        if not 0.0 <= self.blend <= 1.0:
            raise ParameterError(f"{where}.blend", f"must lie in [0, 1], got {self.blend}")
        if self.kind in ("skin", "blend"):
            if self.link == "palm":
                raise ParameterError(f"{where}.link", "a skin marker sits over a digit joint")
            if self.kind == "blend" and (self.depth_m_per_rad or self.excursion_m_per_rad):
                raise ParameterError(f"{where}", "a blend marker has no skin terms")
        elif self.blend != 1.0 or self.depth_m_per_rad or self.excursion_m_per_rad:
            raise ParameterError(
                f"{where}", f"a {self.kind} marker is rigid: blend 1 and no skin terms"
            )

    @property
    def rigid(self) -> bool:
        """Whether the marker moves rigidly with its link."""
        return self.blend == 1.0 and not (self.depth_m_per_rad or self.excursion_m_per_rad)

    def mirrored(self) -> MarkerPlacement:
        """The same placement on the other hand (y -> -y)."""
        x, y, z = self.offset_m
        return MarkerPlacement(
            self.label, self.kind, self.link, (x, -y, z), self.blend,
            self.depth_m_per_rad, self.excursion_m_per_rad, self.bend_ref_rad,
        )  # fmt: skip

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "label": self.label,
            "kind": self.kind,
            "link": self.link,
            "offset_m": list(self.offset_m),
        }
        if self.kind == "blend":
            out["blend"] = self.blend
        if self.kind == "skin":
            out.update(
                blend=self.blend,
                depth_m_per_rad=self.depth_m_per_rad,
                excursion_m_per_rad=self.excursion_m_per_rad,
                bend_ref_rad=self.bend_ref_rad,
            )
        return out

    @classmethod
    def from_dict(cls, data: Any) -> MarkerPlacement:
        if not isinstance(data, dict):
            raise ParameterError("markers", f"expected an object per marker, got {data!r}")
        try:
            return cls(
                label=data["label"],
                kind=data["kind"],
                link=data["link"],
                offset_m=data["offset_m"],
                blend=data.get("blend", 1.0),
                depth_m_per_rad=data.get("depth_m_per_rad", 0.0),
                excursion_m_per_rad=data.get("excursion_m_per_rad", 0.0),
                bend_ref_rad=data.get("bend_ref_rad", 0.0),
            )
        except KeyError as exc:
            raise ParameterError(f"markers.{exc.args[0]}", "missing from a marker") from None
        except (TypeError, ValueError) as exc:
            raise ParameterError("markers", f"malformed marker ({exc})") from None


@dataclass(frozen=True)
class MarkerModel:
    """A hand's marker set: placements by label, and the back-of-hand normal.

    Attributes:
        placements: one per marker, unique labels.
        back_normal: dorsal normal of the back of the hand in the palm frame (unit); the
            proximal side of the skin markers over the base joints (MCP, thumb CMC).
    """

    placements: tuple[MarkerPlacement, ...]
    back_normal: tuple[float, float, float] = (0.0, 0.0, 1.0)
    _index: dict = field(default=None, init=False, repr=False, compare=False)  # type: ignore

    def __post_init__(self) -> None:
        placements = tuple(self.placements)
        if not placements or not all(isinstance(p, MarkerPlacement) for p in placements):
            raise ParameterError("markers", "expected a non-empty list of MarkerPlacement")
        labels = [p.label for p in placements]
        dup = sorted({lb for lb in labels if labels.count(lb) > 1})
        if dup:
            raise ParameterError("markers", f"marker label(s) {', '.join(dup)} occur twice")
        n = np.array(_triple(self.back_normal, "markers.back_normal"))
        if abs(np.linalg.norm(n) - 1.0) > 1e-6 or n[2] <= 0:
            raise ParameterError("markers.back_normal", f"must be a dorsal unit vector, got {n}")
        object.__setattr__(self, "placements", placements)
        object.__setattr__(self, "back_normal", tuple(float(v) for v in n))
        object.__setattr__(self, "_index", {p.label: p for p in placements})

    @property
    def labels(self) -> tuple[str, ...]:
        return tuple(p.label for p in self.placements)

    def __getitem__(self, label: str) -> MarkerPlacement:
        try:
            return self._index[label.upper()]
        except KeyError:
            raise ParameterError("markers", f"the marker model has no marker {label!r}") from None

    def __contains__(self, label: object) -> bool:
        return isinstance(label, str) and label.upper() in self._index

    def __len__(self) -> int:
        return len(self.placements)

    def digit_placements(self, digit: str) -> tuple[MarkerPlacement, ...]:
        """The placements on the links of one digit."""
        return tuple(p for p in self.placements if (link_digit(p.link) or ("",))[0] == digit)

    def mirrored(self) -> MarkerModel:
        x, y, z = self.back_normal
        return MarkerModel(tuple(p.mirrored() for p in self.placements), (x, -y, z))

    def with_skin_terms(self, skin: dict[str, dict[str, Any]]) -> MarkerModel:
        """A copy whose skin markers carry bend-linear skin terms per digit and joint.

        Args:
            skin: per digit ``compression_m_per_rad`` (depth change), ``excursion_m_per_rad``
                and ``bend_ref_rad``, three values each (base joint first), the shape of
                :attr:`handmodel.synth.SimulatedTrial.skin_in_palm`.
        """
        out = []
        for p in self.placements:
            ld = link_digit(p.link)
            if p.kind == "skin" and ld is not None and ld[0] in skin:
                s, j = skin[ld[0]], ld[1]
                p = MarkerPlacement(
                    p.label, p.kind, p.link, p.offset_m, p.blend,
                    float(np.asarray(s["compression_m_per_rad"])[j]),
                    float(np.asarray(s["excursion_m_per_rad"])[j]),
                    float(np.asarray(s["bend_ref_rad"])[j]),
                )  # fmt: skip
            out.append(p)
        return MarkerModel(tuple(out), self.back_normal)

    def to_dict(self) -> dict[str, Any]:
        return {
            "back_normal": list(self.back_normal),
            "placements": [p.to_dict() for p in self.placements],
        }

    @classmethod
    def from_dict(cls, data: Any) -> MarkerModel:
        if not isinstance(data, dict) or not isinstance(data.get("placements"), list):
            raise ParameterError("markers", "expected an object with a list 'placements'")
        return cls(
            tuple(MarkerPlacement.from_dict(p) for p in data["placements"]),
            data.get("back_normal", (0.0, 0.0, 1.0)),
        )

    @classmethod
    def from_parameters(cls, params) -> MarkerModel:
        """The marker model a hand's parameters imply (its explicit one when it has one)."""
        explicit = getattr(params, "markers", None)
        if explicit is not None:
            return explicit
        return derived_marker_model(params)


def derived_back_normal(params) -> np.ndarray:
    """The back-of-hand normal of a hand in its palm frame (:func:`landmarks.back_normal`).

    It is perpendicular to the line from the WRIST marker to the middle MCP centre and to the
    index-little MCP line, and the WRIST marker lies ``wrist_depth_m`` along it from the wrist
    centre: a fixed point, solved by iteration.
    """
    s = params.mirror_sign
    mcp = {d: np.array(params.digit(d).base_in_palm_m) for d in ("index", "middle", "little")}
    n = np.array([0.0, 0.0, 1.0])
    for _ in range(60):
        n = back_normal(params.wrist_depth_m * n, mcp["index"], mcp["middle"], mcp["little"], s)
    return n


def derived_marker_model(params) -> MarkerModel:
    """Today's marker geometry from HandParameters (the one place that derives it).

    Skin markers over the three joints of each digit at ``marker_depths_m`` dorsal of the
    joint centre, blend 0.5 (the bisector model); the fingertip marker at
    ``tip_in_distal_m`` on the distal segment; ``WRIST`` at ``wrist_depth_m`` along the
    back-of-hand normal from the palm origin; the base joints' skin markers turn from the
    palm frame's z (the back of the metacarpals).
    """
    back = derived_back_normal(params)
    out = [
        MarkerPlacement(
            anth.WRIST_MARKER, "segment", "palm", tuple(params.wrist_depth_m * back)
        )
    ]
    for d in anth.DIGITS:
        p = params.digit(d)
        labels = anth.digit_markers(d)
        for j, link in enumerate(SEGMENT_LINKS[d]):
            out.append(
                MarkerPlacement(labels[j], "skin", link, (0.0, 0.0, p.marker_depths_m[j]), 0.5)
            )
        out.append(MarkerPlacement(labels[3], "segment", SEGMENT_LINKS[d][2], p.tip_in_distal_m))
    # the base joints' proximal side is the back of the metacarpals: the palm frame's z
    # (the normal through the WRIST marker places only that marker)
    return MarkerModel(tuple(out), (0.0, 0.0, 1.0))


def _dunit(v: np.ndarray, dv: np.ndarray | None):
    """unit(v) and, with dv (broadcastable against v), its derivative along dv."""
    n = np.sqrt(np.sum(v * v, axis=-1, keepdims=True))
    vh = v / np.maximum(n, 1e-300)
    if dv is None:
        return vh, None
    return vh, (dv - vh * np.sum(vh * dv, axis=-1, keepdims=True)) / np.maximum(n, 1e-300)


def flexion_axis_of_chain(digit: str, centres: np.ndarray, frames: np.ndarray) -> np.ndarray:
    """The digit's flexion axis (..., 3) from its chain (..., 4, 3) and frames (..., 3, 3, 3).

    The thumb's is the y axis of its proximal phalanx frame (its MCP and IP axis); a finger's
    is the palm's z crossed with its proximal segment, as in :func:`landmarks.flexion_axis`.
    """
    if digit == "thumb":
        return frames[..., 1, :, 1]
    u1 = centres[..., 1, :] - centres[..., 0, :]
    return unit(np.stack([-u1[..., 1], u1[..., 0], np.zeros_like(u1[..., 0])], axis=-1))


def chain_fk(digit: str, p, q: np.ndarray, side_sign: int = 1):
    """:func:`kinematics.digit_fk` plus every joint's axis in the palm frame.

    Returns:
        centres (..., 4, 3), segment frames (..., 3, 3, 3), joint axes (..., n, 3) and the
        segment index at whose proximal end each joint sits (n,).
    """
    spec = chain_spec(digit)
    batch = q.shape[:-1]
    R = np.broadcast_to(rpy_matrix(p.rest_rpy_rad), (*batch, 3, 3))
    pos = np.broadcast_to(np.asarray(p.base_in_palm_m, dtype=float), (*batch, 3))
    centres, frames, axes = [pos], [], []
    col = {"x": 0, "y": 1, "z": 2}
    seg = 0
    for j, (axis, mirrored, start) in enumerate(spec):
        if start != seg:
            frames.append(R)
            pos = pos + R[..., :, 0] * p.lengths_m[seg]
            centres.append(pos)
            seg = start
        sign = side_sign if mirrored else 1
        axes.append(sign * R[..., :, col[axis]])
        R = R @ _ROT[axis](q[..., j] * sign)
    frames.append(R)
    centres.append(pos + R[..., :, 0] * p.lengths_m[seg])
    starts = np.array([st for _, _, st in spec], dtype=int)
    return (
        np.stack(centres, axis=-2),
        np.stack(frames, axis=-3),
        np.stack(axes, axis=-2),
        starts,
    )


class MarkerKinematics:
    """Marker positions of one hand for many frames at once (numpy, palm frame).

    Args:
        params: the hand's parameters.
        markers: the marker model (default: ``MarkerModel.from_parameters(params)``).
    """

    def __init__(self, params, markers: MarkerModel | None = None):
        self.params = params
        self.markers = markers or MarkerModel.from_parameters(params)
        self.side_sign = params.mirror_sign
        self.back = np.array(self.markers.back_normal)
        self.palm = [p for p in self.markers.placements if p.link == "palm"]
        self.by_digit: dict[str, list[MarkerPlacement]] = {
            d: list(self.markers.digit_placements(d)) for d in anth.DIGITS
        }
        self._compiled = {d: self._compile(d) for d in anth.DIGITS}

    def _compile(self, digit: str) -> dict[str, np.ndarray]:
        pl = self.by_digit[digit]
        seg = np.array([link_digit(p.link)[1] for p in pl], dtype=int)
        return {
            "seg": seg,
            "offset": np.array([p.offset_m for p in pl]).reshape(-1, 3),
            "skin": np.array([p.kind == "skin" for p in pl], dtype=bool),
            "jblend": np.array([p.kind == "blend" for p in pl], dtype=bool),
            "blend": np.array([p.blend for p in pl]),
            "depth_rate": np.array([p.depth_m_per_rad for p in pl]),
            "excursion": np.array([p.excursion_m_per_rad for p in pl]),
            "bend_ref": np.array([p.bend_ref_rad for p in pl]),
        }

    def labels(self, digit: str | None = None) -> tuple[str, ...]:
        """Labels in the order of :meth:`digit_positions` (``None``: the palm's markers)."""
        pl = self.palm if digit is None else self.by_digit[digit]
        return tuple(p.label for p in pl)

    def palm_positions(self) -> np.ndarray:
        """(K, 3) the palm's markers in the palm frame (they do not move)."""
        return np.array([p.offset_m for p in self.palm]).reshape(-1, 3)

    def digit_positions(self, digit: str, q: np.ndarray) -> np.ndarray:
        """(..., K, 3) the digit's markers in the palm frame at its joint angles q (..., n)."""
        return self.digit_positions_and_jacobian(digit, q, jacobian=False)[0]

    def digit_positions_and_jacobian(
        self, digit: str, q: np.ndarray, jacobian: bool = True
    ) -> tuple[np.ndarray, np.ndarray | None]:
        """The digit's markers (..., K, 3) and their Jacobian (..., K, 3, n) in the palm frame.

        The Jacobian is analytic and exact for every kind (forward-mode derivatives of the
        skin geometry through the flexion axis, the dorsal normals and the bend).
        """
        q = np.asarray(q, dtype=float)
        c = self._compiled[digit]
        centres, frames, axes, starts = chain_fk(
            digit, self.params.digit(digit), q, self.side_sign
        )
        seg = c["seg"]
        origin = centres[..., seg, :]  # (..., K, 3)
        R = frames[..., seg, :, :]  # (..., K, 3, 3)
        pos = origin + np.matmul(R, c["offset"][:, :, None])[..., 0]
        J = None
        rigid = np.nonzero(~c["skin"] & ~c["jblend"])[0]
        if jacobian:  # rigid: joint i turns every marker on a segment at or distal to its own
            J = np.empty((*pos.shape[:-1], len(starts), 3))
            if rigid.size:
                arm = pos[..., rigid, None, :] - centres[..., starts, :][..., None, :, :]
                Jr = cross(np.broadcast_to(axes[..., None, :, :], arm.shape), arm)
                J[..., rigid, :, :] = Jr * (starts[None, :] <= seg[rigid, None])[..., None]
        k = np.nonzero(c["skin"])[0]
        if k.size:
            p, dp = self._skin(digit, c, k, centres, frames, axes, starts, jacobian)
            pos = pos.copy()
            pos[..., k, :] = p
            if jacobian:
                J[..., k, :, :] = np.swapaxes(dp, -3, -2)  # (..., n, k, 3) -> (..., k, n, 3)
        blended = np.nonzero(c["jblend"])[0]
        if blended.size:
            pos = pos.copy()
        for i in blended:
            p, dp = self._joint_blend(digit, c, int(i), q, starts, jacobian)
            pos[..., i, :] = p
            if jacobian:
                J[..., i, :, :] = dp
        return pos, None if J is None else np.swapaxes(J, -1, -2)

    def _joint_blend(self, digit, c, i, q, starts, jacobian):
        """A ``"blend"`` marker (..., 3) and its derivatives (..., n, 3) (module doc)."""
        seg, w = int(c["seg"][i]), float(c["blend"][i])
        scale = np.where(starts < seg, 1.0, np.where(starts == seg, w, 0.0))
        centres, frames, axes, _ = chain_fk(
            digit, self.params.digit(digit), q * scale, self.side_sign
        )
        p = centres[..., seg, :] + frames[..., seg, :, :] @ c["offset"][i]
        if not jacobian:
            return p, None
        arm = p[..., None, :] - centres[..., starts, :]
        return p, cross(axes, arm) * scale[:, None]

    def _skin(self, digit, c, k, centres, frames, axes, starts, jacobian):
        """Skin markers (..., k, 3) and their derivatives (..., n, k, 3) (module doc)."""
        sk = c["seg"][k]
        back = self.back
        u = np.diff(centres, axis=-2)  # (..., 3, 3)
        if digit == "thumb":
            a = frames[..., 1, :, 1]
        else:
            v = np.stack([-u[..., 0, 1], u[..., 0, 0], np.zeros_like(u[..., 0, 0])], axis=-1)
            a, _ = _dunit(v, None)
        zb = back - np.sum(back * a, axis=-1, keepdims=True) * a
        zpb, _ = _dunit(zb, None)
        vs = cross(u, a[..., None, :])
        z_seg, _ = _dunit(vs, None)
        z_prev = np.concatenate([zpb[..., None, :], z_seg[..., :-1, :]], axis=-2)
        zp, zd = z_prev[..., sk, :], z_seg[..., sk, :]
        ak = a[..., None, :]
        x = cross(ak, zd)
        zz = cross(zp, zd)
        S = np.sum(ak * zz, axis=-1)
        C = np.sum(zp * zd, axis=-1)
        theta = np.arctan2(S, C)
        blend = c["blend"][k]
        phi = -(1.0 - blend) * theta
        cp, sp = np.cos(phi)[..., None], np.sin(phi)[..., None]
        xr = cp * x - sp * zd
        zr = cp * zd + sp * x
        off = c["offset"][k]
        ox, oy, oz = off[:, 0, None], off[:, 1, None], off[:, 2, None]
        p = centres[..., sk, :] + ox * xr + oy * ak + oz * zr
        rate, exc, ref = c["depth_rate"][k], c["excursion"][k], c["bend_ref"][k]
        has_skin = bool(np.any(rate) or np.any(exc))
        if has_skin:
            ub = cross(a, zpb)  # the palm side's direction (landmarks._palm_side)
            uh, _ = _dunit(u, None)
            D = np.concatenate([ub[..., None, :], uh], axis=-2)  # (..., 4, 3)
            cosb = np.clip(np.sum(D[..., :-1, :] * D[..., 1:, :], axis=-1), -1.0, 1.0)
            bend_all = np.arccos(cosb)
            tang_all, _ = _dunit(D[..., :-1, :] + D[..., 1:, :], None)
            bend = bend_all[..., sk] - ref
            tang = tang_all[..., sk, :]
            p = p + (rate * bend)[..., None] * zr + (exc * bend)[..., None] * tang
        if not jacobian:
            return p, None
        # forward-mode derivatives: one tangent per joint on a new axis -3 (or -2 for vectors)
        W = axes  # (..., n, 3)
        seg_mask = (starts[:, None] <= np.arange(3)[None, :]).astype(float)  # (n, 3)
        du = cross(W[..., :, None, :], u[..., None, :, :]) * seg_mask[..., None]  # (..., n,3,3)
        arm = centres[..., None, :3, :] - centres[..., starts, :][..., :, None, :]
        dcen = cross(W[..., :, None, :], arm) * seg_mask[..., None]  # (..., n, 3, 3)
        if digit == "thumb":
            da = cross(W, a[..., None, :]) * (starts <= 1)[:, None]
        else:
            dv = np.stack(
                [-du[..., 0, 1], du[..., 0, 0], np.zeros_like(du[..., 0, 0])], axis=-1
            )
            _, da = _dunit(v[..., None, :], dv)
        dzb = -np.sum(back * da, axis=-1, keepdims=True) * a[..., None, :] - np.sum(
            back * a, axis=-1, keepdims=True
        )[..., None, :] * da
        _, dzpb = _dunit(zb[..., None, :], dzb)
        dvs = cross(du, a[..., None, None, :]) + cross(u[..., None, :, :], da[..., :, None, :])
        _, dz_seg = _dunit(vs[..., None, :, :], dvs)  # (..., n, 3, 3)
        dz_prev = np.concatenate([dzpb[..., :, None, :], dz_seg[..., :, :-1, :]], axis=-2)
        dzp, dzd = dz_prev[..., sk, :], dz_seg[..., sk, :]  # (..., n, k, 3)
        dak = da[..., :, None, :]
        zp_, zd_, x_, zz_ = (t[..., None, :, :] for t in (zp, zd, x, zz))
        dx = cross(dak, zd_) + cross(ak[..., None, :, :], dzd)
        dS = np.sum(dak * zz_, axis=-1) + np.sum(
            ak[..., None, :, :] * (cross(dzp, zd_) + cross(zp_, dzd)), axis=-1
        )
        dC = np.sum(dzp * zd_, axis=-1) + np.sum(zp_ * dzd, axis=-1)
        S_, C_ = S[..., None, :], C[..., None, :]
        dtheta = (C_ * dS - S_ * dC) / np.maximum(S_**2 + C_**2, 1e-300)
        dphi = (-(1.0 - blend) * dtheta)[..., None]
        cp_, sp_ = cp[..., None, :, :], sp[..., None, :, :]
        dxr = -sp_ * dphi * x_ + cp_ * dx - cp_ * dphi * zd_ - sp_ * dzd
        dzr = -sp_ * dphi * zd_ + cp_ * dzd + cp_ * dphi * x_ + sp_ * dx
        dp = dcen[..., sk, :] + ox * dxr + oy * dak + oz * dzr
        if has_skin:
            dub = cross(da, zpb[..., None, :]) + cross(a[..., None, :], dzpb)
            _, duh = _dunit(u[..., None, :, :], du)
            dD = np.concatenate([dub[..., :, None, :], duh], axis=-2)  # (..., n, 4, 3)
            D_ = D[..., None, :, :]
            dcos = np.sum(dD[..., :-1, :] * D_[..., 1:, :] + D_[..., :-1, :] * dD[..., 1:, :], -1)
            sinb = np.sqrt(np.maximum(1.0 - cosb**2, 1e-24))[..., None, :]
            dbend = (-dcos / sinb)[..., sk]  # (..., n, k)
            _, dtang = _dunit((D[..., :-1, :] + D[..., 1:, :])[..., None, :, :],
                              dD[..., :-1, :] + dD[..., 1:, :])  # fmt: skip
            dtang = dtang[..., sk, :]
            bend_ = bend[..., None, :, None]
            dp = dp + rate[:, None] * (dbend[..., None] * zr[..., None, :, :] + bend_ * dzr)
            dp = dp + exc[:, None] * (dbend[..., None] * tang[..., None, :, :] + bend_ * dtang)
        return p, dp

    def positions(self, q_by_digit: dict[str, np.ndarray]) -> tuple[tuple[str, ...], np.ndarray]:
        """Every marker in the palm frame: labels and (..., M, 3), palm markers first."""
        parts = []
        labels = list(self.labels(None))
        batch = np.shape(next(iter(q_by_digit.values())))[:-1]
        parts.append(np.broadcast_to(self.palm_positions(), (*batch, len(self.palm), 3)))
        for d in anth.DIGITS:
            parts.append(self.digit_positions(d, q_by_digit[d]))
            labels.extend(self.labels(d))
        return tuple(labels), np.concatenate(parts, axis=-2)

    def rest_in_links(self) -> dict[str, tuple[str, tuple[float, float, float]]]:
        """Per label its link and the rest-posture (q = 0) position in that link's frame.

        This is what the URDF's fixed frame ``marker_<LABEL>`` carries: exact for rigid
        markers, the rest-posture value for skin markers.
        """
        out = {p.label: (p.link, p.offset_m) for p in self.palm}
        for d in anth.DIGITS:
            n = len(anth.DIGIT_JOINTS[d])
            centres, frames = digit_fk(d, self.params.digit(d), np.zeros(n), self.side_sign)
            pos = self.digit_positions(d, np.zeros(n))
            for p, x in zip(self.by_digit[d], pos):
                i = link_digit(p.link)[1]
                local = frames[i].T @ (x - centres[i])
                out[p.label] = (p.link, tuple(float(v) for v in local))
        return out


def frame_positions_in_palm(hand_model, q: np.ndarray, labels) -> np.ndarray:
    """The URDF's ``marker_<LABEL>`` frames through Pinocchio, in the palm frame.

    Args:
        hand_model: a :class:`handmodel.model.HandModel`.
        q: (T, 25) or (25,) configurations in the model's joint order.
        labels: marker labels.

    Returns:
        (T, M, 3) or (M, 3) positions (rigid on their links: exact for rigid markers, the
        rest-posture approximation for skin markers; :class:`MarkerKinematics` is exact).
    """
    q = np.asarray(q, dtype=float)
    one = q.ndim == 1
    out = np.array([
        [hand_model.frame_in_palm(qi, f"marker_{lab}")[:3, 3] for lab in labels]
        for qi in np.atleast_2d(q)
    ])  # fmt: skip
    return out[0] if one else out
