"""The xacro template and render_urdf: validity, determinism, names, inertias, limits."""

from __future__ import annotations

import contextlib
import io
import json
import math
import re
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from handmodel.errors import ModelError
from handmodel.hand import anthropometry as anth
from handmodel.hand.parameters import HandParameters
from handmodel.hand.template import PLACEHOLDERS, parameters_from_urdf, render_urdf, template_path
from handmodel.names import DIGITS, FINGERS, JOINT_NAMES, REQUIRED_MARKERS

MEAN_HL, SD_HL = anth.POPULATION_HAND_LENGTH_M
Z95 = 1.6448536269514722
HL_5, HL_95 = MEAN_HL - Z95 * SD_HL, MEAN_HL + Z95 * SD_HL  # 0.1725 m, 0.1995 m

CHECK_URDF = Path(sys.executable).parent / "check_urdf"


def _hand(hl: float, side: str) -> HandParameters:
    return HandParameters.from_buchholz(hl, anth.HAND_BREADTH_RATIO * hl, side=side)


def _check_urdf(path: Path) -> subprocess.CompletedProcess:
    assert CHECK_URDF.exists(), f"check_urdf not found next to {sys.executable}"
    return subprocess.run([str(CHECK_URDF), str(path)], capture_output=True, text=True, timeout=60)


def test_percentiles_are_the_ones_intended():
    assert HL_5 == pytest.approx(0.1725, abs=1e-4)
    assert HL_95 == pytest.approx(0.1995, abs=1e-4)


@pytest.mark.parametrize("side", ["right", "left"])
@pytest.mark.parametrize("hl", [HL_5, 0.19, HL_95], ids=["p5", "p50", "p95"])
def test_check_urdf_accepts_rendered(tmp_path, side, hl):
    path = tmp_path / f"{side}.urdf"
    path.write_text(render_urdf(_hand(hl, side)), encoding="utf-8")
    res = _check_urdf(path)
    assert res.returncode == 0, res.stdout + res.stderr
    assert "Successfully Parsed XML" in res.stdout
    assert "root Link: forearm" in res.stdout
    for d in DIGITS:
        assert f"{d}_tip" in res.stdout


def test_check_urdf_can_fail(tmp_path, right_params):
    """The check above is meaningful: check_urdf rejects a broken hand."""
    text = render_urdf(right_params)
    broken = re.sub(r"<limit [^>]*/>", "", text, count=1)
    assert broken != text
    path = tmp_path / "broken.urdf"
    path.write_text(broken, encoding="utf-8")
    assert _check_urdf(path).returncode != 0


def test_rendering_is_deterministic(right_params):
    a = render_urdf(right_params)
    b = render_urdf(HandParameters.from_buchholz(0.19, 0.085))
    assert a == b
    assert a.encode("utf-8") == render_urdf(right_params).encode("utf-8")
    assert str(template_path()) not in a  # no machine-specific paths
    assert render_urdf(right_params.mirrored()) != a


def _numeric_tokens(root: ET.Element):
    for el in root.iter():
        for name, value in el.attrib.items():
            for tok in value.split():
                try:
                    float(tok)
                except ValueError:
                    continue
                yield el.tag, name, tok


def test_numbers_have_fixed_precision():
    # awkward numbers: sums that print as 0.30000000000000004 with repr
    p = HandParameters.from_buchholz(0.1 + 0.2 - 0.1 + 1e-17 + 0.0 * 3, 0.0851).with_digit(
        "index", lengths_m=(0.1 + 0.2 - 0.25, 0.1 / 3, 0.3 - 0.28)
    )
    text = render_urdf(p)
    root = ET.fromstring(text)
    n = 0
    for tag, name, tok in _numeric_tokens(root):
        n += 1
        mantissa = re.sub(r"e[-+]?\d+$", "", tok.lower()).lstrip("-").replace(".", "").lstrip("0")
        assert len(mantissa) <= 10, f"<{tag} {name}> prints {tok} with >10 significant digits"
    assert n > 300
    # outside the comments (the embedded JSON keeps full precision on purpose)
    body = re.sub(r"<!--.*?-->", "", text, flags=re.S)
    assert not re.search(r"\d\.\d*0000000\d", body)
    assert not re.search(r"\d\.\d*9999999\d", body)
    # the joint origin still carries the value to 10 digits
    pip = root.find("joint[@name='index_pip_flex']/origin")
    assert float(pip.get("xyz").split()[0]) == pytest.approx(0.1 + 0.2 - 0.25, rel=1e-9)


