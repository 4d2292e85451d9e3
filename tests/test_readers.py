"""Tests of the Qualisys TSV, keypoint CSV and whole-body TRC readers, the built-in marker sets,
and the robustness of every text reader (strict numbers, one-line errors, special files,
bounded memory)."""

from __future__ import annotations

import csv
import os
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest
from helpers import assert_one_line

from handmodel.errors import MissingMarkerError, TrialError
from handmodel.trials.formats import load_trial, write_csv, write_trc
from handmodel.trials.markers import MarkerTrial, validate_trial
from handmodel.trials.markerset import MarkerSet

REPO = Path(__file__).resolve().parents[1]
REAL = REPO.parent / "shared" / "data" / "real"  # shared/ lies beside the checkout
if not REAL.exists():
    REAL = Path("/work/shared/data/real")
DFKI = REAL / "dfki_hand_embodiment" / "recording.tsv"
CALISCOPE = REAL / "caliscope_holistic" / "xyz_SIMPLE_HOLISTIC.csv"
needs_real = pytest.mark.skipif(
    not (DFKI.exists() and CALISCOPE.exists()), reason="real recordings not on this machine"
)

# Our labels in MediaPipe's hand order (0 wrist; 1-4 thumb CMC, MCP, IP, tip; 5-8 index MCP,
# PIP, DIP, tip; 9-12 middle; 13-16 ring; 17-20 pinky), written out from the MediaPipe docs.
MEDIAPIPE_ORDER = (
    "WRIST",
    "THUMB_CMC", "THUMB_MCP", "THUMB_IP", "THUMB_TIP",
    "INDEX_MCP", "INDEX_PIP", "INDEX_DIP", "INDEX_TIP",
    "MIDDLE_MCP", "MIDDLE_PIP", "MIDDLE_DIP", "MIDDLE_TIP",
    "RING_MCP", "RING_PIP", "RING_DIP", "RING_TIP",
    "LITTLE_MCP", "LITTLE_PIP", "LITTLE_DIP", "LITTLE_TIP",
)  # fmt: skip


def _hand_m(n_frames: int, seed: int = 0) -> np.ndarray:
    """n_frames x 21 x 3 (m): a hand-sized cloud (wrist at 0, tips ~0.19 m away), moving."""
    rng = np.random.default_rng(seed)
    base = np.zeros((21, 3))
    for k in range(1, 21):
        digit, joint = divmod(k - 1, 4)
        base[k] = (0.03 + 0.04 * joint, 0.04 - 0.02 * digit, 0.0)
    base[12] = (0.19, 0.0, 0.0)  # middle tip
    drift = 0.01 * np.sin(np.linspace(0, 3, n_frames))[:, None, None]
    return base[None] + drift + rng.normal(0, 2e-4, (n_frames, 21, 3))


# Qualisys TSV --------------------------------------------------------------------------------


def _qualisys_text(pos_mm: np.ndarray, names, rate="100", frame_time=True, extra=()):
    n_frames, n_markers, _ = pos_mm.shape
    head = [
        f"NO_OF_FRAMES\t{n_frames}",
        "NO_OF_CAMERAS\t7",
        f"NO_OF_MARKERS\t{n_markers}",
        f"FREQUENCY\t{rate}",
        "NO_OF_ANALOG\t0",
        "ANALOG_FREQUENCY\t0",
        "DESCRIPTION\t--",
        "TIME_STAMP\t2021-08-26, 15:19:24.317\t1483034.68525310",
        "DATA_INCLUDED\t3D",
        *extra,
        "MARKER_NAMES\t" + "\t".join(names),
        "TRAJECTORY_TYPES\t" + "\t".join("Measured" for _ in names),
    ]
    if frame_time:
        head.append("Frame\tTime\t" + "\t".join(f"{n} {a}" for n in names for a in "XYZ") + "\t")
    rows = []
    for f in range(n_frames):
        cells = [f"{v:.3f}" if np.isfinite(v) else "nan" for v in pos_mm[f].ravel()]
        lead = [str(f + 1), f"{f / 100:.5f}"] if frame_time else []
        rows.append("\t".join(lead + cells) + "\t")
    return "\r\n".join(head + rows) + "\r\n"


@pytest.mark.parametrize("frame_time", [True, False])
def test_qualisys_reads_positions_rate_and_gaps(tmp_path, frame_time):
    pos_mm = np.round(_hand_m(20) * 1000, 3)
    pos_mm[4, 3] = np.nan
    pos_mm[7, 5] = 0.0  # older QTM writes a missing sample as 0 0 0
    path = tmp_path / "hand.tsv"
    path.write_text(_qualisys_text(pos_mm, MEDIAPIPE_ORDER, frame_time=frame_time), newline="")
    trial = load_trial(path)
    assert trial.rate_hz == 100.0 and trial.n_frames == 20 and trial.labels == MEDIAPIPE_ORDER
    gaps = np.isnan(trial.positions_m).any(axis=2)
    assert gaps[4, 3] and gaps[7, 5] and gaps.sum() == 2
    np.testing.assert_allclose(trial.positions_m[~gaps], pos_mm[~gaps] / 1000, atol=1e-12)


