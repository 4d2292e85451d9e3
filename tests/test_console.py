"""The console entry point takes Ctrl-C and SIGTERM from its first instant: one line, 128 + the
signal, never a traceback (issue 26: the imports ran before any handler was installed)."""

from __future__ import annotations

import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

ENTRY = Path(sys.executable).with_name("handmodel")  # the console script pip wrote

# Runs the console script as the shell would, and sends the process the signal from a thread
# of its own, DELAY seconds after the interpreter's start-up (site, the path hooks) is over:
# the delay counts from there and on the process's own clock, so that neither a loaded
# machine's slow interpreter start nor the test process's own scheduling moves the signal
# into code that is not ours, or past the command's end (a signal sent from the test
# process once landed after a loaded machine's fit had finished: status 0, by design).
LAUNCHER = textwrap.dedent(
    """
    import os, sys, threading, time
    delay_s, signum, script = float(sys.argv[1]), int(sys.argv[2]), sys.argv[3]
    sys.argv = sys.argv[3:]
    with open(script, encoding="utf-8") as fh:
        code = compile(fh.read(), script, "exec")

    def send():
        time.sleep(delay_s)
        os.kill(os.getpid(), signum)

    threading.Thread(target=send, daemon=True).start()
    exec(code, {"__name__": "__main__", "__file__": script})
    """
)


@pytest.fixture(scope="module")
def trial(tmp_path_factory) -> Path:
    from handmodel.simulate import synth

    ((grasp, _),) = synth.simulate_study(
        1, seed=5, spec=synth.GraspSpec(duration_s=1.0), calibration=False
    )
    path = tmp_path_factory.mktemp("console") / "S.trc"
    synth.write_simulated(grasp, path)
    return path


def test_the_entry_point_handles_signals_before_any_heavy_import():
    """In a fresh interpreter, the console entry point installs the handlers of SIGINT,
    SIGTERM and SIGHUP before it imports numpy, SciPy or Pinocchio."""
    from importlib.metadata import entry_points

    (ep,) = [e for e in entry_points(group="console_scripts") if e.name == "handmodel"]
    probe = textwrap.dedent(
        f"""
        import signal, sys
        seen = []
        real = signal.signal
        def spy(sig, handler):
            seen.append((int(sig), sorted(m.split(".")[0] for m in sys.modules)))
            return real(sig, handler)
        signal.signal = spy
        from {ep.module} import {ep.attr} as entry
        try:
            entry(["--version"])
        except SystemExit:
            pass
        heavy = {{"numpy", "scipy", "pinocchio", "cma", "matplotlib"}}
        first = {{}}
        for sig, mods in seen:
            first.setdefault(sig, heavy & set(mods))
        print(repr(first))
        """
    )
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                         check=True).stdout  # fmt: skip
    first = eval(out.strip().splitlines()[-1])
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        assert int(sig) in first, f"{ep.value} installs no handler of {sig.name}"
        assert not first[int(sig)], f"{sorted(first[int(sig)])} imported before {sig.name}'s"


@pytest.mark.skipif(not ENTRY.is_file(), reason="the console script is not installed")
@pytest.mark.parametrize(
    "sig, delay_s",
    [(signal.SIGINT, d) for d in (0.05, 0.1, 0.2, 0.4)] + [(signal.SIGTERM, 0.1)],
)
def test_a_signal_in_the_first_instants_is_one_line(trial, tmp_path, sig, delay_s):
    argv = [sys.executable, "-c", LAUNCHER, str(delay_s), str(int(sig)), str(ENTRY), "fit",
            str(trial), "--out", str(tmp_path / "out"), "--subject", "S", "--quiet"]  # fmt: skip
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert "Traceback" not in err, err
    assert proc.returncode == 128 + int(sig), (proc.returncode, err)
    lines = err.splitlines()
    assert len(lines) == 1 and "interrupted" in lines[0], err
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())


def test_a_library_that_turns_the_signal_into_its_own_error_is_still_interrupted(monkeypatch):
    """numpy interrupted while it imports raises ImportError from the KeyboardInterrupt (the
    whole suite hit it: a traceback at SIGTERM 0.1 s after the start): after a signal, any
    ending of the command is the interruption, one line, 128 + the signal."""
    import contextlib
    import io
    import os

    from handmodel.apps import cli, console

    def run(argv):
        try:
            os.kill(os.getpid(), signal.SIGTERM)  # taken by the console's early handler
            time.sleep(1)
        except KeyboardInterrupt as exc:
            raise ImportError("PyCapsule_Import could not import module") from exc
        return 0

    monkeypatch.setattr(cli, "main", run)
    saved = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)}
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        rc = console.main(["fit"])
    assert {s: signal.getsignal(s) for s in saved} == saved  # the caller's handlers back
    assert rc == 128 + int(signal.SIGTERM)
    assert err.getvalue().splitlines() == ["handmodel: interrupted"]


def test_python_m_exits_with_its_status_after_a_caught_interrupt(tmp_path):
    """``python -m handmodel`` ends with the command's status even when a KeyboardInterrupt
    escaped an ``eval`` of a string during the run and was caught (CPython then ends a ``-m``
    run by SIGINT: a batch interrupted inside xacro's expression evaluation exited -2, not
    130). A ``sitecustomize`` makes argparse leave that trace first thing; ``--help`` is 0."""
    import os

    (tmp_path / "sitecustomize.py").write_text(textwrap.dedent(
        """
        import argparse

        _parse = argparse.ArgumentParser.parse_args

        def parse_args(self, *args, **kwargs):
            try:
                exec("raise KeyboardInterrupt")
            except KeyboardInterrupt:
                pass
            return _parse(self, *args, **kwargs)

        argparse.ArgumentParser.parse_args = parse_args
        """
    ))  # fmt: skip
    plain_py = "import argparse\nargparse.ArgumentParser().parse_args([])\n"
    (tmp_path / "plain.py").write_text(plain_py)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(tmp_path), *sys.path])}
    # the trace is left: a plain module run by -m that returns normally ends by SIGINT
    plain = subprocess.run([sys.executable, "-m", "plain"], env=env, capture_output=True,
                           cwd=tmp_path)  # fmt: skip
    assert plain.returncode == -signal.SIGINT
    done = subprocess.run([sys.executable, "-m", "handmodel", "--help"], env=env,
                          capture_output=True, text=True, cwd=tmp_path)  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert "usage: handmodel" in done.stdout
