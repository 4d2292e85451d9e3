"""Published numbers, typed in from their sources, against the code's tables and the URDF.

Every literal below is copied from a publication (as reproduced in the project's
``shared/reference/anthropometry.md`` and ``shared/paper/hand-fk-model-paper.txt``), never
read from :mod:`handmodel.hand.anthropometry`: a changed coefficient or limit in the package fails
here even when the package stays consistent with itself.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET

import pytest

from handmodel.evaluation import report
from handmodel.hand import anthropometry as anth
from handmodel.hand.model import HandModel
from handmodel.hand.parameters import HandParameters
from handmodel.hand.template import render_urdf, template_path
from handmodel.names import JOINT_NAMES
from handmodel.simulate.synth import GraspSpec

DIGITS = ("thumb", "index", "middle", "ring", "little")

# Buchholz, Armstrong & Goldstein (1992), Ergonomics 35(3):261-273, Table 4 (segment length /
# hand length; AnyBody HandSeg.any SegmentLengthTable): wrist->MCP (thumb: wrist->CMC), then
# the three segments to the tip (thumb: metacarpal, proximal, distal).
BUCHHOLZ_TABLE4 = {
    "thumb": (0.118, 0.251, 0.196, 0.158),
    "index": (0.463, 0.245, 0.143, 0.097),
    "middle": (0.446, 0.266, 0.170, 0.108),
    "ring": (0.421, 0.244, 0.165, 0.107),
    "little": (0.414, 0.204, 0.117, 0.093),
}
# Buchholz et al. (1992), Table 5 (JointPositionRelTableXZ): joint centre from the wrist
# centre, (axial x HL along the 3rd metacarpal, radio-ulnar x HB, radial positive).
BUCHHOLZ_TABLE5 = {
    "thumb": (0.073, 0.196),
    "index": (0.447, 0.251),
    "middle": (0.446, 0.0),
    "ring": (0.409, -0.206),
    "little": (0.368, -0.402),
}

# Joint limits in degrees (lower, upper), with the publication each pair comes from:
# SANTOS = Pena-Pitarch, Yang & Abdel-Malek (2005), ranges of the OpenRAVE header;
# Eaton = Eaton Hand clinical normal ranges. Positive: flexion, radial deviation, abduction of
# the index/middle toward the thumb, adduction of the ring/little toward the middle finger
# (the radial direction), thumb CMC abduction away from the palm.
_SOURCED_LIMITS_DEG = {
    "wrist_flex": (-70, 75, "Eaton: extension 70, flexion 75"),
    "wrist_dev": (-35, 20, "Eaton: ulnar 35, radial 20"),
    "thumb_cmc_flex": (-25, 35, "SANTOS: extension 25, flexion 35"),
    "thumb_cmc_abd": (0, 60, "SANTOS: adduction 0, abduction 60"),
    "thumb_mcp_flex": (-10, 55, "SANTOS and Eaton: extension 10, flexion 55"),
    "thumb_mcp_abd": (0, 60, "SANTOS: adduction 0, abduction 60"),
    "thumb_ip_flex": (-15, 80, "SANTOS and Eaton: extension 15, flexion 80"),
    "index_mcp_abd": (-13, 42, "SANTOS: adduction 13 (ulnar), abduction 42 (radial)"),
    "middle_mcp_abd": (-8, 35, "SANTOS: adduction 8, abduction 35"),
    "ring_mcp_abd": (-20, 14, "SANTOS: abduction 20 (ulnar), adduction 14 (radial)"),
    "little_mcp_abd": (-19, 33, "SANTOS: abduction 19 (ulnar), adduction 33 (radial)"),
    **{f"{f}_mcp_flex": (-45, 90, "Eaton: MCP flexion 90, hyperextension 45") for f in DIGITS[1:]},
    **{f"{f}_pip_flex": (0, 100, "SANTOS and Eaton: PIP 0-100") for f in DIGITS[1:]},
    **{f"{f}_dip_flex": (-30, 90, "SANTOS: extension 10 to 30, flexion 90") for f in DIGITS[1:]},
}
# No range in the sources: forearm rotation and the thumb's CMC axial rotation (see
# anthropometry.py: "wide enough for opposition"). They are not pinned here.
UNSOURCED = {"wrist_rot", "thumb_cmc_rot"}


# The one limit the package widens beyond its source, by how much (degrees), and why: the
# thumb CMC's zero is the fitted rest orientation, not SANTOS's reference posture
# (anthropometry.THUMB_CMC_ADDUCTION_MARGIN_RAD). Typed here, not read from the package.
_WIDENED_DEG = {"thumb_cmc_abd": (-10, 0)}


def _limit_params():
    return [
        pytest.param(name, lo, hi, source, id=name)
        for name, (lo, hi, source) in _SOURCED_LIMITS_DEG.items()
    ]


# The paper (Yang et al.), Table 2: fingertip position error, mean (SD) mm, and the grand means
# quoted in its abstract and results.
PAPER_TABLE2 = {
    "proposed": {"index": (2.2, 2.5), "middle": (3.6, 3.2), "ring": (3.1, 2.8),
                 "little": (1.8, 1.5), "grand": 2.7},
    "santos": {"index": (5.4, 3.2), "middle": (6.3, 3.7), "ring": (5.7, 1.5),
               "little": (5.9, 1.3), "grand": 5.8},
}  # fmt: skip


# ---------------------------------------------------------------------- Buchholz 1992
def test_buchholz_segment_table_is_table_4():
    """Protects every Buchholz Table 4 coefficient the package scales hands with."""
    assert anth.BUCHHOLZ_SEGMENT_COEFFS == BUCHHOLZ_TABLE4


def test_buchholz_joint_table_is_table_5():
    """Protects every Buchholz Table 5 joint-position coefficient."""
    assert anth.BUCHHOLZ_JOINT_COEFFS == BUCHHOLZ_TABLE5


@pytest.mark.parametrize("side", ["right", "left"])
@pytest.mark.parametrize(("hl", "hb"), [(0.19, 0.085), (0.1725, 0.0785), (0.2013, 0.0917)])
def test_from_buchholz_scales_the_published_coefficients(hl, hb, side):
    """Protects the SANTOS baseline hand: Table 4 x HL for the segments, Table 5 for the bases."""
    p = HandParameters.from_buchholz(hl, hb, side=side)
    s = 1 if side == "right" else -1
    for d in DIGITS:
        seg = BUCHHOLZ_TABLE4[d]
        ax, ry = BUCHHOLZ_TABLE5[d]
        dp = p.digit(d)
        assert dp.lengths_m == pytest.approx([seg[1] * hl, seg[2] * hl, seg[3] * hl], abs=1e-15)
        assert dp.base_in_palm_m == pytest.approx([ax * hl, s * ry * hb, 0.0], abs=1e-15)
    assert p.hand_length_m == hl and p.hand_breadth_m == hb


@pytest.mark.parametrize("side", ["right", "left"])
def test_rendered_urdf_has_the_buchholz_links(side):
    """Protects the URDF's kinematics: joint origins at q = 0 (Pinocchio) are Buchholz's."""
    hl, hb = 0.188, 0.0861
    model = HandModel.from_parameters(HandParameters.from_buchholz(hl, hb, side=side))
    origins = model.joint_origins_in_palm()
    s = 1 if side == "right" else -1
    chain = {
        "thumb": ("thumb_cmc_flex", "thumb_mcp_flex", "thumb_ip_flex", "thumb_tip"),
        **{f: (f"{f}_mcp_flex", f"{f}_pip_flex", f"{f}_dip_flex", f"{f}_tip") for f in DIGITS[1:]},
    }
    for d, names in chain.items():
        ax, ry = BUCHHOLZ_TABLE5[d]
        assert list(origins[names[0]]) == pytest.approx([ax * hl, s * ry * hb, 0.0], abs=1e-12)
        for k in range(3):
            gap = math.dist(origins[names[k]], origins[names[k + 1]])
            assert gap == pytest.approx(BUCHHOLZ_TABLE4[d][k + 1] * hl, abs=1e-12), (d, k)


def _xacro_defaults() -> dict[str, str]:
    root = ET.parse(template_path()).getroot()
    ns = "{http://www.ros.org/wiki/xacro}"
    return {el.get("name"): el.get("default") for el in root.iter(f"{ns}arg")}


def test_template_defaults_are_a_186_mm_buchholz_hand():
    """Protects the numbers the xacro template repeats: its defaults are HL 186 mm, HB 84.6 mm."""
    args = _xacro_defaults()
    hl, hb = 0.186, float(args["hand_breadth"])
    assert hb == pytest.approx(0.0846, abs=1e-12)
    for d in DIGITS:
        ax, ry = BUCHHOLZ_TABLE5[d]
        base = [float(v) for v in args[f"{d}_base"].split()]
        assert base == pytest.approx([ax * hl, ry * hb, 0.0], abs=1e-9), d
        lengths = [float(v) for v in args[f"{d}_lengths"].split()]
        assert lengths == pytest.approx([c * hl for c in BUCHHOLZ_TABLE4[d][1:]], abs=1e-9), d


# ---------------------------------------------------------------------- joint limits
def test_every_joint_is_pinned_or_declared_unsourced():
    """Protects the completeness of the limit table below (25 joints)."""
    assert set(_SOURCED_LIMITS_DEG) | UNSOURCED == set(JOINT_NAMES)
    assert len(JOINT_NAMES) == 25


@pytest.fixture(scope="module")
def rendered() -> dict:
    """Per side: the URDF's <limit> of every joint and the Pinocchio model's bounds."""
    out = {}
    for side in ("right", "left"):
        params = HandParameters.from_buchholz(0.19, 0.085, side=side)
        joints = ET.fromstring(render_urdf(params)).findall("joint")
        limits = {
            j.get("name"): (
                float(j.find("limit").get("lower")),
                float(j.find("limit").get("upper")),
            )
            for j in joints
            if j.find("limit") is not None
        }
        model = HandModel.from_parameters(params)
        bounds = {n: (model.lower[model.q_index(n)], model.upper[model.q_index(n)]) for n in limits}
        out[side] = (limits, bounds)
    return out


@pytest.mark.parametrize(("name", "lo", "hi", "source"), _limit_params())
def test_joint_limits_are_the_published_ones(rendered, name, lo, hi, source):
    """Protects each published range of motion: the package's table, the URDF of both sides
    and the Pinocchio model all carry it (``source`` names the publication), widened only
    where ``_WIDENED_DEG`` says."""
    dlo, dhi = _WIDENED_DEG.get(name, (0, 0))
    want = (math.radians(lo + dlo), math.radians(hi + dhi))
    assert anth.JOINT_LIMITS_RAD[name] == pytest.approx(want, abs=1e-12), source
    for side, (limits, bounds) in rendered.items():
        assert limits[name] == pytest.approx(want, abs=1e-9), (side, source)
        assert bounds[name] == pytest.approx(want, abs=1e-9), (side, source)
    default = _xacro_defaults()["joint_limits"].split()
    k = default.index(name)
    assert (float(default[k + 1]), float(default[k + 2])) == pytest.approx(want, abs=1e-9)


# ---------------------------------------------------------------------- the paper
def test_paper_table2_is_transcribed():
    """Protects the paper's Table 2 rows shown beside ours in every report."""
    ours = report.PAPER_TABLE2
    assert len(ours) == 2
    proposed = next(v for k, v in ours.items() if "proposed" in k.lower())
    santos = next(v for k, v in ours.items() if "santos" in k.lower())
    for got, want in ((proposed, PAPER_TABLE2["proposed"]), (santos, PAPER_TABLE2["santos"])):
        assert got == want


def test_paper_grand_means_are_the_means_of_its_digits():
    """Protects the transcription itself: the paper's grand means (2.7, 5.8 mm) are the means
    of its four digit means, rounded to its one decimal."""
    for row in PAPER_TABLE2.values():
        mean = sum(row[d][0] for d in ("index", "middle", "ring", "little")) / 4
        assert round(mean, 1) == row["grand"]


def test_population_and_protocol_of_the_paper():
    """Protects the simulated cohort's published inputs: Size Korea (2004) hand length
    186 (SD 8.2) mm, 5 mm markers, 60 Hz capture, a 50 mm ball."""
    assert anth.POPULATION_HAND_LENGTH_M == (0.186, 0.0082)
    assert anth.MARKER_DIAMETER_M == 0.005
    spec = GraspSpec()
    assert spec.rate_hz == 60.0 and spec.ball_diameter_m == 0.05