def test_subject_is_escaped(right_params):
    subject = "Sub <&\"--> 'x' -- end-"
    p = right_params.replace(subject=subject)
    text = render_urdf(p)
    root = ET.fromstring(text)  # expat rejects "--" inside comments and raw < &
    assert re.fullmatch(r"[A-Za-z0-9_]+", root.get("name"))
    for comment in re.findall(r"<!--(.*?)-->", text, re.S):
        assert "--" not in comment
    assert parameters_from_urdf(text).subject == subject
    assert parameters_from_urdf(text) == p


def test_the_urdf_opens_with_its_subject_and_parameters(left_params):
    """Protects the head of a written URDF: the robot named ``handmodel_`` and the subject
    (other characters than letters, digits and _ as _), then a comment naming the subject,
    side, units and frames, then the embedded parameters, before any element."""
    p = left_params.replace(subject="S01 left-hand")
    lines = render_urdf(p).splitlines()
    assert lines[0] == '<?xml version="1.0" ?>'
    assert lines[1] == '<robot name="handmodel_S01_left_hand">'
    assert lines[2] == ("  <!-- handmodel hand of subject S01 left-hand (left); units m, rad, kg; "
                        f"frames: docs/method.md (REP-103); {PLACEHOLDERS} -->")  # fmt: skip
    limits = set(re.findall(r'effort="([^"]*)"[^>]*velocity="([^"]*)"', "\n".join(lines)))
    assert limits == {("10", "10")} and "effort (10 N m)" in lines[2]  # the header says them
    head, payload = lines[3][:29], lines[3][29:]
    assert head == "  <!-- handmodel-parameters: " and payload.endswith(" -->")
    assert json.loads(payload[: -len(" -->")]) == json.loads(json.dumps(p.to_dict()))
    assert lines[4].startswith("  <") and not lines[4].startswith("  <!--")  # an element


def test_parameters_round_trip_through_urdf(tmp_path, left_params):
    text = render_urdf(left_params)
    assert parameters_from_urdf(text) == left_params
    path = tmp_path / "left.urdf"
    path.write_text(text, encoding="utf-8")
    assert parameters_from_urdf(path) == left_params
    with pytest.raises(ModelError):
        parameters_from_urdf("<robot name='x'/>")


def _joints(root: ET.Element) -> dict[str, ET.Element]:
    return {j.get("name"): j for j in root.findall("joint")}


@pytest.mark.parametrize("side", ["right", "left"])
def test_joint_and_link_names(side):
    root = ET.fromstring(render_urdf(_hand(0.19, side)))
    joints = _joints(root)
    revolute = [n for n, j in joints.items() if j.get("type") == "revolute"]
    assert len(revolute) == 25
    assert sorted(revolute) == sorted(JOINT_NAMES)
    others = {n: j.get("type") for n, j in joints.items() if j.get("type") != "revolute"}
    markers = {f"marker_{m}_joint": "fixed" for m in REQUIRED_MARKERS}
    assert others == {**{f"{d}_tip_joint": "fixed" for d in DIGITS}, **markers}
    links = {link.get("name") for link in root.findall("link")}
    assert {"forearm", "palm", *(f"{d}_tip" for d in DIGITS)} <= links
    children = {j.find("child").get("link") for j in joints.values()}
    assert links - children == {"forearm"}  # the single root
    assert joints["wrist_flex"].find("parent").get("link") == "forearm"
    assert joints["wrist_rot"].find("child").get("link") == "palm"
    for d in DIGITS:
        assert joints[f"{d}_tip_joint"].find("child").get("link") == f"{d}_tip"
    assert joints["thumb_cmc_flex"].find("parent").get("link") == "palm"
    for f in FINGERS:
        assert joints[f"{f}_mcp_abd"].find("parent").get("link") == "palm"


