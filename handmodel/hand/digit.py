"""DigitParameters: the geometry of one digit (base, link lengths, joint axes, marker depths), in
SI units and the palm frame; :class:`~handmodel.hand.parameters.HandParameters` is made of them."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from ..errors import ParameterError
from . import anthropometry as anth

# Thumb rest orientation (roll, pitch, yaw of the thumb CMC frame in the palm frame, right
# hand): the metacarpal points distally and radially, dips palmarly, and is pronated so that
# its nail faces radially. A left hand uses the mirrored rotation.
THUMB_REST_RPY_RIGHT = (math.radians(-75.0), math.radians(20.0), math.radians(40.0))

# Plausible ranges (metres), wide enough for the 1st-99th percentile of adults.
_SEGMENT_RANGE_M = (0.005, 0.090)
_BASE_RANGE_M = (0.010, 0.160)
_DEPTH_RANGE_M = (0.0, 0.035)
_HAND_LENGTH_RANGE_M = (0.12, 0.28)
_HAND_BREADTH_RANGE_M = (0.05, 0.13)

LENGTH_ESTIMATORS = {
    "markers": "the marker fit (skin markers over the joints, the paper's cost)",
    "clusters": "the clusters' joint centres (cluster protocol)",
    "keypoints": "the keypoint fit (distances between joint-centre keypoints)",
}
"""What a fitted link's length can come from (``DigitParameters.links_estimated_by``), in
words."""


def _vec(value: Any, n: int, name: str) -> tuple[float, ...]:
    try:
        out = tuple(float(v) for v in value)
    except OverflowError:  # an integer beyond any float
        raise ParameterError(name, "a number too large to be a length or an angle") from None
    except (TypeError, ValueError):
        raise ParameterError(name, f"expected {n} numbers, got {value!r}") from None
    if len(out) != n:
        raise ParameterError(name, f"expected {n} numbers, got {len(out)}")
    if not all(math.isfinite(v) for v in out):
        raise ParameterError(name, f"values must be finite, got {out}")
    return out


def _in_range(name: str, values: tuple[float, ...], lo: float, hi: float) -> None:
    for v in values:
        if not lo <= v <= hi:
            raise ParameterError(
                name,
                f"{v * 1000:.2f} mm is outside the plausible range "
                f"{lo * 1000:.0f}-{hi * 1000:.0f} mm (values are in metres)",
            )


@dataclass(frozen=True)
class DigitParameters:
    """Geometry of one digit.

    Attributes:
        base_in_palm_m: centre of the MCP joint (CMC for the thumb) in the palm frame.
        lengths_m: proximal, middle and distal segment (thumb: metacarpal, proximal, distal
            phalanx); the last one runs from the DIP (IP) centre to the fingertip marker.
        marker_depths_m: distance from each skin marker to its joint centre at MCP, PIP, DIP
            (thumb: CMC, MCP, IP), along the joint's bisector, toward the palm.
        rest_rpy_rad: orientation (roll, pitch, yaw) of the digit's base frame at q = 0 in the
            palm frame; x of that frame runs along the first segment.
        tip_height_m: height of the fingertip marker (on the nail) above the distal
            segment's axis, dorsal; the distal length runs from the DIP (IP) centre to the
            marker, so the marker sits at ``tip_in_distal_m`` in the distal segment's frame.
        links_ci95_m: optional 95 % interval (low, high) of each of the four links (palm origin
            to base joint, then the three segments), with every source of uncertainty
            (:mod:`handmodel.estimate.uncertainty`).
        links_sd_by_source_m: optional per source of uncertainty (frame noise, drift, each
            prior: ``estimate.result.SOURCES``) the SD (m) it gives each of the four links.
        links_estimated_by: optional per link (the four of ``links_ci95_m``) the estimator
            its length comes from, a key of :data:`LENGTH_ESTIMATORS` (a cluster-protocol fit
            takes some lengths from the clusters and the others from the marker fit).
        joint_axes: optional unit axis of each joint (``DIGIT_JOINTS`` order, the hand's own
            coordinates), in the joint's frame: the frame its link has when this joint and
            the ones distal to it are at zero. None: the standard axes of the paper's D-H
            chain (:func:`handmodel.hand.kinematics.standard_axes`).
        joint_rpy_rad: optional fixed rotation (roll, pitch, yaw) of each joint's frame
            relative to the frame before it, the URDF joint's ``<origin rpy>``; zero for the
            chain's first joint (``rest_rpy_rad`` is its origin). None: all zero.
        mcp_flexion_first: a finger's MCP flexes before it abducts (its abduction axis turns
            with the flexion, as in MyoHand); False: abduction first, the paper's chain.
    """

    base_in_palm_m: tuple[float, float, float]
    lengths_m: tuple[float, float, float]
    marker_depths_m: tuple[float, float, float]
    rest_rpy_rad: tuple[float, float, float] = (0.0, 0.0, 0.0)
    tip_height_m: float = 0.0
    name: str = field(default="digit", compare=False)
    links_ci95_m: tuple[tuple[float, float], ...] | None = field(default=None, compare=False)
    links_sd_by_source_m: dict[str, tuple[float, ...]] | None = field(default=None, compare=False)
    links_estimated_by: tuple[str, str, str, str] | None = field(default=None, compare=False)
    joint_axes: tuple[tuple[float, float, float], ...] | None = None
    joint_rpy_rad: tuple[tuple[float, float, float], ...] | None = None
    mcp_flexion_first: bool = False

    def __post_init__(self) -> None:
        n = self.name
        self._check_joints()
        object.__setattr__(
            self, "base_in_palm_m", _vec(self.base_in_palm_m, 3, f"{n}.base_in_palm_m")
        )
        object.__setattr__(self, "lengths_m", _vec(self.lengths_m, 3, f"{n}.lengths_m"))
        object.__setattr__(
            self, "marker_depths_m", _vec(self.marker_depths_m, 3, f"{n}.marker_depths_m")
        )
        object.__setattr__(self, "rest_rpy_rad", _vec(self.rest_rpy_rad, 3, f"{n}.rest_rpy_rad"))
        if self.links_ci95_m is not None:
            ci = self.links_ci95_m
            if len(ci) != 4:
                raise ParameterError(f"{n}.links_ci95_m", f"expected 4 intervals, got {len(ci)}")
            ci = tuple(_vec(pair, 2, f"{n}.links_ci95_m") for pair in ci)
            if any(lo > hi for lo, hi in ci):
                raise ParameterError(f"{n}.links_ci95_m", "an interval has low > high")
            object.__setattr__(self, "links_ci95_m", ci)
        if self.links_sd_by_source_m is not None:
            by = self.links_sd_by_source_m
            if not isinstance(by, dict):
                raise ParameterError(f"{n}.links_sd_by_source_m", "expected an object")
            by = {str(k): _vec(v, 4, f"{n}.links_sd_by_source_m.{k}") for k, v in by.items()}
            if any(x < 0 for v in by.values() for x in v):
                raise ParameterError(f"{n}.links_sd_by_source_m", "an SD is negative")
            object.__setattr__(self, "links_sd_by_source_m", by)
        if self.links_estimated_by is not None:
            by = self.links_estimated_by
            name = f"{n}.links_estimated_by"
            if isinstance(by, str) or not all(isinstance(v, str) for v in by) or len(by) != 4:
                raise ParameterError(name, f"expected one estimator per link (4), got {by!r}")
            if not set(by) <= set(LENGTH_ESTIMATORS):
                known = ", ".join(LENGTH_ESTIMATORS)
                raise ParameterError(name, f"unknown estimator in {list(by)}; known: {known}")
            object.__setattr__(self, "links_estimated_by", tuple(by))
        _in_range(f"{n}.lengths_m", self.lengths_m, *_SEGMENT_RANGE_M)
        _in_range(
            f"{n}.base_in_palm_m (distance from the wrist)", (self.base_length_m,), *_BASE_RANGE_M
        )
        _in_range(f"{n}.marker_depths_m", self.marker_depths_m, *_DEPTH_RANGE_M)
        (h,) = _vec([self.tip_height_m], 1, f"{n}.tip_height_m")
        object.__setattr__(self, "tip_height_m", h)
        if not -0.8 * self.lengths_m[2] <= h <= 0.8 * self.lengths_m[2]:
            raise ParameterError(
                f"{n}.tip_height_m",
                f"{h * 1000:.2f} mm is more than 0.8 distal lengths from the distal axis",
            )
        for v in self.rest_rpy_rad:
            if abs(v) > math.pi:
                raise ParameterError(f"{n}.rest_rpy_rad", f"{v} rad is outside [-pi, pi]")

    def _check_joints(self) -> None:
        """Validate (and normalise to tuples) the optional per-joint structure."""
        n = self.name
        counts = {"thumb": (6,), "digit": (4, 6)}.get(n, (4,))
        if not isinstance(self.mcp_flexion_first, bool):
            raise ParameterError(f"{n}.mcp_flexion_first", "must be true or false")
        if self.mcp_flexion_first and n == "thumb":
            raise ParameterError(f"{n}.mcp_flexion_first", "applies to a finger's MCP only")
        for attr in ("joint_axes", "joint_rpy_rad"):
            value = getattr(self, attr)
            if value is None:
                continue
            try:
                rows = tuple(_vec(v, 3, f"{n}.{attr}") for v in value)
            except TypeError:
                raise ParameterError(f"{n}.{attr}", f"expected a list of triples, got {value!r}"
                                     ) from None  # fmt: skip
            if len(rows) not in counts:
                raise ParameterError(
                    f"{n}.{attr}", f"expected one triple per joint ({counts[0]}), got {len(rows)}"
                )
            if attr == "joint_axes":
                for i, a in enumerate(rows):
                    if abs(math.sqrt(sum(v * v for v in a)) - 1.0) > 1e-9:
                        raise ParameterError(f"{n}.{attr}", f"axis {i} is not a unit vector: {a}")
            else:
                if any(abs(v) > math.pi for r in rows for v in r):
                    raise ParameterError(f"{n}.{attr}", "an angle is outside [-pi, pi]")
                first = 1 if self.mcp_flexion_first else 0
                if any(rows[first]):
                    raise ParameterError(
                        f"{n}.{attr}",
                        "the chain's first joint has no fixed rotation of its own "
                        "(rest_rpy_rad is its origin)",
                    )
            object.__setattr__(self, attr, rows)

    @property
    def base_length_m(self) -> float:
        """Distance from the palm origin (wrist joint centre) to the base joint."""
        return math.sqrt(sum(c * c for c in self.base_in_palm_m))

    @property
    def links_m(self) -> tuple[float, float, float, float]:
        """The four link lengths: palm origin to base joint, then the three segments."""
        return (self.base_length_m, *self.lengths_m)

    @property
    def tip_in_distal_m(self) -> tuple[float, float, float]:
        """Fingertip marker in the distal segment frame (x along the segment, z dorsal)."""
        h = self.tip_height_m
        return (math.sqrt(self.lengths_m[2] ** 2 - h * h), 0.0, h)

    def to_dict(self) -> dict[str, Any]:
        out = {
            "base_in_palm_m": list(self.base_in_palm_m),
            "lengths_m": list(self.lengths_m),
            "marker_depths_m": list(self.marker_depths_m),
            "rest_rpy_rad": list(self.rest_rpy_rad),
            "tip_height_m": self.tip_height_m,
        }
        if self.links_ci95_m is not None:
            out["links_ci95_m"] = [list(pair) for pair in self.links_ci95_m]
        if self.links_sd_by_source_m is not None:
            out["links_sd_by_source_m"] = {k: list(v) for k, v in self.links_sd_by_source_m.items()}
        if self.links_estimated_by is not None:
            out["links_estimated_by"] = list(self.links_estimated_by)
        for attr in ("joint_axes", "joint_rpy_rad"):
            if getattr(self, attr) is not None:
                out[attr] = [list(r) for r in getattr(self, attr)]
        if self.mcp_flexion_first:
            out["mcp_flexion_first"] = True
        return out


def size_from_digits(digits: dict[str, DigitParameters]) -> tuple[float, float]:
    """Hand length and breadth (m) that Buchholz's regression assigns to these digits.

    Length from the middle finger's wrist-to-tip links, breadth from the index-little MCP
    distance across the palm (Buchholz et al. 1992, Tables 4 and 5).
    """
    mid = digits["middle"]
    hl = (mid.base_length_m + sum(mid.lengths_m)) / sum(anth.BUCHHOLZ_SEGMENT_COEFFS["middle"])
    hb = abs(digits["index"].base_in_palm_m[1] - digits["little"].base_in_palm_m[1]) / (
        anth.BUCHHOLZ_JOINT_COEFFS["index"][1] - anth.BUCHHOLZ_JOINT_COEFFS["little"][1]
    )
    return hl, hb
