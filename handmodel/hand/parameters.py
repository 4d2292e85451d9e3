"""HandParameters: everything that defines one subject's hand, in SI units and the palm frame."""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .. import anthropometry as anth
from ..errors import ParameterError
from ..output import write_atomic

SIDES = ("right", "left")
FORMAT = "handmodel.HandParameters"
FORMAT_VERSION = 1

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
            to base joint, then the three segments), from a block bootstrap over frames.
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


@dataclass(frozen=True)
class HandParameters:
    """Everything that defines one subject's hand (SI units, palm frame of DESIGN.md).

    Coordinates are those of the hand's own palm frame, so a left hand has its radial side at
    negative y. Construct with :meth:`from_buchholz`, :meth:`from_json`, or the fitter.

    Attributes:
        subject: subject id (any text; escaped where written to XML).
        side: "right" or "left".
        thumb, index, middle, ring, little: per-digit geometry.
        hand_length_m: hand length (wrist crease to the middle fingertip), for scaling.
        hand_breadth_m: hand breadth across MCP II-V, sizes the visual geometry.
        wrist_depth_m: dorsal wrist marker to the wrist joint centre.
        source: where the numbers came from ("buchholz", "fit:refined", "synth", ...).
        markers: an explicit marker model (:class:`handmodel.hand.markermodel.MarkerModel`); when
            None, the one derived from these parameters
            (:func:`handmodel.hand.markermodel.derived_marker_model`).
    """

    subject: str
    side: str
    thumb: DigitParameters
    index: DigitParameters
    middle: DigitParameters
    ring: DigitParameters
    little: DigitParameters
    hand_length_m: float
    hand_breadth_m: float
    wrist_depth_m: float = anth.NOMINAL_WRIST_DEPTH_M
    source: str = "user"
    markers: Any = None

    def __post_init__(self) -> None:
        if self.markers is not None:
            from .markermodel import MarkerModel

            if not isinstance(self.markers, MarkerModel):
                raise ParameterError(
                    "markers", f"expected a MarkerModel, got {type(self.markers).__name__}"
                )
        if not isinstance(self.subject, str) or not self.subject.strip():
            raise ParameterError("subject", "must be a non-empty string")
        if self.side not in SIDES:
            raise ParameterError("side", f"must be 'right' or 'left', got {self.side!r}")
        for d in anth.DIGITS:
            value = getattr(self, d)
            if not isinstance(value, DigitParameters):
                raise ParameterError(d, f"expected DigitParameters, got {type(value).__name__}")
            if value.name != d:
                object.__setattr__(self, d, dataclasses.replace(value, name=d))
        for name, rng in (
            ("hand_length_m", _HAND_LENGTH_RANGE_M),
            ("hand_breadth_m", _HAND_BREADTH_RANGE_M),
            ("wrist_depth_m", _DEPTH_RANGE_M),
        ):
            (v,) = _vec([getattr(self, name)], 1, name)
            object.__setattr__(self, name, v)
            _in_range(name, (v,), *rng)
        s = self.mirror_sign
        for d in anth.FINGERS:
            if getattr(self, d).base_in_palm_m[0] <= 0:
                raise ParameterError(f"{d}.base_in_palm_m", "the MCP joint must lie distal (x > 0)")
        if s * self.index.base_in_palm_m[1] <= s * self.little.base_in_palm_m[1]:
            raise ParameterError(
                "index.base_in_palm_m",
                f"the index MCP must be radial of the little MCP for a {self.side} hand "
                "(is the side right?)",
            )

    # ------------------------------------------------------------------ accessors
    @property
    def mirror_sign(self) -> int:
        """+1 for a right hand, -1 for a left hand (the sign of the radial y axis)."""
        return 1 if self.side == "right" else -1

    def digit(self, name: str) -> DigitParameters:
        """The parameters of one digit by name."""
        if name not in anth.DIGITS:
            raise ParameterError("digit", f"unknown digit {name!r}; expected one of {anth.DIGITS}")
        return getattr(self, name)

    @property
    def digits(self) -> dict[str, DigitParameters]:
        return {d: getattr(self, d) for d in anth.DIGITS}

    def replace(self, **changes: Any) -> HandParameters:
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)

    def with_digit(self, name: str, **changes: Any) -> HandParameters:
        """A copy with some fields of one digit changed."""
        return self.replace(**{name: dataclasses.replace(self.digit(name), **changes)})

    def mirrored(self) -> HandParameters:
        """The same hand on the other side (y -> -y, rotations mirrored)."""

        def flip(rows):  # axes and rotations (roll, pitch, yaw) alike: x and z flip sign
            return None if rows is None else tuple((-a, b, -c) for a, b, c in rows)

        digits = {}
        for d, p in self.digits.items():
            x, y, z = p.base_in_palm_m
            r, pitch, yaw = p.rest_rpy_rad
            digits[d] = dataclasses.replace(
                p,
                base_in_palm_m=(x, -y, z),
                rest_rpy_rad=(-r, pitch, -yaw),
                joint_axes=flip(p.joint_axes),
                joint_rpy_rad=flip(p.joint_rpy_rad),
            )
        markers = None if self.markers is None else self.markers.mirrored()
        return self.replace(
            side="left" if self.side == "right" else "right", markers=markers, **digits
        )

    # ------------------------------------------------------------------ constructors
    @classmethod
    def from_buchholz(
        cls,
        hand_length_m: float,
        hand_breadth_m: float,
        side: str = "right",
        subject: str = "buchholz",
    ) -> HandParameters:
        """A hand scaled from hand length and breadth by the Buchholz et al. (1992) regression.

        This is the link-length model of the SANTOS hand, the paper's baseline. Marker depths
        are the nominal priors of :mod:`handmodel.anthropometry`.

        Args:
            hand_length_m: wrist crease to the middle fingertip, metres (e.g. 0.19).
            hand_breadth_m: across MCP II-V, metres (e.g. 0.085).
            side: "right" or "left".
            subject: subject id to store.
        """
        (hl,) = _vec([hand_length_m], 1, "hand_length_m")
        (hb,) = _vec([hand_breadth_m], 1, "hand_breadth_m")
        _in_range("hand_length_m", (hl,), *_HAND_LENGTH_RANGE_M)
        _in_range("hand_breadth_m", (hb,), *_HAND_BREADTH_RANGE_M)
        digits = {}
        for d in anth.DIGITS:
            ax, ry = anth.BUCHHOLZ_JOINT_COEFFS[d]
            seg = anth.BUCHHOLZ_SEGMENT_COEFFS[d]
            digits[d] = DigitParameters(
                base_in_palm_m=(ax * hl, ry * hb, 0.0),
                lengths_m=tuple(c * hl for c in seg[1:]),
                marker_depths_m=anth.NOMINAL_MARKER_DEPTH_M[d],
                rest_rpy_rad=THUMB_REST_RPY_RIGHT if d == "thumb" else (0.0, 0.0, 0.0),
                name=d,
            )
        right = cls(
            subject=subject,
            side="right",
            hand_length_m=hl,
            hand_breadth_m=hb,
            source="buchholz",
            **digits,
        )
        if side not in SIDES:
            raise ParameterError("side", f"must be 'right' or 'left', got {side!r}")
        return right if side == "right" else right.mirrored()

    # ------------------------------------------------------------------ JSON
    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict with a stable key order and the units stated."""
        return {
            "format": FORMAT,
            "version": FORMAT_VERSION,
            "units": {"length": "m", "angle": "rad"},
            "frame": (
                "palm frame (REP-103): origin at the wrist joint centre, x distal along the "
                "third metacarpal, z dorsal, y radial for a right hand (ulnar for a left)"
            ),
            "subject": self.subject,
            "side": self.side,
            "source": self.source,
            "hand_length_m": self.hand_length_m,
            "hand_breadth_m": self.hand_breadth_m,
            "wrist_depth_m": self.wrist_depth_m,
            "digits": {d: p.to_dict() for d, p in self.digits.items()},
            **({} if self.markers is None else {"markers": self.markers.to_dict()}),
        }

    def to_json(self) -> str:
        """JSON text (stable key order, SI units stated in the file)."""
        return json.dumps(self.to_dict(), indent=2) + "\n"

    def save(self, path: str | Path, force: bool = False) -> Path:
        """Write :meth:`to_json` to ``path`` atomically."""
        return write_atomic(path, self.to_json(), force=force)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> HandParameters:
        if not isinstance(data, dict) or data.get("format") != FORMAT:
            raise ParameterError("format", f"not a {FORMAT} document")
        units = data.get("units", {})
        if not isinstance(units, dict):
            raise ParameterError("units", f"expected an object, got {units!r}")
        digits_data = data.get("digits")
        if not isinstance(digits_data, dict) or not all(
            isinstance(digits_data.get(d), dict) for d in anth.DIGITS
        ):
            raise ParameterError("digits", "expected an object with one object per digit")
        if units.get("length", "m") != "m" or units.get("angle", "rad") != "rad":
            raise ParameterError("units", f"expected metres and radians, got {units}")
        markers = None
        if data.get("markers") is not None:
            from .markermodel import MarkerModel

            markers = MarkerModel.from_dict(data["markers"])
        try:
            digits = {
                d: DigitParameters(
                    base_in_palm_m=data["digits"][d]["base_in_palm_m"],
                    lengths_m=data["digits"][d]["lengths_m"],
                    marker_depths_m=data["digits"][d]["marker_depths_m"],
                    rest_rpy_rad=data["digits"][d].get("rest_rpy_rad", (0.0, 0.0, 0.0)),
                    tip_height_m=data["digits"][d].get("tip_height_m", 0.0),
                    name=d,
                    links_ci95_m=data["digits"][d].get("links_ci95_m"),
                    joint_axes=data["digits"][d].get("joint_axes"),
                    joint_rpy_rad=data["digits"][d].get("joint_rpy_rad"),
                    mcp_flexion_first=data["digits"][d].get("mcp_flexion_first", False),
                )
                for d in anth.DIGITS
            }
            return cls(
                subject=data["subject"],
                side=data["side"],
                hand_length_m=data["hand_length_m"],
                hand_breadth_m=data["hand_breadth_m"],
                wrist_depth_m=data.get("wrist_depth_m", anth.NOMINAL_WRIST_DEPTH_M),
                source=data.get("source", "user"),
                markers=markers,
                **digits,
            )
        except KeyError as exc:
            raise ParameterError(str(exc.args[0]), "missing from the parameters file") from None
        except TypeError as exc:
            raise ParameterError("parameters", f"malformed value ({exc})") from None

    @classmethod
    def from_json(cls, text: str) -> HandParameters:
        """Parse :meth:`to_json` output."""
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise ParameterError(
                "json", f"not valid JSON ({exc.msg} at line {exc.lineno})"
            ) from None
        except ValueError:  # Python's limit on the digits of an integer
            raise ParameterError("json", "a number has too many digits") from None
        return cls.from_dict(data)

    @classmethod
    def load(cls, path: str | Path) -> HandParameters:
        """Read a parameters JSON file."""
        path = Path(path)
        try:
            text = path.read_text(encoding="utf-8")
        except FileNotFoundError:
            raise ParameterError("path", f"{path}: no such file") from None
        except (OSError, UnicodeDecodeError) as exc:
            raise ParameterError("path", f"{path}: cannot read ({exc})") from None
        try:
            return cls.from_json(text)
        except ParameterError as exc:
            raise ParameterError(exc.field, f"{path}: {str(exc).split(': ', 1)[-1]}") from None
