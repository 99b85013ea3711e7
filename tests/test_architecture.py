"""The import graph of the packages follows DESIGN.md: one way down the layers, no circles.

Every ``.py`` file of the layered packages is parsed with :mod:`ast`; every import counts,
function-local ones and those under ``if TYPE_CHECKING:`` included, relative ones resolved
against the importing module. The layers, top to bottom, are
``app -> behaviors -> control -> perception -> hardware``: a module may import its own package
and the packages below it, the standard library and third-party distributions, nothing else
(in particular nothing of ``tests``, ``benchmarks`` or ``scripts``).
"""

from __future__ import annotations

import ast
import sys
from collections.abc import Iterable
from dataclasses import dataclass
from functools import cache
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LAYERS = ("app", "behaviors", "control", "perception", "hardware")
"""The layered packages, top first: each may import only itself and those after it."""


@dataclass(frozen=True)
class Import:
    """One import statement's target.

    Attributes:
        source: the importing module.
        target: the imported module, dotted (for ``from a import b`` the module ``a.b`` when it
            is one, else ``a``).
        path: the importing file, relative to the repository root.
        line: the statement's line.
        statement: the statement's source text.
    """

    source: str
    target: str
    path: str
    line: int
    statement: str

    def __str__(self) -> str:
        return f"{self.path}:{self.line}: {self.statement}"


def module_name(path: Path) -> str:
    """The dotted module name of a file of a package (``a/b/__init__.py`` is ``a.b``)."""
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


@cache
def layered_files() -> dict[str, Path]:
    """Module name -> file of every module of the layered packages."""
    return {
        module_name(path): path
        for package in LAYERS
        for path in sorted((ROOT / package).rglob("*.py"))
        if "__pycache__" not in path.parts
    }


def _absolute(module: str, is_package: bool, level: int, name: str | None) -> str:
    """Resolve ``from {'.' * level}{name} import ...`` written in ``module``."""
    if level == 0:
        return name or ""
    base = module.split(".") if is_package else module.split(".")[:-1]
    if level - 1 > len(base) - 1:
        raise ValueError(f"relative import beyond the top-level package in {module}")
    base = base[: len(base) - (level - 1)]
    return ".".join([*base, name] if name else base)


def parse_imports(module: str, is_package: bool, path: str, source: str) -> list[Import]:
    """Every import of a module's source, in source order, with relative imports resolved.

    Args:
        module: the module's dotted name.
        is_package: whether it is a package's ``__init__``.
        path: its file, for the reports.
        source: its text.
    """
    tree = ast.parse(source, filename=path)
    known = layered_files()
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            targets = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = _absolute(module, is_package, node.level, node.module)
            targets = []
            for alias in node.names:
                submodule = f"{base}.{alias.name}"
                targets.append(submodule if submodule in known else base)
        else:
            continue
        statement = " ".join((ast.get_source_segment(source, node) or ast.unparse(node)).split())
        found += [Import(module, t, path, node.lineno, statement) for t in dict.fromkeys(targets)]
    return sorted(found, key=lambda i: (i.line, i.target))


@cache
def all_imports() -> tuple[Import, ...]:
    """The imports of every module of the layered packages."""
    return tuple(
        item
        for module, path in layered_files().items()
        for item in parse_imports(
            module,
            path.name == "__init__.py",
            str(path.relative_to(ROOT)),
            path.read_text(encoding="utf-8"),
        )
    )


def _top(module: str) -> str:
    return module.split(".")[0]


@cache
def first_party_names() -> frozenset[str]:
    """Top-level names the repository itself provides (packages, modules, folders of code)."""
    names = {p.stem for p in ROOT.glob("*.py")}
    names |= {
        p.name
        for p in ROOT.iterdir()
        if p.is_dir() and not p.name.startswith(".") and any(p.rglob("*.py"))
    }
    return frozenset(names)


def import_graph() -> dict[str, set[str]]:
    """Module -> the layered modules it imports."""
    known = layered_files()
    graph: dict[str, set[str]] = {m: set() for m in known}
    for item in all_imports():
        if item.target in known and item.target != item.source:
            graph[item.source].add(item.target)
    return graph


