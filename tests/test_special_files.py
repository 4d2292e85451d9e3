"""Every non-trial input must be a regular file of bounded size: a FIFO or /dev/zero given as a
model, parameters, manifest or truth file is one clear error, never a hang or unbounded read."""

from __future__ import annotations

import os
import signal
from contextlib import contextmanager

import pytest

from handmodel.apps.cli import main
from handmodel.hand.parameters import HandParameters
from handmodel.simulate.synth import GraspSpec, simulate_study, write_simulated


@contextmanager
def _deadline(seconds: int):
    def fail(*_):
        raise AssertionError(f"still blocked after {seconds} s")

    old = signal.signal(signal.SIGALRM, fail)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    root = tmp_path_factory.mktemp("special")
    grasp = simulate_study(1, 2, spec=GraspSpec(duration_s=2.0), calibration=False)[0][0]
    write_simulated(grasp, root / "S01.trc")
    fifo = root / "pipe.params.json"
    os.mkfifo(fifo)
    fifo_urdf = root / "pipe.urdf"
    os.mkfifo(fifo_urdf)
    zero = root / "zero.params.json"
    zero.symlink_to("/dev/zero")
    return root, fifo, fifo_urdf, zero


def _run(capsys, *argv):
    capsys.readouterr()
    with _deadline(20):
        rc = main([str(a) for a in argv])
    return rc, capsys.readouterr().err


@pytest.mark.parametrize("which", ["fifo", "fifo_urdf", "zero"])
@pytest.mark.parametrize("command", ["ik", "evaluate", "export"])
def test_a_special_file_as_the_model_is_refused(files, capsys, command, which):
    root, fifo, fifo_urdf, zero = files
    model = {"fifo": fifo, "fifo_urdf": fifo_urdf, "zero": zero}[which]
    trial = root / "S01.trc"
    argv = {
        "ik": ("ik", trial, "--model", model, "--output", root / f"q_{which}.csv"),
        "evaluate": ("evaluate", trial, "--model", model),
        "export": ("export", "--params", model, "-o", root / f"x_{which}.urdf"),
    }[command]
    if command == "export" and which == "fifo_urdf":
        pytest.skip("export --params takes a parameters file")
    rc, err = _run(capsys, *argv)
    assert rc == 2 and len(err.strip().splitlines()) == 1, err
    assert model.name in err and ("not a regular file" in err or "no such" in err), err


def test_a_fifo_manifest_and_a_fifo_truth_file_are_refused(files, capsys, tmp_path):
    root = files[0]
    manifest = tmp_path / "cohort.csv"
    os.mkfifo(manifest)
    rc, err = _run(capsys, "batch", manifest, "--out", tmp_path / "cohort")
    assert rc == 2 and "not a regular file" in err, err
    trial = tmp_path / "T.trc"
    trial.write_bytes((root / "S01.trc").read_bytes())
    os.mkfifo(tmp_path / "T.truth.json")
    model = tmp_path / "m.params.json"
    HandParameters.from_buchholz(0.18, 0.08).save(model)
    rc, err = _run(capsys, "evaluate", trial, "--model", model)
    assert rc == 2 and "T.truth.json" in err and "not a regular file" in err, err
