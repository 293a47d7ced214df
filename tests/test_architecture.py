"""How the code is cut (issue 19): no import cycle, no function over 120 lines, no module over 700.

Imports inside functions count as imports. Since issue 19 nothing in ``gaitfit/`` is over the
limits; a function or module that grows over one is to be cut by concept, not listed here.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest
from conftest import REPO_ROOT

PACKAGE = REPO_ROOT / "gaitfit"
MAX_FUNCTION_LINES = 120
MAX_MODULE_LINES = 700


def _sources() -> dict[str, Path]:
    return {p.relative_to(REPO_ROOT).as_posix(): p for p in sorted(PACKAGE.rglob("*.py"))}


def _module_name(rel: str) -> str:
    name = rel.removesuffix(".py").replace("/", ".")
    return name.removesuffix(".__init__")


def _imports(tree: ast.AST, modules: set[str]) -> set[str]:
    """The gaitfit modules a module imports anywhere in it (``from a.b import c`` → ``a.b.c`` if a module)."""
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            for alias in node.names:
                sub = f"{node.module}.{alias.name}"
                out.add(sub if sub in modules else node.module)
        elif isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
    return out & modules


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while (w := stack.pop()) != v:
                component.append(w)
            if component:
                found.append(sorted([v, *component]))

    for v in graph:
        if v not in index:
            visit(v)
    return found


def test_no_import_cycle() -> None:
    sources = _sources()
    modules = {_module_name(rel) for rel in sources}
    graph = {}
    for rel, path in sources.items():
        name = _module_name(rel)
        graph[name] = _imports(ast.parse(path.read_text(encoding="utf-8")), modules) - {name}
    assert _cycles(graph) == []


def test_the_cycle_finder_finds_one() -> None:
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def _lengths() -> tuple[dict[str, int], dict[str, int]]:
    modules, functions = {}, {}
    for rel, path in _sources().items():
        text = path.read_text(encoding="utf-8")
        modules[rel] = len(text.splitlines())
        for node in ast.walk(ast.parse(text)):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                key = f"{rel}:{node.name}"
                functions[key] = max(functions.get(key, 0), node.end_lineno - node.lineno + 1)
    return modules, functions


@pytest.mark.parametrize(("kind", "limit"), [("module", MAX_MODULE_LINES), ("function", MAX_FUNCTION_LINES)])
def test_nothing_is_over_the_limit(kind: str, limit: int) -> None:
    lengths = _lengths()[0 if kind == "module" else 1]
    over = {k: n for k, n in lengths.items() if n > limit}
    assert not over, f"{kind}s over {limit} lines: {over} — cut them by concept"
