"""Tests of handmodel.trials.markers: MarkerTrial, MarkerSet, validate_trial."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from helpers import assert_one_line

from handmodel.errors import MissingMarkerError, TrialError, UnitsError
from handmodel.names import REQUIRED_MARKERS
from handmodel.trials.labels import canonical_label
from handmodel.trials.markers import MarkerTrial, validate_trial
from handmodel.trials.markerset import MarkerSet

# Rest positions (metres) of a plausible right hand, palm frame: x distal, y radial, z dorsal.
# Wrist to middle fingertip is 0.093 + 0.050 + 0.030 + 0.023 = 0.196 m.
_REST_M = {
    "WRIST": (0.0, 0.0, 0.0),
    "THUMB_CMC": (0.020, 0.030, 0.0),
    "THUMB_MCP": (0.050, 0.055, 0.0),
    "THUMB_IP": (0.080, 0.070, 0.0),
    "THUMB_TIP": (0.100, 0.080, 0.0),
}
for _digit, _y, _x0, _links in (
    ("INDEX", 0.025, 0.095, (0.045, 0.026, 0.022)),
    ("MIDDLE", 0.005, 0.093, (0.050, 0.030, 0.023)),
    ("RING", -0.015, 0.088, (0.047, 0.028, 0.022)),
    ("LITTLE", -0.032, 0.080, (0.037, 0.021, 0.019)),
):
    _x = _x0
    _REST_M[f"{_digit}_MCP"] = (_x, _y, 0.0)
    for _joint, _length in zip(("PIP", "DIP", "TIP"), _links):
        _x += _length
        _REST_M[f"{_digit}_{_joint}"] = (_x, _y, 0.0)

N_FRAMES = 30
RATE_HZ = 50.0


def make_positions(seed: int = 0) -> np.ndarray:
    """30 frames of the rest hand, translated along a sine and with 0.3 mm noise."""
    rng = np.random.default_rng(seed)
    rest = np.array([_REST_M[label] for label in REQUIRED_MARKERS])
    shift = 0.02 * np.sin(np.linspace(0, 2 * np.pi, N_FRAMES))[:, None] * np.array([1, 0.5, 0])
    return rest[None] + shift[:, None, :] + rng.normal(0, 3e-4, (N_FRAMES, len(rest), 3))


@pytest.fixture
def positions() -> np.ndarray:
    pos = make_positions()
    pos[4, REQUIRED_MARKERS.index("INDEX_TIP")] = np.nan
    pos[10:13, REQUIRED_MARKERS.index("THUMB_IP")] = np.nan
    return pos


@pytest.fixture
def trial(positions) -> MarkerTrial:
    return MarkerTrial(positions, REQUIRED_MARKERS, RATE_HZ, side="right", subject="S01")


# MarkerTrial -------------------------------------------------------------------------------


def test_trial_normalises_labels_and_copies_read_only(positions):
    labels = [label.lower() for label in REQUIRED_MARKERS]
    trial = MarkerTrial(positions, labels, 50, side="Right")
    assert trial.labels == REQUIRED_MARKERS
    assert trial.side == "right"
    assert isinstance(trial.rate_hz, float)
    with pytest.raises(ValueError):
        trial.positions_m[0, 0, 0] = 1.0
    positions[0, 0, 0] = 123.0
    assert trial.positions_m[0, 0, 0] != 123.0


@pytest.mark.parametrize(
    ("kwargs", "words"),
    [
        ({"positions_m": np.zeros((5, 21))}, "shape"),
        ({"positions_m": np.zeros((5, 21, 2))}, "shape"),
        ({"labels": REQUIRED_MARKERS[:-1]}, "20 labels"),
        ({"labels": ("wrist", *REQUIRED_MARKERS[1:-1], "WRIST")}, "WRIST"),
        ({"rate_hz": 0.0}, "rate"),
        ({"rate_hz": float("inf")}, "rate"),
        ({"rate_hz": float("nan")}, "rate"),
        ({"side": "up"}, "side"),
    ],
)
def test_trial_rejects_bad_fields(kwargs, words):
    args = {
        "positions_m": np.zeros((5, 21, 3)),
        "labels": REQUIRED_MARKERS,
        "rate_hz": 100.0,
        "source": Path("bad_trial.c3d"),
    }
    args.update(kwargs)
    with pytest.raises(TrialError) as exc:
        MarkerTrial(**args)
    assert_one_line(exc, "bad_trial.c3d", words)


def test_times_n_frames_and_lookup(trial, positions):
    assert trial.n_frames == 30
    np.testing.assert_allclose(trial.times_s[:4], [0.0, 0.02, 0.04, 0.06])
    assert trial.index("middle_tip") == 12
    assert trial.has("Index_Mcp") and not trial.has("FOREARM")
    np.testing.assert_array_equal(trial.marker("ring_dip"), positions[:, 15])
    with pytest.raises(MissingMarkerError) as exc:
        trial.marker("FOREARM")
    assert exc.value.missing == ("FOREARM",)


def test_chain_is_wrist_and_digit_markers(trial, positions):
    chain = trial.chain("index")
    assert chain.shape == (30, 5, 3)
    np.testing.assert_array_equal(chain[:, 0], positions[:, 0])
    np.testing.assert_array_equal(chain[:, 1:], positions[:, 5:9])
    thumb = trial.chain("thumb")
    np.testing.assert_array_equal(thumb[:, 1:], positions[:, 1:5])
    with pytest.raises(ValueError):
        trial.chain("toe")
    partial = trial.select([m for m in REQUIRED_MARKERS if m != "LITTLE_DIP"])
    with pytest.raises(MissingMarkerError) as exc:
        partial.chain("little")
    assert exc.value.missing == ("LITTLE_DIP",)


def test_missing_fraction(trial):
    fractions = trial.missing_fraction()
    assert fractions["INDEX_TIP"] == pytest.approx(1 / 30)
    assert fractions["THUMB_IP"] == pytest.approx(3 / 30)
    assert fractions["WRIST"] == 0.0
    assert len(fractions) == 21


def test_select_slice_and_with_positions(trial, positions):
    sub = trial.select(["middle_tip", "WRIST"])
    assert sub.labels == ("MIDDLE_TIP", "WRIST")
    np.testing.assert_array_equal(sub.positions_m[:, 0], positions[:, 12])
    assert sub.side == "right" and sub.subject == "S01"
    part = trial.slice_frames(5, 15)
    assert part.n_frames == 10
    np.testing.assert_array_equal(part.positions_m, positions[5:15])
    moved = trial.with_positions(positions + 1.0)
    np.testing.assert_allclose(moved.positions_m[0, 0], positions[0, 0] + 1.0)
    assert moved.labels == trial.labels and not moved.positions_m.flags.writeable
    with pytest.raises(TrialError):
        trial.with_positions(np.zeros((3, 20, 3)))


# validate_trial ----------------------------------------------------------------------------


def _with_source(positions, labels=REQUIRED_MARKERS, name="s07_grasp.trc"):
    return MarkerTrial(positions, labels, RATE_HZ, source=Path(name))


def test_valid_trial_passes(trial):
    assert validate_trial(trial) is trial


def test_missing_marker_lists_missing_and_present(positions):
    keep = [i for i, m in enumerate(REQUIRED_MARKERS) if m != "RING_TIP"]
    trial = _with_source(positions[:, keep], [REQUIRED_MARKERS[i] for i in keep])
    with pytest.raises(MissingMarkerError) as exc:
        validate_trial(trial)
    text = assert_one_line(exc, "s07_grasp.trc", "RING_TIP", "WRIST", "LITTLE_TIP")
    assert text.index("RING_TIP") < text.index("the trial has")
    assert exc.value.missing == ("RING_TIP",)


def test_marker_missing_in_most_frames(positions):
    positions[:24, REQUIRED_MARKERS.index("INDEX_TIP")] = np.nan  # 24 of 30 = 80%
    with pytest.raises(TrialError) as exc:
        validate_trial(_with_source(positions))
    assert_one_line(exc, "s07_grasp.trc", "INDEX_TIP", "80%", "50%")
    # allowed when the threshold is raised
    validate_trial(_with_source(positions), max_missing_fraction=0.9)


def test_infinite_values_name_marker_and_frame(positions):
    positions[17, REQUIRED_MARKERS.index("RING_PIP"), 1] = np.inf
    with pytest.raises(TrialError) as exc:
        validate_trial(_with_source(positions))
    assert_one_line(exc, "s07_grasp.trc", "RING_PIP", "frame index 17")


def test_too_few_frames(positions):
    with pytest.raises(TrialError) as exc:
        validate_trial(_with_source(positions[:6]))
    assert_one_line(exc, "s07_grasp.trc", "6 frame", "10")
    validate_trial(_with_source(positions[:6]), min_frames=5)


def test_units_too_large_suggests_millimetres(positions):
    with pytest.raises(UnitsError) as exc:
        validate_trial(_with_source(positions * 1000.0))
    text = assert_one_line(exc, "s07_grasp.trc", "--units mm", "millimetres")
    assert "196 m" in text  # 0.196 m hand read as 196 m


def test_units_too_small_suggests_metres(positions):
    with pytest.raises(UnitsError) as exc:
        validate_trial(_with_source(positions / 1000.0), units="mm")
    text = assert_one_line(exc, "s07_grasp.trc", "--units m")
    assert "--units mm" not in text and "0.196 mm" in text


def test_hand_size_falls_back_to_cloud_extent(positions):
    keep = [i for i, m in enumerate(REQUIRED_MARKERS) if m != "MIDDLE_TIP"]
    labels = [REQUIRED_MARKERS[i] for i in keep]
    validate_trial(_with_source(positions[:, keep], labels), required=labels)
    with pytest.raises(UnitsError):
        validate_trial(_with_source(positions[:, keep] * 100, labels), required=labels)


# MarkerSet ---------------------------------------------------------------------------------


def test_canonical_label():
    assert canonical_label("  Subject01:index_tip ") == "INDEX_TIP"
    assert canonical_label("wrist") == "WRIST"


def test_default_markerset_upper_cases():
    assert MarkerSet.default().apply(["wrist", "S1:Index_Tip", "extra"]) == (
        "WRIST",
        "INDEX_TIP",
        "EXTRA",
    )


def test_markerset_toml_maps_case_insensitively(tmp_path):
    path = tmp_path / "lab.toml"
    path.write_text(
        '[markers]\nwrist = "rwra"\nINDEX_MCP = "RIMCP"\nThumb_Tip = ["RTHT", "r_thumb_end"]\n',
        encoding="utf-8",
    )
    mset = MarkerSet.from_file(path)
    assert mset.mapping == {
        "RWRA": "WRIST",
        "RIMCP": "INDEX_MCP",
        "RTHT": "THUMB_TIP",
        "R_THUMB_END": "THUMB_TIP",
    }
    assert mset.apply(["RWra", "rimcp", "R_Thumb_End", "MIDDLE_TIP"]) == (
        "WRIST",
        "INDEX_MCP",
        "THUMB_TIP",
        "MIDDLE_TIP",
    )
    with pytest.raises(TrialError) as exc:
        mset.apply(["RTHT", "r_thumb_end"], path="t.c3d")
    assert_one_line(exc, "t.c3d", "THUMB_TIP")


def test_markerset_yaml(tmp_path):
    pytest.importorskip("yaml")
    path = tmp_path / "lab.yaml"
    path.write_text("markers:\n  WRIST: RWRA\n  middle_tip: rmt\n", encoding="utf-8")
    assert MarkerSet.from_file(path).apply(["rwra", "RMT"]) == ("WRIST", "MIDDLE_TIP")


@pytest.mark.parametrize(
    ("name", "text", "words"),
    [
        ("broken.toml", "[markers\nWRIST = 'A'\n", "TOML"),
        ("nomarkers.toml", "[labels]\nWRIST = 'A'\n", "markers"),
        ("typo.toml", "[markers]\nINDX_MCP = 'RIMCP'\n", "INDX_MCP"),
        ("number.toml", "[markers]\nWRIST = 3\n", "WRIST"),
        ("twice.toml", "[markers]\nWRIST = 'A'\nFOREARM = 'a'\n", "'a'"),
        ("lab.json", "{}", ".json"),
    ],
)
def test_bad_markerset_file_names_the_file(tmp_path, name, text, words):
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    with pytest.raises(TrialError) as exc:
        MarkerSet.from_file(path)
    assert_one_line(exc, name, words)


def test_missing_markerset_file(tmp_path):
    with pytest.raises(TrialError) as exc:
        MarkerSet.from_file(tmp_path / "nowhere.toml")
    assert_one_line(exc, "nowhere.toml", "no such")


# Point kinds, marker sets on trials, validation by marker set --------------------------------


def test_trial_carries_its_marker_set_and_point_kinds(positions):
    mset = MarkerSet(
        {},
        name="half",
        kinds={"INDEX_TIP": "segment", "WRIST": "centre"},
        segments={"INDEX_TIP": "index_distal"},
    )
    trial = MarkerTrial(positions, REQUIRED_MARKERS, RATE_HZ, markerset=mset)
    kinds = trial.point_kinds
    assert kinds["INDEX_TIP"] == "segment" and kinds["WRIST"] == "centre"
    assert kinds["RING_PIP"] == "skin"  # not listed: the marker set's default kind
    assert trial.kind("index_tip") == "segment" and trial.segment("INDEX_TIP") == "index_distal"
    assert trial.segment("WRIST") is None
    assert trial.select(["WRIST", "INDEX_TIP"]).markerset is mset
    plain = MarkerTrial(positions, REQUIRED_MARKERS, RATE_HZ)
    assert set(plain.point_kinds.values()) == {"skin"} and plain.markerset is None
    with pytest.raises(TrialError) as exc:
        MarkerTrial(positions, REQUIRED_MARKERS, RATE_HZ, markerset="mediapipe")
    assert_one_line(exc, "MarkerSet")


def test_validation_requires_what_the_marker_set_requires(positions):
    labels = ["WRIST", "INDEX_TIP", "MIDDLE_TIP", "THUMB_TIP"]
    idx = [REQUIRED_MARKERS.index(lb) for lb in labels]
    sparse = MarkerSet({}, name="tips", required=labels)
    trial = MarkerTrial(positions[:, idx], labels, RATE_HZ, markerset=sparse)
    assert validate_trial(trial) is trial
    with pytest.raises(MissingMarkerError) as exc:  # without the marker set: all 21
        validate_trial(MarkerTrial(positions[:, idx], labels, RATE_HZ))
    assert "INDEX_MCP" in exc.value.missing


def test_side_specific_labels():
    mset = MarkerSet(
        {"HANDROOT": "WRIST"},
        side_mappings={"right": {"RTHUMB4": "THUMB_TIP"}, "left": {"LTHUMB4": "THUMB_TIP"}},
    )
    assert mset.apply(["RThumb4", "LThumb4"], side="left") == ("RTHUMB4", "THUMB_TIP")
    assert mset.apply(["handroot", "RThumb4"]) == ("WRIST", "THUMB_TIP")
    assert mset.side_of(["RThumb4"]) == "right" and mset.side_of(["x"]) is None
    with pytest.raises(TrialError) as exc:
        mset.apply(["RThumb4", "LThumb4"], path="wb.trc")
    assert_one_line(exc, "wb.trc", "both hands", "--side")


def test_constant_column_is_named(positions):
    positions[:, REQUIRED_MARKERS.index("RING_DIP")] = 0.0
    with pytest.raises(TrialError) as exc:
        validate_trial(_with_source(positions))
    assert_one_line(exc, "s07_grasp.trc", "RING_DIP", "constant")


def test_far_coordinate_names_marker_and_frame(positions):
    positions[9, REQUIRED_MARKERS.index("MIDDLE_DIP"), 2] = 1e27
    with pytest.raises(TrialError) as exc:
        validate_trial(_with_source(positions))
    assert_one_line(exc, "s07_grasp.trc", "MIDDLE_DIP", "frame index 9", "1e+27")


def test_markerset_file_must_be_a_regular_file(tmp_path):
    import os

    fifo = tmp_path / "lab.toml"
    os.mkfifo(fifo)
    with pytest.raises(TrialError) as exc:  # refused at once, never opened for reading
        MarkerSet.from_file(fifo)
    assert_one_line(exc, "lab.toml", "FIFO")
