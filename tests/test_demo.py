"""Tests of ``handmodel demo``: every file it lists exists and is what it claims to be."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from handmodel.apps.cli import main
from handmodel.hand.parameters import HandParameters
from handmodel.names import DIGITS

# The demo (a session fixture, 40 s) runs once: both of its files on one worker.
pytestmark = pytest.mark.xdist_group("demo")

SUBJECTS = [f"S{i:02d}" for i in range(1, 6)]
CELL = re.compile(r"^(\d+\.\d) \((\d+\.\d)\)$")


@pytest.fixture(scope="module")
def listed(demo_run, demo_dir) -> list[Path]:
    """The paths printed after ``files:``."""
    lines = demo_run.stdout.splitlines()
    assert "files:" in lines, demo_run.stdout
    rest = lines[lines.index("files:") + 1 :]
    paths = [Path(line.strip()) for line in rest if line.startswith("  ") and line.strip()]
    assert paths
    return paths


def _of_kind(paths: list[Path], suffix: str) -> dict[str, Path]:
    return {p.name[: -len(suffix)]: p for p in paths if p.name.endswith(suffix)}


def test_demo_succeeds_and_lists_existing_files(demo_run, listed):
    assert demo_run.rc == 0
    assert "Traceback" not in demo_run.stderr
    missing = [p for p in listed if not p.is_file() or p.stat().st_size == 0]
    assert not missing, f"listed but missing or empty: {missing}"
    assert len(set(listed)) == len(listed)
    assert all(demo_run.out in p.parents for p in listed)
    names = {p.name for p in listed}
    for sid in SUBJECTS:
        for name in (
            f"{sid}.urdf",
            f"{sid}.mjcf.xml",
            f"{sid}.params.json",
            f"{sid}.html",
            f"{sid}.trc",
        ):
            assert name in names, name
    assert {"table2.md", "table2.png"} <= names
    leftovers = [p for p in demo_run.out.rglob("*") if p.is_file() and p.name.endswith(".tmp")]
    assert not leftovers


def test_every_urdf_passes_check_urdf(listed):
    exe = Path(sys.executable).with_name("check_urdf")
    if not exe.exists():
        pytest.skip("check_urdf (urdfdom) is not installed beside the interpreter")
    urdfs = _of_kind(listed, ".urdf")
    assert sorted(urdfs) == SUBJECTS
    for sid, path in urdfs.items():
        proc = subprocess.run([str(exe), str(path)], capture_output=True, text=True, timeout=60)
        assert proc.returncode == 0, f"{sid}: {proc.stdout} {proc.stderr}"
        assert "Successfully Parsed XML" in proc.stdout
        assert "root Link: forearm" in proc.stdout


def test_every_mjcf_compiles_in_mujoco(listed):
    mujoco = pytest.importorskip("mujoco")
    from handmodel.hand.model import HandModel

    mjcfs = _of_kind(listed, ".mjcf.xml")
    assert sorted(mjcfs) == SUBJECTS
    for sid, path in mjcfs.items():
        m = mujoco.MjModel.from_xml_path(str(path))
        tips = [n for n in (m.site(i).name for i in range(m.nsite)) if n.endswith("_tip")]
        assert sorted(tips) == sorted(f"{d}_tip" for d in DIGITS), sid
        assert m.njnt == 25
        # at q = 0 the MJCF's tips sit where the subject's URDF puts them (relative to the palm)
        data = mujoco.MjData(m)
        mujoco.mj_forward(m, data)
        palm = m.body("palm").id
        R, o = data.xmat[palm].reshape(3, 3), data.xpos[palm]
        got = np.array([R.T @ (data.site(f"{d}_tip").xpos - o) for d in DIGITS])
        urdf = HandModel.from_urdf(path.with_name(f"{sid}.urdf"))
        np.testing.assert_allclose(got, urdf.fingertips(np.zeros(25)), atol=1e-6)


def test_every_params_file_loads(listed, demo_dir):
    params = _of_kind(listed, ".params.json")
    assert sorted(params) == SUBJECTS
    for sid, path in params.items():
        p = HandParameters.load(path)
        assert p.subject == sid and p.side == "right"
        truth = HandParameters.load(demo_dir / "trials" / f"{sid}.truth.json")
        assert truth.subject == sid and truth.source == "synth"
        for d in DIGITS:  # a sanity bound only; accuracy is a benchmark
            err = np.subtract(p.digit(d).lengths_m, truth.digit(d).lengths_m)
            assert np.abs(err).max() < 0.005, (sid, d, err)


def test_every_viewer_page_is_html_of_its_subject(listed):
    pages = _of_kind(listed, ".html")
    assert sorted(pages) == SUBJECTS
    for sid, path in pages.items():
        text = path.read_text(encoding="utf-8")
        assert len(text) > 10_000
        assert text.lstrip().lower().startswith(("<!doctype html", "<html")), sid
        assert sid in text and "</html>" in text.lower()


def _table(text: str) -> dict[str, list[str]]:
    rows = {}
    for line in text.splitlines():
        if line.startswith("|") and not line.startswith("|---"):
            cells = [c.strip() for c in line.strip().strip("|").split("|")]
            rows[cells[0]] = cells[1:]
    return rows


def test_table2_markdown(demo_dir):
    rows = _table((demo_dir / "table2.md").read_text(encoding="utf-8"))
    head = rows.pop("hand model")
    assert head[:5] == list(DIGITS)
    paper = rows["proposed (ESM), paper"]
    assert paper[:5] == ["n/a", "2.2 (2.5)", "3.6 (3.2)", "3.1 (2.8)", "1.8 (1.5)"]
    assert paper[5] == "2.7"
    santos = rows["SANTOS (Buchholz), paper"]
    assert santos[:5] == ["n/a", "5.4 (3.2)", "6.3 (3.7)", "5.7 (1.5)", "5.9 (1.3)"]
    assert santos[5] == "5.8"
    ours = [r for r in rows if "paper" not in r]
    assert len(ours) == 3, rows
    for row in ours:
        assert all(CELL.match(c) for c in rows[row][:5]), rows[row]


def test_table2_rows_pool_the_subject_evaluations(demo_dir):
    """Our rows are the frame-pooled mean (SD): recomputed from the per-subject JSON files."""
    rows = _table((demo_dir / "table2.md").read_text(encoding="utf-8"))
    evals = [json.loads((demo_dir / "evaluation" / f"{s}.json").read_text()) for s in SUBJECTS]
    labels = {"model": "fitted", "baseline": "SANTOS / Buchholz (ours)", "oracle": "oracle"}
    for key, label in labels.items():
        (row,) = [r for r in rows if r.startswith(label)]
        means = []
        for k, d in enumerate(DIGITS):
            cells = [e[key]["digits"][d] for e in evals]
            n = sum(c["n"] for c in cells)
            mean = sum(c["mean_mm"] * c["n"] for c in cells) / n
            var = sum(c["n"] * (c["sd_mm"] ** 2 + c["mean_mm"] ** 2) for c in cells) / n - mean**2
            got_mean, got_sd = (float(v) for v in CELL.match(rows[row][k]).groups())
            assert got_mean == pytest.approx(mean, abs=0.051), (key, d)
            assert got_sd == pytest.approx(np.sqrt(var), abs=0.051), (key, d)
            means.append(mean)
        assert float(rows[row][5]) == pytest.approx(np.mean(means[1:]), abs=0.006)
        assert float(rows[row][6]) == pytest.approx(np.mean(means), abs=0.006)


def test_table2_figure_is_a_png(demo_dir):
    from PIL import Image

    path = demo_dir / "table2.png"
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with Image.open(path) as im:
        assert im.format == "PNG" and im.width > 200 and im.height > 200


def test_second_demo_refuses_to_overwrite(demo_dir, capsys):
    before = {p: p.stat().st_mtime_ns for p in demo_dir.rglob("*") if p.is_file()}
    capsys.readouterr()
    rc = main(["demo", "--out", str(demo_dir), "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("handmodel demo: error: "), err
    named = re.search(r"error: (\S+) exists", lines[0])
    assert named, lines[0]
    assert Path(named.group(1)).is_file() and demo_dir in Path(named.group(1)).parents
    assert "--force" in lines[0]
    assert {p: p.stat().st_mtime_ns for p in demo_dir.rglob("*") if p.is_file()} == before
