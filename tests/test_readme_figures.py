"""Every measured README figure is tagged with its results file and equals it, to the digits shown.

A figure is tagged by an HTML comment right after it (invisible on the rendered page):
``0.56<!-- fig summary.json|fingertip_grand_mean_mm.model -->``: the file under
``docs/results/`` (written by a script of ``benchmarks/`` or ``experiments/``), then the key, a
dotted path with ``[i]`` for list items. The figure must be the file's value rounded to the
decimals the README shows (``3.4e-11`` keeps its mantissa's decimals).

A tag may name several values: a key list (``a.b,c.d``), a glob (``[*]`` over a list's items,
``*`` over a dict's values), a ratio of two keys (``a.half_mm/a.rms_mm``, element-wise for
globs of the same length) or their difference (``a.bias_mm~b.bias_mm``). Then:

* a range ``82-95<!-- fig ...|keys -->`` (or ``82 to 95``) is the values' minimum and maximum,
  each end to its own decimals;
* a single figure is every value (each must round to it), or with ``|max`` / ``|min`` their
  largest / smallest (``up to 48 degrees``).

Modifiers after the key, applied in their order: ``|less1`` (a ratio's excess over one: "26 %
higher"), ``|x100`` (a fraction shown as a percentage, any ``xN``), ``|abs`` (magnitudes: "off by
2-4 mm" of signed errors), then ``|max`` or ``|min``.

The README's other measured figures (a number with a unit, outside code) must be tagged or
stand in :data:`ALLOWED`, each with the reason it is not a result of ours.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
RESULTS = ROOT / "docs" / "results"

NUM = r"\d[\d,]*(?:\.\d+)?(?:e-?\d+)?"
# a minus is a sign unless it joins a range (``86.6-92.8``: after a digit or a tag)
SIGNED = rf"(?:(?<![\w>])-)?{NUM}"
TAG = re.compile(
    rf"(?:({SIGNED})\s*(?:-|–| to )\s*)?({SIGNED})\s*"
    r"<!-- fig ([\w./-]+)\|([^|>]+?)((?:\|\w+)*) -->"
)
MODIFIER = re.compile(r"x(\d+)|less1|abs|max|min")


@dataclass(frozen=True)
class Tag:
    """One tagged figure (or range) of a text."""

    low: str | None  # a range's first figure, else None
    shown: str
    file: str
    keys: str
    modifiers: tuple[str, ...]

    @property
    def figure(self) -> str:
        return self.shown if self.low is None else f"{self.low}-{self.shown}"


def tags(text: str) -> list[Tag]:
    out = []
    for m in TAG.finditer(text):
        mods = tuple(x for x in m.group(5).split("|") if x)
        out.append(Tag(m.group(1), m.group(2), m.group(3), m.group(4).strip(), mods))
    return out


def _parts(key: str) -> list[str]:
    return re.findall(r"\[\*\]|\[\d+\]|[^.\[\]]+", key)


def lookup(data, key: str) -> list:
    """The values at a key; a glob (``[*]``, ``*``) gives several. A dict key with a dot in it
    (``"nail prior 0.75 d"``) is found by joining parts until one matches."""
    found, parts = [data], _parts(key)
    i = 0
    while i < len(parts):
        part, step = parts[i], 1
        nxt = []
        for d in found:
            if part in ("[*]", "*"):
                nxt += list(d.values()) if isinstance(d, dict) else list(d)
            elif part.startswith("["):
                nxt.append(d[int(part[1:-1])])
            else:
                name, step = part, 1
                while name not in d and i + step < len(parts):
                    name, step = f"{name}.{parts[i + step]}", step + 1
                nxt.append(d[name])
        found, i = nxt, i + step
    return found


def values(data, keys: str) -> list[float]:
    """Every value a tag's keys name: a list of keys, each a key, a ratio of two (``a/b``) or
    a difference (``a~b``)."""
    out: list[float] = []
    for key in keys.split(","):
        op = "/" if "/" in key else "~"
        first, _, second = key.strip().partition(op)
        top = [float(v) for v in lookup(data, first)]
        if second:
            other = [float(v) for v in lookup(data, second)]
            if len(other) != len(top):
                raise KeyError(f"{key}: {len(top)} against {len(other)} values")
            top = [a / b if op == "/" else a - b for a, b in zip(top, other)]
        out += top
    return out


def _rounded(value: float, shown: str, extra: int = 0) -> str:
    """``value`` to the decimals ``shown`` has (``extra`` more, for a message)."""
    plain = shown.replace(",", "")
    if "e" in plain:
        mantissa = plain.split("e")[0]
        decimals = (len(mantissa.split(".")[1]) if "." in mantissa else 0) + extra
        return f"{value:.{decimals}e}".replace("e-0", "e-").replace("e+00", "")
    decimals = (len(plain.split(".")[1]) if "." in plain else 0) + extra
    return f"{value:.{decimals}f}"


def _same(value: float, shown: str) -> bool:
    plain = shown.replace(",", "")
    return _rounded(value, shown) in (plain, plain.replace("e-", "e-0"))


def check(text: str, results: Path = RESULTS) -> list[str]:
    """The mismatches of a text's tagged figures against the results files."""
    bad = []
    for tag in tags(text):
        path = results / tag.file
        if not path.exists():
            bad.append(f"{tag.figure}: {tag.file} does not exist")
            continue
        unknown = [m for m in tag.modifiers if not MODIFIER.fullmatch(m)]
        if unknown:
            bad.append(f"{tag.figure}: unknown modifier {unknown} in {tag.file}|{tag.keys}")
            continue
        try:
            vals = values(json.loads(path.read_text(encoding="utf-8")), tag.keys)
        except (KeyError, IndexError, TypeError, ValueError) as exc:
            bad.append(f"{tag.figure}: {tag.file} has no {tag.keys} ({exc})")
            continue
        for m in tag.modifiers:
            if m.startswith("x"):
                vals = [v * float(m[1:]) for v in vals]
            elif m == "abs":
                vals = [abs(v) for v in vals]
            elif m == "less1":
                vals = [v - 1.0 for v in vals]
        if "max" in tag.modifiers:
            vals = [max(vals)]
        elif "min" in tag.modifiers:
            vals = [min(vals)]
        where = f"{tag.file} {tag.keys}"
        if tag.low is not None:
            lo, hi = min(vals), max(vals)
            if not (_same(lo, tag.low) and _same(hi, tag.shown)):
                bad.append(f"{tag.figure} != {where} = {_rounded(lo, tag.low)}-"
                           f"{_rounded(hi, tag.shown)}")  # fmt: skip
        elif not all(_same(v, tag.shown) for v in vals):
            shown = ", ".join(_rounded(v, tag.shown, extra=2) for v in vals)
            bad.append(f"{tag.shown} != {where} = {shown}")
    return bad


