"""Tests of ``handmodel batch``: outputs, resume, a bad subject, Dask, and a kill halfway.

Three short simulated subjects (1.5 s grasps) fitted with few CMA-ES generations keep this
file to seconds per fit; the fit's accuracy is tested elsewhere.
"""

from __future__ import annotations

import csv
import json
import math
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from helpers import assert_one_line

from handmodel.apps.batch import combine, discover
from handmodel.apps.batch.subject import _interval_of
from handmodel.apps.cli import main
from handmodel.errors import HandModelError
from handmodel.evaluation import report
from handmodel.evaluation.accuracy import evaluate
from handmodel.hand import anthropometry as anth
from handmodel.hand.parameters import HandParameters
from handmodel.names import DIGITS
from handmodel.simulate import synth
from handmodel.trials.formats import load_trial

SUBJECTS = ("S01", "S02", "S03")
FAST = ("--max-iterations", "10", "--quiet")
SUBJECT_FILES = ("{s}.params.json", "{s}.urdf", "{s}.mjcf.xml", "{s}.fit.txt",
                 "{s}.lengths.csv", "evaluation/{s}.trc.json", "batch.json")  # fmt: skip
COHORT_FILES = ("report.md", "table2.md", "lengths.csv", "lengths_vs_buchholz.png",
                "summary.json")  # fmt: skip


def batch(capsys, *argv) -> tuple[int, str, str]:
    """``handmodel batch ARGV --max-iterations 10 --quiet`` in-process: code, stdout, stderr."""
    capsys.readouterr()
    rc = main(["batch", *(str(a) for a in argv), *FAST])
    out, err = capsys.readouterr()
    return rc, out, err


def counts(stdout: str) -> tuple[int, int, int]:
    """(fitted, skipped, failed) from the summary line."""
    line = next(ln for ln in stdout.splitlines() if " subject(s): " in ln)
    words = line.replace(",", "").split()
    return (int(words[words.index("fitted") - 1]), int(words[words.index("unchanged") - 1]),
            int(words[words.index("failed;") - 1]))  # fmt: skip


def mtimes(out: Path) -> dict[str, int]:
    return {s: (out / "subjects" / s / "batch.json").stat().st_mtime_ns for s in SUBJECTS}


def edit_trial(path: Path, row: int, value: str | None = None) -> None:
    """Change one coordinate of a TRC data row (nudge it by 0.001 mm, or write ``value``)."""
    lines = path.read_text().split("\n")
    cells = lines[row].split("\t")
    cells[5] = value if value is not None else f"{float(cells[5]) + 0.001:.6f}"
    lines[row] = "\t".join(cells)
    path.write_text("\n".join(lines))


@pytest.fixture(scope="module")
def cohort(tmp_path_factory) -> Path:
    """Three simulated subjects (1.5 s ball grasps, truth files beside) in one flat folder."""
    root = tmp_path_factory.mktemp("cohort") / "trials"
    spec = synth.GraspSpec(duration_s=1.5)
    for grasp, _ in synth.simulate_study(len(SUBJECTS), seed=3, spec=spec, calibration=False):
        synth.write_simulated(grasp, root / f"{grasp.truth.subject}.trc")
    return root


@pytest.fixture(scope="module")
def first(cohort, tmp_path_factory):
    """The cohort through a process pool of two: (out folder, exit code, stdout, stderr)."""
    import contextlib
    import io

    out = tmp_path_factory.mktemp("batch") / "out"
    stdout, stderr = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
        rc = main(["batch", str(cohort), "--out", str(out), "--workers", "2", *FAST])
    return out, rc, stdout.getvalue(), stderr.getvalue()


def copy_run(first, cohort, tmp_path: Path) -> tuple[Path, Path]:
    """Copies of the cohort and of the first run's outputs (the key holds no paths)."""
    c, o = tmp_path / "trials", tmp_path / "out"
    shutil.copytree(cohort, c)
    shutil.copytree(first[0], o)
    return c, o


# ------------------------------------------------------------------ a full run
def test_every_output_and_the_report(first, cohort):
    out, rc, stdout, stderr = first
    assert rc == 0, stderr
    assert counts(stdout) == (3, 0, 0)
    for s in SUBJECTS:
        for name in SUBJECT_FILES:
            assert (out / "subjects" / s / name.format(s=s)).is_file(), name.format(s=s)
    for name in COHORT_FILES:
        assert (out / name).is_file(), name
    assert [p.name for p in (out / ".staging").iterdir()] == ["lock"]  # nothing left over
    report_md = (out / "report.md").read_text()
    assert "3 subject(s): 3 with outputs, 0 failed." in report_md
    from PIL import Image

    with Image.open(out / "lengths_vs_buchholz.png") as im:
        assert im.size[0] > 800 and im.size[1] > 500
    # every subject's parameters load and are the fit's hand of that subject
    for s in SUBJECTS:
        params = HandParameters.load(out / "subjects" / s / f"{s}.params.json")
        assert params.subject == s and params.source == "fit:refined"


