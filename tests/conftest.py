"""Shared fixtures of the test suite (keep this file small)."""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import NamedTuple

import numpy as np
import pytest

from handmodel.hand.parameters import HandParameters


@pytest.fixture
def right_params() -> HandParameters:
    """A Buchholz right hand (hand length 190 mm, breadth 85 mm)."""
    return HandParameters.from_buchholz(0.19, 0.085, side="right")


@pytest.fixture
def left_params() -> HandParameters:
    """The same hand on the left side."""
    return HandParameters.from_buchholz(0.19, 0.085, side="left")


@pytest.fixture
def rng() -> np.random.Generator:
    """A seeded random generator."""
    return np.random.default_rng(0)


# ------------------------------------------------------------------ the demo, run once
class DemoRun(NamedTuple):
    """One ``handmodel demo --quiet`` run: its output folder, exit code and printed text."""

    out: Path
    rc: int
    stdout: str
    stderr: str


@pytest.fixture(scope="session")
def demo_run(tmp_path_factory) -> DemoRun:
    """``handmodel demo --out DIR --quiet``, run once per session (about half a minute)."""
    import contextlib
    import io

    from handmodel.apps.cli import main

    out = tmp_path_factory.mktemp("demo") / "out"
    stdout, stderr = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
        rc = main(["demo", "--out", str(out), "--quiet"])
    return DemoRun(out, rc, stdout.getvalue(), stderr.getvalue())


@pytest.fixture(scope="session")
def demo_dir(demo_run) -> Path:
    """The output folder of the session's demo run (see :func:`demo_run`)."""
    assert demo_run.rc == 0, f"handmodel demo failed: {demo_run.stderr}"
    return demo_run.out


# ------------------------------------------------------ mutmut: what shared fixtures cover
# `make mutation` runs, for each mutant, only the tests that called the mutated function
# while mutmut collected its stats. A module- or session-scoped fixture is set up once, inside
# the first test that uses it, so mutmut credited the functions it calls to that test alone
# and never ran the others for their mutants (a test that fails on a mutant then counted as
# not covering it). These two hooks credit a fixture's calls to every test that uses it. They
# do nothing outside mutmut's stats pass.
_FIXTURE_HITS: dict[int, set[str]] = {}


def _mutmut_stats() -> set[str] | None:
    """The set mutmut's trampolines add hit functions to during its stats pass, else None."""
    if "mutmut" not in sys.modules:
        return None
    from mutmut.mutation.trampoline import get_mutant_under_test

    if os.environ.get("MUTANT_UNDER_TEST", get_mutant_under_test()) != "stats":
        return None
    from mutmut.state import state

    return state()._stats


class _FixtureCredit:
    """The two hooks, as a plugin: a conftest's own hooks see only the fixtures of its
    directory's nodes, and a session-scoped fixture is set up for the session node."""

    @pytest.hookimpl(hookwrapper=True)
    def pytest_fixture_setup(self, fixturedef, request):
        stats = _mutmut_stats()
        if stats is None:
            yield
            return
        before = set(stats)
        stats.clear()
        try:
            yield
        finally:
            _FIXTURE_HITS.setdefault(id(fixturedef), set()).update(stats)
            stats.update(before)

    @pytest.hookimpl(tryfirst=True)
    def pytest_runtest_teardown(self, item, nextitem):
        stats = _mutmut_stats()
        if stats is None:
            return
        for defs in item._fixtureinfo.name2fixturedefs.values():
            if defs:
                stats.update(_FIXTURE_HITS.get(id(defs[-1]), ()))


def pytest_collection_modifyitems(items):
    """Under ``--dist loadgroup`` (``make test``) a worker takes whole files, as with
    ``loadfile``, so a file's module fixtures are built once; files marked with one
    ``xdist_group`` (the demo's two) go to one worker, so its session fixtures are too."""
    for item in items:
        if not any(item.iter_markers("xdist_group")):
            item.add_marker(pytest.mark.xdist_group(item.nodeid.split("::")[0]))


def pytest_configure(config):
    if "mutmut" in sys.modules:
        config.pluginmanager.register(_FixtureCredit(), "handmodel-mutmut-fixture-credit")
