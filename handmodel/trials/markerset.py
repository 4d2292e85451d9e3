"""Marker sets: how a lab's marker labels map onto the canonical labels and what each point is.

A :class:`MarkerSet` is built from a mapping, a built-in's name (the catalogue of
:mod:`handmodel.trials.markersets`) or a marker-set file (TOML, or YAML if pyyaml is installed).
"""

from __future__ import annotations

import sys
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import DependencyError, TrialError
from ..names import REQUIRED_MARKERS
from .labels import (
    CANONICAL_LABELS,
    POINT_KINDS,
    SEGMENT_LINKS,
    SIDES,
    canonical_label,
)
from .labels import quoted as _quoted
from .markersets import BUILTIN_NAMES, builtin_spec

_MAX_MARKERSET_BYTES = 1 << 20


def _load_mapping_file(path: Path) -> object:
    from ..textio import check_regular_file, open_binary

    suffix = path.suffix.lower()
    if not path.exists():
        raise TrialError("no such marker-set file", path)
    check_regular_file(path)
    with open_binary(path) as handle:
        raw = handle.read(_MAX_MARKERSET_BYTES + 1)
    if len(raw) > _MAX_MARKERSET_BYTES:
        raise TrialError("is larger than 1 MB; not a marker-set file", path)
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise TrialError("cannot read the marker-set file (it is not UTF-8 text)", path) from None
    if suffix == ".toml":
        if sys.version_info >= (3, 11):
            import tomllib
        else:  # pragma: no cover - Python 3.10
            try:
                import tomli as tomllib
            except ImportError:
                raise DependencyError("tomli", "reading a TOML marker-set file") from None
        try:
            return tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            msg = str(exc).replace("\n", " ")
            raise TrialError(f"is not a valid TOML marker-set file ({msg})", path) from None
    if suffix in (".yaml", ".yml"):
        try:
            import yaml
        except ImportError:
            raise DependencyError("pyyaml", "reading a YAML marker-set file") from None
        try:
            return yaml.safe_load(text)
        except yaml.YAMLError as exc:
            msg = " ".join(str(exc).split())
            raise TrialError(f"is not a valid YAML marker-set file ({msg})", path) from None
    raise TrialError(
        f"unknown marker-set file type '{path.suffix}'; expected .toml, .yaml or .yml", path
    )


def _labels_table(data: dict, key: str, path: Path) -> dict[str, str]:
    table = data.get(key, {})
    if not isinstance(table, dict) or not all(
        isinstance(k, str) and isinstance(v, str) for k, v in table.items()
    ):
        raise TrialError(f"the '{key}' table must map labels to strings", path)
    return {canonical_label(k): v.strip() for k, v in table.items()}


