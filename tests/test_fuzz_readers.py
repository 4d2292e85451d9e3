"""Fuzz tests of the text readers (TRC, handmodel CSV, keypoint CSV, Qualisys TSV).

Hypothesis mutates valid files (flipped, deleted and inserted bytes, cut ends, replaced cells
and lines, hostile tokens such as ``1_000``, ``inf``, quotes, NULs, huge counts) and checks that
``load_trial`` either reads the file or raises a TrialError with a one-line message: never
another exception, never a hang. Derandomized and bounded (a fixed number of examples per
reader, no deadline per example), so every run tries the same cases in a few seconds.
"""

from __future__ import annotations

import csv
import io
from pathlib import Path
from tempfile import TemporaryDirectory

import numpy as np
import pytest

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from handmodel.errors import TrialError  # noqa: E402
from handmodel.trials.formats import load_trial, write_csv, write_trc  # noqa: E402
from handmodel.trials.markers import MarkerTrial  # noqa: E402

LABELS = (
    "WRIST",
    *(f"{d}_{j}" for d in ("THUMB",) for j in ("CMC", "MCP", "IP", "TIP")),
    *(
        f"{d}_{j}"
        for d in ("INDEX", "MIDDLE", "RING", "LITTLE")
        for j in ("MCP", "PIP", "DIP", "TIP")
    ),
)
N_FRAMES = 12
EXAMPLES = 120

FUZZ = settings(
    max_examples=EXAMPLES,
    derandomize=True,
    deadline=None,
    database=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)

TOKENS = [
    b"1_000", b"0x10", b"inf", b"-inf", b"nan", b"NaN", b"1e999", b"-1e308", b"\x00", b"\t",
    b",", b'"', b"\n", b"\r", b"\r\n", b"", b" ", b"\xff\xfe", b"\xe2\x80\xae", b"\x1b[31m",
    b"99999999999999999999", b"-1", b"0", b"EXT", b"2D", b"sync_index", b"point_id",
    b"PathFileType", b"NO_OF_FRAMES", b"MARKER_NAMES", b"Frame#", b"../../x", b"1e30",
]  # fmt: skip


def _hand_m() -> np.ndarray:
    rng = np.random.default_rng(0)
    base = np.zeros((21, 3))
    for k in range(1, 21):
        digit, joint = divmod(k - 1, 4)
        base[k] = (0.03 + 0.04 * joint, 0.04 - 0.02 * digit, 0.0)
    base[12] = (0.19, 0.0, 0.0)
    return base[None] + rng.normal(0, 1e-3, (N_FRAMES, 21, 3))


def _written(writer, suffix: str) -> bytes:
    with TemporaryDirectory() as tmp:
        trial = MarkerTrial(_hand_m(), LABELS, 60.0)
        return writer(trial, Path(tmp) / f"t{suffix}").read_bytes()


def _trc() -> bytes:
    return _written(write_trc, ".trc")


def _csv() -> bytes:
    return _written(write_csv, ".csv")


def _keypoint_csv() -> bytes:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["", "sync_index", "point_id", "x_coord", "y_coord", "z_coord", "frame_time"])
    pos = _hand_m()
    row = 0
    for f in range(N_FRAMES):
        for i in range(21):
            for offset, shift in ((100, 0.0), (200, 0.3)):
                xyz = (f"{v + shift:.6f}" for v in pos[f, i])
                w.writerow([row, f, offset + i, *xyz, f"{100 + f / 15:.6f}"])
                row += 1
    return buf.getvalue().encode()


def _qualisys() -> bytes:
    pos = np.round(_hand_m() * 1000, 3)
    names = [lb.lower() for lb in LABELS]
    lines = [
        f"NO_OF_FRAMES\t{N_FRAMES}", "NO_OF_CAMERAS\t7", "NO_OF_MARKERS\t21", "FREQUENCY\t100",
        "NO_OF_ANALOG\t0", "DESCRIPTION\t--", "DATA_INCLUDED\t3D",
        "MARKER_NAMES\t" + "\t".join(names),
        "Frame\tTime\t" + "\t".join(f"{n} {a}" for n in names for a in "XYZ"),
    ]  # fmt: skip
    for f in range(N_FRAMES):
        lines.append(
            "\t".join([str(f + 1), f"{f / 100:.5f}", *(f"{v:.3f}" for v in pos[f].ravel())])
        )
    return ("\r\n".join(lines) + "\r\n").encode()


SEEDS = {"trc": _trc, "csv": _csv, "keypoint.csv": _keypoint_csv, "tsv": _qualisys}


@st.composite
def mutated(draw, seed: bytes) -> bytes:
    """The seed file with a few random edits."""
    data = bytearray(seed)
    rnd = draw(st.randoms(use_true_random=False))  # positions spread over the whole file
    for _ in range(draw(st.integers(1, 4))):
        kind = draw(st.sampled_from(["flip", "delete", "insert", "cut", "token", "line"]))
        pos = rnd.randrange(max(1, len(data)))
        if kind == "flip" and data:
            data[pos] = draw(st.integers(0, 255))
        elif kind == "delete":
            del data[pos : pos + draw(st.integers(1, 64))]
        elif kind == "insert":
            data[pos:pos] = draw(st.binary(min_size=1, max_size=16))
        elif kind == "cut":
            del data[pos:]
        elif kind == "token":
            token = draw(st.sampled_from(TOKENS))
            end = pos + draw(st.integers(0, 8))
            data[pos:end] = token
        else:  # replace a whole line with text of random cells
            lines = bytes(data).split(b"\n")
            k = rnd.randrange(len(lines))
            cells = draw(st.lists(st.sampled_from(TOKENS), min_size=0, max_size=8))
            lines[k] = draw(st.sampled_from([b"\t", b","])).join(cells)
            data = bytearray(b"\n".join(lines))
    return bytes(data)


def _check(path, data: bytes, **kwargs) -> None:
    path.write_bytes(data)
    try:
        load_trial(path, **kwargs)
    except TrialError as exc:
        assert "\n" not in str(exc) and "\r" not in str(exc), repr(str(exc))


@pytest.mark.parametrize("name", list(SEEDS))
def test_seed_files_are_valid(tmp_path, name):
    kwargs = _kwargs(name)
    path = tmp_path / f"seed.{name}"
    path.write_bytes(SEEDS[name]())
    assert load_trial(path, **kwargs).n_frames == N_FRAMES


def _kwargs(name: str) -> dict:
    if name == "csv":
        return {"units": "m"}
    if name == "keypoint.csv":
        return {"side": "right"}
    return {}


def _fuzz(name: str):
    seed = SEEDS[name]()
    kwargs = _kwargs(name)

    @FUZZ
    @given(data=mutated(seed))
    def run(tmp_path_factory, data):
        path = tmp_path_factory.mktemp("fuzz") / f"f.{name}"
        _check(path, data, **kwargs)

    return run


@pytest.mark.parametrize("name", list(SEEDS))
def test_fuzz_reader(tmp_path_factory, name):
    _fuzz(name)(tmp_path_factory)


@FUZZ
@given(data=st.binary(max_size=2000), suffix=st.sampled_from([".trc", ".csv", ".tsv", ".txt"]))
def test_fuzz_random_bytes(tmp_path_factory, data, suffix):
    _check(tmp_path_factory.mktemp("bytes") / f"r{suffix}", data)