def _inertia(link: ET.Element) -> tuple[float, np.ndarray]:
    inertial = link.find("inertial")
    assert inertial is not None, f"link {link.get('name')} has no inertial"
    mass = float(inertial.find("mass").get("value"))
    i = {k: float(v) for k, v in inertial.find("inertia").attrib.items()}
    tensor = np.array(
        [
            [i["ixx"], i["ixy"], i["ixz"]],
            [i["ixy"], i["iyy"], i["iyz"]],
            [i["ixz"], i["iyz"], i["izz"]],
        ]
    )
    return mass, tensor


@pytest.mark.parametrize("side", ["right", "left"])
@pytest.mark.parametrize("hl", [HL_5, HL_95], ids=["p5", "p95"])
def test_inertias_are_physical(side, hl):
    root = ET.fromstring(render_urdf(_hand(hl, side)))
    links = {link.get("name"): link for link in root.findall("link")}
    moving = {j.find("child").get("link") for j in root.findall("joint")}
    assert len(moving) == 30 + len(REQUIRED_MARKERS)  # links, tips and marker frames
    for name in sorted(moving | {"forearm"}):
        mass, tensor = _inertia(links[name])
        assert mass > 0, name
        principal = np.linalg.eigvalsh(tensor)
        assert principal.min() > 0, name
        a, b, c = principal
        tol = 1e-12 * principal.max()
        assert a + b >= c - tol and a + c >= b - tol and b + c >= a - tol, name
    # the segments carry real mass: a finger segment weighs grams, not micrograms
    mass, _ = _inertia(links["index_proximal"])
    r = anth.SEGMENT_RADIUS_RATIO["index"][0] * anth.HAND_BREADTH_RATIO * hl
    length = 0.245 * hl
    assert mass == pytest.approx(anth.TISSUE_DENSITY_KG_M3 * math.pi * r * r * length, rel=1e-8)


@pytest.mark.parametrize("side", ["right", "left"])
def test_every_joint_has_a_limit_with_effort_and_velocity(side):
    """The published values of the limits are pinned in tests/test_published.py."""
    root = ET.fromstring(render_urdf(_hand(0.19, side)))
    for name, joint in _joints(root).items():
        if joint.get("type") != "revolute":
            continue
        limit = joint.find("limit")
        assert float(limit.get("lower")) <= 0 <= float(limit.get("upper")), name
        assert float(limit.get("effort")) > 0 and float(limit.get("velocity")) > 0


def _process_default():
    import xacro

    sink = io.StringIO()
    with contextlib.redirect_stdout(sink), contextlib.redirect_stderr(sink):
        return xacro.process_file(str(template_path()))


def test_template_renders_with_its_defaults(tmp_path):
    doc = _process_default()
    text = doc.toprettyxml(indent="  ")
    root = ET.fromstring(text)
    joints = _joints(root)
    assert sum(j.get("type") == "revolute" for j in joints.values()) == 25
    path = tmp_path / "default.urdf"
    path.write_text(text, encoding="utf-8")
    res = _check_urdf(path)
    assert res.returncode == 0, res.stdout + res.stderr
    # the defaults are a right Buchholz hand of length 186 mm (breadth 84.6 mm)
    ref = _joints(ET.fromstring(render_urdf(HandParameters.from_buchholz(0.186, 0.0846))))
    assert set(ref) == set(joints)
    for name, j in joints.items():
        for tag, attrs in (("origin", ("xyz", "rpy")), ("axis", ("xyz",)),
                           ("limit", ("lower", "upper"))):  # fmt: skip
            el, el_ref = j.find(tag), ref[name].find(tag)
            if el_ref is None:
                assert el is None, (name, tag)
                continue
            for a in attrs:
                got = [float(v) for v in el.get(a).split()]
                want = [float(v) for v in el_ref.get(a).split()]
                assert got == pytest.approx(want, abs=1e-9), (name, tag, a)