def test_table2_pools_every_frame(first, cohort):
    """The cohort's pooled Table 2 equals report.pooled over the frames, evaluated anew."""
    out = first[0]
    evaluations = []
    for s in SUBJECTS:
        params = HandParameters.load(out / "subjects" / s / f"{s}.params.json")
        truth = HandParameters.load(cohort / f"{s}.truth.json")
        evaluations.append(evaluate(load_trial(cohort / f"{s}.trc"), params, truth=truth))
    summary = json.loads((out / "summary.json").read_text())
    for row in ("model", "baseline", "oracle"):
        expected = report.pooled(evaluations, row)
        got = summary["pooled_fingertip_error_mm"][row]
        for d in DIGITS:
            assert got[d]["n"] == expected[d][2]
            assert got[d]["mean_mm"] == pytest.approx(expected[d][0], abs=1e-9)
            assert got[d]["sd_mm"] == pytest.approx(expected[d][1], abs=1e-9)
    for s, ev in zip(SUBJECTS, evaluations):
        got = summary["per_subject_fingertip_error_mm"][s]["model"]
        assert got["index"]["mean_mm"] == pytest.approx(ev.model.digits["index"].mean_mm)
    # the oracle (true hand) row is in the Markdown table, per subject and pooled
    table = (out / "table2.md").read_text()
    assert sum(line.startswith("| oracle: true hand |") for line in table.splitlines()) == 1
    assert sum(line.startswith("| S0") and "oracle" in line for line in table.splitlines()) == 3