@dataclass(frozen=True)
class MarkerSet:
    """How a lab's marker labels map onto canonical labels, and what each point is.

    Attributes:
        mapping: lab label -> canonical label, both upper-case (comparison is
            case-insensitive). Labels not in the mapping are kept (upper-cased).
        source: the marker-set file, or None.
        name: the marker set's name (a built-in's name, the file's ``name``), or None.
        kinds: canonical label -> ``"skin"``, ``"segment"`` or ``"centre"``
            (:data:`POINT_KINDS`); labels not listed are ``default_kind``.
        default_kind: the kind of labels not in ``kinds``.
        segments: canonical label -> URDF link (:data:`SEGMENT_LINKS`) of each ``"segment"``
            marker.
        side_mappings: per side (``"right"``, ``"left"``), more lab labels -> canonical labels
            that hold only for that hand (``RThumb1`` is the right thumb's CMC).
        point_ids: per side, point id -> canonical label, for files that number their points
            (a long-format keypoint CSV).
        required: the canonical labels :func:`validate_trial` requires.

    The file format (TOML, or YAML if pyyaml is installed) has one table ``markers`` whose
    keys are canonical labels (:data:`CANONICAL_LABELS`) and whose values are the LAB's
    labels, a string or a list of alternative strings; optionally a ``name``, a default
    ``kind``, a ``required`` list and ``kinds`` and ``segments`` tables::

        name = "my-lab"
        [markers]
        WRIST = "RWRA"
        INDEX_MCP = "RIMCP"
        THUMB_TIP = ["RTHT", "R_THUMB_TIP"]

    Defaults not named keep their own name.
    """

    mapping: Mapping[str, str] = field(default_factory=dict)
    source: Path | None = None
    name: str | None = None
    kinds: Mapping[str, str] = field(default_factory=dict)
    default_kind: str = "skin"
    segments: Mapping[str, str] = field(default_factory=dict)
    side_mappings: Mapping[str, Mapping[str, str]] = field(default_factory=dict)
    point_ids: Mapping[str, Mapping[int, str]] = field(default_factory=dict)
    required: tuple[str, ...] = REQUIRED_MARKERS

    def __post_init__(self) -> None:
        where = self.source
        clean = {canonical_label(k): canonical_label(v) for k, v in dict(self.mapping).items()}
        object.__setattr__(self, "mapping", clean)
        sided: dict[str, dict[str, str]] = {}
        for side, table in dict(self.side_mappings).items():
            if side not in SIDES:
                raise TrialError(f"side_mappings has side {side!r}, not right or left", where)
            sided[side] = {canonical_label(k): canonical_label(v) for k, v in table.items()}
        object.__setattr__(self, "side_mappings", sided)
        ids: dict[str, dict[int, str]] = {}
        for side, table in dict(self.point_ids).items():
            if side not in SIDES:
                raise TrialError(f"point_ids has side {side!r}, not right or left", where)
            ids[side] = {int(k): canonical_label(v) for k, v in table.items()}
        object.__setattr__(self, "point_ids", ids)
        if self.default_kind not in POINT_KINDS:
            raise TrialError(
                f"the default kind {self.default_kind!r} is not one of {', '.join(POINT_KINDS)}",
                where,
            )
        kinds = {canonical_label(k): str(v).strip().lower() for k, v in dict(self.kinds).items()}
        for label, kind in kinds.items():
            if kind not in POINT_KINDS:
                raise TrialError(
                    f"the kind of {label} is {kind!r}, not one of {', '.join(POINT_KINDS)}", where
                )
        object.__setattr__(self, "kinds", kinds)
        segments = {canonical_label(k): str(v).strip() for k, v in dict(self.segments).items()}
        for label, link in segments.items():
            if link not in SEGMENT_LINKS:
                raise TrialError(
                    f"the segment of {label} is {link!r}, not a link of the hand model (such as "
                    "palm, index_middle, thumb_proximal)",
                    where,
                )
        if isinstance(self.required, str):
            raise TrialError("required must be a sequence of labels, not one string", where)
        required = tuple(canonical_label(r) for r in self.required)
        object.__setattr__(self, "required", required)
        for label in sorted(set(kinds) | set(segments) | set(required)):
            if self.kind(label) == "segment" and label not in segments:
                raise TrialError(f"{label} is a segment marker without a segment", where)
        object.__setattr__(self, "segments", segments)

    @classmethod
    def default(cls) -> MarkerSet:
        """The identity marker set: files already use the default labels (skin markers)."""
        return cls({})

    @classmethod
    def from_name(cls, name: str) -> MarkerSet:
        """A built-in marker set (``mediapipe``, ``keypoints``, ``dfki-glove``).

        Raises:
            TrialError: no built-in marker set has that name.
        """
        return builtin_markerset(name)

    @classmethod
    def resolve(cls, spec: MarkerSet | str | Path | None) -> MarkerSet:
        """A marker set from a MarkerSet, a built-in's name, a marker-set file, or None.

        Raises:
            TrialError: an unknown name that is not a file either, or a bad file.
        """
        if spec is None:
            return cls.default()
        if isinstance(spec, MarkerSet):
            return spec
        text = str(spec)
        if text.strip().lower() in BUILTIN_NAMES and not Path(text).exists():
            return cls.from_name(text)
        if not isinstance(spec, Path) and not Path(text).suffix:
            raise TrialError(
                f"unknown marker set {_quoted(text)}; use one of {', '.join(BUILTIN_NAMES)} or a "
                ".toml file"
            )
        return cls.from_file(text)

    @classmethod
    def from_file(cls, path: str | Path) -> MarkerSet:
        """Read a marker-set file (``.toml``, or ``.yaml``/``.yml`` with pyyaml).

        Raises:
            TrialError: the file is missing, unreadable or malformed (the message names it).
            DependencyError: a YAML file and pyyaml is not installed.
        """
        path = Path(path)
        data = _load_mapping_file(path)
        if not isinstance(data, dict) or not isinstance(data.get("markers"), dict):
            raise TrialError(
                "a marker-set file needs a 'markers' table mapping default labels to lab labels",
                path,
            )
        mapping: dict[str, str] = {}
        for key, value in data["markers"].items():
            canonical = canonical_label(key)
            if canonical not in CANONICAL_LABELS:
                raise TrialError(
                    f"{_quoted(key)} in the markers table is not a canonical label (such as "
                    "INDEX_MCP or HAND_TOP)",
                    path,
                )
            names = [value] if isinstance(value, str) else value
            if (
                not isinstance(names, list)
                or not names
                or not all(isinstance(n, str) and n.strip() for n in names)
            ):
                raise TrialError(
                    f"the lab label of {canonical} must be a non-empty string or list of strings",
                    path,
                )
            for name in names:
                lab = canonical_label(name)
                if lab in mapping and mapping[lab] != canonical:
                    raise TrialError(
                        f"lab label {_quoted(name)} is mapped onto both {mapping[lab]} and "
                        f"{canonical}",
                        path,
                    )
                mapping[lab] = canonical
        name = data.get("name")
        if name is not None and not isinstance(name, str):
            raise TrialError("the marker set's name must be a string", path)
        default_kind = data.get("kind", "skin")
        if not isinstance(default_kind, str):
            raise TrialError("the marker set's kind must be a string", path)
        required = data.get("required", REQUIRED_MARKERS)
        if not isinstance(required, (list, tuple)) or not all(isinstance(r, str) for r in required):
            raise TrialError("required must be a list of labels", path)
        return cls(
            mapping,
            source=path,
            name=name,
            kinds=_labels_table(data, "kinds", path),
            default_kind=default_kind.strip().lower(),
            segments=_labels_table(data, "segments", path),
            required=tuple(required),
        )

    def kind(self, label: str) -> str:
        """What the point of a canonical label is (``"skin"``, ``"segment"`` or ``"centre"``)."""
        return self.kinds.get(canonical_label(label), self.default_kind)

    def segment(self, label: str) -> str | None:
        """The URDF link a segment marker sits on, or None."""
        return self.segments.get(canonical_label(label))

    def side_of(self, labels: Iterable[str]) -> str | None:
        """The hand whose side-specific labels a file uses, None if none or both."""
        keys = {canonical_label(label) for label in labels}
        sides = [s for s in SIDES if keys & set(self.side_mappings.get(s, {}))]
        return sides[0] if len(sides) == 1 else None

    def apply(
        self,
        labels: Iterable[str],
        path: str | Path | None = None,
        side: str | None = None,
    ) -> tuple[str, ...]:
        """Canonical labels of a file's labels.

        Args:
            labels: the labels as the file has them.
            path: the trial file, for error messages.
            side: the hand, for marker sets with side-specific labels; None to take the one
                hand whose labels the file has.

        Raises:
            TrialError: two labels end up with the same canonical label, or the file has
                side-specific labels of both hands and no side is given.
        """
        labels = list(labels)
        if side is None and self.side_mappings:
            keys = {canonical_label(label) for label in labels}
            both = all(keys & set(self.side_mappings.get(s, {})) for s in SIDES)
            if both:
                raise TrialError(
                    "the file has labels of both hands; pass --side right or --side left", path
                )
            side = self.side_of(labels)
        mapping = {**self.mapping, **self.side_mappings.get(side, {})} if side else self.mapping
        out: list[str] = []
        origin: dict[str, str] = {}
        for label in labels:
            key = canonical_label(label)
            canonical = mapping.get(key, key)
            if canonical in origin:
                raise TrialError(
                    f"marker labels {_quoted(origin[canonical])} and {_quoted(label)} both stand "
                    f"for {_quoted(canonical)}",
                    path,
                )
            origin[canonical] = str(label)
            out.append(canonical)
        return tuple(out)


def builtin_markerset(name: str) -> MarkerSet:
    """The built-in marker set of that name (case-insensitive; :mod:`handmodel.trials.markersets`).

    Raises:
        TrialError: no built-in marker set has that name.
    """
    return MarkerSet(**builtin_spec(name))