def test_template_is_inside_the_package():
    path = template_path()
    assert path.name == "hand.urdf.xacro" and path.is_file()
    for macro in ("common.xacro", "finger.xacro", "thumb.xacro", "wrist.xacro"):
        assert (path.parent / macro).is_file()


# ------------------------------------------------------------- a URDF checked against itself
@pytest.fixture(scope="module")
def rendered() -> tuple[HandParameters, str]:
    p = HandParameters.from_buchholz(0.19, 0.085)
    return p, render_urdf(p)


def _joint_block(text: str, name: str) -> str:
    return re.search(rf'<joint name="{name}".*?</joint>', text, re.S).group(0)


def _nums(values: str, scale: float = 1.0) -> str:
    """Numbers of an attribute as the error message prints them (3 decimals, in its unit)."""
    return ", ".join(f"{float(v) * scale:.3f}" for v in values.split())


def _load(tmp_path: Path, text: str) -> tuple[Path, str]:
    from handmodel.hand.template import load_model_urdf

    path = tmp_path / "S01.urdf"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(ModelError) as info:
        load_model_urdf(path)
    return path, str(info.value)


def test_a_urdf_that_is_not_well_formed_names_the_file_and_the_line(tmp_path, rendered):
    """Protects the parse error of ``load_model_urdf`` / ``check_urdf``: the file and the
    line of the damage (the line the junk was put on), or the root element of a non-URDF."""
    from handmodel.hand.template import check_urdf

    params, text = rendered
    lines = text.splitlines()
    lines.insert(6, "<joint <")  # line 7
    path, message = _load(tmp_path, "\n".join(lines))
    assert message == f"{path}: is not a well-formed URDF (line 7)"
    with pytest.raises(ModelError) as info:
        check_urdf("\n".join(lines), params, "upload.urdf")
    assert str(info.value) == "upload.urdf: is not a well-formed URDF (line 7)"
    path, message = _load(tmp_path, "<?xml version='1.0'?>\n<sdf version='1.6'/>\n")
    assert message == f"{path}: is not a URDF (its root element is <sdf>)"


def test_a_joint_on_other_links_is_named_with_both_links(tmp_path, rendered):
    """Protects the structure check (parent and child links of every joint)."""
    _, text = rendered
    block = _joint_block(text, "index_pip_flex")
    parent = ET.fromstring(block).find("parent").get("link")
    child = ET.fromstring(block).find("child").get("link")
    assert (parent, child) == ("index_proximal", "index_middle")
    moved = block.replace(f'<parent link="{parent}"/>', '<parent link="palm"/>')
    path, message = _load(tmp_path, text.replace(block, moved))
    assert message == (f"{path}: joint index_pip_flex: its parent is 'palm', the embedded "
                       "parameters say 'index_proximal'")  # fmt: skip
    moved = block.replace(f'<child link="{child}"/>', '<child link="index_distal"/>')
    path, message = _load(tmp_path, text.replace(block, moved))
    assert message == (f"{path}: joint index_pip_flex: its child is 'index_distal', the "
                       "embedded parameters say 'index_middle'")  # fmt: skip
    retyped = block.replace('type="revolute"', 'type="fixed"')
    path, message = _load(tmp_path, text.replace(block, retyped))
    assert message == (f"{path}: joint index_pip_flex: its type is 'fixed', the embedded "
                       "parameters say 'revolute'")  # fmt: skip


