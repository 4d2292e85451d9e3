"""HandParameters: everything that defines one subject's hand, in SI units and the palm frame."""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..errors import ParameterError
from ..names import DIGITS, FINGERS
from ..output import write_atomic
from . import anthropometry as anth
from .digit import (
    _DEPTH_RANGE_M,
    _HAND_BREADTH_RANGE_M,
    _HAND_LENGTH_RANGE_M,
    THUMB_REST_RPY_RIGHT,
    DigitParameters,
    _in_range,
    _vec,
)
from .markermodel import MarkerModel

SIDES = ("right", "left")
FORMAT = "handmodel.HandParameters"
FORMAT_VERSION = 1


@dataclass(frozen=True)
class HandParameters:
    """Everything that defines one subject's hand (SI units, palm frame of docs/method.md).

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
        hand_length_ci95_m: optional 95 % interval (low, high) of the hand length (a hand
            scaled from sparse markers: its scale's interval times the nominal length).
        hand_length_sd_by_source_m: optional per source of uncertainty the SD of the hand
            length (m).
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
    hand_length_ci95_m: tuple[float, float] | None = field(default=None, compare=False)
    hand_length_sd_by_source_m: dict[str, float] | None = field(default=None, compare=False)

    def __post_init__(self) -> None:
        if self.markers is not None:
            if not isinstance(self.markers, MarkerModel):
                raise ParameterError(
                    "markers", f"expected a MarkerModel, got {type(self.markers).__name__}"
                )
        if not isinstance(self.subject, str) or not self.subject.strip():
            raise ParameterError("subject", "must be a non-empty string")
        if self.side not in SIDES:
            raise ParameterError("side", f"must be 'right' or 'left', got {self.side!r}")
        for d in DIGITS:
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
        if self.hand_length_ci95_m is not None:
            lo, hi = _vec(self.hand_length_ci95_m, 2, "hand_length_ci95_m")
            if lo > hi:
                raise ParameterError("hand_length_ci95_m", "the interval has low > high")
            object.__setattr__(self, "hand_length_ci95_m", (lo, hi))
        if self.hand_length_sd_by_source_m is not None:
            by = self.hand_length_sd_by_source_m
            if not isinstance(by, dict):
                raise ParameterError("hand_length_sd_by_source_m", "expected an object")
            by = {str(k): _vec([v], 1, f"hand_length_sd_by_source_m.{k}")[0] for k, v in by.items()}
            if any(v < 0 for v in by.values()):
                raise ParameterError("hand_length_sd_by_source_m", "an SD is negative")
            object.__setattr__(self, "hand_length_sd_by_source_m", by)
        s = self.mirror_sign
        for d in FINGERS:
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
        if name not in DIGITS:
            raise ParameterError("digit", f"unknown digit {name!r}; expected one of {DIGITS}")
        return getattr(self, name)

    @property
    def digits(self) -> dict[str, DigitParameters]:
        return {d: getattr(self, d) for d in DIGITS}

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
        are the nominal priors of :mod:`handmodel.hand.anthropometry`.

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
        for d in DIGITS:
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
            **(
                {}
                if self.hand_length_ci95_m is None
                else {"hand_length_ci95_m": list(self.hand_length_ci95_m)}
            ),
            **(
                {}
                if self.hand_length_sd_by_source_m is None
                else {"hand_length_sd_by_source_m": dict(self.hand_length_sd_by_source_m)}
            ),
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
            isinstance(digits_data.get(d), dict) for d in DIGITS
        ):
            raise ParameterError("digits", "expected an object with one object per digit")
        if units.get("length", "m") != "m" or units.get("angle", "rad") != "rad":
            raise ParameterError("units", f"expected metres and radians, got {units}")
        markers = None
        if data.get("markers") is not None:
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
                    links_sd_by_source_m=data["digits"][d].get("links_sd_by_source_m"),
                    links_estimated_by=data["digits"][d].get("links_estimated_by"),
                    joint_axes=data["digits"][d].get("joint_axes"),
                    joint_rpy_rad=data["digits"][d].get("joint_rpy_rad"),
                    mcp_flexion_first=data["digits"][d].get("mcp_flexion_first", False),
                )
                for d in DIGITS
            }
            return cls(
                subject=data["subject"],
                side=data["side"],
                hand_length_m=data["hand_length_m"],
                hand_breadth_m=data["hand_breadth_m"],
                wrist_depth_m=data.get("wrist_depth_m", anth.NOMINAL_WRIST_DEPTH_M),
                source=data.get("source", "user"),
                markers=markers,
                hand_length_ci95_m=data.get("hand_length_ci95_m"),
                hand_length_sd_by_source_m=data.get("hand_length_sd_by_source_m"),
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
        except RecursionError:  # arrays or objects nested thousands deep
            raise ParameterError("json", "nested too deep to be a hand's parameters") from None
        return cls.from_dict(data)

    @classmethod
    def load(cls, path: str | Path) -> HandParameters:
        """Read a parameters JSON file."""
        path = Path(path)
        from ..textio import read_regular_file

        try:
            text = read_regular_file(path).decode("utf-8")
        except FileNotFoundError:
            raise ParameterError("path", f"{path}: no such file") from None
        except (OSError, ValueError) as exc:
            why = exc.strerror if isinstance(exc, OSError) and exc.strerror else exc
            raise ParameterError("path", f"{path}: cannot read ({why})") from None
        try:
            return cls.from_json(text)
        except ParameterError as exc:
            raise ParameterError(exc.field, f"{path}: {str(exc).split(': ', 1)[-1]}") from None