# ---------------------------------------------------------------- untagged figures
UNIT = (
    r"(?:mm/rad|mm\^?2|g/cm\^3|frames/s|frames|frame|mm|MB|GB|kg|Hz|ms|s|m|%|°|deg(?:rees?)?"
    r"|x|×|times|cores?|mutants|subjects|phalanges|files|repositories|pairs|replicates)"
)
FIGURE = re.compile(rf"(?<![\w.])({NUM})((?:\s*(?:/|-|–|to|and|or)\s*{NUM})*)\s*{UNIT}(?![\w])")
CODE = re.compile(r"```.*?```|`[^`\n]*`", re.S)

ALLOWED: dict[str, str] = {
    # the paper's own figures, cited as the paper's
    "2.7 mm for its fitted model against 5.8 mm for SANTOS": "the paper's Table 2",
    # the simulated experiment's settings and the options' defaults (inputs, not results)
    "five subjects grasping a 50 mm ball at 60 Hz": "the demo's simulation settings",
    "10 s at 60 Hz": "the benchmark's trial length and rate (its settings)",
    "200k-frame TRC": "bench_memory's input size (its setting)",
    "20,000-frame budget": "the fit's frame budget (an option default, docs/method.md)",
    "200 replicates": "the intervals' default replicate count (an option default)",
    "every offset a 95 % interval": "the glove intervals' level",
    "sandwich over 1 s blocks": "the glove sandwich's block length (a setting)",
    "placement prior (10 mm per offset component)": "the prior's stated width (an input)",
    "under 10 degrees per angle": "the joint-axis prior's stated width (an input, docs/method.md)",
    "at 0 / 0.15 / 0.3 mm of noise": "the noise levels diag_shaft_noise simulates (inputs)",
    "system with 0.15 mm of noise": "a noise level diag_shaft_noise simulates (an input)",
    "the 0.4 mm bar": "issue 23's bar for the identifying protocol (a target)",
    "clusters 12 mm wide": "the cluster size feasibility_clusters simulates (an input)",
    "(95 % 1.110": "the glove scale interval's level",
    "0.3 mm marker noise, skin sliding of 2.5 mm/rad (SD 0.8)": "the simulator's artefacts",
    "1 / 3 mm noise, 160 pairs each": "bench_coverage's simulated noise and pair count",
    "5 subjects per row": "bench_simulators' sample size (its setting)",
    "15 phalanges x 5 subjects": "bench_simulators' sample size (its setting)",
    "median CPU time over 5 subjects": "bench_fit's sample size (its setting)",
    "median over 5 subjects": "bench_fit's sample size (its setting)",
    "Machine: x86_64, 2 cores": "the machine",
    "| 95 % interval coverage": "the interval's level",
    "to 1e-6 m at random postures": "a test's tolerance (tests/test_simulators.py)",
    "20 single-frame deletions and one 10 m spike": "bench_stability's cases (its setting)",
    "691 frames at 15 Hz": "the caliscope recording's size and rate (its metadata)",
    "6000 frames at 100 Hz": "the glove recording's size and rate (its metadata)",
    "50 random postures": "opensim_agreement's sample size (its setting)",
    "30-frame grasp": "opensim_agreement's trial (its setting)",
    "(0.3 mm\nnoise, no sliding, no gaps)": "opensim_agreement's trial (its setting)",
    "a Cauchy loss (5 mm)": "the IK's loss scale (an option default)",
    "(SD 0.5 mm, `handmodel fit --placements FILE`)": "the placements' stated SD (an input)",
    "the measurement's own 0.5 mm": "the placements' stated SD (an input)",
    "stated 2 mm SD from CT studies": "the thumb-base prior's stated width (an input)",
    "(the benchmark's lab: SD 0.5 mm)": "the placements' stated SD (an input)",
    "between 5 s blocks": "the drift blocks' length (an option default)",
    "(`--bootstrap N`, default 200;": "an option default",
    "(default 200 replicates)": "an option default",
    "the default 100 iterations": "an option default",
    "5 %": "the refined method's threshold (an option default, docs/method.md)",
    # anthropometric and physical constants
    "(tissue\n  density 1.1 g/cm^3)": "a physical constant",
    "the published coupling DIP = 2/3 PIP": "the published coupling ratio (Rijpkema and Girard)",
    # the quality targets: the bars a result is measured against (docs/method.md), not results
    "| 0.2 mm |": "a target",
    "| 0.8 mm |": "a target",
    "| 0.4 mm |": "a target",
    "| +-0.2 mm |": "a target",
    "the target is 1.0 s": "a target",
    "the target is 1.7x": "a target",
    "the target is 5 s": "a target",
    "the target is 2,000": "a target",
    "the target is 400 MB": "a target",
    "the 25 % target": "a target (the plan against the coverage benchmark)",
    "the target is 90 %": "a target",
    "the target is 0.1 mm": "a target",
    "| 0.8 mm: missed |": "a target",
    "| 0.5 mm: missed |": "a target",
    "| 90-98 % |": "a target",
    "above the 0.5 mm target": "a target",
    "the 90-98 % and 2.5 x targets": "targets",
    "bars (0.4 mm RMS, +-0.2 mm bias per segment over\nall 15 phalanges, intervals of "
    "90-98 %) are met": "issue 23's identifying-protocol bars (targets)",
    "(by 20 degrees or more;": "the cluster protocol's rule (clusterfit.CMC_SPAN_DEG, a setting)",
    "the 0.4 mm / 0.2 mm bars": "targets",
    "above the 0.4 mm\ntarget": "a target",
    "(95 % interval": "the interval's level",
    "95 % block-bootstrap interval": "the level",
    "95 % intervals on every length": "the interval's level",
    "its 95 % interval": "the interval's level",
    "their combined 95 % intervals": "the level",
    "95th percentiles": "a percentile's name",
    "95 % half-width": "the interval's level",
    # the command's start-up, measured by hand and stated as an order of magnitude
    "about 1.5 s of CPU: Python, NumPy, Pinocchio": "an order of magnitude, not a result",
    "about 10 s": "make reproduce's duration, an order of magnitude, not a result",
}
"""Figures of the README that are not our results, by the text around them: why each stays."""


