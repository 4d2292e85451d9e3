"""Issue 14: hostile but realistic use of the command line (ids, paths, models, sides, signals).

Each case is one defect of the issue; every test fails on the code before the fix.
"""

from __future__ import annotations

import errno
import os
import re
import signal
import stat
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from handmodel.apps.cli import main
from handmodel.trials.formats import load_trial, write_trial


def run(capsys, *argv) -> tuple[int, str, str]:
    """``main(argv)`` in-process: exit code, stdout, stderr."""
    capsys.readouterr()
    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


def one_line_error(rc: int, err: str, command: str, *names: str, code: int = 2) -> str:
    """A non-zero exit, exactly one line on stderr naming the problem; returns the line."""
    assert rc == code, f"exit code {rc}; stderr: {err!r}"
    assert "Traceback" not in err
    lines = err.splitlines()
    assert len(lines) == 1, f"expected one line on stderr, got {len(lines)}: {err!r}"
    assert lines[0].startswith(f"handmodel {command}: "), lines[0]
    for name in names:
        assert name in lines[0], f"{name!r} not in {lines[0]!r}"
    assert ".tmp" not in lines[0], "a temporary file name leaked into the message"
    return lines[0]


def tree(root: Path) -> dict[str, bytes]:
    """Every file under ``root`` (relative path -> content)."""
    return {
        str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()
    }


@pytest.fixture(scope="module")
def w(tmp_path_factory) -> dict[str, Path]:
    """A right and a left simulated trial and a model fitted on the right one."""
    root = tmp_path_factory.mktemp("safety")
    common = ["--subjects", "1", "--duration-s", "3"]
    assert main(["synth", "--out", str(root / "right"), *common, "--seed", "1"]) == 0
    left = ["--seed", "2", "--side", "left"]
    assert main(["synth", "--out", str(root / "left"), *common, *left]) == 0
    trial = root / "right" / "S01.trc"
    assert main(["fit", str(trial), "--out", str(root / "models"), "--quiet"]) == 0
    from handmodel.estimate.fit import fit_trial
    from handmodel.estimate.result import FitOptions

    cached = fit_trial(load_trial(trial), options=FitOptions(method="esm", restarts=0))
    return {
        "fit_result": cached,
        "root": root,
        "trial": trial,
        "left": root / "left" / "S01.trc",
        "model": root / "models" / "S01.urdf",
        "params": root / "models" / "S01.params.json",
    }


# ------------------------------------------------------------------ 1. ids and paths
BAD_IDS = [
    pytest.param("../../etc/x", id="parent"),
    pytest.param("a/b", id="slash"),
    pytest.param(".", id="dot"),
    pytest.param("..", id="dotdot"),
    pytest.param(".hidden", id="leading-dot"),
    pytest.param("a\nb", id="newline"),
    pytest.param("\x1b[31mred", id="escape"),
    pytest.param("x" * 65, id="too-long"),
    pytest.param("", id="empty"),
    pytest.param("/abs/path", id="absolute"),
    pytest.param("a b", id="space"),
]


@pytest.mark.parametrize("subject", BAD_IDS)
def test_bad_subject_is_refused_in_one_line(subject, w, tmp_path, capsys):
    out = tmp_path / "out"
    rc, _, err = run(capsys, "fit", w["trial"], "--out", out, "--subject", subject, "--quiet")
    one_line_error(rc, err, "fit", "--subject", "not a valid subject id")
    assert not out.exists()


@pytest.mark.parametrize("subject", BAD_IDS)
def test_bad_subject_is_refused_by_export(subject, tmp_path, capsys):
    target = tmp_path / "hand.urdf"
    argv = ["export", "--hand-length", "0.19", "--hand-breadth", "0.085", "-o", target]
    rc, _, err = run(capsys, *argv, "--subject", subject)
    one_line_error(rc, err, "export", "--subject")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    ("raw", "expected"),
    [
        ("../../pwned", "pwned"),
        ("/etc/passwd", "etc_passwd"),
        (".", "subject"),
        ("a\nb", "a_b"),
        ("\x1b[31mred", "31mred"),
        ("S01", "S01"),
        ("x" * 80, "x" * 64),
    ],
)
def test_ids_from_files_are_sanitized(raw, expected):
    from handmodel import ids

    got = ids.sanitize(raw)
    assert got == expected
    assert re.fullmatch(r"[A-Za-z0-9_-][A-Za-z0-9_.-]{0,63}", got)  # the rule, restated


