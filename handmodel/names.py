"""The names the whole package shares: digits, joints and default marker labels (docs/method.md).

The vocabulary of trials, the hand model and every reader; the published numbers that go with
them (Buchholz, ranges of motion) are in :mod:`handmodel.hand.anthropometry`.
"""

from __future__ import annotations

DIGITS: tuple[str, ...] = ("thumb", "index", "middle", "ring", "little")
"""The five digits, in the order every array of the package uses."""

FINGERS: tuple[str, ...] = DIGITS[1:]
"""Digits II-V (the paper fits only these)."""

JOINT_LABELS: dict[str, tuple[str, str, str, str]] = {
    "thumb": ("CMC", "MCP", "IP", "TIP"),
    "index": ("MCP", "PIP", "DIP", "TIP"),
    "middle": ("MCP", "PIP", "DIP", "TIP"),
    "ring": ("MCP", "PIP", "DIP", "TIP"),
    "little": ("MCP", "PIP", "DIP", "TIP"),
}
"""Per digit the landmark names from proximal to distal (the paper's M_MCP .. M_FT)."""

WRIST_MARKER = "WRIST"
FOREARM_MARKERS: tuple[str, ...] = ("WRIST_RAD", "WRIST_ULN", "FOREARM")


def digit_markers(digit: str) -> tuple[str, str, str, str]:
    """Default marker labels of one digit, proximal to distal (``INDEX_MCP`` .. ``INDEX_TIP``)."""
    return tuple(f"{digit.upper()}_{j}" for j in JOINT_LABELS[digit])  # type: ignore[return-value]


REQUIRED_MARKERS: tuple[str, ...] = (
    WRIST_MARKER,
    *(m for d in DIGITS for m in digit_markers(d)),
)
"""The 21 markers every trial needs (docs/method.md)."""

SHAFT_SEGMENTS: dict[str, tuple[str, ...]] = {
    "thumb": ("MC", "PP", "DP"),
    **{f: ("MC", "PP", "MP", "DP") for f in FINGERS},
}
"""Per digit the bones that carry a shaft marker in the ``shaft`` marker set: metacarpal,
proximal, middle (fingers) and distal phalanx."""

SHAFT_CHAIN_POSITION: dict[str, tuple[int, ...]] = {
    "thumb": (1, 2, 3),
    **{f: (0, 1, 2, 3) for f in FINGERS},
}
"""Per digit and shaft marker the index ``i`` in the digit's chain (base joint, second, third,
tip) of the end of the bone it sits on: the bone runs from point ``i - 1`` to point ``i``; 0 is
a finger's metacarpal, rigid with the palm (it ends at the MCP)."""


def shaft_markers(digit: str) -> tuple[str, ...]:
    """Shaft marker labels of one digit, proximal to distal (``INDEX_MC_SHAFT`` ..
    ``INDEX_DP_SHAFT``): one marker rigid on the dorsal shaft of each bone."""
    return tuple(f"{digit.upper()}_{b}_SHAFT" for b in SHAFT_SEGMENTS[digit])


SHAFT_MARKERS: tuple[str, ...] = tuple(m for d in DIGITS for m in shaft_markers(d))
"""The 19 shaft markers of the ``shaft`` marker set (docs/method.md)."""


WRIST_JOINTS: tuple[str, str, str] = ("wrist_flex", "wrist_dev", "wrist_rot")

DIGIT_JOINTS: dict[str, tuple[str, ...]] = {
    "thumb": (
        "thumb_cmc_flex",
        "thumb_cmc_abd",
        "thumb_cmc_rot",
        "thumb_mcp_flex",
        "thumb_mcp_abd",
        "thumb_ip_flex",
    ),
    **{f: (f"{f}_mcp_abd", f"{f}_mcp_flex", f"{f}_pip_flex", f"{f}_dip_flex") for f in FINGERS},
}

JOINT_NAMES: tuple[str, ...] = WRIST_JOINTS + tuple(j for d in DIGITS for j in DIGIT_JOINTS[d])
"""The 25 joint names of docs/method.md (this order is documentation; use Pinocchio's for q)."""


PALM_COORDINATES: tuple[str, ...] = ("palm_rx", "palm_ry", "palm_rz", "palm_tx", "palm_ty",
                                     "palm_tz")  # fmt: skip
"""The palm's pose in the lab as the exported .osim's free joint and the .mot's columns: the
palm frame's rotation as body-fixed X-Y-Z angles (R = Rx Ry Rz; radians, degrees in a .mot),
then the palm origin (the wrist centre) in the lab (metres)."""


CLUSTER_SEGMENTS: dict[str, tuple[str, ...]] = {
    d: tuple(b for b, i in zip(SHAFT_SEGMENTS[d], SHAFT_CHAIN_POSITION[d]) if i > 0) for d in DIGITS
}
"""Per digit the bones that carry a rigid three-marker cluster in the ``cluster`` marker set:
those of :data:`SHAFT_SEGMENTS` that move against the palm (the thumb's metacarpal and
phalanges, a finger's three phalanges; a finger's metacarpal is rigid with the palm, whose
cluster is :data:`PALM_CLUSTER_MARKERS`)."""

CLUSTER_SIZE = 3
"""Markers per bone's cluster."""


def cluster_markers(digit: str) -> tuple[tuple[str, ...], ...]:
    """Per bone of :data:`CLUSTER_SEGMENTS` its cluster's labels, proximal to distal
    (``INDEX_PP_C1``, ``INDEX_PP_C2``, ``INDEX_PP_C3``, then ``INDEX_MP_C1`` ...)."""
    return tuple(tuple(f"{digit.upper()}_{b}_C{k + 1}" for k in range(CLUSTER_SIZE))
                 for b in CLUSTER_SEGMENTS[digit])  # fmt: skip


CLUSTER_MARKERS: tuple[str, ...] = tuple(m for d in DIGITS for bone in cluster_markers(d)
                                         for m in bone)  # fmt: skip
"""The 45 bone-cluster markers of the ``cluster`` marker set."""

PALM_CLUSTER_MARKERS: tuple[str, ...] = tuple(
    m for d in DIGITS for m, i in zip(shaft_markers(d), SHAFT_CHAIN_POSITION[d]) if i == 0
)
"""The palm's markers of the ``cluster`` marker set besides ``WRIST``: the ``shaft`` set's
markers rigid with the palm, one on the dorsal shaft of each finger metacarpal."""
