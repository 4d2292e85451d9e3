"""HandParameters: validation, JSON, the Buchholz regression, mirroring, loading files."""

from __future__ import annotations

import json
import math

import pytest

from handmodel.errors import HandModelError, OutputExistsError, ParameterError
from handmodel.hand import anthropometry as anth
from handmodel.hand.digit import DigitParameters
from handmodel.hand.parameters import HandParameters
from handmodel.names import DIGITS


def _raises_on(field: str, fn, *args, **kwargs) -> ParameterError:
    with pytest.raises(ParameterError) as info:
        fn(*args, **kwargs)
    assert info.value.field == field
    assert str(info.value).startswith(field + ":")
    return info.value


# ---------------------------------------------------------------------- validation
def test_negative_length_names_the_field(right_params):
    _raises_on("index.lengths_m", right_params.with_digit, "index", lengths_m=(-0.01, 0.03, 0.02))


def test_nan_names_the_field(right_params):
    err = _raises_on(
        "ring.lengths_m", right_params.with_digit, "ring", lengths_m=(0.04, math.nan, 0.02)
    )
    assert "finite" in str(err)
    _raises_on("hand_length_m", right_params.replace, hand_length_m=math.nan)
    _raises_on("middle.base_in_palm_m", right_params.with_digit, "middle",
               base_in_palm_m=(0.08, math.inf, 0.0))  # fmt: skip


def test_millimetres_instead_of_metres_are_rejected(right_params):
    mm = tuple(1000 * v for v in right_params.index.lengths_m)
    err = _raises_on("index.lengths_m", right_params.with_digit, "index", lengths_m=mm)
    assert "metres" in str(err)
    _raises_on("hand_length_m", HandParameters.from_buchholz, 190.0, 85.0)
    _raises_on("hand_breadth_m", HandParameters.from_buchholz, 0.19, 85.0)
    _raises_on("wrist_depth_m", right_params.replace, wrist_depth_m=16.0)


def test_wrong_side_is_rejected(right_params):
    _raises_on("side", right_params.replace, side="Right")
    _raises_on("side", HandParameters.from_buchholz, 0.19, 0.085, side="both")


def test_index_must_be_radial_of_little(right_params, left_params):
    # right-hand coordinates labelled as a left hand: the index would be ulnar
    err = _raises_on("index.base_in_palm_m", right_params.replace, side="left")
    assert "left" in str(err)
    _raises_on("index.base_in_palm_m", left_params.replace, side="right")
    x, _, z = right_params.index.base_in_palm_m
    _raises_on(
        "index.base_in_palm_m", right_params.with_digit, "index", base_in_palm_m=(x, -0.05, z)
    )


def test_other_digit_fields_validated(right_params):
    _raises_on("thumb.marker_depths_m", right_params.with_digit, "thumb",
               marker_depths_m=(0.01, -0.001, 0.008))  # fmt: skip
    _raises_on("little.lengths_m", right_params.with_digit, "little", lengths_m=(0.03, 0.02))
    _raises_on("index.rest_rpy_rad", right_params.with_digit, "index", rest_rpy_rad=(0, 0, 4.0))
    _raises_on("middle.base_in_palm_m", right_params.with_digit, "middle",
               base_in_palm_m=(-0.08, 0.0, 0.0))  # fmt: skip
    _raises_on("subject", right_params.replace, subject="  ")


def test_valid_parameters_accepted(right_params):
    p = right_params.with_digit("index", lengths_m=(0.05, 0.03, 0.02))
    assert p.index.lengths_m == (0.05, 0.03, 0.02)
    assert p.index.name == "index"


def test_a_digit_takes_the_name_of_its_place(right_params):
    """Protects the naming of digits: a DigitParameters built without a name takes the name
    of the field it is given as, so that its later errors name that digit."""
    ring = right_params.ring
    unnamed = DigitParameters(ring.base_in_palm_m, ring.lengths_m, ring.marker_depths_m)
    assert unnamed.name == "digit"
    p = right_params.replace(ring=unnamed)
    assert p.ring.name == "ring" and p.ring == ring
    err = _raises_on("ring.lengths_m", p.with_digit, "ring", lengths_m=(0.03, -0.02, 0.02))
    assert str(err) == ("ring.lengths_m: -20.00 mm is outside the plausible range 5-90 mm "
                        "(values are in metres)")  # fmt: skip


