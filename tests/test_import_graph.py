"""No import circle between the files of ``tomato_nerf``, and no file over :data:`MAX_LINES` lines (issue 28).

Every module is parsed with :mod:`ast` (nothing is imported), and every import of a project module is an
edge: at the top, under ``if TYPE_CHECKING:`` and inside functions alike (an import moved into a function
hides a circle from Python, not from the reader). A circle is a strongly connected component of more than
one file. ``python -m tests.test_import_graph`` prints the circles and the function-level imports.
"""

from __future__ import annotations

import ast
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Dict, Iterator, List, Optional, Set

PACKAGE = "tomato_nerf"
ROOT = Path(__file__).resolve().parents[1]
MAX_LINES = 400
"""A module longer than this holds more than one job: split it (issue 28)."""

KNOWN_CYCLES: List[Set[str]] = []
"""Circles that are known and owned by another change: listed here, they do not fail the test (remove an
entry once its circle is broken; a new circle, or a known one that grows, fails)."""


@dataclass(frozen=True)
class Edge:
    source: str
    target: str
    line: int
    where: str
    """"top", "type-checking" or "function"."""


def modules(root: Path = ROOT) -> Dict[str, Path]:
    """{dotted module name: file} of every module of the package (a package is its ``__init__.py``)."""
    found = {}
    for path in sorted((root / PACKAGE).rglob("*.py")):
        parts = list(path.relative_to(root).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        found[".".join(parts)] = path
    return found


def _owner(name: str, known: Dict[str, Path]) -> Optional[str]:
    """The module that defines ``name`` (a module, or an attribute of one)."""
    while name and name not in known:
        name = name.rpartition(".")[0]
    return name or None


def _where(node: ast.AST, parents: Dict[ast.AST, ast.AST]) -> str:
    while node in parents:
        node = parents[node]
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)):
            return "function"
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            return "type-checking"
    return "top"


def edges(known: Dict[str, Path]) -> Iterator[Edge]:
    """Every import of a project module by a project module."""
    for module, path in known.items():
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        parents = {child: node for node in ast.walk(tree) for child in ast.iter_child_nodes(node)}
        package = module if path.name == "__init__.py" else module.rpartition(".")[0]
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                    base = ".".join(anchor + ([node.module] if node.module else []))
                # "from a import b" imports module a.b when there is one, else attribute b of a
                names = [f"{base}.{alias.name}" for alias in node.names if f"{base}.{alias.name}" in known] or [base]
            else:
                continue
            for name in names:
                target = _owner(name, known) if name.split(".")[0] == PACKAGE else None
                if target is not None and target != module:
                    yield Edge(module, target, node.lineno, _where(node, parents))


def cycles(graph: Dict[str, Set[str]]) -> List[Set[str]]:
    """Strongly connected components of more than one module (Tarjan, iterative)."""
    index: Dict[str, int] = {}
    low: Dict[str, int] = {}
    stack: List[str] = []
    on_stack: Set[str] = set()
    found: List[Set[str]] = []
    for start in graph:
        if start in index:
            continue
        work = [(start, iter(sorted(graph[start])))]
        index[start] = low[start] = len(index)
        stack.append(start)
        on_stack.add(start)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is not None:
                if child not in index:
                    index[child] = low[child] = len(index)
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(sorted(graph[child]))))
                elif child in on_stack:
                    low[node] = min(low[node], index[child])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[node])
            if low[node] == index[node]:
                component = set()
                while True:
                    member = stack.pop()
                    on_stack.discard(member)
                    component.add(member)
                    if member == node:
                        break
                if len(component) > 1:
                    found.append(component)
    return found


def import_graph() -> Dict[str, Set[str]]:
    known = modules()
    graph: Dict[str, Set[str]] = {module: set() for module in known}
    for edge in edges(known):
        graph[edge.source].add(edge.target)
    return graph


def test_cycles_are_found() -> None:
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}, "e": {"e"}}
    assert cycles(graph) == [{"a", "b", "c"}]


def test_no_import_circle_between_files() -> None:
    found = [component for component in cycles(import_graph()) if component not in KNOWN_CYCLES]
    assert not found, "import circles: " + "; ".join(" <-> ".join(sorted(component)) for component in found)


def test_no_module_over_max_lines() -> None:
    lengths = {module: len(path.read_text(encoding="utf-8").splitlines()) for module, path in modules().items()}
    long = {module: count for module, count in lengths.items() if count > MAX_LINES}
    assert not long, f"modules over {MAX_LINES} lines: {long}"


def report() -> None:
    known = modules()
    all_edges = list(edges(known))
    graph: Dict[str, Set[str]] = {module: set() for module in known}
    for edge in all_edges:
        graph[edge.source].add(edge.target)
    for component in cycles(graph):
        print("circle:", " <-> ".join(sorted(component)))
        for edge in all_edges:
            if edge.source in component and edge.target in component:
                print(f"    {known[edge.source].relative_to(ROOT)}:{edge.line} -> {edge.target} ({edge.where})")
    inner = [edge for edge in all_edges if edge.where == "function"]
    print(f"{len(inner)} function-level imports of project modules:")
    for edge in inner:
        print(f"    {known[edge.source].relative_to(ROOT)}:{edge.line} -> {edge.target}")


if __name__ == "__main__":
    report()
    sys.exit(0)
