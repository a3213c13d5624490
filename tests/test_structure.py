"""The code's shape, read from its source: no module outside ``solvers/obstacles/`` asks what
kind an obstacle is, no import cycle (type-only imports included), functions and modules a
reader can take in."""

from __future__ import annotations

import ast
import re
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("service", "solvers", "schemas")
#: a test of an obstacle's class or kind (the kinds' own package may, and nothing else)
KIND_TEST = re.compile(
    r"isinstance\([^)]*\b(MovingCircle|TrackedCircle|UncertainCircle|Zone|Region)\b"
    r"|\.kind\s*==|\bkind\s*===?\s*[\"']"
)
MAX_FUNCTION_LINES = 120
MAX_MODULE_LINES = 600


def sources() -> dict[str, Path]:
    """Module name -> file, for every module of the packages."""
    out = {}
    for top in PACKAGES:
        for path in sorted((ROOT / top).rglob("*.py")):
            name = ".".join(path.relative_to(ROOT).with_suffix("").parts)
            out[name.removesuffix(".__init__")] = path
    return out


def test_no_module_outside_the_kinds_asks_what_kind_an_obstacle_is() -> None:
    found = []
    files = [p for p in sources().values() if "obstacles" not in p.relative_to(ROOT).parts[:2]]
    files += sorted((ROOT / "service" / "static").glob("*.js"))
    for path in files:
        for k, line in enumerate(path.read_text().splitlines(), 1):
            if KIND_TEST.search(line):
                found.append(f"{path.relative_to(ROOT)}:{k}: {line.strip()}")
    assert not found, "\n".join(found)


def _imports(modules: dict[str, Path]) -> dict[str, set[str]]:
    """Who imports whom among the modules (type-only imports included; a module's own
    packages left out: importing a package runs its __init__, which is no cycle of the
    module's making)."""

    def resolve(name: str) -> str:
        while name and name not in modules:
            name = name.rpartition(".")[0]
        return name

    graph: dict[str, set[str]] = defaultdict(set)
    for name, path in modules.items():
        own = {".".join(name.split(".")[:i]) for i in range(1, name.count(".") + 1)}
        for node in ast.walk(ast.parse(path.read_text())):
            targets: list[str] = []
            if isinstance(node, ast.ImportFrom) and node.module and not node.level:
                targets = [resolve(f"{node.module}.{a.name}") for a in node.names]
            elif isinstance(node, ast.Import):
                targets = [resolve(a.name) for a in node.names]
            graph[name].update(t for t in targets if t and t != name and t not in own)
    return graph


def test_no_import_cycle() -> None:
    graph = _imports(sources())
    cycles: list[list[str]] = []
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []

    def visit(v: str) -> None:  # Tarjan's strongly connected components
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                cycles.append(sorted(component))

    for v in list(graph):
        if v not in index:
            visit(v)
    assert not cycles, cycles


def test_functions_and_modules_fit_a_reading() -> None:
    long = []
    for path in sources().values():
        text = path.read_text()
        if text.count("\n") > MAX_MODULE_LINES:
            long.append(f"{path.relative_to(ROOT)}: {text.count(chr(10))} lines")
        for node in ast.walk(ast.parse(text)):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                lines = (node.end_lineno or node.lineno) - node.lineno + 1
                if lines > MAX_FUNCTION_LINES:
                    long.append(f"{path.relative_to(ROOT)}:{node.lineno} {node.name}: {lines}")
    assert not long, long
