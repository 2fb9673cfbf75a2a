"""The shape of the package: arrows between its parts go one way, and modules stay small.

A *part* is a sub-package of ``dualrate`` (``dualrate.simulate``) or a top-level module
(``dualrate.cli``). Every import of every module counts, also those inside functions and
under ``TYPE_CHECKING``: a lazy import is still an arrow.
"""

from __future__ import annotations

import ast
from collections.abc import Iterator
from pathlib import Path

import pytest

import dualrate

ROOT = Path(dualrate.__file__).parent
MAX_LINES = 400
OVER_ON_OTHER_BRANCHES = {}
"""Modules known to be too long whose fix is under way elsewhere; strict: remove when fixed."""


def _modules() -> Iterator[tuple[str, Path]]:
    for path in sorted(ROOT.rglob("*.py")):
        rel = path.relative_to(ROOT.parent).with_suffix("")
        parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
        yield ".".join(parts), path


def _part(module: str) -> str:
    """``dualrate.simulate.batch`` -> ``dualrate.simulate``; ``dualrate`` stays itself."""
    return ".".join(module.split(".")[:2])


def _is_module(name: str) -> bool:
    rel = Path(*name.split("."))
    return (ROOT.parent / rel).is_dir() or (ROOT.parent / rel).with_suffix(".py").is_file()


def imported(module: str, path: Path) -> set[str]:
    """The ``dualrate`` modules that ``module`` imports (absolute and relative imports)."""
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                name = ".".join([*base, node.module] if node.module else base)
            else:
                name = node.module or ""
            out.add(name)
            # ``from dualrate import paper_values`` imports the module dualrate.paper_values
            out.update(f"{name}.{a.name}" for a in node.names if _is_module(f"{name}.{a.name}"))
    return {m for m in out if m == "dualrate" or m.startswith("dualrate.")}


def part_graph() -> dict[str, set[str]]:
    """Arrows between the parts: ``a -> b`` when a module of ``a`` imports one of ``b``."""
    graph: dict[str, set[str]] = {}
    for module, path in _modules():
        src = _part(module)
        graph.setdefault(src, set())
        for target in imported(module, path):
            dst = _part(target)
            if dst != src:
                graph[src].add(dst)
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one part (Tarjan's algorithm)."""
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
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_cycles_finds_a_planted_cycle() -> None:
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}
    assert cycles(graph) == [["a", "b", "c"]]
    assert cycles({"a": {"b"}, "b": set()}) == []


def test_imported_resolves_relative_and_from_package_imports() -> None:
    path = ROOT / "simulate" / "sweep.py"
    found = imported("dualrate.simulate.sweep", path)
    assert "dualrate.scenarios" in found
    assert "dualrate.simulate.montecarlo" in found
    report = imported("dualrate.reproduce.report", ROOT / "reproduce" / "report.py")
    assert "dualrate.paper_values" in report


def test_no_part_imports_a_part_that_imports_it_back() -> None:
    graph = part_graph()
    assert "dualrate.cli" in graph and "dualrate.commands" in graph["dualrate.cli"]
    assert cycles(graph) == []


@pytest.mark.parametrize(
    "module",
    [
        pytest.param(m, marks=pytest.mark.xfail(reason=OVER_ON_OTHER_BRANCHES[m], strict=True))
        if m in OVER_ON_OTHER_BRANCHES
        else m
        for m, _ in _modules()
    ],
)
def test_module_is_at_most_400_lines(module: str) -> None:
    path = dict(_modules())[module]
    n = len(path.read_text().splitlines())
    assert n <= MAX_LINES, f"{path.relative_to(ROOT.parent)} has {n} lines"
