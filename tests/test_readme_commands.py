"""The README's shell commands as benchmarks/readme_commands.py runs them (it runs them all in a
fresh clone; here only what it reads, in order)."""

from __future__ import annotations

import importlib
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _steps(monkeypatch, text=None):
    monkeypatch.syspath_prepend(str(ROOT / "benchmarks"))
    sys.modules.pop("readme_commands", None)
    mod = importlib.import_module("readme_commands")
    return mod.steps(text if text is not None else (ROOT / "README.md").read_text("utf-8"))


def test_the_readme_runs_in_order_from_make_demo(monkeypatch):
    steps = _steps(monkeypatch)
    run = [s.line for s in steps if s.kind == "run"]
    assert run[0] == "make demo" and "make test" not in run
    assert not any(c.startswith("handmodel view") and "--html" not in c for c in run)
    assert all("[" not in c and "#" not in c for c in run)
    # a file the README shows is written before the first command that reads it
    for i, step in enumerate(steps):
        if step.kind == "write":
            readers = [j for j, s in enumerate(steps) if s.kind == "run" and step.line in s.line]
            assert readers and min(readers) > i, step.line
    # every output goes under out/ (or the demo's default out/demo)
    for c in run:
        for flag in ("--out", "-o", "--json", "--html"):
            if f" {flag} " in f" {c} ":
                assert c.split(f" {flag} ")[1].startswith("out/"), c


def test_the_rules_for_a_line(monkeypatch):
    text = (
        "```\nhandmodel demo --force [--out out/demo]   # a comment\n# handmodel fit mine.trc\n"
        "handmodel view a.trc --model m.urdf [--port 0]\nmake test\n```\n\n"
        "`out/m.csv`:\n\n```csv\na,b\n```\n\n```python\nprint(1)\n```\n"
    )
    steps = _steps(monkeypatch, text)
    assert [(s.kind, s.line) for s in steps] == [
        ("run", "handmodel demo --force"),
        ("skip", "# handmodel fit mine.trc"),
        ("skip", "handmodel view a.trc --model m.urdf"),
        ("skip", "make test"),
        ("write", "out/m.csv"),
    ]
    assert steps[-1].content == "a,b\n"