def _no_fit(w, monkeypatch) -> None:
    """Tests of what happens around a fit reuse one (a real one, fitted once)."""
    import handmodel.estimate.fit

    monkeypatch.setattr(handmodel.estimate.fit, "fit_trial", lambda *a, **k: w["fit_result"])


def _relabel_trc(src: Path, dst: Path, prefix: str) -> None:
    lines = src.read_text().splitlines(keepends=True)
    head = lines[3].split("\t")
    lines[3] = "\t".join(f"{prefix}{c}" if c.strip() not in ("", "Frame#", "Time") else c
                         for c in head)  # fmt: skip
    dst.write_text("".join(lines))


@pytest.mark.parametrize(
    ("kind", "raw", "sid"),
    [
        pytest.param("trc", "../../pwned", "pwned", id="trc-label-prefix"),
        pytest.param("c3d", "/ABS/pwned", "ABS_pwned", id="c3d-absolute"),
        pytest.param("c3d", "../../../pwned", "pwned", id="c3d-parent"),
    ],
)
def test_subject_from_a_file_stays_inside_out(kind, raw, sid, w, tmp_path, capsys, monkeypatch):
    _no_fit(w, monkeypatch)
    work = tmp_path / "work"
    work.mkdir()
    src = work / f"trial.{kind}"
    if kind == "trc":
        _relabel_trc(w["trial"], src, raw + ":")
        assert load_trial(src).subject == raw  # the reader takes the prefix as the subject
    else:
        import dataclasses

        trial = load_trial(w["trial"])
        write_trial(dataclasses.replace(trial, subject=raw), src)
        assert load_trial(src).subject == raw
    out = work / "a" / "b" / "out"
    before = set(tmp_path.rglob("*"))
    cwd = os.getcwd()
    os.chdir(work)  # `./pwned.*` would land here
    try:
        rc, _, err = run(capsys, "fit", src, "--out", out, "--quiet")
    finally:
        os.chdir(cwd)
    assert rc == 0, err
    assert "not a valid id" in err and "warning" in err
    new = {p for p in set(tmp_path.rglob("*")) - before if p.is_file()}
    assert new and all(p.resolve().is_relative_to(out.resolve()) for p in new), new
    assert sorted(p.name for p in new) == [f"{sid}.params.json", f"{sid}.urdf"]
    assert not Path("/ABS").exists()


def test_output_through_a_link_out_of_out_is_refused(w, tmp_path, capsys):
    out, elsewhere = tmp_path / "out", tmp_path / "elsewhere"
    out.mkdir()
    elsewhere.mkdir()
    (elsewhere / "S01.urdf").write_text("precious")
    (out / "S01.urdf").symlink_to(elsewhere / "S01.urdf")
    rc, _, err = run(capsys, "fit", w["trial"], "--out", out, "--quiet", "--force")
    one_line_error(rc, err, "fit", "S01.urdf", "outside the output folder")
    assert (elsewhere / "S01.urdf").read_text() == "precious"
    assert sorted(p.name for p in out.iterdir()) == ["S01.urdf"]


