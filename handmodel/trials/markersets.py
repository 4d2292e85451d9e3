"""The catalogue of built-in marker sets, chosen by name (``--markerset mediapipe``).

Each entry is the keyword arguments of a :class:`~handmodel.trials.markerset.MarkerSet`
(:func:`builtin_spec`); ``MarkerSet.from_name`` and
:func:`~handmodel.trials.markerset.builtin_markerset` build them.

- ``mediapipe``: the 21 hand keypoints of MediaPipe Hands / Holistic, which OpenPose, MMPose's
  COCO-WholeBody hand and Pose2Sim's ``HAND_21`` / ``COCO_133`` skeletons share (wrist; thumb
  CMC, MCP, IP, tip; per finger MCP, PIP, DIP, tip). Joint centres (``"centre"``). The names
  understood: MediaPipe's (``INDEX_FINGER_PIP``, ``PINKY_TIP``), MMPose's (``forefinger2``,
  ``right_pinky_finger4``), Pose2Sim's (``RThumb1``, ``RIndex2``, ``LPinky4``; its
  ``RThumb``, ``RIndex``, ``RPinky`` are the thumb MCP and the index and little MCPs),
  FreeMoCap's (``right_hand_index_finger_mcp``), and caliscope's point ids (right hand
  100 + MediaPipe index, left hand 200 + index).
- ``keypoints``: the default labels of docs/method.md (``WRIST``, ``INDEX_MCP``, ...) as joint
  centres: for points already at the joints, e.g. converted from another keypoint format.
- ``dfki-glove``: the glove of the DFKI ``hand_embodiment`` recordings: ``hand_top``,
  ``hand_left``, ``hand_right`` rigid on the back of the hand (palm), and per digit
  ``<digit>_tip`` on the distal phalanx and ``<digit>_middle`` on the middle phalanx of each
  finger and on the proximal phalanx of the thumb.
- ``shaft``: the paper's 21 skin markers (default labels) plus one marker rigid on the dorsal
  shaft of every metacarpal and phalanx (``INDEX_MC_SHAFT``, ``INDEX_PP_SHAFT``,
  ``INDEX_MP_SHAFT``, ``INDEX_DP_SHAFT``; the thumb ``THUMB_MC_SHAFT``, ``THUMB_PP_SHAFT``,
  ``THUMB_DP_SHAFT``), 40 markers: the protocol whose motion tells where along the digit each
  joint marker sits (docs/method.md, "The shaft protocol").
- ``cluster``: the paper's 21 skin markers, the four finger metacarpals' shaft markers
  (``INDEX_MC_SHAFT`` ...: with ``WRIST`` the palm's cluster) and a rigid triad on the dorsal
  shaft of every phalanx and of the thumb's metacarpal (``INDEX_PP_C1`` .. ``INDEX_PP_C3``,
  ``INDEX_MP_C1`` ..., ``THUMB_MC_C1`` ...), 70 markers: the protocol whose bones' poses give
  the joint centres without a skin model (docs/method.md, "The cluster protocol").
"""

from __future__ import annotations

from ..errors import TrialError
from ..names import (
    CLUSTER_MARKERS,
    DIGITS,
    FINGERS,
    PALM_CLUSTER_MARKERS,
    REQUIRED_MARKERS,
    SHAFT_MARKERS,
    cluster_markers,
    shaft_markers,
)
from .labels import SEGMENT_MARKER_LABELS

MEDIAPIPE_HAND_LANDMARKS: tuple[str, ...] = (
    "WRIST",
    "THUMB_CMC",
    "THUMB_MCP",
    "THUMB_IP",
    "THUMB_TIP",
    "INDEX_FINGER_MCP",
    "INDEX_FINGER_PIP",
    "INDEX_FINGER_DIP",
    "INDEX_FINGER_TIP",
    "MIDDLE_FINGER_MCP",
    "MIDDLE_FINGER_PIP",
    "MIDDLE_FINGER_DIP",
    "MIDDLE_FINGER_TIP",
    "RING_FINGER_MCP",
    "RING_FINGER_PIP",
    "RING_FINGER_DIP",
    "RING_FINGER_TIP",
    "PINKY_MCP",
    "PINKY_PIP",
    "PINKY_DIP",
    "PINKY_TIP",
)
"""MediaPipe's ``HandLandmark`` names, in MediaPipe's order (index 0-20)."""

CALISCOPE_ID_OFFSETS: dict[str, int] = {"right": 100, "left": 200}
"""caliscope's point id of a hand keypoint: this offset + the MediaPipe index."""

# Our canonical label of each MediaPipe index (both lists run wrist, thumb, index ... little,
# proximal to distal).
_CANONICAL_BY_INDEX: tuple[str, ...] = REQUIRED_MARKERS

_MMPOSE_DIGITS = ("thumb", "forefinger", "middle_finger", "ring_finger", "pinky_finger")
_POSE2SIM_DIGITS = ("Thumb", "Index", "Middle", "Ring", "Pinky")


