"""Every README figure tagged with its results file equals that file, to the digits shown.

A figure is tagged by an HTML comment right after it (invisible on the rendered page):
``0.56<!-- fig summary.json|fingertip_grand_mean_mm.model -->``, the file under
``docs/results/`` (written by a script of ``benchmarks/``), the key a dotted path with ``[i]``
for list items, and an optional ``|x100`` (a fraction shown as a percentage). The figure must be
the file's value rounded to the decimals the README shows.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
RESULTS = ROOT / "docs" / "results"
# a minus is a sign unless it joins a range (``86.6-92.8``: after a digit or a tag)
TAG = re.compile(
    r"((?:(?<![\w>])-)?\d[\d,]*(?:\.\d+)?)\s*<!-- fig ([\w./-]+)\|([^|>]+?)(?:\|x(\d+))? -->"
)


def tags(text: str) -> list[tuple[str, str, str, float]]:
    return [(m.group(1), m.group(2), m.group(3).strip(), float(m.group(4) or 1))
            for m in TAG.finditer(text)]  # fmt: skip


def lookup(data, key: str):
    for part in re.findall(r"[^.\[\]]+|\[\d+\]", key):
        data = data[int(part[1:-1])] if part.startswith("[") else data[part]
    return data


def check(text: str, results: Path = RESULTS) -> list[str]:
    """The mismatches of a text's tagged figures against the results files."""
    bad = []
    for shown, name, key, scale in tags(text):
        path = results / name
        if not path.exists():
            bad.append(f"{shown}: {name} does not exist")
            continue
        value = float(lookup(json.loads(path.read_text(encoding="utf-8")), key)) * scale
        decimals = len(shown.split(".")[1]) if "." in shown else 0
        if f"{value:.{decimals}f}" != shown.replace(",", ""):
            bad.append(f"{shown} != {name} {key} = {value:.{decimals + 2}f}")
    return bad


def test_readme_figures_equal_their_results_files():
    text = README.read_text(encoding="utf-8")
    found = tags(text)
    assert len(found) >= 80, len(found)  # every figure of the results tables, tagged
    assert check(text) == []


def test_a_drifted_figure_is_caught(tmp_path):
    (tmp_path / "r.json").write_text(json.dumps({"a": {"b": [0.5, 1.3849]}, "c": 0.95}))
    ok = "1.38<!-- fig r.json|a.b[1] --> and 95.0<!-- fig r.json|c|x100 --> %"
    assert check(ok, tmp_path) == []
    assert check("1.39<!-- fig r.json|a.b[1] -->", tmp_path) == ["1.39 != r.json a.b[1] = 1.3849"]
    assert check("95<!-- fig r.json|c -->", tmp_path) == ["95 != r.json c = 0.95"]
    assert len(check("1<!-- fig gone.json|a -->", tmp_path)) == 1
    # a range: its second figure is not negative; a figure after a space may be
    (tmp_path / "s.json").write_text(json.dumps({"lo": 0.866, "hi": 0.928, "d": -0.65}))
    both = (
        "86.6<!-- fig s.json|lo|x100 -->-92.8<!-- fig s.json|hi|x100 --> and "
        "-0.65<!-- fig s.json|d -->"
    )
    assert [t[0] for t in tags(both)] == ["86.6", "92.8", "-0.65"]
    assert check(both, tmp_path) == []


def test_tagged_files_are_written_by_a_benchmark():
    """Each results file the README cites is one a script of benchmarks/ says it writes."""
    names = sorted({name for _, name, _, _ in tags(README.read_text(encoding="utf-8"))})
    assert len(names) >= 12, names
    scripts = {p: p.read_text(encoding="utf-8") for p in (ROOT / "benchmarks").glob("*.py")}
    stems = {name: name.removesuffix(".json") for name in names}
    # a script names the file, or writes the JSON beside the markdown of the same name
    unwritten = [
        name
        for name in names
        if not any(name in text or f"{stems[name]}.md" in text for text in scripts.values())
    ]
    assert unwritten == []