def test_lengths_csv_holds_every_length(first):
    out = first[0]
    with open(out / "lengths.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == len(SUBJECTS) * 5 * 4
    for s in SUBJECTS:
        data = json.loads((out / "subjects" / s / f"{s}.params.json").read_text())
        mine = [r for r in rows if r["subject"] == s]
        for d in DIGITS:
            digit = data["digits"][d]
            links = [math.dist(digit["base_in_palm_m"], (0, 0, 0)), *digit["lengths_m"]]
            got = [float(r["length_m"]) for r in mine if r["digit"] == d]
            np.testing.assert_allclose(got, links, atol=1e-9)
            hl = float(mine[0]["hand_length_m"])
            segs = [float(r["buchholz_m"]) for r in mine if r["digit"] == d][1:]
            np.testing.assert_allclose(segs, np.array(anth.BUCHHOLZ_SEGMENT_COEFFS[d][1:]) * hl,
                                       atol=1e-8)  # fmt: skip
        # no intervals in the parameters yet: the columns are there and empty
        assert all(r["ci95_low_m"] == "" and r["ci95_high_m"] == "" for r in mine)
        # the paper's markers: every length the marker fit's, as the parameters say
        assert (
            [r["estimated_by"] for r in mine]
            == [e for d in DIGITS for e in data["digits"][d]["links_estimated_by"]]
            == ["markers"] * 20
        )


def test_interval_read_where_the_parameters_carry_one():
    class Digit:  # DigitParameters with or without the fit's bootstrap intervals
        links_ci95_m = None

    assert _interval_of(Digit(), 1) is None
    digit = Digit()
    digit.links_ci95_m = ((0.08, 0.09), (0.039, 0.041), (0.024, 0.026), (0.017, 0.019))
    assert _interval_of(digit, 0) == (0.08, 0.09)
    assert _interval_of(digit, 2) == (0.024, 0.026)


def test_combine_is_the_statistics_of_the_union():
    rng = np.random.default_rng(1)
    groups = [rng.normal(3.0, 1.0, n) for n in (5, 40, 1, 300)]
    stats = [(g.mean(), g.std(), g.size) for g in groups] + [(math.nan, math.nan, 0)]
    allv = np.concatenate(groups)
    m, s, n = combine(stats)
    assert n == allv.size
    assert m == pytest.approx(allv.mean(), rel=1e-12)
    assert s == pytest.approx(allv.std(), rel=1e-10)


# ------------------------------------------------------------------ resume
def test_second_run_skips_all(first, cohort, capsys):
    out = first[0]
    before = mtimes(out)
    params_before = {s: (out / "subjects" / s / f"{s}.params.json").read_bytes()
                     for s in SUBJECTS}  # fmt: skip
    report_before = (out / "report.md").read_bytes()
    cohort_mtimes = {name: (out / name).stat().st_mtime_ns for name in COHORT_FILES}
    rc, stdout, err = batch(capsys, cohort, "--out", out)
    assert rc == 0, err
    assert counts(stdout) == (0, 3, 0)
    assert "nothing to run" in stdout
    assert mtimes(out) == before
    for s in SUBJECTS:
        assert (out / "subjects" / s / f"{s}.params.json").read_bytes() == params_before[s]
    assert (out / "report.md").read_bytes() == report_before  # no timings in the report
    assert {name: (out / name).stat().st_mtime_ns for name in COHORT_FILES} == cohort_mtimes


def test_changing_one_trial_redoes_that_subject_only(first, cohort, tmp_path, capsys):
    c, o = copy_run(first, cohort, tmp_path)
    before = mtimes(o)
    edit_trial(c / "S02.trc", row=30)
    rc, stdout, err = batch(capsys, c, "--out", o, "--workers", "1")
    assert rc == 0, err
    assert counts(stdout) == (1, 2, 0)
    after = mtimes(o)
    assert after["S01"] == before["S01"] and after["S03"] == before["S03"]
    assert after["S02"] != before["S02"]
    record = json.loads((o / "subjects" / "S02" / "batch.json").read_text())
    assert record["inputs"][0]["path"] == str(c / "S02.trc")


def test_settings_are_part_of_the_key_and_force_redoes(first, cohort, tmp_path, capsys):
    """A measured hand size, another seed, --force and --viewer; one subject: two fits."""
    c, o = copy_run(first, cohort, tmp_path)
    manifest = c / "one.csv"
    manifest.write_text("subject,trials,hand_length_m,hand_breadth_m\nS01,S01.trc,0.19,0.085\n")
    rc, stdout, _ = batch(capsys, manifest, "--out", o, "--workers", "1")
    assert rc == 0 and counts(stdout) == (1, 0, 0)  # the size given is part of the key
    folder = o / "subjects" / "S01"
    ev = json.loads((folder / "evaluation" / "S01.trc.json").read_text())
    assert ev["baseline_size"] == {"how": "given", "hand_length_m": 0.19, "hand_breadth_m": 0.085}
    with open(o / "lengths.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert {(r["hand_length_m"], r["hand_length_source"]) for r in rows} == {
        ("0.190000000", "given")
    }
    distal = next(r for r in rows if r["digit"] == "ring" and r["link"] == "distal")
    assert float(distal["buchholz_m"]) == pytest.approx(0.107 * 0.19, abs=1e-9)
    rc, stdout, _ = batch(capsys, manifest, "--out", o, "--seed", "1")
    assert rc == 0 and counts(stdout) == (1, 0, 0)
    rc, stdout, _ = batch(capsys, manifest, "--out", o, "--seed", "1")
    assert rc == 0 and counts(stdout) == (0, 1, 0)
    assert not (folder / "S01.html").exists()
    rc, stdout, _ = batch(capsys, manifest, "--out", o, "--seed", "1", "--force", "--viewer")
    assert rc == 0 and counts(stdout) == (1, 0, 0)
    assert "S01.html" in json.loads((folder / "batch.json").read_text())["files"]
    assert (folder / "S01.html").stat().st_size > 10_000


# ------------------------------------------------------------------ a bad subject
def test_a_corrupt_trial_fails_alone(first, cohort, tmp_path, capsys):
    c, o = copy_run(first, cohort, tmp_path)
    shutil.rmtree(o / "subjects" / "S01")  # redone in the same run as the failure
    shutil.rmtree(o / "subjects" / "S03")
    edit_trial(c / "S03.trc", row=20, value="1.2.3")
    rc, stdout, err = batch(capsys, c, "--out", o, "--workers", "1")
    assert rc == 1
    assert counts(stdout) == (1, 1, 1)
    assert "Traceback" not in err
    bad = str(c / "S03.trc")
    err_lines = [ln for ln in err.splitlines() if bad in ln]
    # one line naming the subject, the file, the line, the marker and the bad cell
    assert len(err_lines) == 1, err_lines
    assert err_lines[0].startswith(f"handmodel batch: S03: {bad}: line 21 ")
    assert "'THUMB_CMC'" in err_lines[0] and "'1.2.3' is not a number" in err_lines[0]
    assert "1 of 3 subject(s) failed" in err
    lines = [ln for ln in (o / "report.md").read_text().splitlines() if "S03.trc" in ln]
    assert len(lines) == 1 and lines[0].startswith("- S03: ") and "line 21" in lines[0]
    assert not (o / "subjects" / "S03").exists()  # nothing half-written
    assert [p.name for p in (o / ".staging").iterdir()] == ["lock"]
    assert (o / "subjects" / "S01" / "batch.json").is_file()
    summary = json.loads((o / "summary.json").read_text())
    assert summary["subjects"]["S03"]["status"] == "failed"
    assert set(summary["per_subject_fingertip_error_mm"]) == {"S01", "S02"}


def test_a_missing_trial_in_a_manifest_fails_alone(first, cohort, tmp_path, capsys):
    c, o = copy_run(first, cohort, tmp_path)
    manifest = c / "cohort.csv"
    manifest.write_text("subject,trials\nS01,S01.trc\nS02,S02.trc\nS09,S09.trc\n")
    rc, stdout, err = batch(capsys, manifest, "--out", o)
    assert rc == 1 and counts(stdout) == (0, 2, 1)
    assert f"handmodel batch: S09: {c / 'S09.trc'}: no such file" in err.splitlines()


def test_a_folder_batch_did_not_write_is_refused(cohort, tmp_path, capsys):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "notes.txt").write_text("keep me")
    rc, _, err = batch(capsys, cohort, "--out", out)
    assert rc == 2 and len(err.splitlines()) == 1
    assert str(out) in err and "--force" in err
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt"]


