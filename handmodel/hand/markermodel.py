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
  :mod:`handmodel.hand.landmarks` (a marker ``depth`` over the joint centre along the bisector),
  which is exactly what :func:`landmarks.centres_from_markers` inverts, optional bend-linear
  skin terms included (depth change and excursion along the digit per radian of bend beyond
  ``bend_ref_rad``, the fit's ``skin=`` model). At the base joint (MCP, thumb CMC) the
  proximal side is the back of the hand, whose dorsal normal :attr:`MarkerModel.back_normal`
  the model carries;
* ``"blend"``: a skin marker over the joint(s) at the origin of its link, skinned to the two
  segments in joint space: it sits at ``offset_m`` in the frame the link would have with the
  angles of those joints at ``blend`` times their value (the proximal joints as they are),
  i.e. it turns by ``blend`` of the joint's rotation about the joint's own axes (the linear
  blend skinning of an anatomical simulator such as :mod:`handmodel.simulate.myohand`).

The flexion axis of a digit is that of :mod:`handmodel.hand.landmarks`: for a finger
``unit(z_palm x u1)`` (the MCP flexion axis), for the thumb the y axis of its proximal phalanx
(its MCP and IP flexion axis). :func:`MarkerModel.from_parameters` derives today's geometry
from :class:`~handmodel.hand.parameters.HandParameters`; a hand may carry an explicit model instead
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

from ..errors import ParameterError
from ..names import DIGIT_JOINTS, DIGITS, WRIST_MARKER, digit_markers
from .kinematics import digit_chain, digit_fk, digit_fk_axes, joint_segments, rpy_matrix
from .landmarks import back_normal

KINDS = ("skin", "segment", "centre", "blend")

SEGMENT_LINKS: dict[str, tuple[str, str, str]] = {
    d: (
        ("thumb_metacarpal", "thumb_proximal", "thumb_distal")
        if d == "thumb"
        else (f"{d}_proximal", f"{d}_middle", f"{d}_distal")
    )
    for d in DIGITS
}
"""Per digit the URDF links of its three segments, proximal to distal."""

LINKS: tuple[str, ...] = ("palm", *(lk for d in DIGITS for lk in SEGMENT_LINKS[d]))
_LINK_DIGIT = {lk: (d, i) for d in DIGITS for i, lk in enumerate(SEGMENT_LINKS[d])}


def link_digit(link: str) -> tuple[str, int] | None:
    """The digit and segment index (0-2) of a link, or None for the palm."""
    return _LINK_DIGIT.get(link)


def _pair(value: Any, name: str) -> tuple[float, float]:
    try:
        lo, hi = (float(v) for v in value)
    except (TypeError, ValueError):
        raise ParameterError(name, f"expected (low, high), got {value!r}") from None
    if not (math.isfinite(lo) and math.isfinite(hi)) or lo > hi:
        raise ParameterError(name, f"expected finite low <= high, got ({lo}, {hi})")
    return lo, hi


def _triple(value: Any, name: str) -> tuple[float, float, float]:
    try:
        out = tuple(float(v) for v in value)
    except OverflowError:  # an integer beyond any float
        raise ParameterError(name, "a number too large to be a position") from None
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
    offset_ci95_m: tuple[tuple[float, float], ...] | None = field(default=None, compare=False)
    offset_sd_by_source_m: dict[str, tuple[float, float, float]] | None = field(
        default=None, compare=False
    )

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
        if self.offset_ci95_m is not None:  # the fit's interval of each component
            ci = self.offset_ci95_m
            if not isinstance(ci, (list, tuple)) or len(ci) != 3:
                raise ParameterError(f"{where}.offset_ci95_m", "expected 3 intervals")
            ci = tuple(_pair(p, f"{where}.offset_ci95_m") for p in ci)
            object.__setattr__(self, "offset_ci95_m", ci)
        by = self.offset_sd_by_source_m
        if by is not None:  # source -> SD of each component
            name = f"{where}.offset_sd_by_source_m"
            if not isinstance(by, dict):
                raise ParameterError(name, "expected an object")
            by = {str(k): _triple(v, f"{name}.{k}") for k, v in by.items()}
            if any(x < 0 for v in by.values() for x in v):
                raise ParameterError(name, "an SD is negative")
            object.__setattr__(self, "offset_sd_by_source_m", by)

    @property
    def rigid(self) -> bool:
        """Whether the marker moves rigidly with its link."""
        return self.blend == 1.0 and not (self.depth_m_per_rad or self.excursion_m_per_rad)

    def mirrored(self) -> MarkerPlacement:
        """The same placement on the other hand (y -> -y)."""
        x, y, z = self.offset_m
        ci = self.offset_ci95_m
        if ci is not None:
            ci = (ci[0], (-ci[1][1], -ci[1][0]), ci[2])
        return MarkerPlacement(
            self.label, self.kind, self.link, (x, -y, z), self.blend,
            self.depth_m_per_rad, self.excursion_m_per_rad, self.bend_ref_rad,
            ci, self.offset_sd_by_source_m,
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
        if self.offset_ci95_m is not None:
            out["offset_ci95_m"] = [list(p) for p in self.offset_ci95_m]
        if self.offset_sd_by_source_m is not None:
            out["offset_sd_by_source_m"] = {
                k: list(v) for k, v in self.offset_sd_by_source_m.items()
            }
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
                offset_ci95_m=data.get("offset_ci95_m"),
                offset_sd_by_source_m=data.get("offset_sd_by_source_m"),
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
        return tuple(p for p in self.placements if (link_digit(p.link) or (None,))[0] == digit)

    def mirrored(self) -> MarkerModel:
        x, y, z = self.back_normal
        return MarkerModel(tuple(p.mirrored() for p in self.placements), (x, -y, z))

    def with_skin_terms(self, skin: dict[str, dict[str, Any]]) -> MarkerModel:
        """A copy whose skin markers carry bend-linear skin terms per digit and joint.

        Args:
            skin: per digit ``compression_m_per_rad`` (depth change), ``excursion_m_per_rad``
                and ``bend_ref_rad``, three values each (base joint first), the shape of
                :attr:`handmodel.simulate.synth.SimulatedTrial.skin_in_palm`; optionally
                ``placement_m``, each marker's offset along the digit (added to its offset's
                x, the flexion frame's direction along the digit).
        """
        out = []
        for p in self.placements:
            ld = link_digit(p.link)
            if p.kind == "skin" and ld is not None and ld[0] in skin:
                s, j = skin[ld[0]], ld[1]
                along = float(np.asarray(s.get("placement_m", np.zeros(3)))[j])
                offset = (p.offset_m[0] + along, p.offset_m[1], p.offset_m[2])
                p = MarkerPlacement(
                    p.label, p.kind, p.link, offset, p.blend,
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
    out = [MarkerPlacement(WRIST_MARKER, "segment", "palm", tuple(params.wrist_depth_m * back))]
    for d in DIGITS:
        p = params.digit(d)
        labels = digit_markers(d)
        for j, link in enumerate(SEGMENT_LINKS[d]):
            out.append(
                MarkerPlacement(labels[j], "skin", link, (0.0, 0.0, p.marker_depths_m[j]), 0.5)
            )
        out.append(MarkerPlacement(labels[3], "segment", SEGMENT_LINKS[d][2], p.tip_in_distal_m))
    # the base joints' proximal side is the back of the metacarpals: the palm frame's z
    # (the normal through the WRIST marker places only that marker)
    return MarkerModel(tuple(out), (0.0, 0.0, 1.0))


def chain_fk(digit: str, p, q: np.ndarray, side_sign: int = 1):
    """:func:`kinematics.digit_fk` plus every joint's axis in the palm frame.

    Returns:
        centres (..., 4, 3) (the last the distal segment's end on its axis), segment frames
        (..., 3, 3, 3), joint axes (..., n, 3) in ``DIGIT_JOINTS`` order and the segment
        index at whose proximal end each joint sits (n,).
    """
    centres, frames, axes = digit_fk_axes(digit, p, np.asarray(q, dtype=float), side_sign)
    return centres, frames, axes, joint_segments(digit)


# ---------------------------------------------------------------------------------------
# The fast evaluator: component-first arrays (3, ..., T), digits of the same structure at
# once, closed-form derivatives of the skin geometry (module doc of MarkerKinematics).


def _c3(a, b):
    """Cross product of component-first vectors (3, ...)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2],
                     a[0] * b[1] - a[1] * b[0]])  # fmt: skip


def _d3(a, b):
    """Dot product of component-first vectors (3, ...)."""
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


class _Group:
    """Digits of one chain kind whose marker sets have the same structure (kinds and
    segments in order), evaluated together: parameters and offsets on a digit axis G.

    Arrays are component-first, ``(3, ..., G, T)``. The derivatives w.r.t. joint ``j``
    (axis ``W_j`` in the palm frame): a rigid marker turns about the axis,
    ``W_j x (p - c_j)``; a skin marker sits at ``c + F o`` with ``F = (x_r, a, z_r)`` its
    flexion frame rotated by ``phi = -(1 - blend) theta`` about the flexion axis ``a``, and
    ``F`` turns at ``(da . z) x + (beta + dphi) a - (x . da) z``, where ``beta_s = dz_s .
    (a x z_s)`` is the turn of segment s's dorsal normal about ``a`` (a dot product of the
    joint axes with one vector per segment) and ``dtheta`` the difference of the two normals'
    turns; the skin terms add the bend's derivative through the two segment directions.
    """

    def __init__(self, digits, kin):
        self.digits = tuple(digits)
        self.thumb = digits[0] == "thumb"
        par = [kin.params.digit(d) for d in digits]
        chains = [digit_chain(d, p, kin.side_sign) for d, p in zip(digits, par)]
        self.n = len(chains[0])
        self.starts = joint_segments(digits[0])
        # m[j, s]: joint j turns segment s (and the points distal to its start)
        self.mask = (self.starts[:, None] <= np.arange(3)[None, :]).astype(float)
        # the chain in turning order: per joint its index, segment, and either a standard
        # axis shared by the digits (fast path) or per digit its axis and fixed rotation
        self.chain = []
        for pos in range(self.n):
            js = [c[pos] for c in chains]
            j0 = js[0]
            if all(j.name == j0.name and j.origin is None for j in js) and j0.name is not None:
                self.chain.append((j0.index, j0.segment, j0.name, None, None))
                continue
            axis = np.array([j.axis for j in js], dtype=float).T[:, :, None]  # (3, G, 1)
            origin = np.stack([np.eye(3) if j.origin is None else j.origin for j in js])
            self.chain.append((j0.index, j0.segment, None, axis, origin[:, :, :, None]))
        R0 = np.stack([rpy_matrix(p.rest_rpy_rad) for p in par])  # (G, 3, 3)
        self.R0 = [R0[:, :, c].T[:, :, None] for c in range(3)]  # columns, each (3, G, 1)
        self.base = np.array([p.base_in_palm_m for p in par], dtype=float).T[:, :, None]
        self.length = np.array([p.lengths_m for p in par], dtype=float).T[:, :, None]  # (3,G,1)
        pls = [kin.by_digit[d] for d in digits]
        k = len(pls[0])
        self.k = k
        self.seg = np.array([link_digit(p.link)[1] for p in pls[0]], dtype=int)
        skin = np.array([p.kind == "skin" for p in pls[0]], dtype=bool)
        jblend = np.array([p.kind == "blend" for p in pls[0]], dtype=bool)
        self.skin_idx = np.nonzero(skin)[0]
        self.rigid_idx = np.nonzero(~skin & ~jblend)[0]
        self.blend_idx = np.nonzero(jblend)[0]

        def table(attr, idx):  # (len(idx), G, 1)
            return np.array([[getattr(pl[i], attr) for pl in pls] for i in idx],
                            dtype=float).reshape(len(idx), len(pls), 1)  # fmt: skip

        def offsets(idx):  # (3, len(idx), G, 1)
            return np.array([[pl[i].offset_m for pl in pls] for i in idx],
                            dtype=float).reshape(len(idx), len(pls), 3).transpose(2, 0, 1)[
                                ..., None]  # fmt: skip

        ks, kr = self.skin_idx, self.rigid_idx
        self.off_r = offsets(kr)
        self.off_b = offsets(self.blend_idx)
        self.blend_b = table("blend", self.blend_idx)  # (kb, G, 1)
        self.off_s = offsets(ks)
        self.sk = self.seg[ks]
        self.blend = table("blend", ks)
        self.rate, self.exc, self.ref = (table(a, ks) for a in
                                         ("depth_m_per_rad", "excursion_m_per_rad",
                                          "bend_ref_rad"))  # fmt: skip
        self.has_skin = bool(np.any(self.rate) or np.any(self.exc))
        self.back = np.array(kin.back)[:, None, None]

    def _fk(self, q: np.ndarray):
        """Joint centres (3, 4, G, T), joint axes (3, n, G, T) and the three segment frames
        (each its columns x, y, z) at angles q (n, G, T)."""
        n = self.n
        shape = (3, *np.broadcast_shapes(q.shape[1:], self.base.shape[1:]))
        X, Y, Z = self.R0
        L = self.length
        C = np.empty((3, 4, *shape[1:]))  # joint centres and the distal end
        W = np.empty((3, n, *shape[1:]))  # joint axes
        C[:, 0] = pos = self.base
        frames = []
        seg = 0
        for j, start, name, axis, origin in self.chain:
            if start != seg:
                frames.append((X, Y, Z))
                C[:, start] = pos = pos + X * L[seg]
                seg = start
            if name is None:  # any axis, after the joint's fixed rotation (R O, column-wise)
                o = origin  # (G, 3, 3, 1)
                X, Y, Z = (o[:, 0, i] * X + o[:, 1, i] * Y + o[:, 2, i] * Z for i in range(3))
                w = axis[0] * X + axis[1] * Y + axis[2] * Z
                W[:, j] = w
                c, s = np.cos(q[j]), np.sin(q[j])
                X, Y, Z = (c * v + s * _c3(w, v) + ((1.0 - c) * _d3(w, v)) * w
                           for v in (X, Y, Z))  # fmt: skip
                continue
            axis, sg = name
            th = q[j] * sg
            c, s = np.cos(th), np.sin(th)
            if axis == "x":
                W[:, j] = X * sg
                Y, Z = c * Y + s * Z, c * Z - s * Y
            elif axis == "y":
                W[:, j] = Y * sg
                X, Z = c * X - s * Z, s * X + c * Z
            else:
                W[:, j] = Z * sg
                X, Y = c * X + s * Y, c * Y - s * X
        frames.append((X, Y, Z))
        C[:, 3] = pos + X * L[seg]
        return C, W, frames

    def evaluate(self, q: np.ndarray, jacobian: bool = True):
        """Markers (3, k, G, T) and Jacobian (3, k, n, G, T) at angles q (n, G, T)."""
        n, starts, mask = self.n, self.starts, self.mask
        C, W, frames = self._fk(q)
        shape = C[:, 0].shape
        K = self.k
        P = np.empty((3, K, *shape[1:]))
        J = np.zeros((3, K, n, *shape[1:])) if jacobian else None
        kr = self.rigid_idx
        if kr.size:
            sr = self.seg[kr]
            Fx = np.stack([frames[s][0] for s in sr], axis=1)  # (3, kr, G, T)
            Fy = np.stack([frames[s][1] for s in sr], axis=1)
            Fz = np.stack([frames[s][2] for s in sr], axis=1)
            o = self.off_r
            pr = C[:, sr] + o[0] * Fx + o[1] * Fy + o[2] * Fz
            P[:, kr] = pr
            if jacobian:  # joint j turns the marker about its axis if at or proximal to it
                arm = pr[:, :, None] - C[:, starts][:, None]  # (3, kr, n, G, T)
                m = mask[:, sr].T[:, :, None, None]  # (kr, n, 1, 1)
                J[:, kr] = _c3(W[:, None], arm) * m
        ks = self.skin_idx
        if ks.size:
            p, dp = self._skin(C, frames, W, jacobian)
            P[:, ks] = p
            if jacobian:
                J[:, ks] = dp
        for b, i in enumerate(self.blend_idx):  # on the chain with its joints' angles scaled
            k = self.seg[i]
            own = (starts == k)[:, None, None]
            scale = np.where(own, self.blend_b[b][None], (starts < k)[:, None, None] * 1.0)
            Cb, Wb, fb = self._fk(q * scale)  # scale (n, G, 1)
            o = self.off_b[:, b]
            pb = Cb[:, k] + o[0] * fb[k][0] + o[1] * fb[k][1] + o[2] * fb[k][2]
            P[:, i] = pb
            if jacobian:  # joint j turns it about its axis on that chain, at its scale
                arm = pb[:, None] - Cb[:, starts]  # (3, n, G, T)
                J[:, i] = _c3(Wb, arm) * scale
        return P, J

    def _skin(self, C, frames, W, jacobian):
        """Skin markers (3, ks, G, T) and their Jacobian (3, ks, n, G, T)."""
        mask, starts = self.mask, self.starts
        U = C[:, 1:] - C[:, :-1]  # (3, 3, G, T) segment vectors
        back = self.back
        if self.thumb:
            a = np.broadcast_to(frames[1][1], U[:, 0].shape)
        else:
            v = np.array([-U[1, 0], U[0, 0], np.zeros_like(U[0, 0])])
            nv = np.maximum(np.sqrt(_d3(v, v)), 1e-300)
            a = v / nv
        ba = _d3(back, a)
        zb = back - ba * a
        nzb = np.maximum(np.sqrt(_d3(zb, zb)), 1e-300)
        zpb = zb / nzb
        VS = _c3(U, a[:, None])  # (3, 3, G, T)
        nvs = np.maximum(np.sqrt(_d3(VS, VS)), 1e-300)
        Zs = VS / nvs  # segment dorsal normals
        Xs = _c3(a[:, None], Zs)
        Zall = np.concatenate([zpb[:, None], Zs], axis=1)  # (3, 4, G, T): back, seg 0..2
        sk = self.sk
        zp, zd = Zall[:, sk], Zall[:, sk + 1]  # (3, ks, G, T)
        x = Xs[:, sk]
        S = _d3(a[:, None], _c3(zp, zd))
        Cc = _d3(zp, zd)
        theta = np.arctan2(S, Cc)
        blend = self.blend
        phi = -(1.0 - blend) * theta
        cp, sp = np.cos(phi), np.sin(phi)
        xr = cp * x - sp * zd
        zr = cp * zd + sp * x
        o = self.off_s
        ak = a[:, None]
        ov = o[0] * xr + o[1] * ak + o[2] * zr  # the offset in the palm frame
        p = C[:, sk] + ov
        if self.has_skin:
            ub = _c3(a, zpb)
            nu = np.maximum(np.sqrt(_d3(U, U)), 1e-300)
            UH = U / nu
            D = np.concatenate([ub[:, None], UH], axis=1)  # (3, 4, G, T)
            cosb = np.clip(_d3(D[:, :-1], D[:, 1:]), -1.0, 1.0)[sk]  # (ks, G, T)
            bend = np.arccos(cosb) - self.ref
            tsum = D[:, sk] + D[:, sk + 1]
            ntsum = np.maximum(np.sqrt(_d3(tsum, tsum)), 1e-300)
            tang = tsum / ntsum
            p = p + (self.rate * bend) * zr + (self.exc * bend) * tang
        if not jacobian:
            return p, None
        Wn = W  # (3, n, G, T): one tangent per joint
        if self.thumb:
            da = _c3(Wn, a[:, None]) * mask[:, 1][:, None, None]  # (3, n, G, T)
        else:
            du0 = _c3(Wn, U[:, 0][:, None]) * mask[:, 0][:, None, None]
            dv = np.array([-du0[1], du0[0], np.zeros_like(du0[0])])
            da = (dv - a[:, None] * _d3(a[:, None], dv)) / nv
        # beta_s: the rate at which normal s turns about a (d z_s . (a x z_s))
        #   segment s: z_s = unit(u_s x a): (-m_js W_j.(u_s x z_s) + da_j.(x_s x u_s)) / |v_s|
        g1 = _c3(U, Zs)  # (3, 3, G, T)
        g2 = _c3(Xs, U)
        WG1 = np.einsum("cn...,cs...->sn...", Wn, g1)  # (3seg, n, G, T)
        DG2 = np.einsum("cn...,cs...->sn...", da, g2)
        beta_s = (-(mask.T[:, :, None, None]) * WG1 + DG2) / nvs[:, None]  # (3, n, G, T)
        #   the back: z = unit(back - (back.a) a): -(back.a) da.(a x zpb) / |zb|
        beta_b = -ba * _d3(da, _c3(a, zpb)[:, None]) / nzb  # (n, G, T)
        beta = np.concatenate([beta_b[None], beta_s], axis=0)  # (4, n, G, T)
        # angular velocity of the frame (x_s, a, z_s): (da.z) x + beta a - (x.da) z
        daz = np.einsum("cn...,cs...->sn...", da, Zs)  # (3seg, n, G, T)
        dax = np.einsum("cn...,cs...->sn...", da, Xs)
        dtheta = beta[sk + 1] - beta[sk]  # (ks, n, G, T)
        dphi = -(1.0 - blend)[:, None] * dtheta
        # the marker's frame turns at om_F = daz x + (beta + dphi) a - dax z (per tangent),
        # so d(F v) = om_F x (F v) = daz (x x Fv) + (beta + dphi) (a x Fv) - dax (z x Fv)
        c_x, c_a, c_z = daz[sk], beta_s[sk] + dphi, dax[sk]

        def turn(v):
            return (c_x * _c3(x, v)[:, :, None] + c_a * _c3(ak, v)[:, :, None]
                    - c_z * _c3(zd, v)[:, :, None])  # fmt: skip

        arm = C[:, sk][:, :, None] - C[:, starts][:, None]  # (3, ks, n, G, T)
        msk = mask[:, sk].T[:, :, None, None]  # (ks, n, 1, 1)
        dp = _c3(W[:, None], arm) * msk + turn(ov)
        if self.has_skin:
            dzr = turn(zr)
            # d cos(bend): the two directions D_sk, D_sk+1 (sk >= 1: segments sk-1, sk)
            dUH = _c3(Wn[:, None], UH[:, :, None]) * mask.T[None, :, :, None, None]  # (3,3,n,..)
            dzb = -_d3(back, da) * a[:, None] - ba * da
            dzpb = (dzb - zpb[:, None] * _d3(zpb[:, None], dzb)) / nzb
            dub = _c3(da, zpb[:, None]) + _c3(a[:, None], dzpb)  # (3, n, G, T)
            dD = np.concatenate([dub[:, None], dUH], axis=1)  # (3, 4, n, G, T)
            dDa, dDb = dD[:, sk], dD[:, sk + 1]  # (3, ks, n, G, T)
            Da, Db = D[:, sk][:, :, None], D[:, sk + 1][:, :, None]
            dcos = _d3(dDa, Db) + _d3(Da, dDb)
            sinb = np.sqrt(np.maximum(1.0 - cosb**2, 1e-24))
            dbend = -dcos / sinb[:, None]  # (ks, n, G, T)
            dts = dDa + dDb
            tg = tang[:, :, None]
            dtang = (dts - tg * _d3(tg, dts)) / ntsum[:, None]
            b_ = bend[:, None]
            rate, exc = self.rate[:, None], self.exc[:, None]
            dp = dp + rate * (dbend * zr[:, :, None] + b_ * dzr)
            dp = dp + exc * (dbend * tg + b_ * dtang)
        return p, dp


class MarkerKinematics:
    """Marker positions of one hand for many frames at once (numpy, palm frame).

    Digits whose marker sets have the same structure (the four fingers, usually) are
    evaluated together; the Jacobians are in closed form (:class:`_Group`).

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
            d: list(self.markers.digit_placements(d)) for d in DIGITS
        }
        self._single = {d: _Group((d,), self) for d in DIGITS}
        sig: dict = {}
        for d in DIGITS:
            kinds = tuple((p.kind == "skin", p.kind == "blend", link_digit(p.link)[1])
                          for p in self.by_digit[d])  # fmt: skip
            key = (d == "thumb", self.params.digit(d).mcp_flexion_first, kinds)
            sig.setdefault(key, []).append(d)
        self._groups = [self._single[ds[0]] if len(ds) == 1 else _Group(tuple(ds), self)
                        for ds in sig.values()]  # fmt: skip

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

        The Jacobian is analytic and exact for every kind (closed-form derivatives of the
        skin geometry through the flexion axis, the dorsal normals and the bend).
        """
        q = np.asarray(q, dtype=float)
        batch = q.shape[:-1]
        grp = self._single[digit]
        qf = q.reshape(-1, q.shape[-1]).T[:, None, :]  # (n, 1, T)
        P, J = grp.evaluate(qf, jacobian)
        pos = P[:, :, 0].transpose(2, 1, 0).reshape(*batch, grp.k, 3)
        if not jacobian:
            return pos, None
        return pos, J[:, :, :, 0].transpose(3, 1, 0, 2).reshape(*batch, grp.k, 3, grp.n)

    def evaluate(self, q_by_digit: dict[str, np.ndarray], jacobian: bool = True):
        """Every digit's markers and Jacobians for many frames at once (the IK's hot path).

        Args:
            q_by_digit: per digit the angles (T, n).
            jacobian: also the Jacobians.

        Returns:
            per digit the markers (T, K, 3) and the Jacobian (T, K, 3, n) (or None), in the
            palm frame; digits of the same structure are evaluated together.
        """
        out = {}
        for grp in self._groups:
            q = np.stack([np.asarray(q_by_digit[d], dtype=float).T for d in grp.digits], 1)
            P, J = grp.evaluate(q, jacobian)
            for g, d in enumerate(grp.digits):
                out[d] = (
                    P[:, :, g].transpose(2, 1, 0),
                    None if J is None else J[:, :, :, g].transpose(3, 1, 0, 2),
                )
        return out

    def positions(self, q_by_digit: dict[str, np.ndarray]) -> tuple[tuple[str, ...], np.ndarray]:
        """Every marker in the palm frame: labels and (..., M, 3), palm markers first."""
        parts = []
        labels = list(self.labels(None))
        batch = np.shape(next(iter(q_by_digit.values())))[:-1]
        parts.append(np.broadcast_to(self.palm_positions(), (*batch, len(self.palm), 3)))
        flat = {d: np.asarray(q, dtype=float).reshape(-1, np.shape(q)[-1])
                for d, q in q_by_digit.items()}  # fmt: skip
        ev = self.evaluate(flat, jacobian=False)  # the digits of one structure together
        for d in DIGITS:
            parts.append(ev[d][0].reshape(*batch, -1, 3))
            labels.extend(self.labels(d))
        return tuple(labels), np.concatenate(parts, axis=-2)

    def rest_in_links(self) -> dict[str, tuple[str, tuple[float, float, float]]]:
        """Per label its link and the rest-posture (q = 0) position in that link's frame.

        This is what the URDF's fixed frame ``marker_<LABEL>`` carries: exact for rigid
        markers, the rest-posture value for skin markers.
        """
        out = {p.label: (p.link, p.offset_m) for p in self.palm}
        for d in DIGITS:
            n = len(DIGIT_JOINTS[d])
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
        hand_model: a :class:`handmodel.hand.model.HandModel`.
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