# ------------------------------------------------------------------ 4. the model is its URDF
def _edit_cut(text: str) -> str:
    return text[: len(text) // 2]


def _edit_robot_end(text: str) -> str:
    return text.replace("</robot>", "</robo")


def _edit_delete_joint(text: str) -> str:
    return re.sub(r'<joint name="ring_dip_flex".*?</joint>', "", text, count=1, flags=re.S)


def _edit_move_index(text: str) -> str:
    block = re.search(r'<joint name="index_pip_flex".*?</joint>', text, re.S).group(0)
    origin = re.search(r'xyz="([^"]+)"', block.split("<axis")[0]).group(1)
    x, y, z = (float(v) for v in origin.split())
    moved = re.sub(r'(<origin[^>]*xyz=")[^"]+"', rf'\g<1>{x + 0.05:.10g} {y:.10g} {z:.10g}"',
                   block, count=1)  # fmt: skip
    return text.replace(block, moved)


def _edit_axis(text: str) -> str:
    block = re.search(r'<joint name="middle_mcp_flex".*?</joint>', text, re.S).group(0)
    return text.replace(block, re.sub(r'<axis xyz="[^"]+"', '<axis xyz="1 0 0"', block))


def _edit_limit(text: str) -> str:
    block = re.search(r'<joint name="thumb_ip_flex".*?</joint>', text, re.S).group(0)
    return text.replace(block, re.sub(r'upper="[^"]+"', 'upper="3.0"', block))


URDF_EDITS = {
    "cut-in-half": (_edit_cut, ("well-formed",)),
    "robot-end-broken": (_edit_robot_end, ("well-formed",)),
    "joint-deleted": (_edit_delete_joint, ("ring_dip_flex", "misses")),
    "index-moved-50mm": (_edit_move_index, ("index_pip_flex", "disagrees")),
    "axis-changed": (_edit_axis, ("middle_mcp_flex", "axis")),
    "limit-changed": (_edit_limit, ("thumb_ip_flex", "upper")),
}


@pytest.mark.parametrize("command", ["evaluate", "view"])
@pytest.mark.parametrize("edit", list(URDF_EDITS))
def test_a_urdf_that_disagrees_with_itself_is_refused(edit, command, w, tmp_path, capsys):
    func, words = URDF_EDITS[edit]
    bad = tmp_path / "S01.urdf"
    bad.write_text(func(w["model"].read_text()))
    argv = [command, w["trial"], "--model", bad]
    argv += ["--html", tmp_path / "page.html"] if command == "view" else []
    rc, _, err = run(capsys, *argv)
    one_line_error(rc, err, command, "S01.urdf", *words)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["S01.urdf"]


def test_the_written_urdf_agrees_with_its_parameters(w):
    from handmodel.hand.template import check_urdf, parameters_from_urdf

    text = w["model"].read_text()
    check_urdf(text, parameters_from_urdf(text))  # no error: the check is not always failing


# ------------------------------------------------------------------ 5. all-or-nothing outputs
def test_a_folder_in_the_way_is_found_before_any_work(w, tmp_path, capsys, monkeypatch):
    import handmodel.estimate.fit

    (tmp_path / "S01.urdf").mkdir()
    monkeypatch.setattr(handmodel.estimate.fit, "fit_trial", lambda *a, **k: pytest.fail("fitted"))
    rc, _, err = run(capsys, "fit", w["trial"], "--out", tmp_path, "--quiet", "--force")
    one_line_error(rc, err, "fit", "S01.urdf", "folder")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["S01.urdf"]


@pytest.fixture
def refit(w, tmp_path):
    """A copy of the fitted model set, to be refitted with --force."""
    out = tmp_path / "models"
    out.mkdir()
    for key in ("model", "params"):
        (out / w[key].name).write_bytes(w[key].read_bytes())
    (out / "S01.params.json").write_text(w["params"].read_text().replace('"S01"', '"S01" '))
    return out


@pytest.mark.parametrize(
    ("failure", "code"),
    [
        pytest.param(KeyboardInterrupt(), 130, id="ctrl-c"),
        pytest.param(OSError(errno.ENOSPC, "No space left on device"), 2, id="disk-full"),
    ],
)
def test_an_interrupted_refit_leaves_the_previous_set(failure, code, w, refit, capsys,
                                                      monkeypatch):  # fmt: skip
    import handmodel.output as output

    _no_fit(w, monkeypatch)
    before = tree(refit)
    real = output._place  # every output file passes here, after it is written

    def failing(tmp, path, force):
        if str(path).endswith(".urdf"):  # the second file of the set
            raise failure
        return real(tmp, path, force)

    monkeypatch.setattr(output, "_place", failing)
    rc, _, err = run(capsys, "fit", w["trial"], "--out", refit, "--quiet", "--force")
    assert rc == code, err
    assert len(err.splitlines()) == 1 and "Traceback" not in err
    assert tree(refit) == before, "the old set was changed"
    assert sorted(os.listdir(refit)) == ["S01.params.json", "S01.urdf"]  # no temporary file


@pytest.mark.parametrize("command", ["synth", "demo"])
def test_an_interrupted_run_writes_nothing(command, tmp_path, capsys, monkeypatch):
    import handmodel.output as output

    calls = []
    real = output._place

    def failing(tmp, path, force):
        calls.append(path)
        if len(calls) == 4:
            raise KeyboardInterrupt
        return real(tmp, path, force)

    monkeypatch.setattr(output, "_place", failing)
    out = tmp_path / "out"
    argv = [command, "--out", out, "--subjects", "2", "--seed", "3"]
    argv += ["--duration-s", "2"] if command == "synth" else ["--quiet", "--no-viewer"]
    rc, _, err = run(capsys, *argv)
    assert len(calls) == 4, "the run should have been interrupted"
    assert rc == 130 and err.strip().endswith("interrupted")
    leftovers = [p for p in tmp_path.rglob("*") if p.is_file()]
    assert leftovers == [], leftovers


def test_ctrl_c_during_xacro_is_130(tmp_path, capsys, monkeypatch):
    import xacro

    real = xacro.process_file

    def interrupted(*args, **kwargs):  # xacro turns what happens inside into its own error
        try:
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(1.0)
        except KeyboardInterrupt:
            raise xacro.XacroException("interrupted\nwhen evaluating\nexpression") from None
        return real(*args, **kwargs)

    monkeypatch.setattr(xacro, "process_file", interrupted)
    target = tmp_path / "hand.urdf"
    rc, _, err = run(capsys, "export", "--hand-length", "0.19", "--hand-breadth", "0.085", "-o",
                     target)  # fmt: skip
    assert rc == 130, err
    assert err.splitlines() == ["handmodel export: interrupted"]
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_a_signal_during_fit_is_128_plus_it_and_writes_nothing(sig, w, tmp_path):
    out = tmp_path / "out"
    proc = subprocess.Popen(
        [sys.executable, "-m", "handmodel", "fit", str(w["trial"]), "--out", str(out)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        deadline = time.monotonic() + 60
        seen = ""
        while "fitting" not in seen and time.monotonic() < deadline:  # the progress bar
            seen += proc.stderr.read(1)
        proc.send_signal(sig)
        rc = proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
        rest = proc.stderr.read()
        proc.stderr.close()
        proc.stdout.close()
    assert rc == 128 + sig, seen + rest
    assert "Traceback" not in rest and "interrupted" in rest
    assert not out.exists() or list(out.rglob("*")) == []


# ------------------------------------------------------------------ 6. sides
def test_a_left_trial_with_a_right_model_is_refused(w, tmp_path, capsys):
    rc, _, err = run(capsys, "evaluate", w["left"], "--model", w["model"])
    one_line_error(rc, err, "evaluate", "left", "right")


@pytest.mark.parametrize("command", ["evaluate", "view"])
def test_side_option_is_honoured_or_refused(command, w, tmp_path, capsys):
    argv = [command, w["trial"], "--model", w["model"], "--side", "left"]
    argv += ["--html", tmp_path / "p.html"] if command == "view" else []
    rc, _, err = run(capsys, *argv)
    one_line_error(rc, err, command, "--side left", "right hand")
    assert list(tmp_path.iterdir()) == []


def test_a_right_and_a_left_trial_are_not_fitted_together(w, tmp_path, capsys):
    rc, _, err = run(capsys, "fit", w["trial"], w["left"], "--out", tmp_path, "--quiet")
    one_line_error(rc, err, "fit", "not all of one hand", w["left"].name)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    "option",
    [("--side", "left"), ("--subject", "X"), ("--hand-length", "0.2"), ("--hand-breadth", "0.09")],
    ids=lambda o: o[0],
)
def test_export_params_refuses_options_it_would_ignore(option, w, tmp_path, capsys):
    rc, _, err = run(capsys, "export", "--params", w["params"], "-o", tmp_path / "x.urdf", *option)
    one_line_error(rc, err, "export", option[0], "--params")
    assert list(tmp_path.iterdir()) == []


# ------------------------------------------------------------------ 7. output paths, one line
def test_out_that_is_a_file_is_named(w, tmp_path, capsys):
    blocker = tmp_path / "S01.trc"
    blocker.write_text("data")
    rc, _, err = run(capsys, "synth", "--out", blocker, "--subjects", "1", "--duration-s", "1")
    line = one_line_error(rc, err, "synth", "S01.trc", "not a folder")
    assert "File exists" not in line
    assert blocker.read_text() == "data"


def test_json_into_a_folder_is_found_before_the_evaluation(w, tmp_path, capsys, monkeypatch):
    import handmodel.evaluation.accuracy

    monkeypatch.setattr(
        handmodel.evaluation.accuracy, "evaluate", lambda *a, **k: pytest.fail("ran")
    )
    (tmp_path / "e.json").mkdir()
    rc, _, err = run(capsys, "evaluate", w["trial"], "--model", w["model"], "--json",
                     tmp_path / "e.json", "--force")  # fmt: skip
    one_line_error(rc, err, "evaluate", "e.json", "folder")


def test_a_file_name_too_long_is_found_before_the_fit(w, tmp_path, capsys):
    target = tmp_path / ("x" * 250 + ".json")
    rc, _, err = run(capsys, "evaluate", w["trial"], "--model", w["model"], "--json", target)
    one_line_error(rc, err, "evaluate", "too long")
    assert list(tmp_path.iterdir()) == []


def test_a_newline_in_a_message_stays_on_one_line(tmp_path, capsys):
    odd = tmp_path / "two\nlines\x1b[2J.urdf"
    rc, _, err = run(capsys, "export", "--params", odd, "-o", tmp_path / "x.urdf")
    one_line_error(rc, err, "export", "no such file")
    assert "\x1b" not in err


# ------------------------------------------------------------------ 8. special files
@pytest.mark.parametrize("kind", ["fifo", "socket", "link-to-dev-null", "device-node"])
def test_special_files_are_never_replaced(kind, tmp_path, capsys):
    # Never aim this at /dev/null itself: the code before the fix, run as root, replaced it.
    target = tmp_path / "hand.urdf"
    if kind == "fifo":
        os.mkfifo(target)
    elif kind == "socket":
        import socket

        sock = socket.socket(socket.AF_UNIX)
        sock.bind(str(target))
        sock.close()
    elif kind == "link-to-dev-null":
        target.symlink_to("/dev/null")
    else:
        try:
            os.mknod(target, 0o600 | stat.S_IFCHR, os.makedev(1, 3))  # a second /dev/null
        except PermissionError:
            pytest.skip("creating a device node needs root")
    before = os.lstat(target)
    rc, _, err = run(capsys, "export", "--hand-length", "0.19", "--hand-breadth", "0.085", "-o",
                     target, "--force")  # fmt: skip
    one_line_error(rc, err, "export", "special file")
    after = os.lstat(target)
    assert (after.st_mode, after.st_ino) == (before.st_mode, before.st_ino)
    assert [p.name for p in tmp_path.iterdir()] == ["hand.urdf"]


# ------------------------------------------------------------------ 9. argument ranges
RANGE_CASES = [
    ("synth", "--rate-hz", "inf"),
    ("synth", "--rate-hz", "0.001"),
    ("synth", "--rate-hz", "nan"),
    ("synth", "--duration-s", "inf"),
    ("synth", "--duration-s", "1e9"),
    ("synth", "--duration-s", "-1"),
    ("synth", "--seed", "-1"),
    ("synth", "--subjects", "100000"),
    ("synth", "--noise-mm", "inf"),
    ("fit", "--seed", "-1"),
    ("demo", "--seed", "-1"),
    ("demo", "--subjects", "0"),
    ("export", "--hand-length", "inf"),
    ("export", "--hand-breadth", "nan"),
    ("view", "--port", "70000"),
]


@pytest.mark.parametrize(("command", "option", "value"), RANGE_CASES,
                         ids=[f"{c}{o}={v}" for c, o, v in RANGE_CASES])  # fmt: skip
def test_arguments_out_of_range_are_one_line(command, option, value, w, tmp_path, capsys):
    out = tmp_path / "out"
    argv = {
        "synth": ["synth", "--out", out, "--subjects", "1"],
        "fit": ["fit", w["trial"], "--out", out, "--quiet"],
        "demo": ["demo", "--out", out, "--quiet", "--subjects", "1"],
        "export": ["export", "--hand-length", "0.19", "--hand-breadth", "0.085", "-o",
                   out / "x.urdf"],
        "view": ["view", w["trial"], "--model", w["model"], "--no-browser"],
    }[command]  # fmt: skip
    if option in argv:
        argv = argv[: argv.index(option)] + argv[argv.index(option) + 2 :]
    rc, _, err = run(capsys, *argv, option, value)
    one_line_error(rc, err, command, option)
    assert not out.exists()


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP])
def test_signal_exit_codes_are_128_plus_the_signal(sig, tmp_path, capsys, monkeypatch):
    import handmodel.apps.cli as cli

    def signalled(args):
        os.kill(os.getpid(), sig)
        time.sleep(1.0)

    monkeypatch.setattr(cli, "check_ranges", signalled)
    before = signal.signal(sig, signal.SIG_DFL)  # as a shell starts it (not under nohup)
    try:
        rc, _, err = run(capsys, "export", "-o", tmp_path / "x.urdf")
        after = signal.getsignal(sig)
    finally:
        signal.signal(sig, before)
    assert rc == 128 + sig and err.strip() == "handmodel export: interrupted"
    assert after is signal.SIG_DFL  # the handlers are restored after main


