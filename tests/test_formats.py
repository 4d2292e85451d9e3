"""Tests of handmodel.trials.formats: C3D, TRC and CSV reading and writing, and bad input."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import ezc3d
import numpy as np
import pytest
from helpers import assert_one_line

from handmodel.errors import MissingMarkerError, OutputExistsError, TrialError, UnitsError
from handmodel.names import REQUIRED_MARKERS
from handmodel.trials.formats import (
    load_trial,
    read_c3d,
    read_csv,
    read_trc,
    write_c3d,
    write_csv,
    write_trc,
    write_trial,
)
from handmodel.trials.markers import MarkerTrial

REPO = Path(__file__).resolve().parents[1]
N_FRAMES = 30
RATE_HZ = 120.0


def _rest_hand_m() -> np.ndarray:
    """Rest marker positions (21 x 3, metres) of a hand whose wrist-middle tip is 0.196 m."""
    rest = {
        "WRIST": (0.0, 0.0, 0.0),
        "THUMB_CMC": (0.020, 0.030, 0.0),
        "THUMB_MCP": (0.050, 0.055, 0.0),
        "THUMB_IP": (0.080, 0.070, 0.0),
        "THUMB_TIP": (0.100, 0.080, 0.0),
    }
    for digit, y, x, links in (
        ("INDEX", 0.025, 0.095, (0.045, 0.026, 0.022)),
        ("MIDDLE", 0.005, 0.093, (0.050, 0.030, 0.023)),
        ("RING", -0.015, 0.088, (0.047, 0.028, 0.022)),
        ("LITTLE", -0.032, 0.080, (0.037, 0.021, 0.019)),
    ):
        rest[f"{digit}_MCP"] = (x, y, 0.0)
        for joint, length in zip(("PIP", "DIP", "TIP"), links):
            x += length
            rest[f"{digit}_{joint}"] = (x, y, 0.0)
    return np.array([rest[label] for label in REQUIRED_MARKERS])


@pytest.fixture
def positions() -> np.ndarray:
    """30 frames x 21 markers x 3 (m): the rest hand moving 1-2 cm, 0.3 mm noise, 3 gaps."""
    rng = np.random.default_rng(1234)
    shift = 0.015 * np.sin(np.linspace(0, 2 * np.pi, N_FRAMES))[:, None] * np.array([1, 0.4, 0.2])
    pos = _rest_hand_m()[None] + shift[:, None] + rng.normal(0, 3e-4, (N_FRAMES, 21, 3))
    pos[3, REQUIRED_MARKERS.index("INDEX_TIP")] = np.nan
    pos[20:22, REQUIRED_MARKERS.index("LITTLE_DIP")] = np.nan
    return pos


@pytest.fixture
def trial(positions) -> MarkerTrial:
    return MarkerTrial(positions, REQUIRED_MARKERS, RATE_HZ, side="left", subject="P03")


def _gap_mask(pos: np.ndarray) -> np.ndarray:
    return np.isnan(pos).any(axis=2)


# Round trips -------------------------------------------------------------------------------


@pytest.mark.parametrize("suffix", [".c3d", ".trc", ".csv", ".TRC"])
def test_round_trip(tmp_path, trial, positions, suffix):
    path = tmp_path / f"trial{suffix}"
    write_trial(trial, path)
    units = "m" if suffix == ".csv" else None
    back = load_trial(path, units=units)
    assert back.labels == REQUIRED_MARKERS
    assert back.rate_hz == pytest.approx(RATE_HZ, rel=1e-9)
    assert back.n_frames == N_FRAMES
    np.testing.assert_array_equal(_gap_mask(back.positions_m), _gap_mask(positions))
    assert _gap_mask(positions).sum() == 3
    ok = ~_gap_mask(positions)
    np.testing.assert_allclose(back.positions_m[ok], positions[ok], rtol=0, atol=1e-6)
    assert back.source == path
    assert sorted(p.name for p in tmp_path.iterdir()) == [path.name]


def test_c3d_keeps_side_and_subject(tmp_path, trial):
    write_c3d(trial, tmp_path / "t.c3d")
    back = read_c3d(tmp_path / "t.c3d")
    assert (back.side, back.subject) == ("left", "P03")


def test_c3d_gaps_are_zero_with_negative_residual(tmp_path, trial, positions):
    path = write_c3d(trial, tmp_path / "t.c3d")
    c3d = ezc3d.c3d(str(path))
    assert c3d["parameters"]["POINT"]["UNITS"]["value"] == ["mm"]
    col = REQUIRED_MARKERS.index("INDEX_TIP")
    assert c3d["data"]["meta_points"]["residuals"][0, col, 3] < 0
    assert c3d["data"]["meta_points"]["residuals"][0, col, 4] >= 0
    np.testing.assert_allclose(c3d["data"]["points"][:3, 0, 5], positions[5, 0] * 1000, atol=1e-3)


@pytest.mark.parametrize(("csv_units", "scale"), [("mm", 1000.0), ("cm", 100.0)])
def test_csv_other_units(tmp_path, trial, positions, csv_units, scale):
    path = write_csv(trial, tmp_path / "t.csv", units=csv_units)
    header, first = path.read_text().splitlines()[:2]
    assert header.startswith("frame,time,WRIST_X,WRIST_Y,WRIST_Z,THUMB_CMC_X")
    assert float(first.split(",")[2]) == pytest.approx(positions[0, 0, 0] * scale, abs=1e-6)
    back = read_csv(path, units=csv_units)
    np.testing.assert_allclose(back.positions_m[0], positions[0], atol=1e-6)


# Files written by other programs -----------------------------------------------------------


def _ezc3d_file(path: Path, values: np.ndarray, units: str, labels, rate=100.0) -> Path:
    """A C3D made with ezc3d directly; ``values`` frames x markers x 3 in ``units``."""
    c3d = ezc3d.c3d()
    c3d["parameters"]["POINT"]["UNITS"]["value"] = [units]
    c3d["parameters"]["POINT"]["RATE"]["value"] = [rate]
    c3d["parameters"]["POINT"]["LABELS"]["value"] = list(labels)
    points = np.ones((4, values.shape[1], values.shape[0]))
    points[:3] = np.transpose(np.nan_to_num(values), (2, 1, 0))
    c3d["data"]["points"] = points
    residuals = np.zeros((1, values.shape[1], values.shape[0]))
    residuals[0, 2, 7] = -1.0  # THUMB_MCP in frame 7: a gap flagged by the residual
    c3d["data"]["meta_points"]["residuals"] = residuals
    c3d.write(str(path))
    return path


@pytest.mark.parametrize(("units", "scale"), [("mm", 1000.0), ("m", 1.0), ("cm", 100.0)])
def test_read_c3d_from_ezc3d(tmp_path, units, scale):
    rng = np.random.default_rng(7)
    truth_m = _rest_hand_m()[None] + rng.normal(0, 1e-3, (N_FRAMES, 21, 3))
    values = truth_m * scale
    values[12, 9] = 0.0  # MIDDLE_MCP all zeros in frame 12: a gap
    path = _ezc3d_file(tmp_path / f"lab_{units}.c3d", values, units, REQUIRED_MARKERS)
    trial = load_trial(path)
    assert trial.rate_hz == 100.0 and trial.labels == REQUIRED_MARKERS
    expected = truth_m.copy()
    expected[7, 2] = np.nan
    expected[12, 9] = np.nan
    np.testing.assert_array_equal(np.isnan(trial.positions_m), np.isnan(expected))
    np.testing.assert_allclose(trial.positions_m, expected, atol=1e-6)


def test_c3d_units_override_and_vicon_prefix(tmp_path):
    truth_m = np.repeat(_rest_hand_m()[None], 12, axis=0) + np.array([0.1, 0.2, 0.3])
    labels = [f"P07:{label.lower()}" for label in REQUIRED_MARKERS]
    path = _ezc3d_file(tmp_path / "vicon.c3d", truth_m * 1000.0, "mm", labels)
    trial = load_trial(path)
    assert trial.labels == REQUIRED_MARKERS and trial.subject == "P07"
    # forcing metres on millimetre data reads a 196 m hand, which validation refuses
    as_m = load_trial(path, units="m", validate=False)
    np.testing.assert_allclose(as_m.marker("MIDDLE_TIP")[0], [296.0, 205.0, 300.0], atol=1e-3)
    with pytest.raises(UnitsError) as exc:
        load_trial(path, units="m")
    assert_one_line(exc, "vicon.c3d", "--units mm")


def _opensim_trc(values_mm: np.ndarray, labels, rate=60.0) -> str:
    n_frames, n_markers = values_mm.shape[:2]
    lines = [
        "PathFileType\t4\t(X/Y/Z)\thand.trc",
        "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\t"
        "OrigDataStartFrame\tOrigNumFrames",
        f"{rate:.2f}\t{rate:.2f}\t{n_frames}\t{n_markers}\tmm\t{rate:.2f}\t1\t{n_frames}",
        "Frame#\tTime\t" + "".join(f"{label}\t\t\t" for label in labels),
        "\t\t" + "\t".join(f"X{i}\tY{i}\tZ{i}" for i in range(1, n_markers + 1)) + "\t",
        "",
    ]
    for f in range(n_frames):
        fields = [str(f + 1), f"{f / rate:.5f}"]
        for m in range(n_markers):
            if np.isnan(values_mm[f, m]).any():
                fields += ["", "", ""] if (f + m) % 2 else ["NaN", "NaN", "NaN"]
            else:
                fields += [f"{v:.5f}" for v in values_mm[f, m]]
        lines.append("\t".join(fields) + "\t")
    return "\r\n".join(lines) + "\r\n"


def test_read_opensim_trc(tmp_path):
    rng = np.random.default_rng(3)
    truth_m = _rest_hand_m()[None] + rng.normal(0, 1e-3, (12, 21, 3))
    truth_m[2, 5] = np.nan  # empty fields or NaN text
    truth_m[3, 5] = np.nan
    values_mm = np.round(truth_m * 1000, 5)
    path = tmp_path / "hand.trc"
    path.write_text(_opensim_trc(values_mm, REQUIRED_MARKERS), encoding="utf-8", newline="")
    trial = load_trial(path)
    assert trial.rate_hz == 60.0 and trial.n_frames == 12
    assert trial.labels == REQUIRED_MARKERS
    np.testing.assert_array_equal(np.isnan(trial.positions_m), np.isnan(truth_m))
    np.testing.assert_allclose(trial.positions_m, truth_m, atol=1e-8)


def test_write_trc_layout(tmp_path, trial):
    path = write_trc(trial, tmp_path / "out.trc")
    lines = path.read_text().split("\n")
    assert lines[0] == "PathFileType\t4\t(X/Y/Z)\tout.trc"
    assert lines[1].split("\t") == [
        "DataRate",
        "CameraRate",
        "NumFrames",
        "NumMarkers",
        "Units",
        "OrigDataRate",
        "OrigDataStartFrame",
        "OrigNumFrames",
    ]
    assert lines[2].split("\t") == ["120", "120", "30", "21", "mm", "120", "1", "30"]
    assert lines[3].split("\t")[:6] == ["Frame#", "Time", "WRIST", "", "", "THUMB_CMC"]
    assert lines[4].split("\t")[:5] == ["", "", "X1", "Y1", "Z1"]
    assert lines[5] == ""
    row = lines[6].split("\t")
    assert row[0] == "1" and float(row[1]) == 0.0 and len(row) == 2 + 63


def test_trc_header_keys_are_separated_by_tabs_only(tmp_path, trial):
    """Protects the TRC reader's header keys (a sampled survivor of ``make mutation`` split
    them at any whitespace): a key with a space in it ('Camera Rate') stays one key, so the
    keys after it keep their own values (line 3 is split at tabs)."""
    path = write_trc(trial, tmp_path / "spaced.trc")
    text = path.read_text(encoding="utf-8")
    path.write_text(text.replace("\tCameraRate\t", "\tCamera Rate\t", 1), encoding="utf-8")
    assert path.read_text(encoding="utf-8") != text
    back = load_trial(path)
    assert back.rate_hz == trial.rate_hz and back.n_frames == trial.n_frames
    assert back.labels == trial.labels
    np.testing.assert_allclose(back.positions_m, trial.positions_m, atol=1e-9)


# Bad input ---------------------------------------------------------------------------------


def test_missing_file(tmp_path):
    with pytest.raises(TrialError) as exc:
        load_trial(tmp_path / "absent.c3d")
    assert_one_line(exc, "absent.c3d", "no such file")


def test_unknown_suffix(tmp_path):
    path = tmp_path / "trial.xyz"
    path.write_text("1,2,3\n")
    with pytest.raises(TrialError) as exc:
        load_trial(path)
    assert_one_line(exc, "trial.xyz", ".xyz", ".c3d")


@pytest.mark.parametrize("kind", ["random", "empty", "header_only", "random_params"])
def test_corrupt_c3d(tmp_path, trial, kind):
    good = write_c3d(trial, tmp_path / "good.c3d").read_bytes()
    rng = np.random.default_rng(99)
    data = {
        "random": rng.bytes(6000),
        "empty": b"",
        "header_only": good[:512],
        "random_params": good[:516] + rng.bytes(len(good) - 516),
    }[kind]
    path = tmp_path / "broken.c3d"
    path.write_bytes(data)
    with pytest.raises(TrialError) as exc:
        load_trial(path)
    assert_one_line(exc, "broken.c3d", "C3D")


def test_truncated_c3d(tmp_path, trial):
    good = write_c3d(trial, tmp_path / "good.c3d").read_bytes()
    path = tmp_path / "cut.c3d"
    path.write_bytes(good[: len(good) // 2])
    with pytest.raises(TrialError) as exc:
        load_trial(path)
    assert_one_line(exc, "cut.c3d", "truncated")


def _parameter_offsets(raw: bytes) -> tuple[int, int]:
    """Byte offsets of the POINT group's description length and of POINT:LABELS' ndim."""
    start = (raw[0] - 1) * 512
    assert raw[start + 6 : start + 11] == b"POINT"  # first record: group POINT
    point_desc = start + 4 + 2 + 5 + 2
    labels = raw.index(b"\x06\x01LABELS", start)
    return point_desc, labels + 2 + 6 + 2 + 1


@pytest.mark.parametrize("which", [0, 1])
def test_c3d_that_crashes_ezc3d_is_refused_or_read_by_py_c3d(tmp_path, trial, which):
    # ezc3d dies with a segmentation fault on these files; run in a child process so that a
    # regression shows up as a failed test, not as a crashed test run. py-c3d (which skips
    # a group's description) reads the first as written, and the warning says so.
    raw = bytearray(write_c3d(trial, tmp_path / "good.c3d").read_bytes())
    offsets = _parameter_offsets(bytes(raw))
    raw[offsets[which]] = (255, 0)[which]
    path = tmp_path / "crash.c3d"
    path.write_bytes(bytes(raw))
    code = (
        "import sys\n"
        "from handmodel.errors import TrialError\n"
        "from handmodel.trials.formats import load_trial\n"
        "import warnings\n"
        "try:\n"
        "    with warnings.catch_warnings(record=True) as w:\n"
        "        warnings.simplefilter('always')\n"
        "        t = load_trial(sys.argv[1])\n"
        "    print('READ', t.n_frames, ' '.join(str(x.message) for x in w))\n"
        "except TrialError as exc:\n"
        "    print('REFUSED', exc)\n"
    )
    env = dict(os.environ, PYTHONPATH=str(REPO))
    done = subprocess.run(
        [sys.executable, "-c", code, str(path)],
        capture_output=True,
        text=True,
        timeout=60,
        env=env,
    )
    assert done.returncode == 0, done.stderr
    if done.stdout.startswith("READ"):
        assert f"READ {trial.n_frames} " in done.stdout and "read with py-c3d" in done.stdout
        assert "ezc3d crashed" in done.stdout
    else:
        assert done.stdout.startswith("REFUSED") and "crash.c3d" in done.stdout
        assert "C3D" in done.stdout and "py-c3d" in done.stdout


def test_truncated_trc(tmp_path, trial):
    text = write_trc(trial, tmp_path / "good.trc").read_text()
    cut_row = tmp_path / "cut_row.trc"
    cut_row.write_text(text[: len(text) // 2])
    with pytest.raises(TrialError) as exc:
        load_trial(cut_row)
    assert_one_line(exc, "cut_row.trc", "truncated")
    lines = text.splitlines(keepends=True)
    cut_lines = tmp_path / "cut_lines.trc"
    cut_lines.write_text("".join(lines[:20]))
    with pytest.raises(TrialError) as exc:
        load_trial(cut_lines)
    assert_one_line(exc, "cut_lines.trc", "truncated", "30 frames", "14")
    header = tmp_path / "header.trc"
    header.write_text("".join(lines[:3]))
    with pytest.raises(TrialError) as exc:
        load_trial(header)
    assert_one_line(exc, "header.trc", "truncated")


def test_not_a_trc(tmp_path):
    path = tmp_path / "noise.trc"
    path.write_bytes(np.random.default_rng(5).bytes(3000))
    with pytest.raises(TrialError) as exc:
        load_trial(path)
    assert_one_line(exc, "noise.trc")


def test_missing_marker_in_file(tmp_path, trial):
    keep = [m for m in REQUIRED_MARKERS if m != "RING_TIP"]
    path = write_trc(trial.select(keep), tmp_path / "no_ring.trc")
    with pytest.raises(MissingMarkerError) as exc:
        load_trial(path)
    assert_one_line(exc, "no_ring.trc", "RING_TIP", "WRIST", "LITTLE_TIP")
    assert exc.value.missing == ("RING_TIP",)
    assert "RING_TIP" not in exc.value.available


def test_marker_missing_in_80_percent(tmp_path, positions):
    positions[:24, REQUIRED_MARKERS.index("MIDDLE_DIP")] = np.nan
    trial = MarkerTrial(positions, REQUIRED_MARKERS, RATE_HZ)
    path = write_c3d(trial, tmp_path / "gappy.c3d")
    with pytest.raises(TrialError) as exc:
        load_trial(path)
    assert_one_line(exc, "gappy.c3d", "MIDDLE_DIP", "80%")


def test_infinite_values(tmp_path, trial):
    path = write_csv(trial, tmp_path / "inf.csv")
    lines = path.read_text().splitlines()
    fields = lines[6].split(",")  # frame index 5
    col = 2 + 3 * REQUIRED_MARKERS.index("THUMB_TIP") + 1
    fields[col] = "inf"
    lines[6] = ",".join(fields)
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(TrialError) as exc:
        load_trial(path, units="m")
    assert_one_line(exc, "inf.csv", "THUMB_TIP", "frame index 5")


def test_units_1000_times_too_large(tmp_path, trial, positions):
    path = write_trc(trial.with_positions(positions * 1000), tmp_path / "big.trc", units="m")
    with pytest.raises(UnitsError) as exc:
        load_trial(path)
    assert_one_line(exc, "big.trc", "millimetres", "--units mm")
    fixed = load_trial(path, units="mm")
    ok = ~_gap_mask(positions)
    np.testing.assert_allclose(fixed.positions_m[ok], positions[ok], atol=1e-6)


def test_units_1000_times_too_small(tmp_path, trial, positions):
    path = write_trc(trial.with_positions(positions / 1000), tmp_path / "small.trc", units="mm")
    with pytest.raises(UnitsError) as exc:
        load_trial(path)
    assert_one_line(exc, "small.trc", "metres", "--units m")
    fixed = load_trial(path, units="m")
    ok = ~_gap_mask(positions)
    np.testing.assert_allclose(fixed.positions_m[ok], positions[ok], atol=1e-6)


def test_too_few_frames(tmp_path, trial):
    path = write_trc(trial.slice_frames(0, 4), tmp_path / "short.trc")
    with pytest.raises(TrialError) as exc:
        load_trial(path)
    assert_one_line(exc, "short.trc", "4 frame")


def test_csv_needs_units(tmp_path, trial):
    path = write_csv(trial, tmp_path / "nounits.csv")
    for call in (lambda: load_trial(path), lambda: read_csv(path)):
        with pytest.raises(UnitsError) as exc:
            call()
        assert_one_line(exc, "nounits.csv", "pass --units")


def test_unknown_units(tmp_path, trial):
    path = write_trc(trial, tmp_path / "t.trc")
    with pytest.raises(UnitsError) as exc:
        load_trial(path, units="furlong")
    assert_one_line(exc, "t.trc", "furlong")
    path.write_text(path.read_text().replace("\tmm\t", "\tinch\t", 1))
    with pytest.raises(UnitsError) as exc:
        read_trc(path)
    assert_one_line(exc, "t.trc", "inch", "--units")
    np.testing.assert_allclose(
        read_trc(path, units="mm").positions_m[0, 0], trial.positions_m[0, 0], atol=1e-6
    )


def test_bad_csv_value(tmp_path, trial):
    path = write_csv(trial, tmp_path / "bad.csv")
    lines = path.read_text().splitlines()
    lines[3] = lines[3].replace(",", ",abc,", 1).rsplit(",", 1)[0]
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(TrialError) as exc:
        load_trial(path, units="m")
    assert_one_line(exc, "bad.csv", "line 4")


# Marker sets through load_trial ------------------------------------------------------------


def test_load_with_markerset_file(tmp_path, trial, positions):
    lab = [f"R{label.replace('_', '').lower()}" for label in REQUIRED_MARKERS]
    lab_trial = MarkerTrial(positions, lab, RATE_HZ)
    path = write_trc(lab_trial, tmp_path / "lab.trc")
    mapping = tmp_path / "lab.toml"
    lines = ["[markers]"] + [f'{c.lower()} = "{n.upper()}"' for c, n in zip(REQUIRED_MARKERS, lab)]
    mapping.write_text("\n".join(lines) + "\n")
    with pytest.raises(MissingMarkerError):
        load_trial(path)
    loaded = load_trial(path, markerset=mapping, side="right")
    assert loaded.labels == REQUIRED_MARKERS and loaded.side == "right"
    ok = ~_gap_mask(positions)
    np.testing.assert_allclose(loaded.positions_m[ok], positions[ok], atol=1e-6)
    broken = tmp_path / "broken.toml"
    broken.write_text("[markers]\nWRIST = \n")
    with pytest.raises(TrialError) as exc:
        load_trial(path, markerset=broken)
    assert_one_line(exc, "broken.toml")


# Writers -----------------------------------------------------------------------------------


@pytest.mark.parametrize("suffix", [".c3d", ".trc", ".csv"])
def test_writers_do_not_overwrite(tmp_path, trial, suffix):
    path = tmp_path / f"out{suffix}"
    write_trial(trial, path)
    before = path.read_bytes()
    with pytest.raises(OutputExistsError) as exc:
        write_trial(trial.slice_frames(0, 12), path)
    assert_one_line(exc, f"out{suffix}", "--force")
    assert path.read_bytes() == before
    write_trial(trial.slice_frames(0, 12), path, force=True)
    assert path.read_bytes() != before
    units = "m" if suffix == ".csv" else None
    assert load_trial(path, units=units).n_frames == 12
    assert [p.name for p in tmp_path.iterdir()] == [path.name]


def test_write_unknown_suffix(tmp_path, trial):
    with pytest.raises(TrialError) as exc:
        write_trial(trial, tmp_path / "out.mat")
    assert_one_line(exc, "out.mat", ".mat")
    assert list(tmp_path.iterdir()) == []


# Sampled survivors of `make mutation` (issue 15) -------------------------------------------


@pytest.mark.parametrize("writer", [write_trc, write_csv, write_c3d])
def test_each_writer_refuses_to_overwrite_by_default(tmp_path, trial, writer):
    """Protects the writers' ``force=False`` default (a sampled survivor made write_trc's
    True): called without ``force`` a writer refuses an existing file and leaves it as it was."""
    path = tmp_path / f"out.{writer.__name__.split('_')[1]}"
    writer(trial, path)
    before = path.read_bytes()
    with pytest.raises(OutputExistsError) as exc:
        writer(trial.slice_frames(0, 12), path)
    assert_one_line(exc, path.name, "--force")
    assert path.read_bytes() == before


@pytest.mark.parametrize(
    "suffix, column, name",
    [(".csv", 0, "frame"), (".csv", 1, "time"), (".trc", 0, "Frame#"), (".trc", 1, "Time")],
)
def test_a_bad_leading_cell_is_named_by_its_column_as_the_file_names_it(
    tmp_path, trial, suffix, column, name
):
    """Protects the readers' names of their leading columns in a message (a sampled survivor
    upper-cased the CSV's ``frame``): a cell that is not a number names the file, the line,
    the frame and the column under the header's own name."""
    sep = "," if suffix == ".csv" else "\t"
    path = write_trial(trial, tmp_path / f"bad{suffix}")
    lines = path.read_text().split("\n")
    row = 3 if suffix == ".csv" else 8  # the third frame (index 2) of either layout
    fields = lines[row].split(sep)
    fields[column] = "x7"
    lines[row] = sep.join(fields)
    path.write_text("\n".join(lines))
    with pytest.raises(TrialError) as exc:
        load_trial(path, units="m" if suffix == ".csv" else None)
    assert_one_line(exc, path.name, f"line {row + 1}", "frame index 2", f"the {name} column")