def _mediapipe() -> dict:
    common: dict[str, str] = {}
    sided: dict[str, dict[str, str]] = {"right": {}, "left": {}}
    for index, (mp_name, ours) in enumerate(zip(MEDIAPIPE_HAND_LANDMARKS, _CANONICAL_BY_INDEX)):
        common[mp_name] = ours
        digit, joint = divmod(index - 1, 4)
        for side, word, letter in (("right", "right", "R"), ("left", "left", "L")):
            names = sided[side]
            names[f"{word}_hand_{mp_name}"] = ours  # FreeMoCap
            if index == 0:
                names[f"{letter}Wrist"] = ours  # Pose2Sim (the body's wrist keypoint)
                names[f"{word}_hand_root"] = ours  # MMPose COCO-WholeBody
                continue
            names[f"{letter}{_POSE2SIM_DIGITS[digit]}{joint + 1}"] = ours
            names[f"{word}_{_MMPOSE_DIGITS[digit]}{joint + 1}"] = ours
        if index:
            common[f"{_MMPOSE_DIGITS[digit]}{joint + 1}"] = ours
        else:
            common["hand_root"] = ours
    for side, letter in (("right", "R"), ("left", "L")):
        # Pose2Sim COCO_133 / HALPE_136 / BODY_135 name three points without a number.
        sided[side][f"{letter}Thumb"] = "THUMB_MCP"
        sided[side][f"{letter}Index"] = "INDEX_MCP"
        sided[side][f"{letter}Pinky"] = "LITTLE_MCP"
    point_ids = {
        side: {offset + i: ours for i, ours in enumerate(_CANONICAL_BY_INDEX)}
        for side, offset in CALISCOPE_ID_OFFSETS.items()
    }
    return dict(
        mapping=common,
        name="mediapipe",
        default_kind="centre",
        side_mappings=sided,
        point_ids=point_ids,
        required=REQUIRED_MARKERS,
    )


def _keypoints() -> dict:
    return dict(mapping={}, name="keypoints", default_kind="centre", required=REQUIRED_MARKERS)


def _dfki_glove() -> dict:
    mapping = {"hand_top": "HAND_TOP", "hand_left": "HAND_LEFT", "hand_right": "HAND_RIGHT"}
    segments = {"HAND_TOP": "palm", "HAND_LEFT": "palm", "HAND_RIGHT": "palm"}
    for digit in DIGITS:
        upper = digit.upper()
        mapping[f"{digit}_tip"] = f"{upper}_TIP"
        mapping[f"{digit}_middle"] = f"{upper}_PHALANX"
        segments[f"{upper}_TIP"] = f"{digit}_distal"
        # The thumb has no middle phalanx: its marker sits on the proximal phalanx (its
        # distance to thumb_tip changes with the IP joint, 30-36 mm over the recording).
        segments[f"{upper}_PHALANX"] = f"{digit}_middle" if digit in FINGERS else "thumb_proximal"
    required = (
        *SEGMENT_MARKER_LABELS[:3],
        *(f"{d.upper()}_{j}" for d in DIGITS for j in ("PHALANX", "TIP")),
    )
    return dict(
        mapping=mapping,
        name="dfki-glove",
        kinds={label: "segment" for label in segments},
        segments=segments,
        required=required,
    )


SHAFT_LINKS: dict[str, tuple[str, ...]] = {
    "thumb": ("thumb_metacarpal", "thumb_proximal", "thumb_distal"),
    **{f: ("palm", f"{f}_proximal", f"{f}_middle", f"{f}_distal") for f in FINGERS},
}
"""Per digit the URDF link of each shaft marker (:func:`handmodel.names.shaft_markers`): a
finger's metacarpal is rigid with the palm."""


def _shaft() -> dict:
    segments = {lab: link for d in DIGITS for lab, link in zip(shaft_markers(d), SHAFT_LINKS[d])}
    return dict(
        mapping={},
        name="shaft",
        kinds={label: "segment" for label in SHAFT_MARKERS},
        segments=segments,
        required=REQUIRED_MARKERS + SHAFT_MARKERS,
    )


CLUSTER_LINKS: dict[str, tuple[str, ...]] = {
    d: tuple(link for link in SHAFT_LINKS[d] if link != "palm") for d in DIGITS
}
"""Per digit the URDF link of each bone's cluster (``handmodel.names.CLUSTER_SEGMENTS``): the
shaft markers' links but the palm."""


def _cluster() -> dict:
    segments = {lab: "palm" for lab in PALM_CLUSTER_MARKERS}
    for d in DIGITS:
        for bone, link in zip(cluster_markers(d), CLUSTER_LINKS[d], strict=True):
            segments.update({lab: link for lab in bone})
    return dict(
        mapping={},
        name="cluster",
        kinds={label: "segment" for label in segments},
        segments=segments,
        required=REQUIRED_MARKERS + PALM_CLUSTER_MARKERS + CLUSTER_MARKERS,
    )


_BUILDERS = {
    "mediapipe": _mediapipe,
    "keypoints": _keypoints,
    "dfki-glove": _dfki_glove,
    "shaft": _shaft,
    "cluster": _cluster,
}

BUILTIN_NAMES: tuple[str, ...] = tuple(_BUILDERS)
"""Names of the built-in marker sets."""


def builtin_spec(name: str) -> dict:
    """The keyword arguments of the built-in marker set of that name (case-insensitive).

    Raises:
        TrialError: no built-in marker set has that name.
    """
    key = str(name).strip().lower()
    if key not in _BUILDERS:
        raise TrialError(
            f"unknown marker set {str(name)[:40]!r}; use one of {', '.join(BUILTIN_NAMES)} or a "
            ".toml file"
        )
    return _BUILDERS[key]()
