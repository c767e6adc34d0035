"""The package is laid out as its data flow: this test reads every module's
imports (top level, inside functions and under ``TYPE_CHECKING`` alike) and
fails on an import cycle or on a wing importing a wing above it.

    ground floor (errors, _io, schema)  <  parsers, cell  <  characterisation, vehicle
    <  schedules, archive  <  reports  <  commands  <  cli
"""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parents[1] / "cyclerkit"

#: wing -> rank; a module may import its own wing or a wing of lower rank only.
RANK = {
    "ground": 0,
    "parsers": 1, "cell": 1,
    "characterisation": 2, "vehicle": 2,
    "schedules": 3, "archive": 3,
    "reports": 4,
    "commands": 5,
    "cli": 6, "__main__": 7,
}


def _module_name(path: Path) -> str:
    rel = path.relative_to(PKG.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _modules() -> dict[str, Path]:
    return {_module_name(p): p for p in PKG.rglob("*.py")}


def _imports(name: str, path: Path, known: set[str]) -> set[str]:
    """Modules of the package that *name* imports anywhere in its body."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    pkg = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                if a.name.startswith("cyclerkit"):
                    out.add(a.name)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = pkg.split(".")
                base = base[: len(base) - (node.level - 1)]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            if not mod.startswith("cyclerkit"):
                continue
            for a in node.names:  # `from . import x` may name a submodule
                sub = f"{mod}.{a.name}"
                out.add(sub if sub in known else mod)
    return {m for m in out if m in known and m != name}


GROUND = {"errors", "_io", "schema", "_log", "_progress"}


def _wing(mod: str) -> str:
    parts = mod.split(".")
    w = parts[1] if len(parts) > 1 else "__init__"
    return "ground" if w in GROUND else w


@pytest.fixture(scope="module")
def graph() -> dict[str, set[str]]:
    mods = _modules()
    known = set(mods)
    return {m: _imports(m, p, known) for m, p in mods.items()}


def test_every_wing_has_a_rank(graph):
    missing = sorted({_wing(m) for m in graph} - set(RANK) - {"__init__", "data"})
    assert {"parsers", "cell", "characterisation", "vehicle", "schedules", "reports", "commands"} <= set(
        _wing(m) for m in graph)
    assert not missing, f"wings without a place in the layout: {missing} (add them to RANK)"


def test_no_upward_or_sideways_imports(graph):
    bad = []
    for mod, deps in graph.items():
        w = _wing(mod)
        if w == "__init__":  # the top-level package maps names lazily, by string
            continue
        for d in deps:
            dw = _wing(d)
            if dw == w or dw == "__init__" and d == "cyclerkit":
                continue
            if RANK[dw] >= RANK[w]:
                bad.append(f"{mod} imports {d} ({w} rank {RANK[w]} -> {dw} rank {RANK[dw]})")
    assert not bad, "imports against the data flow:\n" + "\n".join(sorted(bad))


def test_no_import_cycles(graph):
    # Tarjan's strongly connected components over the module graph.
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    cycles: list[list[str]] = []
    counter = [0]

    def visit(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph[v]:
            # a package's __init__ re-exporting its own submodules is not a cycle of concepts
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                cycles.append(sorted(comp))

    for v in graph:
        if v not in index:
            visit(v)
    assert not cycles, f"import cycles: {cycles}"


def test_modules_stay_small():
    big = {m: n for m, p in _modules().items()
           if (n := len(p.read_text(encoding="utf-8").splitlines())) > 650}
    assert not big, f"modules over ~600 lines (split them by concept): {big}"


def test_graph_sees_known_edges(graph):
    # the checker itself must see imports, or the tests above pass vacuously
    assert "cyclerkit.errors" in graph["cyclerkit.parsers"]
    assert "cyclerkit.cell.model" in graph["cyclerkit.cell"]