def find_cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """One cycle (``[a, b, ..., a]``) through each strongly connected component of the graph.

    Tarjan's algorithm finds the components; a breadth-first search inside each gives its
    shortest cycle through the component's first module.
    """
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    components: list[list[str]] = []

    def visit(node: str) -> None:
        index[node] = low[node] = len(index)
        stack.append(node)
        on_stack.add(node)
        for nxt in sorted(graph[node]):
            if nxt not in index:
                visit(nxt)
                low[node] = min(low[node], low[nxt])
            elif nxt in on_stack:
                low[node] = min(low[node], index[nxt])
        if low[node] == index[node]:
            component = []
            while True:
                member = stack.pop()
                on_stack.discard(member)
                component.append(member)
                if member == node:
                    break
            if len(component) > 1 or node in graph[node]:
                components.append(sorted(component))

    limit = sys.getrecursionlimit()
    sys.setrecursionlimit(max(limit, 10 * len(graph) + 100))
    try:
        for node in sorted(graph):
            if node not in index:
                visit(node)
    finally:
        sys.setrecursionlimit(limit)

    cycles = []
    for component in components:
        members, start = set(component), component[0]
        parent: dict[str, str] = {}
        frontier = [start]
        while frontier and start not in parent:
            following = []
            for node in frontier:
                for nxt in sorted(graph[node] & members):
                    if nxt not in parent:
                        parent[nxt] = node
                        following.append(nxt)
            frontier = following
        path = [start]
        node = parent[start]
        while node != start:
            path.append(node)
            node = parent[node]
        cycles.append([start, *reversed(path[1:]), start])
    return sorted(cycles)


def upward_imports(imports: Iterable[Import]) -> list[Import]:
    """The imports of a layered module that point to a layer above its own."""
    rank = {package: level for level, package in enumerate(LAYERS)}
    return [
        item
        for item in imports
        if _top(item.target) in rank and rank[_top(item.target)] < rank[_top(item.source)]
    ]


def foreign_imports(imports: Iterable[Import]) -> list[Import]:
    """The imports of the repository's own code outside the layered packages, or of no module.

    A name under a layered package must be a module of it (or a name in one); any other
    top-level name of the repository (``tests``, ``benchmarks``, ``scripts``, ...) is refused.
    Everything else is the standard library or a third-party distribution.
    """
    known = layered_files()
    found = []
    for item in imports:
        top = _top(item.target)
        if top in LAYERS:
            if item.target not in known:
                found.append(item)
        elif top in first_party_names() and top not in sys.stdlib_module_names:
            found.append(item)
    return found


def test_the_walk_sees_every_kind_of_import():
    source = (
        "from typing import TYPE_CHECKING\n"
        "import hardware.interfaces\n"
        "from . import shapes, nothing\n"
        "from ..interfaces import ArmState\n"
        "if TYPE_CHECKING:\n"
        "    from perception.template import TemplateMesh\n"
        "def f():\n"
        "    from app import cli\n"
    )
    found = parse_imports("hardware.sim.world", False, "hardware/sim/world.py", source)
    assert [(i.line, i.target) for i in found] == [
        (1, "typing"),
        (2, "hardware.interfaces"),
        (3, "hardware.sim"),
        (3, "hardware.sim.shapes"),
        (4, "hardware.interfaces"),
        (6, "perception.template"),
        (8, "app.cli"),
    ]
    assert str(found[-1]) == "hardware/sim/world.py:8: from app import cli"
    package = parse_imports("hardware.sim", True, "hardware/sim/__init__.py", "from . import world")
    assert [i.target for i in package] == ["hardware.sim.world"]


def test_the_checks_catch_upward_and_foreign_imports():
    source = (
        "import json, numpy\n"
        "import hardware.interfaces\n"
        "from perception.template import TemplateMesh\n"
        "from tests.conftest import rectangle\n"
        "import benchmarks\n"
        "from hardware.no_such_module import thing\n"
    )
    found = parse_imports("hardware.sim.world", False, "hardware/sim/world.py", source)
    assert [i.line for i in upward_imports(found)] == [3]
    assert [i.line for i in foreign_imports(found)] == [4, 5, 6]
    below = parse_imports("app.cli", False, "app/cli.py", "from hardware.sim import world")
    assert upward_imports(below) == [] and foreign_imports(below) == []


def test_the_walk_covers_the_packages():
    modules = layered_files()
    assert {"app.cli", "behaviors.tree", "control.controller", "hardware.interfaces"} <= set(
        modules
    )
    assert {_top(m) for m in modules} == set(LAYERS)
    assert any(
        i.source == "app.commands.template" and i.target == "perception.template"
        for i in all_imports()
    )


def test_cycles_are_found_and_reported_as_paths():
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a", "d"}, "d": set(), "e": {"e"}}
    assert find_cycles(graph) == [["a", "b", "c", "a"], ["e", "e"]]
    assert find_cycles({"a": {"b"}, "b": set()}) == []


def test_the_packages_import_no_circle():
    cycles = find_cycles(import_graph())
    assert not cycles, "import circles:\n" + "\n".join(" -> ".join(c) for c in cycles)


def test_imports_point_down_the_layers():
    upward = upward_imports(all_imports())
    assert not upward, f"imports against {' -> '.join(LAYERS)}:\n" + "\n".join(
        str(i) for i in upward
    )


def test_the_packages_import_only_themselves_the_stdlib_and_third_party_code():
    foreign = foreign_imports(all_imports())
    assert not foreign, "imports outside the layered packages or of no module:\n" + "\n".join(
        str(i) for i in foreign
    )
