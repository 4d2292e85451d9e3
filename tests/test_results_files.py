"""Each benchmark's JSON says what its markdown says (the README's figures are checked on the JSON).

The benchmarks write both files from the same run; a few JSON files were first written from
their markdown alone (``--from-md``). Here the markdown is read back by the benchmark's own
parser and compared with the committed JSON, to the markdown's rounding.
"""

from __future__ import annotations

import importlib
import json
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "docs" / "results"


@pytest.fixture
def bench(monkeypatch):
    """Import a script of benchmarks/ by name."""
    monkeypatch.syspath_prepend(str(ROOT / "benchmarks"))

    def load(name: str):
        sys.modules.pop(name, None)
        return importlib.import_module(name)

    return load


def leaves(data, prefix=""):
    """A nested dict's numbers by dotted key."""
    if isinstance(data, dict):
        out = {}
        for k, v in data.items():
            out |= leaves(v, f"{prefix}{k}.")
        return out
    return {prefix[:-1]: data} if isinstance(data, (int, float)) else {}


def assert_same(from_md: dict, committed: dict, tol: float) -> None:
    a, b = leaves(from_md), leaves(committed)
    assert a, "the parser found nothing"
    diff = {k: (v, b.get(k)) for k, v in a.items() if b.get(k) is None or abs(v - b[k]) > tol}
    assert diff == {}


def read(name: str):
    return (RESULTS / name).read_text(encoding="utf-8")


def test_simulators_json_matches_its_markdown(bench):
    rows = bench("bench_simulators").rows_from_markdown(read("simulators.md"))
    assert len(rows) == 12
    assert_same(rows, json.loads(read("simulators.json"))["rows"], tol=0.0051)


def test_memory_json_matches_its_markdown(bench):
    mod = bench("bench_memory")
    frames, rows = mod.rows_from_markdown(read("memory.md"))
    assert [mod.step_key(r[0]) for r in rows] == ["baseline", "load_trial", "fit", "evaluate"]
    assert_same(mod.record(frames, rows), json.loads(read("memory.json")), tol=0.51)


@pytest.mark.parametrize("name", ["mutation", "mutation_seed5"])
def test_mutation_json_matches_its_markdown(bench, name):
    records = bench("mutation_report").records_from_markdown(read(f"{name}.md"))
    assert records["total"]["sampled"] == sum(m["sampled"] for m in records["modules"].values())
    assert_same(records, json.loads(read(f"{name}.json")), tol=1e-12)


def test_c3d_json_matches_its_markdown(bench):
    counts = bench("c3d_conformance").counts_from_markdown(read("c3d.md"))
    assert counts["through_pyc3d"] <= counts["load_trial_loads"] <= counts["either_reads"]
    assert max(counts["ezc3d_reads"], counts["pyc3d_reads"]) <= counts["either_reads"]
    data = json.loads(read("c3d.json"))
    assert_same(counts, {k: data[k] for k in counts}, tol=0)
    assert data["max_coordinate_difference_m"] <= 1e-9


def test_ik_speed_parser_reads_the_last_run_of_the_speed_section(bench):
    text = (
        "## Speed\n\n    CPU time 2.000 s -> 1,800 frames/s; wall 3.000 s ->   1,200 frames/s\n"
        "load average 0.5 before and after:\n\n"
        "    CPU time 1.000 s -> 3,600 frames/s; wall 1.200 s -> 3,000 frames/s\n\n"
        "## Later\n\n    CPU time 9.000 s -> 400 frames/s; wall 9.000 s -> 400 frames/s\n"
    )
    rec = bench("bench_ik").record_from_markdown(text)
    assert (rec["frames_per_s_cpu"], rec["frames_per_s_wall"]) == (3600, 3000)
    assert rec["load_average_before"] == 0.5


def test_batch_speedup_is_throughput_over_serial(bench):
    runs = {
        "serial": {"subjects": 40, "wall_s": 80.0},
        "pool": {"subjects": 40, "wall_s": 40.0},
        "dask": {"subjects": 40, "wall_s": 50.0},
    }
    assert bench("bench_batch").speedups(runs) == {"pool": 2.0, "dask": 1.6}
    committed = json.loads(read("batch.json"))
    assert committed["speedup"] == bench("bench_batch").speedups(committed["main"])
