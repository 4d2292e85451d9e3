"""The hostile-user battery's batch defects: side check, warnings shown, one file name twice,
folder discovery, options that batch cannot honour refused up front."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from handmodel.apps.batch import discover
from handmodel.apps.cli import main
from handmodel.simulate import synth
from handmodel.trials.formats import load_trial, write_trial

FAST = ("--max-iterations", "10", "--quiet", "--workers", "1")


@pytest.fixture(scope="module")
def cohort(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("battery")
    spec = synth.GraspSpec(duration_s=1.5)
    for grasp, _ in synth.simulate_study(2, seed=3, spec=spec, calibration=False):
        sid = grasp.truth.subject
        synth.write_simulated(grasp, root / sid / "grasp.trc")
    return root


def _batch(capsys, *argv):
    capsys.readouterr()
    rc = main(["batch", *(str(a) for a in argv), *FAST])
    out, err = capsys.readouterr()
    return rc, out, err


def test_a_manifest_side_the_markers_contradict_fails_that_subject(cohort, capsys, tmp_path):
    manifest = tmp_path / "m.csv"
    manifest.write_text(f"subject,side,trials\nP01,left,{cohort}/S01/grasp.trc\n")
    _, out, err = _batch(capsys, manifest, "--out", tmp_path / "out")
    assert "1 failed" in out and "look like a right hand" in err and "P01" in err, err
    assert not (tmp_path / "out" / "subjects" / "P01" / "P01.params.json").exists()


def test_two_trials_of_one_file_name_and_each_warning_shown(cohort, capsys, tmp_path):
    # two sessions' grasp.trc of one subject; the second has a 10 m spike (a warning)
    trial = load_trial(cohort / "S01" / "grasp.trc")
    p = trial.positions_m.copy()
    tip = trial.labels.index("INDEX_TIP")
    frame = int(np.flatnonzero(np.isfinite(p[:, tip, 0]))[30])
    p[frame, tip, 0] += 10.0
    (tmp_path / "s2").mkdir()
    write_trial(dataclasses.replace(trial, positions_m=p), tmp_path / "s2" / "grasp.trc")
    manifest = tmp_path / "m.csv"
    manifest.write_bytes(  # with a UTF-8 byte-order mark, as spreadsheets write it
        b"\xef\xbb\xbfsubject,trials\n"
        + f"P12,{cohort}/S01/grasp.trc;{tmp_path}/s2/grasp.trc\n".encode()
    )
    rc, out, err = _batch(capsys, manifest, "--out", tmp_path / "out")
    assert rc == 0 and "1 fitted" in out, err
    ev = tmp_path / "out" / "subjects" / "P12" / "evaluation"
    assert sorted(p.name for p in ev.iterdir()) == ["S01-grasp.trc.json", "s2-grasp.trc.json"]
    assert "P12: warning:" in err and "INDEX_TIP" in err and "outlier" in err, err


def test_folder_discovery_takes_only_trial_csv_files(cohort, tmp_path):
    trial = load_trial(cohort / "S01" / "grasp.trc")
    write_trial(dataclasses.replace(trial), tmp_path / "A01.csv")
    (tmp_path / "lengths.csv").write_text("subject,digit,link,length_mm\nS01,index,1,40\n")
    (tmp_path / "frame_time_history.csv").write_text("sync_index,port,frame_time\n0,0,0.1\n")
    assert [s.subject for s in discover(tmp_path)] == ["A01"]


@pytest.mark.parametrize(
    ("extra", "words"),
    [
        (("--rate-hz", "60"), ("--rate-hz", "not taken by batch")),
        (("--markerset", "nosuchset"), ("nosuchset",)),
    ],
)
def test_options_batch_cannot_honour_are_refused_up_front(cohort, capsys, tmp_path, extra, words):
    rc, _, err = _batch(capsys, cohort, "--out", tmp_path / "out", *extra)
    assert rc == 2 and len(err.strip().splitlines()) == 1 and all(w in err for w in words), err
    assert not (tmp_path / "out").exists()


def test_a_bogus_scheduler_is_refused_at_once_and_out_is_not_made(cohort, capsys, tmp_path):
    import time

    t0 = time.monotonic()
    rc, _, err = _batch(capsys, cohort, "--out", tmp_path / "out", "--scheduler", "bogus")
    assert rc == 2 and "not a Dask scheduler address" in err and "Traceback" not in err, err
    assert time.monotonic() - t0 < 10 and not (tmp_path / "out").exists()


def test_a_peer_that_is_no_dask_scheduler_times_out(cohort, capsys, tmp_path, monkeypatch):
    import http.server
    import threading

    from handmodel.apps.batch import runner

    monkeypatch.setattr(runner, "CONNECT_TIMEOUT_S", 1)
    server = http.server.HTTPServer(("127.0.0.1", 0), http.server.SimpleHTTPRequestHandler)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        address = f"tcp://127.0.0.1:{server.server_address[1]}"
        rc, _, err = _batch(capsys, cohort, "--out", tmp_path / "out", "--scheduler", address)
    finally:
        server.shutdown()
        server.server_close()
    assert rc == 2 and "does not answer like a Dask scheduler" in err, err
    assert not (tmp_path / "out").exists()
