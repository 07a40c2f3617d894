"""The package's import graph: no circles, and no module importing a layer above its own.

Every ``import``/``from ... import`` of a ``pctp_sumo`` module counts, also the ones inside functions
(made lazy for speed) and under ``TYPE_CHECKING``: a circle that only type checkers see is still two
modules that cannot be understood one without the other.
"""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "pctp_sumo"

# Lower number = lower layer. A module may import its own layer and the ones below.
LAYERS = {
    "": 0,  # pctp_sumo/__init__ (the version)
    "errors": 0,
    "constants": 0,
    "torch_floor": 0,  # the torch version check
    "fileio": 0,
    "config": 0,
    "recipes": 0,  # package data (the embedded default recipe, the shipped recipes)
    "specs": 0,  # package data (the shipped sweep specs)
    "resources": 0,  # shipped recipes and specs by name
    "overrides": 0,  # --set section.key=value
    "scenarios": 1,  # the AV2 format, a run's record, windows: what simulation hands down
    "sim": 2,  # SUMO: networks, demand, libsumo runs, SUMO -> AV2 frames
    "data": 2,
    "metrics": 2,
    "generation": 3,  # orchestration above sim and scenarios
    "stats": 3,  # `pctp-sumo stats`: reads a generated dataset through the data reader
    "model": 3,
    "training": 4,
    "evaluation": 5,
    "catalog": 6,  # `pctp-sumo list`: presets, methods, shipped recipes and specs
    "sweep": 6,  # grids of training runs scored as `eval` scores them, and their reports
    "cli": 7,
    "__main__": 8,
}


def module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def import_graph() -> dict[str, set[str]]:
    modules = {module_name(p): p for p in PACKAGE.rglob("*.py")}
    graph: dict[str, set[str]] = {}
    for name, path in modules.items():
        deps: set[str] = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("pctp_sumo"):
                # `from pctp_sumo.x import y` imports the module y when there is one, else x
                subs = {f"{node.module}.{a.name}" for a in node.names} & modules.keys()
                deps |= subs or {node.module}
            elif isinstance(node, ast.Import):
                deps |= {a.name for a in node.names if a.name.startswith("pctp_sumo")}
        graph[name] = {d for d in deps if d in modules and d != name}
    return graph


def circles(graph: dict[str, set[str]]) -> list[set[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    out: list[set[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = set()
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.add(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(comp)

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def layer(module: str) -> int:
    parts = module.split(".")
    return LAYERS[parts[1] if len(parts) > 1 else ""]


def test_no_import_circles() -> None:
    found = circles(import_graph())
    assert not found, f"import circles: {[sorted(c) for c in found]}"


def test_no_upward_imports() -> None:
    graph = import_graph()
    upward = sorted(f"{m} -> {d}" for m, deps in graph.items() for d in deps if layer(d) > layer(m))
    assert not upward, upward


def test_every_package_has_a_layer() -> None:
    assert {m.split(".")[1] if "." in m else "" for m in import_graph()} <= LAYERS.keys()


def test_the_checker_finds_a_circle() -> None:
    assert circles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [{"a", "b", "c"}]


def test_comments_cite_nothing_the_repository_lacks() -> None:
    """Comments state facts; they do not point at research notes or issue numbers outside the repo."""
    import re

    root = PACKAGE.parent
    pattern = re.compile(r"\b(pcnet|av2|peers|design)\.md\b|\bissue \d+\b|shared/research")
    hits = [
        f"{p.relative_to(root)}:{i}"
        for d in ("pctp_sumo", "tests", "benchmarks")
        for p in (root / d).rglob("*.py")
        if p.name != "test_imports.py"
        for i, line in enumerate(p.read_text().splitlines(), 1)
        if pattern.search(line)
    ]
    assert not hits, hits
