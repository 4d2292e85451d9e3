"""A corrupt caliscope sync_index row is named, without sizing the trial by it."""

from __future__ import annotations

import tracemalloc
from pathlib import Path

import pytest

from handmodel.errors import TrialError
from handmodel.trials.formats import load_trial

DATA = Path(__file__).parent / "data" / "caliscope_left_frames" / "xyz_frames_10_29_left.csv"


def _load(path):
    return load_trial(path, markerset="mediapipe", side="left", rate_hz=30.0, validate=False)


def test_one_corrupt_sync_index_row_is_named_in_bounded_memory(tmp_path):
    lines = DATA.read_text().splitlines()
    good = _load(DATA)
    bad = tmp_path / "xyz_corrupt.csv"
    bad.write_text("\n".join([*lines, "9999,690000,200,0.1,0.2,0.3"]) + "\n")
    tracemalloc.start()
    try:
        with pytest.raises(TrialError) as exc:
            _load(bad)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    text = str(exc.value)
    assert f"line {len(lines) + 1}" in text and "sync_index 690000" in text, text
    assert peak < 50 * 2**20, peak  # the 690001-frame array was 350 MB
    # a corrupt row of a point id of no hand (the body's) is named too: the frames are shared
    other = tmp_path / "xyz_other.csv"
    other.write_text("\n".join([*lines, "9999,690000,5,0.1,0.2,0.3"]) + "\n")
    with pytest.raises(TrialError, match=f"line {len(lines) + 1}: sync_index 690000"):
        _load(other)
    assert good.n_frames < 100


def test_a_keypoint_csv_with_a_wrong_header_is_called_one(tmp_path):
    lines = DATA.read_text().splitlines()
    bad = tmp_path / "xyz_header.csv"
    bad.write_text("\n".join([",sync_index,point_id,x_coord,y_coord,depth", *lines[1:]]) + "\n")
    with pytest.raises(TrialError) as exc:
        load_trial(bad, markerset="mediapipe", side="left", validate=False)
    text = str(exc.value)
    assert "keypoint CSV" in text and "z_coord" in text and "'depth'" in text, text