def untagged(text: str, allowed: dict[str, str] = ALLOWED) -> list[str]:
    """The README's measured figures (a number with a unit, outside code) neither tagged nor
    allowed, each with its line number."""
    spans = [m.span() for m in CODE.finditer(text)]  # code
    spans += [m.span() for m in TAG.finditer(text)]  # tagged figures and their tags
    for snippet in allowed:  # whole words: "5 %" does not allow "95 %"
        spans += [m.span() for m in re.finditer(rf"(?<![\w.]){re.escape(snippet)}(?!\w)", text)]
    blank = list(text)
    for a, b in spans:  # blanked, line breaks kept
        blank[a:b] = ["\n" if c == "\n" else "\0" for c in text[a:b]]
    cleaned = "".join(blank)
    return [f"line {cleaned.count(chr(10), 0, m.start()) + 1}: {m.group()!r}"
            for m in FIGURE.finditer(cleaned)]  # fmt: skip


# ---------------------------------------------------------------- tests
def test_readme_figures_equal_their_results_files():
    text = README.read_text(encoding="utf-8")
    assert len(tags(text)) >= 140, len(tags(text))  # every results figure, tagged
    assert check(text) == []


def test_docs_pages_figures_equal_their_results_files():
    """docs/*.md quote results too: the figures they tag equal the files (method.md's
    results paragraphs are tagged; its priors, options and targets are inputs)."""
    pages = {p.name: p.read_text(encoding="utf-8") for p in (ROOT / "docs").glob("*.md")}
    assert len(tags(pages["method.md"])) >= 30
    assert {name: check(text) for name, text in pages.items()} == {name: [] for name in pages}