# ------------------------------------------------------------------ Dask
def test_dask_scheduler_gives_byte_identical_parameters(first, cohort, tmp_path, capsys):
    from distributed import LocalCluster

    out = tmp_path / "dask"
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=False, host="127.0.0.1",
                      protocol="tcp://", dashboard_address=None) as cluster:  # fmt: skip
        rc, stdout, err = batch(capsys, cohort, "--out", out, "--scheduler",
                                cluster.scheduler_address)  # fmt: skip
    assert rc == 0, err
    assert counts(stdout) == (3, 0, 0) and "Dask scheduler tcp://127.0.0.1:" in stdout
    for s in SUBJECTS:
        name = f"subjects/{s}/{s}.params.json"
        assert (out / name).read_bytes() == (first[0] / name).read_bytes(), s


def test_unreachable_scheduler_is_one_line(cohort, tmp_path, capsys):
    import socket

    with socket.socket() as sock:  # a free port nobody listens on
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    import dask

    with dask.config.set({"distributed.comm.timeouts.connect": "1s"}):
        rc, _, err = batch(capsys, cohort, "--out", tmp_path / "o", "--scheduler",
                           f"tcp://127.0.0.1:{port}")  # fmt: skip
    assert rc == 2 and len(err.splitlines()) == 1 and "Dask scheduler" in err


# ------------------------------------------------------------------ a kill halfway
@pytest.mark.parametrize("sig, workers", [(signal.SIGTERM, "2"), (signal.SIGINT, "1")])
def test_killed_halfway_then_rerun_finishes(cohort, tmp_path, capsys, sig, workers):
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "handmodel", "batch", str(cohort), "--out", str(out),
           "--workers", workers, *FAST]  # fmt: skip
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 300
        while not list(out.glob("subjects/*/batch.json")):
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "no subject finished in time"
            time.sleep(0.05)
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "run the same command again" in err
    done = sorted(p.parent.name for p in out.glob("subjects/*/batch.json"))
    assert 1 <= len(done) < len(SUBJECTS)
    # what exists is whole: every subject folder has all its files; nothing is staged
    for s in (p.name for p in (out / "subjects").iterdir()):
        assert s in done
        for name in SUBJECT_FILES:
            assert (out / "subjects" / s / name.format(s=s)).is_file()
        HandParameters.load(out / "subjects" / s / f"{s}.params.json")
    assert [p.name for p in (out / ".staging").iterdir()] == ["lock"]
    assert not (out / "report.md").exists()
    rc, stdout, err = batch(capsys, cohort, "--out", out, "--workers", "1")
    assert rc == 0, err
    assert counts(stdout) == (len(SUBJECTS) - len(done), len(done), 0)
    for s in SUBJECTS:
        assert (out / "subjects" / s / "batch.json").is_file()
    assert "3 subject(s): 3 with outputs" in (out / "report.md").read_text()


