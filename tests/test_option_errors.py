"""Absurd options and inputs are named in one line, not shown as an internal error."""

from __future__ import annotations

import pytest

from handmodel.apps.cli import main
from handmodel.hand.parameters import HandParameters


@pytest.fixture
def model(tmp_path):
    path = tmp_path / "m.params.json"
    HandParameters.from_buchholz(0.18, 0.08).save(path)
    return path


def _run(capsys, *argv):
    capsys.readouterr()
    rc = main([str(a) for a in argv])
    return rc, capsys.readouterr().err


@pytest.mark.parametrize(
    ("argv", "words"),
    [
        (("fit", "t.trc", "--out", "o", "--bootstrap", "-1"), ("--bootstrap", "-1")),
        (("fit", "t.trc", "--out", "o", "--bootstrap", "1000000000"), ("--bootstrap", "10000")),
        (("batch", "d", "--out", "o", "--max-iterations", "0"), ("--max-iterations", "0")),
        (("batch", "d", "--out", "o", "--max-iterations", "3"), ("--max-iterations", "at least 5")),
        (
            ("ik", "t.trc", "--model", "m.urdf", "--output", "q.csv", "--max-iterations", "0"),
            ("--max-iterations",),
        ),
    ],
)
def test_an_option_out_of_range_is_named(capsys, tmp_path, monkeypatch, argv, words):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "d").mkdir()
    rc, err = _run(capsys, *argv)
    assert rc == 2 and len(err.strip().splitlines()) == 1 and "unexpected" not in err, err
    assert all(w in err for w in words), err


def test_a_deeply_nested_json_model_is_named(capsys, tmp_path):
    deep = tmp_path / "deep.params.json"
    deep.write_text("[" * 100_000 + "]" * 100_000)
    rc, err = _run(capsys, "export", "--params", deep, "-o", tmp_path / "x.urdf")
    assert rc == 2 and "nested too deep" in err and "unexpected" not in err, err


def test_a_long_subject_id_in_a_manifest_is_named(capsys, tmp_path):
    manifest = tmp_path / "m.csv"
    manifest.write_text(f"subject,trials\n{'P' * 300},t.trc\n")
    rc, err = _run(capsys, "batch", manifest, "--out", tmp_path / "o")
    assert rc == 2 and "row 2" in err and "300 characters" in err and "64" in err, err