def test_qualisys_external_timebase_needs_a_rate(tmp_path):
    path = tmp_path / "ext.tsv"
    path.write_text(_qualisys_text(np.round(_hand_m(12) * 1000, 3), MEDIAPIPE_ORDER, rate="EXT"))
    with pytest.raises(TrialError) as exc:
        load_trial(path)
    assert_one_line(exc, "ext.tsv", "EXT", "--rate-hz")
    assert load_trial(path, rate_hz=250).rate_hz == 250.0
    fixed = tmp_path / "fixed.tsv"
    fixed.write_text(_qualisys_text(np.round(_hand_m(12) * 1000, 3), MEDIAPIPE_ORDER))
    with pytest.raises(TrialError) as exc:
        load_trial(fixed, rate_hz=250)
    assert_one_line(exc, "fixed.tsv", "--rate-hz")


@pytest.mark.parametrize(
    ("edit", "words"),
    [
        (lambda t: t.replace("NO_OF_MARKERS\t21", "NO_OF_MARKERS\t22"), ("22", "MARKER_NAMES")),
        (lambda t: t.replace("DATA_INCLUDED\t3D", "DATA_INCLUDED\t2D"), ("2D", "not 3D")),
        (lambda t: t.replace("FREQUENCY\t100\r\n", ""), ("FREQUENCY",)),
        (lambda t: t.replace("NO_OF_FRAMES\t12", "NO_OF_FRAMES\t13"), ("truncated", "13")),
        (lambda t: t[: t.rindex("\t", 0, len(t) - 40)], ("truncated",)),
        (lambda t: "FRAMES\t3\n" + t, ("not a Qualisys",)),
    ],
    ids=["marker-count", "2d", "no-frequency", "frame-count", "cut", "not-qualisys"],
)
def test_qualisys_bad_header_or_body(tmp_path, edit, words):
    path = tmp_path / "bad.tsv"
    path.write_text(
        edit(_qualisys_text(np.round(_hand_m(12) * 1000, 3), MEDIAPIPE_ORDER)), newline=""
    )
    with pytest.raises(TrialError) as exc:
        load_trial(path)
    assert_one_line(exc, "bad.tsv", *words)


@needs_real
def test_real_qualisys_glove_recording():
    trial = load_trial(DFKI, markerset="dfki-glove")
    assert trial.n_frames == 6000 and trial.rate_hz == 100.0  # README: 6000 frames at 100 Hz
    assert trial.markerset.name == "dfki-glove"
    # The README's gap counts: thumb_tip 493 frames, middle_tip 78, ring_tip 42.
    gaps = trial.missing_fraction()
    assert [round(gaps[k] * 6000) for k in ("THUMB_TIP", "MIDDLE_TIP", "RING_TIP")] == [493, 78, 42]
    # First frame of hand_top, read from the text independently: columns 3-5 of line 13, mm.
    with open(DFKI, encoding="latin-1") as handle:
        lines = handle.read().splitlines()
    names = lines[9].split("\t")[1:]
    row = lines[12].split("\t")
    k = names.index("index_middle")
    expected_m = np.array([float(v) for v in row[2 + 3 * k : 5 + 3 * k]]) / 1000
    np.testing.assert_allclose(trial.marker("INDEX_PHALANX")[0], expected_m, atol=1e-12)
    assert trial.kind("HAND_TOP") == "segment" and trial.segment("HAND_TOP") == "palm"
    assert trial.segment("THUMB_PHALANX") == "thumb_proximal"
    assert trial.segment("INDEX_PHALANX") == "index_middle"
    assert trial.segment("LITTLE_TIP") == "little_distal"
    assert trial.point_kinds["RIGHT_ELBOW"] == "skin"  # not part of the glove


@needs_real
def test_glove_validation_requires_only_its_markers():
    trial = load_trial(DFKI, markerset="dfki-glove", validate=False)
    assert not trial.has("WRIST")
    validate_trial(trial)  # no WRIST, no MCP/PIP/DIP markers: fine for this marker set
    without_tip = trial.select([lb for lb in trial.labels if lb != "INDEX_TIP"])
    with pytest.raises(MissingMarkerError) as exc:
        validate_trial(without_tip)
    assert exc.value.missing == ("INDEX_TIP",)
    with pytest.raises(MissingMarkerError):  # read as skin markers, it lacks the defaults
        load_trial(DFKI)


# Keypoint CSV (caliscope) ------------------------------------------------------------------