def test_a_vicon_subject_is_everything_before_the_last_colon(tmp_path, trial):
    """Protects ``formats._split_prefix`` (a sampled survivor split at the first colon): the
    labels ``Lab:P07:WRIST`` ... give the subject ``Lab:P07`` and the labels ``WRIST`` ...,
    so that subject, colon and label give back the file's label."""
    path = write_csv(trial, tmp_path / "vicon.csv")
    lines = path.read_text().split("\n")
    head = lines[0].split(",")
    lines[0] = ",".join(head[:2] + [f"Lab:P07:{h}" for h in head[2:]])
    path.write_text("\n".join(lines))
    got = load_trial(path, units="m")
    assert got.subject == "Lab:P07"
    assert got.labels == REQUIRED_MARKERS
    np.testing.assert_allclose(got.positions_m, trial.positions_m, atol=1e-9)


def test_a_path_without_a_suffix_is_refused_naming_the_types(tmp_path, trial):
    """Protects ``_suffix``'s message for a path without a suffix (a sampled survivor)."""
    with pytest.raises(TrialError) as exc:
        write_trial(trial, tmp_path / "out")
    text = assert_one_line(exc, "out")
    assert text.endswith("out: unknown file type (no suffix); expected .c3d, .trc or .csv"), text
    assert list(tmp_path.iterdir()) == []