# ---------------------------------------------------------------------- JSON
def test_the_intervals_of_the_links_survive_json(right_params):
    """Protects the optional 95 % intervals of the four links in the JSON (they take no part
    in ==, so the round trip above does not see them)."""
    ci = ((0.090, 0.094), (0.044, 0.047), (0.025, 0.028), (0.018, 0.021))
    p = right_params.with_digit("index", links_ci95_m=ci)
    data = json.loads(p.to_json())
    assert data["digits"]["index"]["links_ci95_m"] == [list(pair) for pair in ci]
    assert "links_ci95_m" not in data["digits"]["ring"]
    q = HandParameters.from_json(p.to_json())
    assert q.index.links_ci95_m == ci and q.ring.links_ci95_m is None


def _awkward(params: HandParameters) -> HandParameters:
    """A hand with numbers that do not print short (0.1 + 0.2 style)."""
    return params.with_digit("index", lengths_m=(0.1 / 3 + 0.01, 0.1 + 0.2 - 0.27, 1 / 47)).replace(
        subject='S<&"--01 ü', hand_length_m=0.1 + 0.2 - 0.1 + 0.0000001
    )


@pytest.mark.parametrize("side", ["right", "left"])
def test_json_round_trip_is_exact(side):
    p = _awkward(HandParameters.from_buchholz(0.1873, 0.0851, side=side))
    text = p.to_json()
    q = HandParameters.from_json(text)
    assert q == p
    for d in DIGITS:  # == on the dataclass already compares floats exactly; be explicit
        for f in ("base_in_palm_m", "lengths_m", "marker_depths_m", "rest_rpy_rad"):
            assert getattr(q.digit(d), f) == getattr(p.digit(d), f)
    assert q.subject == p.subject and q.side == side and q.source == p.source
    assert q.to_json() == text  # stable: a second trip gives the same bytes


def test_json_key_order_is_stable(right_params):
    data = json.loads(right_params.to_json())
    assert list(data) == [
        "format", "version", "units", "frame", "subject", "side", "source",
        "hand_length_m", "hand_breadth_m", "wrist_depth_m", "digits",
    ]  # fmt: skip
    assert list(data["digits"]) == list(DIGITS)
    for d in DIGITS:
        assert list(data["digits"][d]) == [
            "base_in_palm_m", "lengths_m", "marker_depths_m", "rest_rpy_rad", "tip_height_m",
        ]  # fmt: skip
    # the same parameters built twice give identical text
    again = HandParameters.from_buchholz(0.19, 0.085).to_json()
    assert again == right_params.to_json()


def test_units_stated_in_file(right_params, tmp_path):
    path = right_params.save(tmp_path / "p.json")
    data = json.loads(path.read_text(encoding="utf-8"))
    assert data["units"] == {"length": "m", "angle": "rad"}
    assert "palm frame" in data["frame"] and "REP-103" in data["frame"]
    assert data["hand_length_m"] == 0.19
    assert HandParameters.load(path) == right_params
    with pytest.raises(OutputExistsError):
        right_params.save(path)
    right_params.save(path, force=True)


def test_other_units_rejected(right_params):
    data = right_params.to_dict()
    data["units"] = {"length": "mm", "angle": "rad"}
    _raises_on("units", HandParameters.from_dict, data)


def test_missing_key_names_it(right_params):
    data = right_params.to_dict()
    del data["digits"]["ring"]["lengths_m"]
    _raises_on("lengths_m", HandParameters.from_dict, data)


@pytest.mark.parametrize("mutate", ["digits_list", "digit_null", "units_string"])
def test_wrong_structure_is_a_parameter_error(right_params, mutate):
    data = right_params.to_dict()
    if mutate == "digits_list":
        data["digits"] = []
    elif mutate == "digit_null":
        data["digits"]["index"] = None
    else:
        data["units"] = "m"
    with pytest.raises(ParameterError):
        HandParameters.from_dict(data)


def test_a_malformed_value_is_named_as_such(right_params):
    """Protects the message of a value of the wrong type that no field check names (here the
    intervals of a digit given as a number): the field "parameters" and Python's reason."""
    data = right_params.to_dict()
    data["digits"]["ring"]["links_ci95_m"] = 5
    try:
        len(5)
    except TypeError as exc:
        reason = str(exc)  # "object of type 'int' has no len()"
    with pytest.raises(ParameterError) as info:
        HandParameters.from_dict(data)
    assert info.value.field == "parameters"
    assert str(info.value) == f"parameters: malformed value ({reason})"