def _long_csv(path: Path, pos_by_id: dict[int, np.ndarray], header=None, times=None):
    header = header or ["", "sync_index", "point_id", "x_coord", "y_coord", "z_coord"]
    with open(path, "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(header + (["frame_time"] if times is not None else []))
        row = 0
        n_frames = len(next(iter(pos_by_id.values())))
        for f in range(n_frames):
            for pid, pos in pos_by_id.items():
                if np.isnan(pos[f]).any():
                    continue
                cells = [row, f, pid, *(repr(float(v)) for v in pos[f])]
                if header[0] != "":
                    cells = cells[1:]
                if times is not None:
                    cells.append(repr(float(times[f])))
                writer.writerow(cells)
                row += 1
    return path


def _both_hands(n_frames=15):
    right, left = _hand_m(n_frames, 1), _hand_m(n_frames, 2) + 0.3
    ids = {100 + i: right[:, i] for i in range(21)}
    ids.update({200 + i: left[:, i] for i in range(21)})
    ids[0] = np.zeros((n_frames, 3))  # a body point: ignored
    ids[501] = np.ones((n_frames, 3))  # a face point: ignored
    return right, left, ids


def test_keypoint_csv_chooses_the_hand_by_side(tmp_path):
    right, left, ids = _both_hands()
    ids[104][3] = np.nan  # right thumb tip absent in frame 3
    path = _long_csv(tmp_path / "xyz.csv", ids)
    for side, truth in (("right", right), ("left", left)):
        trial = load_trial(path, markerset="mediapipe", side=side, rate_hz=30)
        assert trial.labels == MEDIAPIPE_ORDER and trial.side == side
        assert trial.rate_hz == 30.0 and trial.n_frames == 15
        assert set(trial.point_kinds.values()) == {"centre"}
        gaps = np.isnan(trial.positions_m).any(axis=2)
        np.testing.assert_array_equal(truth[~gaps], trial.positions_m[~gaps])
        assert gaps.sum() == (1 if side == "right" else 0)
    with pytest.raises(TrialError) as exc:
        load_trial(path, markerset="mediapipe", rate_hz=30)
    assert_one_line(exc, "xyz.csv", "both hands", "--side")


def test_keypoint_csv_rate_from_frame_times(tmp_path):
    _, _, ids = _both_hands()
    path = _long_csv(tmp_path / "a" / "xyz.csv", ids) if (tmp_path / "a").mkdir() is None else 0
    with pytest.raises(TrialError) as exc:
        load_trial(path, side="right")
    assert_one_line(exc, "xyz.csv", "frame_time_history.csv", "--rate-hz")
    # caliscope's frame_time_history.csv beside it: 4 cameras, 1/15 s apart, small jitter.
    rng = np.random.default_rng(4)
    with open(path.with_name("frame_time_history.csv"), "w", newline="") as handle:
        w = csv.writer(handle)
        w.writerow(["sync_index", "cam_id", "frame_time"])
        for f in range(15):
            for cam in range(1, 5):
                w.writerow([f, cam, 900.0 + f / 15.0 + rng.normal(0, 1e-4)])
    assert load_trial(path, side="right").rate_hz == pytest.approx(15.0, rel=2e-3)
    # A frame_time column in the points file itself.
    timed = _long_csv(tmp_path / "timed.csv", ids, times=10 + np.arange(15) / 24.0)
    assert load_trial(timed, side="left").rate_hz == pytest.approx(24.0, rel=1e-9)


def test_keypoint_csv_is_told_by_its_header(tmp_path):
    _, _, ids = _both_hands()
    path = _long_csv(tmp_path / "points.txt", ids, header=["sync_index", "point_id", "x", "y", "z"])
    trial = load_trial(path, side="left", rate_hz=15)
    assert trial.markerset.name == "mediapipe" and trial.n_frames == 15


def test_keypoint_csv_errors(tmp_path):
    _, _, ids = _both_hands()
    path = _long_csv(tmp_path / "xyz.csv", ids)
    with pytest.raises(TrialError) as exc:
        load_trial(path, markerset="dfki-glove", side="right", rate_hz=15)
    assert_one_line(exc, "xyz.csv", "point ids", "mediapipe")
    lines = path.read_text().splitlines()
    dup = tmp_path / "dup.csv"
    dup.write_text("\n".join([*lines, lines[3]]) + "\n")
    with pytest.raises(TrialError) as exc:
        load_trial(dup, side="right", rate_hz=15)
    assert_one_line(exc, "dup.csv", "twice", "THUMB_MCP", "sync_index 0")
    only_left = _long_csv(tmp_path / "left.csv", {k: v for k, v in ids.items() if k >= 200})
    with pytest.raises(TrialError) as exc:
        load_trial(only_left, side="right", rate_hz=15)
    assert_one_line(exc, "left.csv", "right hand", "100-120")
    assert load_trial(only_left, rate_hz=15).side == "left"  # the one hand present


@needs_real
def test_real_caliscope_recording():
    # The README: 691 frames, all 21 right points in 657 frames, all left points in 663.
    complete = {}
    for side in ("right", "left"):
        trial = load_trial(CALISCOPE, markerset="mediapipe", side=side)
        assert trial.n_frames == 691 and trial.labels == MEDIAPIPE_ORDER
        complete[side] = int(trial.visible().all(axis=1).sum())
        assert trial.kind("INDEX_TIP") == "centre"
    assert complete == {"right": 657, "left": 663}
    # The rate from frame_time_history.csv, computed here the plain way: span / steps.
    with open(CALISCOPE.with_name("frame_time_history.csv")) as handle:
        rows = list(csv.DictReader(handle))
    first = np.mean([float(r["frame_time"]) for r in rows if r["sync_index"] == "0"])
    last = np.mean([float(r["frame_time"]) for r in rows if r["sync_index"] == "690"])
    assert trial.rate_hz == pytest.approx(690 / (last - first), rel=0.01)
    # One row checked against the text: sync_index 15, point 108 (right index tip).
    with open(CALISCOPE) as handle:
        row = next(
            r for r in csv.DictReader(handle) if r["sync_index"] == "15" and r["point_id"] == "108"
        )
    right = load_trial(CALISCOPE, side="right")
    expected = [float(row[k]) for k in ("x_coord", "y_coord", "z_coord")]
    np.testing.assert_array_equal(right.marker("INDEX_TIP")[15], expected)


# Whole-body markerless TRC (Pose2Sim, FreeMoCap) ---------------------------------------------

# Pose2Sim's COCO_133 skeleton: names of the right-hand keypoints, MediaPipe index 1-20 (its
# wrist is the body keypoint RWrist), copied from Pose2Sim/skeletons.py.
POSE2SIM_RIGHT = (
    "RWrist",
    "RThumb1", "RThumb", "RThumb3", "RThumb4",
    "RIndex", "RIndex2", "RIndex3", "RIndex4",
    "RMiddle1", "RMiddle2", "RMiddle3", "RMiddle4",
    "RRing1", "RRing2", "RRing3", "RRing4",
    "RPinky", "RPinky2", "RPinky3", "RPinky4",
)  # fmt: skip
BODY = ("Hip", "RShoulder", "RElbow", "LShoulder", "LElbow", "Nose")


def test_pose2sim_whole_body_trc(tmp_path):
    right, left = _hand_m(12, 3), _hand_m(12, 4) - 0.4
    left_names = tuple("L" + n[1:] for n in POSE2SIM_RIGHT)
    body = np.random.default_rng(5).normal(0, 0.3, (12, len(BODY), 3))
    labels = (*BODY, *POSE2SIM_RIGHT, *left_names)
    trial = MarkerTrial(np.concatenate([body, right, left], axis=1), labels, 30.0)
    path = write_trc(trial, tmp_path / "pose2sim.trc", units="m")
    with pytest.raises(TrialError) as exc:
        load_trial(path, markerset="mediapipe")
    assert_one_line(exc, "pose2sim.trc", "both hands", "--side")
    for side, truth in (("right", right), ("left", left)):
        loaded = load_trial(path, markerset="mediapipe", side=side)
        hand = loaded.select(MEDIAPIPE_ORDER)
        np.testing.assert_allclose(hand.positions_m, truth, atol=1e-9)
        assert loaded.side == side and hand.point_kinds == dict.fromkeys(MEDIAPIPE_ORDER, "centre")
    only_right = write_trc(trial.select((*BODY, *POSE2SIM_RIGHT)), tmp_path / "r.trc")
    assert load_trial(only_right, markerset="mediapipe").side == "right"


@pytest.mark.parametrize(
    "names",
    [
        # MediaPipe HandLandmark names, MMPose COCO-WholeBody hand names, FreeMoCap names.
        ("WRIST", "THUMB_CMC", "THUMB_MCP", "THUMB_IP", "THUMB_TIP", "INDEX_FINGER_MCP",
         "INDEX_FINGER_PIP", "INDEX_FINGER_DIP", "INDEX_FINGER_TIP", "MIDDLE_FINGER_MCP",
         "MIDDLE_FINGER_PIP", "MIDDLE_FINGER_DIP", "MIDDLE_FINGER_TIP", "RING_FINGER_MCP",
         "RING_FINGER_PIP", "RING_FINGER_DIP", "RING_FINGER_TIP", "PINKY_MCP", "PINKY_PIP",
         "PINKY_DIP", "PINKY_TIP"),
        ("right_hand_root", *(f"right_{d}{j}" for d in ("thumb", "forefinger",
         "middle_finger", "ring_finger", "pinky_finger") for j in range(1, 5))),
        tuple(f"left_hand_{n.lower()}" for n in ("WRIST", "THUMB_CMC", "THUMB_MCP", "THUMB_IP",
              "THUMB_TIP", "INDEX_FINGER_MCP", "INDEX_FINGER_PIP", "INDEX_FINGER_DIP",
              "INDEX_FINGER_TIP", "MIDDLE_FINGER_MCP", "MIDDLE_FINGER_PIP", "MIDDLE_FINGER_DIP",
              "MIDDLE_FINGER_TIP", "RING_FINGER_MCP", "RING_FINGER_PIP", "RING_FINGER_DIP",
              "RING_FINGER_TIP", "PINKY_MCP", "PINKY_PIP", "PINKY_DIP", "PINKY_TIP")),
    ],
    ids=["mediapipe", "mmpose", "freemocap"],
)  # fmt: skip
def test_mediapipe_names_of_other_tools(tmp_path, names):
    truth = _hand_m(12, 6)
    path = write_trc(MarkerTrial(truth, names, 60.0), tmp_path / "hand.trc")
    trial = load_trial(path, markerset="mediapipe")
    assert trial.labels == MEDIAPIPE_ORDER
    np.testing.assert_allclose(trial.positions_m, truth, atol=1e-9)


# Marker sets -----------------------------------------------------------------------------


def test_builtin_marker_sets_and_kinds(tmp_path):
    keypoints = MarkerSet.resolve("keypoints")
    assert keypoints.kind("INDEX_PIP") == "centre" and keypoints.required == MEDIAPIPE_ORDER
    assert MarkerSet.resolve(None).kind("INDEX_PIP") == "skin"
    path = write_trc(MarkerTrial(_hand_m(12), MEDIAPIPE_ORDER, 60.0), tmp_path / "kp.trc")
    trial = load_trial(path, markerset="keypoints")
    assert set(trial.point_kinds.values()) == {"centre"} and trial.markerset.name == "keypoints"
    assert set(load_trial(path).point_kinds.values()) == {"skin"}
    with pytest.raises(TrialError) as exc:
        load_trial(path, markerset="openpose-body")
    assert_one_line(exc, "openpose-body", "mediapipe", "dfki-glove")


def test_glove_segments_are_links_of_the_model(right_params):
    import xml.etree.ElementTree as ET

    from handmodel.hand.template import render_urdf

    links = {link.get("name") for link in ET.fromstring(render_urdf(right_params)).iter("link")}
    glove = MarkerSet.resolve("dfki-glove")
    assert set(glove.required) == {"HAND_TOP", "HAND_LEFT", "HAND_RIGHT"} | {
        f"{d}_{j}"
        for d in ("THUMB", "INDEX", "MIDDLE", "RING", "LITTLE")
        for j in ("PHALANX", "TIP")
    }
    for label in glove.required:
        assert glove.kind(label) == "segment"
        assert glove.segment(label) in links, label


def test_toml_marker_set_with_kinds_and_segments(tmp_path):
    toml = tmp_path / "lab.toml"
    toml.write_text(
        'name = "lab-glove"\nrequired = ["HAND_TOP", "INDEX_TIP"]\n'
        '[markers]\nHAND_TOP = "RHT"\nINDEX_TIP = "RIT"\n'
        '[kinds]\nHAND_TOP = "segment"\nINDEX_TIP = "segment"\n'
        '[segments]\nHAND_TOP = "palm"\nINDEX_TIP = "index_distal"\n'
    )
    mset = MarkerSet.resolve(toml)
    assert mset.name == "lab-glove" and mset.segment("INDEX_TIP") == "index_distal"
    assert mset.required == ("HAND_TOP", "INDEX_TIP")
    assert MarkerSet.resolve(str(toml)).mapping == {"RHT": "HAND_TOP", "RIT": "INDEX_TIP"}
    for text, words in (
        ('[markers]\nWRIST = "W"\n[kinds]\nWRIST = "bone"\n', ("bone", "skin")),
        ('[markers]\nWRIST = "W"\n[kinds]\nWRIST = "segment"\n', ("WRIST", "without a segment")),
        ('[markers]\nWRIST = "W"\n[segments]\nWRIST = "ulna"\n', ("ulna", "link")),
    ):
        bad = tmp_path / "bad.toml"
        bad.write_text(text)
        with pytest.raises(TrialError) as exc:
            MarkerSet.resolve(bad)
        assert_one_line(exc, "bad.toml", *words)


# Strict numbers, one-line errors ------------------------------------------------------------

BAD_CELLS = ["1_000", "0x10", "inf", "-Infinity", "1e999", "١٢", "1,5", "12abc", "--1"]


def _trial(n_frames=12):
    return MarkerTrial(_hand_m(n_frames), MEDIAPIPE_ORDER, 60.0)


def _replace_cell(text: str, line_index: int, column: int, value: str, sep: str) -> str:
    lines = text.split("\n")
    fields = lines[line_index].split(sep)
    fields[column] = value
    lines[line_index] = sep.join(fields)
    return "\n".join(lines)


@pytest.mark.parametrize("cell", BAD_CELLS)
@pytest.mark.parametrize("fmt", ["trc", "csv", "tsv"])
def test_bad_cell_names_file_line_frame_and_marker(tmp_path, fmt, cell):
    col = 2 + 3 * MEDIAPIPE_ORDER.index("INDEX_DIP") + 1  # INDEX_DIP Y, frame index 7
    if fmt == "trc":
        text = write_trc(_trial(), tmp_path / "good.trc").read_text()
        text, sep, line = text, "\t", 6 + 7
    elif fmt == "csv":
        text = write_csv(_trial(), tmp_path / "good.csv").read_text()
        sep, line = ",", 1 + 7
        cell = f'"{cell}"' if "," in cell else cell
    else:
        text = _qualisys_text(np.round(_hand_m(12) * 1000, 3), MEDIAPIPE_ORDER)
        text, sep, line = text.replace("\r\n", "\n"), "\t", 12 + 7
    path = tmp_path / f"bad.{fmt}"
    path.write_text(_replace_cell(text, line, col, cell, sep), encoding="utf-8")
    with pytest.raises(TrialError) as exc:
        load_trial(path, units="m" if fmt == "csv" else None)
    assert_one_line(exc, f"bad.{fmt}", f"line {line + 1}", "frame index 7", "INDEX_DIP", "Y")


@pytest.mark.parametrize("cell", BAD_CELLS[:6])
def test_bad_cell_in_keypoint_csv(tmp_path, cell):
    _, _, ids = _both_hands()
    path = _long_csv(tmp_path / "xyz.csv", ids)
    lines = path.read_text().splitlines()
    k = next(i for i, ln in enumerate(lines) if ln.split(",")[1:3] == ["4", "107"])
    fields = lines[k].split(",")
    fields[4] = cell
    lines[k] = ",".join(fields)
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    with pytest.raises(TrialError) as exc:
        load_trial(path, side="right", rate_hz=15)
    assert_one_line(exc, "xyz.csv", f"line {k + 1}", "sync_index 4", "INDEX_DIP", "y")


@pytest.mark.parametrize("gap", ["", "nan", "NaN", " nan "])
def test_nan_and_empty_cells_are_gaps(tmp_path, gap):
    text = write_trc(_trial(), tmp_path / "good.trc").read_text()
    col = 2 + 3 * MEDIAPIPE_ORDER.index("RING_TIP")
    for axis in range(3):
        text = _replace_cell(text, 6 + 2, col + axis, gap, "\t")
    path = tmp_path / "gap.trc"
    path.write_text(text)
    trial = load_trial(path)
    gaps = np.isnan(trial.positions_m).any(axis=2)
    assert gaps[2, MEDIAPIPE_ORDER.index("RING_TIP")] and gaps.sum() == 1


def test_a_cell_of_1e30_names_marker_and_frame(tmp_path):
    text = write_trc(_trial(), tmp_path / "good.trc").read_text()
    col = 2 + 3 * MEDIAPIPE_ORDER.index("MIDDLE_PIP")
    path = tmp_path / "huge.trc"
    path.write_text(_replace_cell(text, 6 + 4, col, "1e30", "\t"))
    with pytest.raises(TrialError) as exc:
        load_trial(path)
    assert_one_line(exc, "huge.trc", "MIDDLE_PIP", "frame index 4")


def test_newline_in_a_csv_value_stays_on_one_line(tmp_path):
    text = write_csv(_trial(), tmp_path / "good.csv").read_text()
    col = 2 + 3 * MEDIAPIPE_ORDER.index("THUMB_IP")
    path = tmp_path / "nl.csv"
    path.write_text(_replace_cell(text, 3, col, '"0.1\nrm -rf /"', ","))
    with pytest.raises(TrialError) as exc:
        load_trial(path, units="m")
    text = assert_one_line(exc, "nl.csv", "THUMB_IP", "frame index 2")
    assert "\\n" in text  # shown escaped
    header = tmp_path / "label.csv"
    header.write_text('frame,time,"WR\nIST_X",WRIST_Y,WRIST_Z\n0,0,1,2,3\n1,0.1,1,2,3\n')
    with pytest.raises(TrialError) as exc:
        load_trial(header, units="m")
    assert_one_line(exc, "label.csv", "control character")


# Special files, memory ----------------------------------------------------------------------


def test_fifo_is_refused_at_once(tmp_path):
    fifo = tmp_path / "trial.trc"
    os.mkfifo(fifo)
    result: dict = {}

    def read():
        try:
            load_trial(fifo)
        except TrialError as exc:
            result["error"] = exc

    worker = threading.Thread(target=read, daemon=True)
    worker.start()
    worker.join(10)
    if worker.is_alive():  # unblock the reader before failing
        with open(fifo, "w"):
            pass
        pytest.fail("load_trial blocked on a FIFO")
    assert "FIFO" in str(result["error"]) and "\n" not in str(result["error"])


@pytest.mark.parametrize("target", ["/dev/zero", "/dev/urandom"])
def test_devices_and_links_to_them_are_refused(tmp_path, target):
    link = tmp_path / "zero.trc"
    link.symlink_to(target)
    for path in (Path(target), link):
        with pytest.raises(TrialError) as exc:
            load_trial(path)
        assert_one_line(exc, path.name, "device", "regular file")


def _peak_rss_mb(code: str, *args: str) -> float:
    probe = (
        "import resource, subprocess, sys\n"
        "subprocess.run([sys.executable, '-c', sys.argv[1], *sys.argv[2:]])\n"
        "print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss)\n"
    )
    env = dict(os.environ, PYTHONPATH=str(REPO))
    out = subprocess.run(
        [sys.executable, "-c", probe, code, *args],
        capture_output=True,
        text=True,
        check=True,
        env=env,
        timeout=120,
    )
    return int(out.stdout.split()[-1]) / 1024.0


def test_a_120_mb_single_line_trc_is_refused_without_reading_it(tmp_path):
    path = tmp_path / "one_line.trc"
    with open(path, "wb") as handle:
        handle.write(b"PathFileType\t4\t(X/Y/Z)\tone_line.trc\n")
        handle.write(b"1\t" * (60 * 1024 * 1024))  # 120 MB without a newline
    code = (
        "import sys\nfrom handmodel.trials.formats import load_trial\nfrom handmodel.errors import "
        "TrialError\ntry:\n    load_trial(sys.argv[1])\nexcept TrialError as e:\n"
        "    print('REFUSED', e)\n"
    )
    baseline = _peak_rss_mb("import handmodel.trials.formats")
    peak = _peak_rss_mb(code, str(path))
    assert peak - baseline < 40, f"{peak:.0f} MB peak against {baseline:.0f} MB for the import"
    with pytest.raises(TrialError) as exc:
        load_trial(path)
    assert_one_line(exc, "one_line.trc", "line 2", "longer than")


# Command line --------------------------------------------------------------------------------


def test_cli_takes_builtin_marker_sets_and_a_rate(tmp_path, capsys):
    from handmodel.apps.cli import main

    _, _, ids = _both_hands()
    path = _long_csv(tmp_path / "xyz.csv", ids)
    out = tmp_path / "fit"
    rc = main(
        [
            "fit",
            str(path),
            "--markerset",
            "mediapipe",
            "--rate-hz",
            "15",
            "--out",
            str(out),
            "--quiet",
        ]
    )
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "\n" not in err and "both hands" in err and "--side" in err
    trc = write_trc(_trial(), tmp_path / "t.trc")
    rc = main(["fit", str(trc), "--rate-hz", "15", "--out", str(out), "--quiet"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "\n" not in err and "--rate-hz" in err
    rc = main(["fit", str(trc), "--markerset", "vicon-plug-in-gait", "--out", str(out)])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "\n" not in err and "mediapipe" in err
    assert not out.exists()


# Every refusal of the handmodel CSV and TRC readers (sampled survivors of `make mutation`) ---


def _edit_lines(edit):
    def apply(text: str) -> str:
        lines = text.split("\n")
        edit(lines)
        return "\n".join(lines)

    return apply


def _set_line(i: int, make):
    return _edit_lines(lambda lines: lines.__setitem__(i, make(lines[i])))


def _set_trc_header(key: str, value: str):
    def edit(lines):
        values = lines[2].split("\t")
        values[lines[1].split("\t").index(key)] = value
        lines[2] = "\t".join(values)

    return _edit_lines(edit)


def _set_csv_time(i: int, value: str):
    return _set_line(i, lambda line: ",".join([line.split(",")[0], value, *line.split(",")[2:]]))


# (case, edit of a good 12-frame, 21-marker file's text, the message after the file's name)
CSV_REFUSALS = [
    ("empty", lambda t: "", "is empty"),
    ("header", lambda t: t.replace("frame,time", "index,time", 1),
     "is not a handmodel CSV file (the header must start with frame,time)"),
    ("columns", _set_line(0, lambda h: h + ",EXTRA_X"),
     "has 64 coordinate columns, not a multiple of three (LABEL_X,_Y,_Z)"),
    ("triple", lambda t: t.replace("WRIST_Y", "THUMB_Y", 1),
     "columns 'WRIST_X, THUMB_Y, WRIST_Z' are not LABEL_X, LABEL_Y, LABEL_Z of one marker"),
    ("one row", lambda t: "\n".join(t.split("\n")[:2]) + "\n",
     "needs at least two rows to tell the sampling rate from the time"),
    ("no time", _set_csv_time(2, ""),
     "has a missing value in the time column at frame index 1 (0-based)"),
    ("time back", _set_csv_time(3, "0.0"),
     "has a time column that does not increase (at frame index 2, 0-based)"),
    ("uneven", _set_csv_time(4, "0.06"),
     "has unevenly spaced times (dropped frames? first at frame index 3, 0-based)"),
    ("long row", _set_line(3, lambda r: r + ",1.0"),
     "line 4 has 66 fields, more than the 65 expected"),
    ("short row", _set_line(3, lambda r: ",".join(r.split(",")[:10])),
     "line 4 has 10 of 65 fields"),
    ("cut", lambda t: t.rstrip("\n").rsplit(",", 55)[0],
     "is truncated (its last line 13 has 10 of 65 fields)"),
]  # fmt: skip
TRC_REFUSALS = [
    ("four lines", lambda t: "\n".join(t.split("\n")[:4]),
     "is a truncated TRC file (the TRC header needs five lines)"),
    ("no rate", _set_line(1, lambda k: k.replace("DataRate", "Rate", 1)),
     "has a TRC header without DataRate on line 2"),
    ("rate word", _set_trc_header("DataRate", "fast"), "line 3, DataRate: 'fast' is not a number"),
    ("rate empty", _set_trc_header("DataRate", ""), "line 3 has no value for DataRate"),
    ("rate 0", _set_trc_header("DataRate", "0"), "has an invalid DataRate of 0 Hz on line 3"),
    ("markers -2", _set_trc_header("NumMarkers", "-2"), "line 3 has an invalid NumMarkers '-2'"),
    ("frames word", _set_trc_header("NumFrames", "many"),
     "line 3, NumFrames: 'many' is not a number"),
    ("markers empty", _set_trc_header("NumMarkers", ""), "line 3 has no value for NumMarkers"),
    ("no units", _set_line(1, lambda k: k.replace("Units", "Unit", 1)),
     "the file does not say its units; pass --units m, cm or mm"),
    ("markers 22", _set_trc_header("NumMarkers", "22"), "declares 22 markers but line 4 names 21"),
    ("frames 13", _set_trc_header("NumFrames", "13"),
     "is a truncated TRC file (the header declares 13 frames, 12 were read)"),
    ("axes", _set_line(4, lambda a: "\t\tA1\tB1"),
     "is not a TRC file (line 5 does not name the axes X1 Y1 Z1 ...)"),
    ("Frame#", _set_line(3, lambda h: h.replace("Frame#", "Index", 1)),
     "is not a TRC file (line 4 does not start with Frame#)"),
    ("long row", _set_line(8, lambda r: r + "\t1.0"),
     "line 9 has 66 fields, more than the 65 expected"),
    ("cut", lambda t: t.rstrip("\n").rsplit("\t", 55)[0],
     "is truncated (its last line 18 has 10 of 65 fields)"),
]  # fmt: skip


@pytest.mark.parametrize(
    "suffix, edit, message",
    [(".csv", e, m) for _, e, m in CSV_REFUSALS] + [(".trc", e, m) for _, e, m in TRC_REFUSALS],
    ids=[f"csv-{c}" for c, _, _ in CSV_REFUSALS] + [f"trc-{c}" for c, _, _ in TRC_REFUSALS],
)
def test_every_refusal_of_the_csv_and_trc_readers_says_what_is_wrong(
    tmp_path, suffix, edit, message
):
    """Protects the messages of the handmodel CSV and TRC readers (several were sampled
    survivors of ``make mutation``): each bad file ends in one sentence, the file's name then
    what is wrong with it, and where (line, frame index, header key, column)."""
    writer = write_csv if suffix == ".csv" else write_trc
    good = writer(_trial(), tmp_path / f"good{suffix}").read_text()
    path = tmp_path / f"bad{suffix}"
    path.write_text(edit(good), encoding="utf-8")
    with pytest.raises(TrialError) as exc:
        load_trial(path, units="m" if suffix == ".csv" else None)
    text = assert_one_line(exc, f"bad{suffix}")
    assert text.endswith(f"bad{suffix}: {message}"), text


def test_every_refusal_of_load_trials_arguments_names_the_file_and_the_argument(
    tmp_path, monkeypatch
):
    """Protects ``load_trial``'s checks of its arguments (sampled survivors of ``make
    mutation`` dropped a message's file or its words): a bad side or rate, a rate for a file
    that states its own, and a marker set without point ids for a keypoint CSV, named by its
    name, its file or as the one given."""
    monkeypatch.chdir(tmp_path)  # marker-set files by short relative names
    trc = write_trc(_trial(), tmp_path / "hand.trc")
    _, _, ids = _both_hands()
    keypoints = _long_csv(tmp_path / "xyz.csv", ids)
    Path("lab.toml").write_text('[markers]\nWRIST = "W"\n')
    no_ids = "is a keypoint CSV (points by id) but the marker set {} has no point ids; use " \
        "--markerset mediapipe"  # fmt: skip
    cases = [
        (trc, dict(side="up"), "side must be right or left, not 'up'"),
        (trc, dict(rate_hz="fast"), "the rate 'fast' is not a number"),
        (trc, dict(rate_hz=-3), "the rate must be a positive number of Hz, not -3"),
        (keypoints, dict(rate_hz=0), "the rate must be a positive number of Hz, not 0"),
        (keypoints, dict(rate_hz=1e6 + 1), "the rate must be a positive number of Hz, not 1e+06"),
        (trc, dict(rate_hz=15), "states its own rate; --rate-hz applies only to keypoint CSV "
         "files and Qualisys exports without one"),
        (keypoints, dict(markerset="dfki-glove"), no_ids.format("'dfki-glove'")),
        (keypoints, dict(markerset=Path("lab.toml")), no_ids.format("'lab.toml'")),
        (keypoints, dict(markerset=MarkerSet(mapping={"W": "WRIST"})), no_ids.format("'given'")),
    ]  # fmt: skip
    for path, kwargs, message in cases:
        if path == keypoints:
            kwargs = {"side": "right", "rate_hz": 15, **kwargs}
        with pytest.raises(TrialError) as exc:
            load_trial(path, **kwargs)
        text = assert_one_line(exc, path.name)
        assert text.endswith(f"{path.name}: {message}"), text
    assert load_trial(keypoints, side="right", rate_hz=1e6).rate_hz == 1e6  # the upper bound