def test_ctrl_c_during_a_subjects_commit_stops_the_run(cohort, tmp_path, capsys, monkeypatch):
    """The cause of the flaky kill test: a SIGINT that lands while a subject's output set is
    renamed into its staging folder was recorded and dropped, and the in-process run went on
    to finish every subject (exit 0). Deferred, it stops the run once the set is placed."""
    import os

    from handmodel import output

    real, calls = output._OutputSet.commit, []

    def commit(self):
        calls.append(1)
        if len(calls) == 2:  # the second subject's set, while its files are renamed
            os.kill(os.getpid(), signal.SIGINT)
        return real(self)

    monkeypatch.setattr(output._OutputSet, "commit", commit)
    out = tmp_path / "out"
    rc, _, err = batch(capsys, cohort, "--out", out, "--workers", "1")
    assert rc == 130, err
    assert "run the same command again" in err and "Traceback" not in err
    done = sorted(p.parent.name for p in out.glob("subjects/*/batch.json"))
    assert done == ["S01"]
    assert [p.name for p in (out / ".staging").iterdir()] == ["lock"]
    assert not (out / "report.md").exists()


# ------------------------------------------------------------------ cohort inputs
def test_folder_layouts(tmp_path):
    (tmp_path / "P1").mkdir()
    (tmp_path / "P1" / "grasp.c3d").write_bytes(b"")
    (tmp_path / "P1" / "notes.txt").write_text("")
    (tmp_path / "P2.trc").write_text("")
    (tmp_path / "P2_cal.trc").write_text("")
    (tmp_path / "P2.truth.json").write_text("{}")
    (tmp_path / ".hidden.trc").write_text("")
    (tmp_path / "empty").mkdir()
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "x.trc").write_text("")
    specs = discover(tmp_path, side="left", exclude=tmp_path / "out")
    assert [s.subject for s in specs] == ["P1", "P2"]
    assert [t.name for t in specs[0].trials] == ["grasp.c3d"]
    assert [t.name for t in specs[1].trials] == ["P2.trc", "P2_cal.trc"]
    assert all(s.side == "left" for s in specs)


def test_manifests_csv_and_toml(tmp_path):
    (tmp_path / "lab.toml").write_text("")
    csv_path = tmp_path / "cohort.csv"
    csv_path.write_text(
        "# a comment\n"
        "subject,side,trials,markerset,hand_length_m,hand_breadth_m\n"
        "A1,left,a/grasp.c3d; a/cal.c3d,lab.toml,0.19,0.085\n"
        "B2,,b.trc,,,\n"
    )
    toml_path = tmp_path / "cohort.toml"
    toml_path.write_text(
        'units = "mm"\n'
        '[[subjects]]\nsubject = "A1"\nside = "left"\ntrials = ["a/grasp.c3d", "a/cal.c3d"]\n'
        'markerset = "lab.toml"\nhand_length_m = 0.19\nhand_breadth_m = 0.085\n'
        '[[subjects]]\nsubject = "B2"\ntrials = ["b.trc"]\n'
    )
    for path, units in ((csv_path, None), (toml_path, "mm")):
        a, b = discover(path)
        assert a.subject == "A1" and a.side == "left" and a.units == units
        assert a.trials == (tmp_path / "a" / "grasp.c3d", tmp_path / "a" / "cal.c3d")
        assert a.markerset == tmp_path / "lab.toml"
        assert (a.hand_length_m, a.hand_breadth_m) == (0.19, 0.085)
        assert b.subject == "B2" and b.side is None and b.hand_length_m is None
        assert b.trials == (tmp_path / "b.trc",)


@pytest.mark.parametrize(
    "text, parts",
    [
        ("subject,trials,height\nA,a.trc,1\n", ("cohort.csv, row 2", "unknown field", "height")),
        ("subject,trials,hand_length_m,hand_breadth_m\nA,a.trc,tall,0.08\n",
         ("row 2", "hand_length_m", "'tall'")),
        ("subject,trials,hand_length_m\nA,a.trc,0.19\n", ("row 2", "both")),
        ("subject,trials\nA,a.trc\nA,b.trc\n", ("cohort.csv", "A is given twice")),
        ("subject,trials\n../up,a.trc\n", ("row 2", "'../up'", "cannot name a folder")),
        ("subject,trials\nA,\n", ("row 2", "no trials")),
    ],
)  # fmt: skip
def test_bad_manifest_is_one_sentence(tmp_path, text, parts):
    path = tmp_path / "cohort.csv"
    path.write_text(text)
    with pytest.raises(HandModelError) as exc:
        discover(path)
    assert_one_line(exc, *parts)