@pytest.mark.parametrize(
    ("joint", "tag", "attr", "value", "key", "scale", "unit"),
    [
        ("index_pip_flex", "origin", "xyz", "0.09655 0 0", "xyz", 1e3, " mm"),
        ("ring_mcp_abd", "origin", "rpy", "0 0.2 0", "rpy", 1.0, " rad"),
        ("middle_mcp_flex", "axis", "xyz", "1 0 0", "axis", 1.0, ""),
        ("thumb_ip_flex", "limit", "upper", "3.0", "upper", 1.0, " rad"),
        ("little_dip_flex", "limit", "lower", "-0.5", "lower", 1.0, " rad"),
        ("ring_pip_flex", "origin", "xyz", "0.03 0 0 7", "xyz", 1e3, " mm"),  # 4 numbers
    ],
)
def test_a_joint_that_disagrees_with_the_parameters_is_named_with_both_values(
    tmp_path, rendered, joint, tag, attr, value, key, scale, unit
):
    """Protects the geometry check: the file, the joint, the attribute, the file's value (its
    first three numbers) and the value the embedded parameters give, in the attribute's unit
    (mm, rad, none)."""
    _, text = rendered
    block = _joint_block(text, joint)
    el = ET.fromstring(block).find(tag)
    old = el.get(attr)
    edited = re.sub(rf'(<{tag}\b[^>]*\b{attr}=")[^"]*"', rf'\g<1>{value}"', block, count=1)
    assert edited != block
    path, message = _load(tmp_path, text.replace(block, edited))
    assert message == (
        f"{path}: joint {joint} disagrees with the URDF's embedded parameters "
        f"({key} {_nums(' '.join(value.split()[:3]), scale)}{unit}, the parameters give "
        f"{_nums(old, scale)}{unit})"
    )


def test_missing_joints_are_named_the_first_five_then_dots(tmp_path, rendered):
    """Protects the list of missing joints: all of them up to five, else five and " ..."."""
    _, text = rendered
    names = [j.get("name") for j in ET.fromstring(text).iter("joint")]  # document order
    cut = text.replace(_joint_block(text, "ring_dip_flex"), "")
    path, message = _load(tmp_path, cut)
    assert message == f"{path}: misses joint(s) ring_dip_flex of the hand"
    gone = [n for n in names if "little" in n.lower()]  # 5 joints and 4 marker frames
    assert len(gone) == 9
    for n in gone:
        text = text.replace(_joint_block(text, n), "")
    path, message = _load(tmp_path, text)
    assert message == f"{path}: misses joint(s) {', '.join(gone[:5])} ... of the hand"


def test_corrupt_embedded_parameters_name_the_file(tmp_path, rendered):
    """Protects the embedded parameters' errors of ``load_model_urdf``: the file named."""
    from handmodel.hand.template import PARAMETERS_COMMENT

    _, text = rendered
    path, message = _load(tmp_path, text.replace('"side":"right"', '"side":"up"', 1))
    assert message == (f"{path}: its embedded parameters are invalid (side: must be 'right' "
                       "or 'left', got 'up')")  # fmt: skip
    path, message = _load(tmp_path, text.replace(PARAMETERS_COMMENT, "a comment:", 1))
    assert message == (f"{path}: carries no handmodel parameters (was it written by "
                       "handmodel?)")  # fmt: skip


def test_the_palm_and_forearm_scale_with_the_hand_breadth():
    """Protects the template's ``hand_breadth`` argument (a sampled survivor of ``make
    mutation`` renamed it, so the template fell back to its default breadth): two hands that
    differ only in breadth (0.080 and 0.096 m) have palm boxes and forearm cylinders whose
    thickness and radius are in the ratio of the breadths, 1.2."""
    import dataclasses

    narrow = HandParameters.from_buchholz(0.19, 0.080)
    wide = dataclasses.replace(narrow, hand_breadth_m=0.096)

    def sizes(params):
        root = ET.fromstring(render_urdf(params))
        links = {link.get("name"): link for link in root.findall("link")}
        box = [float(v) for v in links["palm"].find("visual/geometry/box").get("size").split()]
        radius = float(links["forearm"].find("visual/geometry/cylinder").get("radius"))
        return box, radius

    (box_n, r_n), (box_w, r_w) = sizes(narrow), sizes(wide)
    assert box_w[2] / box_n[2] == pytest.approx(1.2, rel=1e-8)
    assert r_w / r_n == pytest.approx(1.2, rel=1e-8)
    assert box_w[0] == pytest.approx(box_n[0], rel=1e-9)  # the length is the MCPs'