def test_every_measured_readme_figure_is_tagged_or_allowed():
    text = README.read_text(encoding="utf-8")
    assert untagged(text) == []
    stale = [s for s in ALLOWED if s not in text]  # an allowance outliving its figure
    assert stale == []


def test_an_untagged_figure_is_caught():
    text = README.read_text(encoding="utf-8")
    planted = text.replace("## Command line", "The fit takes 0.93 s here.\n\n## Command line")
    assert untagged(planted) == [f"line {planted[:planted.index('0.93')].count(chr(10)) + 1}: "
                                 "'0.93 s'"]  # fmt: skip
    # a range, a list, a code span and a tagged figure
    assert untagged("medians 0.3-0.7 mm and 1 / 2 MB", {}) == [
        "line 1: '0.3-0.7 mm'",
        "line 1: '1 / 2 MB'",
    ]
    assert untagged("`--noise-mm 0.3 mm` 0.5<!-- fig r.json|a --> mm", {}) == []
    assert untagged("```\nfit 4 s\n```\nthen 5 s", {}) == ["line 4: '5 s'"]


def test_a_drifted_figure_is_caught(tmp_path):
    (tmp_path / "r.json").write_text(json.dumps({"a": {"b": [0.5, 1.3849]}, "c": 0.95}))
    ok = "1.38<!-- fig r.json|a.b[1] --> and 95.0<!-- fig r.json|c|x100 --> %"
    assert check(ok, tmp_path) == []
    assert check("1.39<!-- fig r.json|a.b[1] -->", tmp_path) == ["1.39 != r.json a.b[1] = 1.3849"]
    assert check("95<!-- fig r.json|c -->", tmp_path) == ["95 != r.json c = 0.95"]
    assert len(check("1<!-- fig gone.json|a -->", tmp_path)) == 1
    assert len(check("1<!-- fig r.json|nope -->", tmp_path)) == 1
    assert len(check("1<!-- fig r.json|c|x100|sqrt -->", tmp_path)) == 1
    # a range of two tags: its second figure is not negative; a figure after a space may be
    (tmp_path / "s.json").write_text(json.dumps({"lo": 0.866, "hi": 0.928, "d": -0.65}))
    both = (
        "86.6<!-- fig s.json|lo|x100 -->-92.8<!-- fig s.json|hi|x100 --> and "
        "-0.65<!-- fig s.json|d -->"
    )
    assert [t.figure for t in tags(both)] == ["86.6", "92.8", "-0.65"]
    assert check(both, tmp_path) == []