def test_a_signal_ignored_at_start_stays_ignored(tmp_path, capsys, monkeypatch):
    """Under ``nohup`` SIGHUP is ignored when the command starts: a hangup then does not stop
    it (the output is written, exit 0), and SIGHUP is still ignored after main."""
    import handmodel.apps.cli as cli

    real = cli.check_ranges

    def hung_up(args):
        os.kill(os.getpid(), signal.SIGHUP)
        time.sleep(0.2)
        return real(args)

    monkeypatch.setattr(cli, "check_ranges", hung_up)
    before = signal.signal(signal.SIGHUP, signal.SIG_IGN)
    try:
        rc, _, err = run(capsys, "export", "--hand-length", "0.19", "--hand-breadth", "0.085",
                         "-o", tmp_path / "x.urdf")  # fmt: skip
        after = signal.getsignal(signal.SIGHUP)
    finally:
        signal.signal(signal.SIGHUP, before)
    assert rc == 0 and "interrupted" not in err and (tmp_path / "x.urdf").is_file()
    assert after is signal.SIG_IGN


def test_outliers_are_dropped_by_evaluate_too(w, tmp_path, capsys):
    trial = load_trial(w["trial"])
    x = np.array(trial.positions_m)
    x[106, trial.labels.index("INDEX_DIP"), 0] = 10.0  # 10000 mm in frame 107
    wild = tmp_path / "wild.trc"
    write_trial(trial.with_positions(x), wild)
    rc, out, err = run(capsys, "evaluate", wild, "--model", w["model"])
    assert rc == 0, err
    _, clean_out, _ = run(capsys, "evaluate", w["trial"], "--model", w["model"])
    assert "INDEX_DIP" in err and "107" in err and "warning" in err
    row = next(ln for ln in out.splitlines() if re.match(r"model\s+\d", ln))
    clean = next(ln for ln in clean_out.splitlines() if re.match(r"model\s+\d", ln))
    index_mean = float(row.split()[3])  # model, thumb mean, (SD), index mean, ...
    assert abs(index_mean - float(clean.split()[3])) < 0.3


