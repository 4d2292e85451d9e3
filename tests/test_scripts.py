"""Every script of benchmarks/ and experiments/ still imports against the package.

The scripts are run by hand to write docs/results; none runs in the suite, so an API they use
can change under them unnoticed (bench_linearisation imported a helper that bench_coverage no
longer had). Importing runs their module level only (each guards its run by ``__main__``;
``benchrun`` is their shared helpers).
"""

from __future__ import annotations

import importlib
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SCRIPTS = sorted(p for d in ("benchmarks", "experiments") for p in (ROOT / d).glob("*.py"))


def test_the_scripts_have_distinct_names():
    stems = [p.stem for p in SCRIPTS]
    assert len(stems) == len(set(stems)) and len(stems) > 30


@pytest.mark.parametrize("path", SCRIPTS, ids=lambda p: f"{p.parent.name}/{p.name}")
def test_a_script_imports(path, monkeypatch):
    for folder in ("benchmarks", "experiments"):
        monkeypatch.syspath_prepend(str(ROOT / folder))
    monkeypatch.delitem(sys.modules, path.stem, raising=False)
    module = importlib.import_module(path.stem)
    assert module.__doc__, "a script says what it measures and where it writes it"
    if path.stem != "benchrun":  # the benchmarks' shared helpers, not a script
        assert callable(getattr(module, "main", None))
