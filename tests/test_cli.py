"""Tests of the ``handmodel`` command: one-line errors, --help, the pipeline, the viewer."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from handmodel.apps.cli import main
from handmodel.hand.model import HandModel
from handmodel.hand.parameters import HandParameters
from handmodel.names import DIGITS
from handmodel.trials.formats import load_trial, write_trial

RING = ("RING_MCP", "RING_PIP", "RING_DIP", "RING_TIP")
ROW = re.compile(r"^(model|baseline|oracle)\s+((?:\d+\.\d+ \(\d+\.\d+\)\s+){5})(\d+\.\d+)\s*$")


def run(capsys, *argv) -> tuple[int, str, str]:
    """``main(argv)`` in-process: exit code, stdout, stderr."""
    capsys.readouterr()
    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


def assert_one_line_error(rc: int, err: str, command: str, *names: str) -> None:
    """A non-zero exit with exactly one line on stderr that names the problem."""
    assert rc == 2, f"exit code {rc}; stderr: {err}"
    assert "Traceback" not in err
    lines = err.splitlines()
    assert len(lines) == 1, f"expected one line on stderr, got {len(lines)}: {err!r}"
    assert lines[0].startswith(f"handmodel {command}: error: "), lines[0]
    for name in names:
        assert name in lines[0], f"{name!r} not in {lines[0]!r}"


# ------------------------------------------------------------------ input files
@pytest.fixture(scope="module")
def files(tmp_path_factory) -> dict[str, Path]:
    """A simulated trial, a model, and files of the wrong kind."""
    root = tmp_path_factory.mktemp("cli")
    assert (
        main(
            [
                "synth",
                "--out",
                str(root / "trials"),
                "--subjects",
                "1",
                "--duration-s",
                "3",
                "--seed",
                "0",
            ]
        )
        == 0
    )
    trial = root / "trials" / "S01.trc"
    f = {"root": root, "trial": trial}
    f["model"] = root / "buchholz.urdf"
    assert (
        main(["export", "--hand-length", "0.19", "--hand-breadth", "0.085", "-o", str(f["model"])])
        == 0
    )
    f["params"] = HandParameters.from_buchholz(0.19, 0.085).save(root / "buchholz.params.json")
    f["missing"] = root / "missing.trc"
    f["txt"] = root / "notes.txt"
    f["txt"].write_text("wrist 1 2 3\n")
    from PIL import Image

    f["tiny_png"] = root / "tiny.c3d"
    Image.new("RGB", (8, 8), (200, 20, 20)).save(f["tiny_png"], format="PNG")
    f["png"] = root / "figure.c3d"  # a real picture (> 512 bytes), renamed
    pixels = np.random.default_rng(0).integers(0, 255, (64, 64, 3), dtype=np.uint8)
    Image.fromarray(pixels).save(f["png"], format="PNG")
    f["garbage_trc"] = root / "garbage.trc"
    f["garbage_trc"].write_text("this is not\ta marker file\n1\t2\t3\n")
    f["nul_trc"] = root / "binary.trc"
    f["nul_trc"].write_bytes(b"PathFileType\t4\t(X/Y/Z)\tx.trc\n\x00\x01\x02" * 20)
    t = load_trial(trial)
    f["noring"] = write_trial(
        t.select([lb for lb in t.labels if lb not in RING]), root / "noring.trc"
    )
    f["missing_json"] = root / "missing.json"
    f["broken_json"] = root / "broken.params.json"
    f["broken_json"].write_text("{ not json")
    f["other_json"] = root / "other.params.json"
    f["other_json"].write_text(json.dumps({"subject": "S01", "model": {}}))
    f["foreign_urdf"] = root / "foreign.urdf"
    f["foreign_urdf"].write_text('<robot name="arm"><link name="base"/></robot>\n')
    f["png_urdf"] = root / "picture.urdf"
    f["png_urdf"].write_bytes(f["png"].read_bytes())
    return f


def _trial_command(command: str, trial: Path, files: dict, tmp_path: Path) -> list:
    if command == "fit":
        return ["fit", trial, "--out", tmp_path / "fit", "--quiet"]
    if command == "evaluate":
        return ["evaluate", trial, "--model", files["model"], "--json", tmp_path / "ev.json"]
    return ["view", trial, "--model", files["model"], "--html", tmp_path / "page.html"]


TRIAL_CASES = [
    pytest.param("missing", ("no such file",), id="missing"),
    pytest.param("txt", (".txt",), id="txt"),
    pytest.param("tiny_png", ("C3D",), id="tiny_png"),
    pytest.param("png", ("not a", "C3D"), id="png"),
    pytest.param("garbage_trc", ("TRC",), id="garbage_trc"),
    pytest.param("nul_trc", ("text",), id="nul_trc"),
    pytest.param("noring", RING, id="noring"),
]


@pytest.mark.parametrize("command", ["fit", "evaluate", "view"])
@pytest.mark.parametrize(("case", "expected"), TRIAL_CASES)
def test_bad_trial_is_one_line(command, case, expected, files, tmp_path, capsys):
    trial = files[case]
    rc, _, err = run(capsys, *_trial_command(command, trial, files, tmp_path))
    assert_one_line_error(rc, err, command, trial.name, *expected)
    assert list(tmp_path.rglob("*")) == [], "an error left a file behind"


@pytest.mark.parametrize("case", ["txt", "noring"])
def test_bad_trial_in_a_subprocess(case, files, tmp_path):
    """The installed entry point (``python -m handmodel``): the same one line, no traceback."""
    trial = files[case]
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "handmodel",
            "view",
            str(trial),
            "--model",
            str(files["model"]),
            "--no-browser",
        ],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=tmp_path,
    )
    assert_one_line_error(proc.returncode, proc.stderr, "view", trial.name)
    assert proc.stdout == ""


MODEL_CASES = {
    "missing_json": ("no such file",),
    "txt": (".txt",),
    "broken_json": ("JSON",),
    "other_json": ("HandParameters",),
    "foreign_urdf": ("handmodel",),
    "png_urdf": ("URDF",),
}


@pytest.mark.parametrize("command", ["evaluate", "view", "export"])
@pytest.mark.parametrize("case", list(MODEL_CASES))
def test_bad_model_is_one_line(command, case, files, tmp_path, capsys):
    model = files[case]
    if command == "export":
        argv = ["export", "--params", model, "-o", tmp_path / "x.urdf"]
    else:
        argv = [command, files["trial"], "--model", model]
        argv += ["--html", tmp_path / "p.html"] if command == "view" else []
    rc, _, err = run(capsys, *argv)
    assert_one_line_error(rc, err, command, model.name, *MODEL_CASES[case])
    assert list(tmp_path.iterdir()) == []


def test_other_errors_are_one_line(files, tmp_path, capsys):
    rc, _, err = run(capsys, "synth", "--out", tmp_path, "--subjects", "0")
    assert_one_line_error(rc, err, "synth", "--subjects")
    rc, _, err = run(capsys, "export", "-o", tmp_path / "x.urdf")
    assert_one_line_error(rc, err, "export", "--params", "--hand-length")
    rc, _, err = run(
        capsys, "export", "--hand-length", "190", "--hand-breadth", "85", "-o", tmp_path / "x.urdf"
    )
    assert_one_line_error(rc, err, "export", "hand_length_m", "metres")
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    rc, _, err = run(
        capsys,
        "export",
        "--hand-length",
        "0.19",
        "--hand-breadth",
        "0.085",
        "-o",
        blocker / "x.urdf",
    )
    assert_one_line_error(rc, err, "export", "a_file")
    rc, _, err = run(capsys, "fit", files["trial"], "--out", tmp_path, "--units", "m", "--quiet")
    assert_one_line_error(rc, err, "fit", files["trial"].name)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a_file"]


def test_bad_placements_file_is_one_line(files, tmp_path, capsys):
    bad = tmp_path / "placements.toml"
    bad.write_text("[markers.RING_DIP]\noffset_m = 2.0\nsd_m = 0.0005\n")
    out = tmp_path / "out"
    rc, _, err = run(capsys, "fit", files["trial"], "--out", out, "--placements", bad, "--quiet")
    assert_one_line_error(rc, err, "fit", "placements.toml", "RING_DIP", "metres")
    assert not out.exists() or not any(out.iterdir())


# ------------------------------------------------------------------ --help
HELP_WORDS = {
    "plan": ("--markerset", "--placements", "half-width", "both simulators"),
    "synth": (".trc", ".c3d", "truth.json", "truth.npz", "--out"),
    "fit": (".c3d", ".trc", ".csv", "params.json", ".urdf", "--out"),
    "evaluate": ("URDF", ".params.json", "--json", "trial", "baseline", "oracle"),
    "view": ("trial", "--model", "--html", "127.0.0.1", "page"),
    "export": ("--params", "urdf", "mjcf", "--output", "Buchholz"),
    "demo": ("URDF", "MJCF", "Table 2", "viewer", "--out"),
}


@pytest.mark.parametrize("command", list(HELP_WORDS))
def test_help_says_what_it_reads_and_writes(command, capsys):
    with pytest.raises(SystemExit) as exc:
        main([command, "--help"])
    assert exc.value.code == 0
    out = " ".join(capsys.readouterr().out.split())
    for word in HELP_WORDS[command]:
        assert word in out, f"`handmodel {command} --help` does not mention {word!r}"


def test_top_level_help_lists_every_command(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    for command in HELP_WORDS:
        assert command in out


# ------------------------------------------------------------------ the pipeline
@pytest.fixture(scope="module")
def pipeline(files, tmp_path_factory) -> dict:
    """synth -> fit -> evaluate --json, in-process, outputs captured."""
    import contextlib
    import io

    out = tmp_path_factory.mktemp("pipeline")
    result = {"out": out}
    for step, argv in (
        ("fit", ["fit", files["trial"], "--out", out / "models", "--quiet"]),
        (
            "evaluate",
            [
                "evaluate",
                files["trial"],
                "--model",
                out / "models" / "S01.urdf",
                "--json",
                out / "S01.eval.json",
            ],
        ),
    ):
        stdout, stderr = io.StringIO(), io.StringIO()
        with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
            rc = main([str(a) for a in argv])
        assert rc == 0, stderr.getvalue()
        result[step] = stdout.getvalue()
    return result


def test_fit_writes_params_and_urdf(pipeline, files):
    models = pipeline["out"] / "models"
    lines = pipeline["fit"].splitlines()
    assert lines[-2:] == [str(models / "S01.params.json"), str(models / "S01.urdf")]
    params = HandParameters.load(models / "S01.params.json")
    model = HandModel.from_urdf(models / "S01.urdf")
    assert model.params == params and params.subject == "S01" and params.side == "right"
    truth = HandParameters.load(files["trial"].with_name("S01.truth.json"))
    for d in DIGITS:  # a sanity bound, not the accuracy bar (that is a benchmark)
        err = np.subtract(params.digit(d).lengths_m, truth.digit(d).lengths_m)
        assert np.abs(err).max() < 0.005, (d, err)


def test_evaluate_json_and_table_agree(pipeline):
    data = json.loads((pipeline["out"] / "S01.eval.json").read_text())
    assert data["subject"] == "S01"
    for row in ("model", "baseline", "oracle"):
        assert set(data[row]["digits"]) == set(DIGITS)
        for cell in data[row]["digits"].values():
            assert {"mean_mm", "sd_mm", "n"} <= set(cell) and cell["n"] > 0
        means = [data[row]["digits"][d]["mean_mm"] for d in DIGITS]
        assert data[row]["grand_mean_mm"] == pytest.approx(np.mean(means), rel=1e-12)
    rows = {}
    for line in pipeline["evaluate"].splitlines():
        m = ROW.match(line)
        if m:
            rows[m.group(1)] = m
    assert set(rows) == {"model", "baseline", "oracle"}, pipeline["evaluate"]
    for row, m in rows.items():
        assert float(m.group(3)) == pytest.approx(data[row]["grand_mean_mm"], abs=0.01)
        cells = re.findall(r"(\d+\.\d+) \((\d+\.\d+)\)", m.group(2))
        for d, (mean, sd) in zip(DIGITS, cells):
            assert float(mean) == pytest.approx(data[row]["digits"][d]["mean_mm"], abs=0.01)
            assert float(sd) == pytest.approx(data[row]["digits"][d]["sd_mm"], abs=0.01)
    assert data["oracle"]["grand_mean_mm"] < data["baseline"]["grand_mean_mm"]
    assert str(pipeline["out"] / "S01.eval.json") in pipeline["evaluate"]


def test_evaluate_without_truth_has_no_oracle(pipeline, files, tmp_path, capsys):
    alone = write_trial(load_trial(files["trial"]), tmp_path / "alone.trc")
    rc, out, _ = run(
        capsys,
        "evaluate",
        alone,
        "--model",
        pipeline["out"] / "models" / "S01.urdf",
        "--json",
        tmp_path / "e.json",
    )
    assert rc == 0
    assert json.loads((tmp_path / "e.json").read_text())["oracle"] is None
    assert "no oracle" in out and not any(line.startswith("oracle") for line in out.splitlines())


def test_evaluate_does_not_overwrite_json(pipeline, files, capsys):
    target = pipeline["out"] / "S01.eval.json"
    before = target.read_bytes()
    rc, _, err = run(
        capsys, "evaluate", files["trial"], "--model", files["model"], "--json", target
    )
    assert_one_line_error(rc, err, "evaluate", str(target), "--force")
    assert target.read_bytes() == before


def test_export_urdf_and_mjcf_from_params(pipeline, tmp_path, capsys):
    params_path = pipeline["out"] / "models" / "S01.params.json"
    params = HandParameters.load(params_path)
    rc, out, _ = run(capsys, "export", "--params", params_path, "-o", tmp_path / "x.urdf")
    assert rc == 0 and out.strip() == str(tmp_path / "x.urdf")
    exported = HandModel.from_urdf(tmp_path / "x.urdf")
    reference = HandModel.from_parameters(params)
    qs = reference.random_configuration(np.random.default_rng(1), 5)
    np.testing.assert_allclose(exported.fingertips(qs), reference.fingertips(qs), atol=1e-9)
    rc, _, _ = run(
        capsys, "export", "--params", params_path, "--format", "mjcf", "-o", tmp_path / "x.mjcf"
    )
    assert rc == 0
    mujoco = pytest.importorskip("mujoco")
    m = mujoco.MjModel.from_xml_path(str(tmp_path / "x.mjcf"))
    sites = {m.site(i).name for i in range(m.nsite)}
    assert {f"{d}_tip" for d in DIGITS} <= sites
    assert m.njnt == 25


VIEW_OPTIONS = [
    pytest.param((), id="plain"),
    pytest.param(("--baseline",), id="baseline"),
]


@pytest.mark.parametrize("options", VIEW_OPTIONS)
def test_view_html_writes_a_page(options, pipeline, files, tmp_path, capsys):
    page = tmp_path / "page.html"
    urdf = pipeline["out"] / "models" / "S01.urdf"
    rc, out, err = run(capsys, "view", files["trial"], "--model", urdf, "--html", page, *options)
    assert rc == 0 and str(page) in out, err
    text = page.read_text(encoding="utf-8")
    assert len(text) > 10_000 and "<html" in text.lower() and "S01" in text
    rc, _, err = run(capsys, "view", files["trial"], "--model", urdf, "--html", page, *options)
    assert_one_line_error(rc, err, "view", str(page))
    assert page.read_text(encoding="utf-8") == text


def test_outputs_have_the_usual_permissions(tmp_path, capsys):
    rc, _, _ = run(
        capsys,
        "export",
        "--hand-length",
        "0.19",
        "--hand-breadth",
        "0.085",
        "-o",
        tmp_path / "hand.urdf",
    )
    assert rc == 0
    umask = os.umask(0)
    os.umask(umask)
    assert (tmp_path / "hand.urdf").stat().st_mode & 0o777 == 0o666 & ~umask


def test_export_buchholz_refuses_to_overwrite(tmp_path, capsys):
    target = tmp_path / "hand.urdf"
    argv = [
        "export",
        "--hand-length",
        "0.19",
        "--hand-breadth",
        "0.085",
        "--side",
        "right",
        "-o",
        target,
    ]
    rc, out, _ = run(capsys, *argv)
    assert rc == 0 and out.strip() == str(target)
    before, mtime = target.read_bytes(), target.stat().st_mtime_ns
    exported = HandModel.from_urdf(target)
    buch = HandModel.from_parameters(HandParameters.from_buchholz(0.19, 0.085, side="right"))
    q = buch.random_configuration(np.random.default_rng(0), 3)
    np.testing.assert_allclose(exported.fingertips(q), buch.fingertips(q), atol=1e-9)
    rc, _, err = run(capsys, *argv[:-2], "--side", "left", "-o", target)
    assert_one_line_error(rc, err, "export", str(target), "--force")
    assert target.read_bytes() == before and target.stat().st_mtime_ns == mtime
    assert sorted(p.name for p in tmp_path.iterdir()) == ["hand.urdf", "hand_meshes"]
    meshes = {p.name: p.read_bytes() for p in (tmp_path / "hand_meshes").iterdir()}
    rc, _, _ = run(capsys, *argv[:-2], "--side", "left", "-o", target, "--force")
    assert rc == 0 and HandModel.from_urdf(target).params.side == "left"
    mirrored = {p.name: p.read_bytes() for p in (tmp_path / "hand_meshes").iterdir()}
    assert mirrored.keys() == meshes.keys()
    assert all(mirrored[n] != meshes[n] for n in mirrored if n.endswith(".stl"))


# ------------------------------------------------------------------ live viewer
def _children(pid: int) -> list[int]:
    """Pids of the live processes whose parent is ``pid`` (from /proc)."""
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            text = stat.read_text()
        except OSError:
            continue
        fields = text.rsplit(")", 1)[1].split()
        if int(fields[1]) == pid and fields[0] != "Z":
            out.append(int(stat.parent.name))
    return out


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:  # a zombie is not running
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


@pytest.mark.browser
@pytest.mark.slow
@pytest.mark.parametrize("options", VIEW_OPTIONS)
def test_live_viewer_serves_and_stops(options, pipeline, files):
    from test_viewer import _port_open, check_live_viewer

    urdf = pipeline["out"] / "models" / "S01.urdf"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "handmodel",
            "view",
            str(files["trial"]),
            "--model",
            str(urdf),
            "--no-browser",
            "--port",
            "0",  # any free port: a busy 7000 would be an error, not a move
            *options,
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    url, children, seen = None, [], []
    try:
        deadline = time.monotonic() + 60
        while url is None and time.monotonic() < deadline:
            line = proc.stdout.readline()
            if not line:
                break
            seen.append(line)
            m = re.search(r"http://127\.0\.0\.1:\d+\S*", line)
            if m:
                url = m.group(0)
        assert url is not None, f"no URL printed: {''.join(seen)} (exit code {proc.poll()})"
        children = _children(proc.pid)
        assert children, "the meshcat server should run as a child process"
        check_live_viewer(url)
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            rc = proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
            for pid in _children(proc.pid):
                os.kill(pid, signal.SIGKILL)
            raise
        finally:
            proc.stdout.close()
            stderr = proc.stderr.read()
            proc.stderr.close()
    assert rc == 0, stderr
    assert "Traceback" not in stderr
    deadline = time.monotonic() + 5
    while any(_alive(c) for c in children) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not [c for c in children if _alive(c)], "the meshcat server outlived the CLI"
    assert not _port_open(url), "the viewer's port still accepts connections"