@pytest.mark.parametrize("value", [["markers"] * 3, ["markers", "clusters", "clusters", "tape"],
                                   "markers"])  # fmt: skip
def test_an_estimator_per_link_is_checked(right_params, value):
    """Four names of LENGTH_ESTIMATORS, or the digit's field is named; a valid list comes
    back from the JSON as it went in."""
    data = right_params.to_dict()
    data["digits"]["ring"]["links_estimated_by"] = value
    _raises_on("ring.links_estimated_by", HandParameters.from_dict, data)
    data["digits"]["ring"]["links_estimated_by"] = ["markers", "clusters", "clusters", "clusters"]
    back = HandParameters.from_json(HandParameters.from_dict(data).to_json())
    assert back.ring.links_estimated_by == ("markers", "clusters", "clusters", "clusters")
    assert back.index.links_estimated_by is None  # optional: absent unless a fit says it
    assert "links_estimated_by" not in json.dumps(right_params.to_dict())


# ---------------------------------------------------------------------- Buchholz
@pytest.mark.parametrize("hl, hb", [(0.19, 0.085), (0.1725, 0.0785), (0.2013, 0.0917)])
def test_from_buchholz_metadata_and_priors(hl, hb):
    """The Buchholz hand's size, source and priors; its coefficients are pinned against the
    publication in tests/test_published.py."""
    p = HandParameters.from_buchholz(hl, hb)
    for d in DIGITS:
        assert p.digit(d).marker_depths_m == anth.NOMINAL_MARKER_DEPTH_M[d]
    assert p.index.base_in_palm_m[1] > 0 > p.little.base_in_palm_m[1]  # radial is +y (right)
    assert p.hand_length_m == hl and p.hand_breadth_m == hb
    assert p.wrist_depth_m == anth.NOMINAL_WRIST_DEPTH_M
    assert p.source == "buchholz"


def test_links_are_base_distance_then_segments(right_params):
    for d in DIGITS:
        dp = right_params.digit(d)
        assert dp.links_m[0] == pytest.approx(math.hypot(*dp.base_in_palm_m), abs=1e-15)
        assert dp.links_m[1:] == dp.lengths_m
        assert dp.tip_in_distal_m == (dp.lengths_m[2], 0.0, 0.0)


def test_left_is_mirror_of_right(right_params, left_params):
    assert left_params.side == "left" and left_params.mirror_sign == -1
    assert right_params.mirror_sign == 1
    for d in DIGITS:
        r, lp = right_params.digit(d), left_params.digit(d)
        x, y, z = r.base_in_palm_m
        assert lp.base_in_palm_m == (x, -y, z)
        assert lp.lengths_m == r.lengths_m
        assert lp.marker_depths_m == r.marker_depths_m
        roll, pitch, yaw = r.rest_rpy_rad
        assert lp.rest_rpy_rad == (-roll, pitch, -yaw)
    assert left_params == right_params.mirrored()
    assert left_params.mirrored() == right_params
    assert left_params.hand_length_m == right_params.hand_length_m


# ---------------------------------------------------------------------- load
def test_load_missing_file_names_it(tmp_path):
    path = tmp_path / "nope" / "subject.json"
    with pytest.raises(ParameterError) as info:
        HandParameters.load(path)
    assert str(path) in str(info.value)


@pytest.mark.parametrize(
    "content",
    ['{"format": "handmodel.HandParameters", ', "", "[1, 2]", b"\xff\xfe\x00"],
    ids=["truncated", "empty", "not-a-document", "binary"],
)
def test_load_malformed_file_names_it(tmp_path, content):
    path = tmp_path / "subject.json"
    if isinstance(content, bytes):
        path.write_bytes(content)
    else:
        path.write_text(content, encoding="utf-8")
    with pytest.raises(ParameterError) as info:
        HandParameters.load(path)
    assert str(path) in str(info.value)
    assert "Traceback" not in str(info.value)


