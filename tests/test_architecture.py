"""The package's layout: no import cycles among its modules, and no layer importing one that is
meant to sit above it (the order is the table of docs/architecture.md, read here).

Every import statement of every module counts, at any depth (inside functions too), by the
standard library's ``ast``."""

from __future__ import annotations

import ast
import re
import sys
from pathlib import Path

import pytest

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "handmodel"
ARCHITECTURE = ROOT / "docs" / "architecture.md"
MAX_LINES = 800
API = "api"  # handmodel/__init__.py and __main__.py: above every layer


def allowed_imports(text: str) -> dict[str, set[str]]:
    """Layer -> the layers it may import, from the "Layers" table of docs/architecture.md."""
    section = text.split("## Layers", 1)[1].split("\n## ", 1)[0]
    table: dict[str, set[str]] = {}
    for line in section.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) != 3 or not cells[0].startswith("`"):
            continue
        layer = cells[0].strip("`").rstrip("/")
        table[layer] = {name.rstrip("/") for name in re.findall(r"`([^`]+)`", cells[2])}
    return table


def module_name(path: Path, package: Path = PACKAGE) -> str:
    parts = path.relative_to(package.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def import_graph(package: Path = PACKAGE) -> dict[str, set[str]]:
    """Module -> the package's modules it imports (every ``import`` and ``from`` at any depth)."""
    files = {module_name(p, package): p for p in package.rglob("*.py")}
    graph: dict[str, set[str]] = {}
    for name, path in files.items():
        is_package = path.name == "__init__.py"
        here = name.split(".") if is_package else name.split(".")[:-1]
        found: set[str] = set()
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Import):
                targets = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    parent = here[: len(here) - (node.level - 1)]
                    base = ".".join([*parent, *([node.module] if node.module else [])])
                # ``from pkg import mod`` imports the module; ``from mod import name`` the module
                targets = [
                    f"{base}.{a.name}" if f"{base}.{a.name}" in files else base for a in node.names
                ]
            else:
                continue
            for target in targets:
                while target and target not in files:  # ``import a.b.c`` of a module: a.b.c
                    target = target.rpartition(".")[0]
                if target and target != name:
                    found.add(target)
        graph[name] = found
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one node (Tarjan), and self-loops."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1 or v in graph.get(v, ()):
                out.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def layer_of(module: str) -> str:
    parts = module.split(".")
    if module in ("handmodel", "handmodel.__main__"):
        return API
    return "top" if len(parts) == 2 else parts[1]


@pytest.fixture(scope="module")
def table() -> dict[str, set[str]]:
    return allowed_imports(ARCHITECTURE.read_text(encoding="utf-8"))


@pytest.fixture(scope="module")
def graph() -> dict[str, set[str]]:
    return import_graph()


def test_the_cycle_finder_finds_a_cycle_through_an_import_inside_a_function(tmp_path):
    """The check can fail: a planted cycle (one side imports inside a function) is found."""
    pkg = tmp_path / "handmodel"
    (pkg / "a").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "a" / "__init__.py").write_text("")
    (pkg / "a" / "one.py").write_text("from . import two\n")
    (pkg / "a" / "two.py").write_text("def f():\n    from ..a.one import x\n")
    (pkg / "three.py").write_text("import handmodel.a.two\n")
    planted = import_graph(pkg)
    assert planted["handmodel.a.two"] == {"handmodel.a.one"}
    assert planted["handmodel.three"] == {"handmodel.a.two"}
    assert cycles(planted) == [["handmodel.a.one", "handmodel.a.two"]]


def test_no_import_cycles_among_the_modules(graph):
    assert len(graph) > 40  # the whole package was read
    assert cycles(graph) == []


def test_the_layer_table_is_an_order(table):
    """The table names every layer once, each allowed import is a layer of the table, and the
    rows are in an order in which every layer imports only rows above it."""
    layers = list(table)
    assert layers[0] == "top" and len(layers) >= 6
    for k, layer in enumerate(layers):
        assert table[layer] <= set(layers[:k]), f"{layer} may import a layer below its row"


def test_every_subpackage_is_a_layer_and_is_shipped(table):
    on_disk = {p.name for p in PACKAGE.iterdir() if (p / "__init__.py").is_file()}
    assert on_disk == set(table) - {"top"}
    shipped = set(
        tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"]
    )
    every = {module_name(p.parent) for p in PACKAGE.rglob("__init__.py")}
    assert every <= shipped, sorted(every - shipped)


def test_no_layer_imports_one_above_it(graph, table):
    bad = []
    for module, targets in sorted(graph.items()):
        src = layer_of(module)
        for target in sorted(targets):
            dst = layer_of(target)
            if dst == API and src != API:
                bad.append(f"{module} imports the package's API ({target})")
            elif src in (API, dst) or dst == "top":
                continue
            elif src == "top" or dst not in table[src]:
                bad.append(f"{module} ({src}) imports {target} ({dst})")
    assert bad == []


def test_no_module_is_longer_than_800_lines_without_saying_why():
    long = []
    for path in sorted(PACKAGE.rglob("*.py")):
        text = path.read_text(encoding="utf-8")
        doc = ast.get_docstring(ast.parse(text)) or ""
        if text.count("\n") > MAX_LINES and "longer than 800 lines" not in doc:
            long.append(f"{path.relative_to(ROOT)}: {text.count(chr(10))} lines")
    assert long == []


def test_the_documented_module_paths_are_the_modules():
    import handmodel
    import handmodel.apps.study
    import handmodel.apps.viewer
    import handmodel.motion.ik
    import handmodel.simulate.synth

    assert handmodel.ik is handmodel.motion.ik
    assert handmodel.synth is handmodel.simulate.synth
    assert handmodel.study is handmodel.apps.study
    assert handmodel.viewer is handmodel.apps.viewer
    assert callable(handmodel.evaluate)  # the function, not the evaluation subpackage
    assert set(handmodel.__all__) <= set(dir(handmodel)) | {"ik", "study", "synth", "viewer"}


def test_the_names_and_the_joint_limits_agree():
    """The joint names (handmodel.names) and their limits (hand.anthropometry) are written
    in two modules: the same 25 joints in the same order."""
    from handmodel.hand.anthropometry import JOINT_LIMITS_RAD
    from handmodel.names import DIGIT_JOINTS, DIGITS, JOINT_NAMES, WRIST_JOINTS

    assert tuple(JOINT_LIMITS_RAD) == JOINT_NAMES
    assert len(JOINT_NAMES) == 25 == len(WRIST_JOINTS) + sum(len(DIGIT_JOINTS[d]) for d in DIGITS)