# ------------------------------------------------------------------ 2. the live viewer
def _tree_pids(pid: int) -> list[int]:
    import psutil

    p = psutil.Process(pid)
    return [p.pid] + [c.pid for c in p.children(recursive=True)]


def _start_view(w, *options) -> tuple[subprocess.Popen, str, str]:
    proc = subprocess.Popen(
        [sys.executable, "-m", "handmodel", "view", str(w["trial"]), "--model", str(w["model"]),
         "--no-browser", *options],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    seen = []
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if not line:
            break
        seen.append(line)
        m = re.search(r"viewer: (http://\S+)", line)
        if m:
            return proc, m.group(1), "".join(seen)
    proc.kill()
    raise AssertionError(f"no URL: {''.join(seen)} {proc.stderr.read()}")


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM, signal.SIGHUP],
                         ids=["SIGINT", "SIGTERM", "SIGHUP"])  # fmt: skip
def test_live_viewer_is_on_loopback_and_stops_on_signals(sig, w):
    import psutil
    from test_viewer import _listening, _ss_listening

    proc, url, _ = _start_view(w, "--port", "0")
    try:
        pids = _tree_pids(proc.pid)
        assert len(pids) >= 2, "the meshcat server should be a child process"
        listening = _listening(pids)
        assert listening and {a for a, _ in listening} == {"127.0.0.1"}, listening
        port = int(url.rsplit(":", 1)[1].split("/")[0])
        assert port != 0 and _ss_listening(port) == ["127.0.0.1"]
        proc.send_signal(sig)
        rc = proc.wait(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
        err = proc.stderr.read()
        proc.stdout.close()
        proc.stderr.close()
    assert "Traceback" not in err
    assert rc == 0, (rc, err)  # a signal is the normal way to stop a live viewer
    deadline = time.monotonic() + 10
    while any(psutil.pid_exists(p) and psutil.Process(p).status() != psutil.STATUS_ZOMBIE
              for p in pids) and time.monotonic() < deadline:  # fmt: skip
        time.sleep(0.1)
    left = [p for p in pids if psutil.pid_exists(p)
            and psutil.Process(p).status() != psutil.STATUS_ZOMBIE]  # fmt: skip
    assert not left, "a process of the viewer outlived the signal"
    assert _ss_listening(port) == []


def test_a_second_viewer_on_a_busy_port_is_an_error(w):
    first, url, _ = _start_view(w, "--port", "0")
    try:
        port = url.rsplit(":", 1)[1].split("/")[0]
        second = subprocess.run(
            [sys.executable, "-m", "handmodel", "view", str(w["trial"]), "--model",
             str(w["model"]), "--no-browser", "--port", port],
            capture_output=True, text=True, timeout=120,
        )  # fmt: skip
    finally:
        first.send_signal(signal.SIGINT)
        first.wait(timeout=20)
        first.stdout.close()
        first.stderr.close()
    one_line_error(second.returncode, second.stderr, "view", f"port {port}", "in use")


def test_another_host_is_served_with_a_warning(w):
    proc, url, _ = _start_view(w, "--port", "0", "--host", "127.0.0.2")
    try:
        from test_viewer import _listening

        assert url.startswith("http://127.0.0.2:")
        assert "0.0.0.0" not in {a for a, _ in _listening(_tree_pids(proc.pid))}
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=20)
        err = proc.stderr.read()
        proc.stdout.close()
        proc.stderr.close()
    assert "warning: serving on 127.0.0.2" in err


def test_an_impossible_fitted_hand_names_the_trial(w, tmp_path, capsys, monkeypatch):
    import handmodel.estimate.fit
    from handmodel.errors import ParameterError

    def impossible(*args, **kwargs):
        raise ParameterError("index.lengths_m", "2777.0 mm is outside the plausible range")

    monkeypatch.setattr(handmodel.estimate.fit, "fit_trial", impossible)
    rc, _, err = run(capsys, "fit", w["trial"], "--out", tmp_path, "--quiet")
    one_line_error(rc, err, "fit", str(w["trial"]), "index.lengths_m", "labels")
    assert list(tmp_path.iterdir()) == []