def test_load_invalid_value_names_file_and_field(tmp_path, right_params):
    data = right_params.to_dict()
    data["digits"]["index"]["lengths_m"] = [45.5, 26.6, 18.0]  # millimetres
    path = tmp_path / "mm.json"
    path.write_text(json.dumps(data), encoding="utf-8")
    with pytest.raises(ParameterError) as info:
        HandParameters.load(path)
    assert info.value.field == "index.lengths_m"
    assert str(path) in str(info.value)


def test_digit_lookup(right_params):
    assert right_params.digit("ring") is right_params.ring
    assert list(right_params.digits) == list(DIGITS)
    _raises_on("digit", right_params.digit, "pinky")
    assert isinstance(right_params.thumb, DigitParameters)


@pytest.mark.parametrize(
    "edit, field",
    [
        (lambda d: d.__setitem__("hand_length_m", 10**400), "hand_length_m"),
        (lambda d: d["digits"]["ring"]["lengths_m"].__setitem__(1, -(10**400)), "lengths_m"),
        (lambda d: d["markers"]["placements"][0].__setitem__("offset_m", [10**400, 0, 0]),
         "offset"),
    ],
)  # fmt: skip
def test_a_number_beyond_any_float_is_refused_naming_its_field(edit, field):
    from handmodel.hand.markermodel import derived_marker_model

    p = HandParameters.from_buchholz(0.19, 0.085, side="right")
    data = json.loads(p.replace(markers=derived_marker_model(p)).to_json())
    edit(data)
    with pytest.raises(ParameterError, match=field) as err:
        HandParameters.from_dict(data)
    assert "too large" in str(err.value)


def test_an_integer_past_pythons_digit_limit_is_refused_in_one_sentence(tmp_path):
    from handmodel.hand.template import load_model_urdf, render_urdf

    p = HandParameters.from_buchholz(0.19, 0.085, side="right")
    text = p.to_json().replace('"hand_length_m": 0.19', '"hand_length_m": ' + "9" * 5000, 1)
    assert text != p.to_json()
    with pytest.raises(ParameterError) as err:
        HandParameters.from_json(text)
    assert str(err.value) == "json: a number has too many digits"
    urdf = render_urdf(p)
    bad = tmp_path / "bad.urdf"
    bad.write_text(urdf.replace('"hand_length_m":0.19', '"hand_length_m":' + "9" * 5000, 1))
    assert bad.read_text() != urdf
    with pytest.raises(HandModelError, match=r"bad\.urdf.*corrupt handmodel parameters"):
        load_model_urdf(bad)


def test_a_digit_that_is_not_digit_parameters_is_named_with_its_type(right_params):
    """Protects the digit type check of ``HandParameters`` (a sampled survivor of ``make
    mutation`` named NoneType instead of the value's type): the digit and the type given."""
    import dataclasses

    with pytest.raises(ParameterError) as exc:
        dataclasses.replace(right_params, ring=(0.05, 0.03, 0.02))
    assert str(exc.value) == "ring: expected DigitParameters, got tuple"


def test_bad_fields_are_named(right_params):
    """Seed-5 mutation survivors: the field a ParameterError names, and the index-little
    order on the radial side when both MCPs sit radially (both y > 0)."""
    from handmodel.hand.markermodel import MarkerModel, MarkerPlacement

    bad_ci = ((0.09, 0.094), (0.044, 0.047), (0.025, 0.028), (0.018, "x"))
    _raises_on("index.links_ci95_m", right_params.with_digit, "index", links_ci95_m=bad_ci)
    _raises_on("markers", right_params.replace, markers={"WRIST": (0, 0, 0.016)})
    tip = MarkerPlacement("INDEX_TIP", "segment", "index_distal", (0.018, 0.0, 0.0))
    with pytest.raises(ParameterError, match="dorsal unit vector") as exc:
        MarkerModel((tip,), (0.0, 0.0, -1.0))
    assert exc.value.field == "markers.back_normal"
    with pytest.raises(ParameterError) as exc:
        MarkerPlacement("INDEX_TIP", "segment", "index_distal", (10**400, 0, 0))
    assert str(exc.value) == "markers.INDEX_TIP.offset_m: a number too large to be a position"
    import dataclasses

    index = dataclasses.replace(right_params.index, base_in_palm_m=(0.08, 0.01, 0.0))
    little = dataclasses.replace(right_params.little, base_in_palm_m=(0.07, 0.02, 0.0))
    err = _raises_on("index.base_in_palm_m", right_params.replace, index=index, little=little)
    assert "radial of the little MCP" in str(err)