def test_a_range_is_the_min_and_max_of_its_keys(tmp_path):
    rows = {"rows": [{"m": 0.29, "p": 0.79, "h": 4.18, "r": 0.547}, {"m": 0.69, "p": 2.61,
                     "h": 4.07, "r": 0.330}, {"m": 0.44, "p": 1.87, "h": 4.19, "r": 1.91}],
            "t": {"a": -3.99, "b": 2.05, "c": 2.31}, "e": 3.4e-11}  # fmt: skip
    (tmp_path / "g.json").write_text(json.dumps(rows))
    ok = (
        "medians 0.3-0.7<!-- fig g.json|rows[*].m --> mm, 95th 0.8-2.6<!-- fig g.json|rows[*].p -->"
        " mm, 2.2-12.3<!-- fig g.json|rows[*].h/rows[*].r --> x, 7.6 to 12.3<!-- fig "
        "g.json|rows[0].h/rows[0].r,rows[1].h/rows[1].r --> x, off by 2-4<!-- fig g.json|t.*|abs"
        " --> mm, up to 2.61<!-- fig g.json|rows[*].p|max --> mm, about 4<!-- fig "
        "g.json|rows[*].h --> mm, within 3.4e-11<!-- fig g.json|e --> m, 2.9<!-- fig "
        "g.json|rows[2].h/rows[1].h|less1|x100 --> % higher"
    )
    assert [t.figure for t in tags(ok)][:4] == ["0.3-0.7", "0.8-2.6", "2.2-12.3", "7.6-12.3"]
    assert check(ok, tmp_path) == []
    # a drifted end, a value outside a single figure, a wrong reducer: each caught
    assert check("0.3-0.8<!-- fig g.json|rows[*].m --> mm", tmp_path) == [
        "0.3-0.8 != g.json rows[*].m = 0.3-0.7"
    ]
    assert len(check("0.2-0.7<!-- fig g.json|rows[*].m --> mm", tmp_path)) == 1
    assert len(check("off by 2-4<!-- fig g.json|t.* --> mm", tmp_path)) == 1  # -3.99 is signed
    assert len(check("about 0.5<!-- fig g.json|rows[*].m --> mm", tmp_path)) == 1
    assert len(check("up to 2.61<!-- fig g.json|rows[*].p|min --> mm", tmp_path)) == 1
    assert len(check("3.5e-11<!-- fig g.json|e --> m", tmp_path)) == 1
    assert len(check("1<!-- fig g.json|rows[*].h/e --> x", tmp_path)) == 1  # 3 over 1
    # a difference; a dict key with a dot in it
    (tmp_path / "k.json").write_text(json.dumps({"s": {"as is": [1.41, -1.20], "nail 0.75 d":
                                                       [0.92, -0.20]}}))  # fmt: skip
    diff = (
        "+0.49<!-- fig k.json|s.as is[0]~s.nail 0.75 d[0] --> / "
        "-1.00<!-- fig k.json|s.as is[1]~s.nail 0.75 d[1] -->"
    )
    assert check(diff, tmp_path) == []
    assert len(check("0.50<!-- fig k.json|s.as is[0]~s.nail 0.75 d[0] -->", tmp_path)) == 1


def test_tagged_files_are_written_by_a_script():
    """Each results file the README cites is one a script of benchmarks/ or experiments/ says
    it writes."""
    names = sorted({t.file for t in tags(README.read_text(encoding="utf-8"))})
    assert len(names) >= 18, names
    scripts = {
        p: p.read_text(encoding="utf-8")
        for folder in ("benchmarks", "experiments")
        for p in (ROOT / folder).glob("*.py")
    }
    stems = {name: name.removesuffix(".json") for name in names}
    # a script names the file, or writes the JSON beside the markdown of the same name
    unwritten = [
        name
        for name in names
        if not any(name in text or f"{stems[name]}.md" in text for text in scripts.values())
    ]
    assert unwritten == []
