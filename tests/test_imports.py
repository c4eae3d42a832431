"""The package's import graph has no cycle, function-level imports included.

Every module of ``uavtrack_rl`` (``pkgutil.walk_packages``) is parsed with ``ast`` and every
``import`` / ``from ... import`` of a ``uavtrack_rl`` module anywhere in it (module level, inside
functions, methods or ``if`` blocks) becomes an edge; relative imports are resolved against the
importing module's package. The edges, for a module ``m``:

- ``import a.b.c`` and ``from a.b.c import x``: ``m -> a.b.c``;
- ``from a.b import y`` where ``a.b.y`` is a module: ``m -> a.b.y`` (Python imports the
  submodule); where ``y`` is a name that ``a/b/__init__.py`` binds (a re-export): ``m -> a.b``,
  and a package ``__init__``'s own imports are edges from it like any module's;
- the packages above an imported module (``a`` and ``a.b`` for ``a.b.c``), which Python runs
  first: ``m -> a.b`` and ``m -> a``, except for the packages above ``m`` itself. Those have
  always started (and bound their module object) before ``m`` runs, and a package whose
  ``__init__`` is still running lets its submodules import each other; what a cycle breaks is a
  module asking for a *name* of a module that has not finished running, which the two rules
  above keep as edges.

So a package ``__init__`` importing its children, and a child importing a sibling by its full
path, are no cycle; a child importing a name its own package's ``__init__`` re-exports is an edge
to that ``__init__``, and a cycle if the ``__init__`` (directly or not) imports the child.
"""

from __future__ import annotations

import ast
import importlib.util
import pkgutil
from pathlib import Path

import uavtrack_rl

ROOT = "uavtrack_rl"


def _modules() -> dict[str, tuple[Path, bool]]:
    """``{module name: (source file, is a package)}`` for the whole package."""
    found = {ROOT: (Path(uavtrack_rl.__file__), True)}
    for info in pkgutil.walk_packages(uavtrack_rl.__path__, prefix=ROOT + "."):
        spec = importlib.util.find_spec(info.name)
        assert spec is not None and spec.origin is not None, info.name
        found[info.name] = (Path(spec.origin), info.ispkg)
    return found


def _parents(name: str) -> list[str]:
    """``a.b.c`` -> ``["a", "a.b"]``."""
    parts = name.split(".")
    return [".".join(parts[:i]) for i in range(1, len(parts))]


def _base(module: str, is_package: bool, level: int) -> str:
    """The package a relative import of ``level`` dots in ``module`` starts from."""
    package = module if is_package else module.rpartition(".")[0]
    for _ in range(level - 1):
        package = package.rpartition(".")[0]
    return package


def import_graph() -> dict[str, set[str]]:
    """``{module: modules it imports}`` within the package, by the rules of the module docstring."""
    modules = _modules()
    graph: dict[str, set[str]] = {name: set() for name in modules}
    for name, (path, is_package) in modules.items():
        own_parents = set(_parents(name))
        targets: set[str] = set()
        for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
            if isinstance(node, ast.Import):
                targets.update(alias.name for alias in node.names)
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    base = _base(name, is_package, node.level)
                    source = f"{base}.{node.module}" if node.module else base
                else:
                    source = node.module
                for alias in node.names:
                    sub = f"{source}.{alias.name}"
                    targets.add(sub if sub in modules else source)
        for target in targets:
            if target != ROOT and not target.startswith(ROOT + "."):
                continue
            assert target in modules, f"{name} imports {target}, which is not a module of the package"
            graph[name].add(target)
            graph[name].update(p for p in _parents(target) if p not in own_parents)
        graph[name].discard(name)
    return graph


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One cycle of ``graph`` as ``[m0, m1, ..., m0]``, or None (depth-first search)."""
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    path: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        path.append(node)
        for nxt in sorted(graph[node]):
            if state.get(nxt) == 1:
                return path[path.index(nxt):] + [nxt]
            if nxt not in state:
                cycle = visit(nxt)
                if cycle:
                    return cycle
        path.pop()
        state[node] = 2
        return None

    for node in sorted(graph):
        if node not in state:
            cycle = visit(node)
            if cycle:
                return cycle
    return None


def test_the_package_has_no_import_cycle():
    graph = import_graph()
    assert len(graph) > 40  # every module was found (subpackages included)
    cycle = find_cycle(graph)
    assert cycle is None, "import cycle: " + " -> ".join(cycle)


def test_the_graph_sees_function_level_relative_and_re_exported_imports():
    """The rules on checkable cases: a function-level import (``trainer.read_checkpoint`` is
    imported inside ``evaluate``'s functions), a relative import (``localization/__init__`` imports
    ``.crlb``), a ``from package import submodule`` (``entry`` imports ``training.sweep``), a
    re-exported name (``training.loops`` imports ``Algorithm`` from ``uavtrack_rl.algorithms``) and
    a non-ancestor package run first (``evaluate`` -> ``uavtrack_rl.training``)."""
    graph = import_graph()
    assert "uavtrack_rl.training.trainer" in graph["uavtrack_rl.evaluate"]
    assert "uavtrack_rl.training" in graph["uavtrack_rl.evaluate"]
    assert "uavtrack_rl.localization.crlb" in graph["uavtrack_rl.localization"]
    assert "uavtrack_rl.training.sweep" in graph["uavtrack_rl.training.entry"]
    assert "uavtrack_rl.training" not in graph["uavtrack_rl.training.entry"]  # its own package
    assert "uavtrack_rl.algorithms" in graph["uavtrack_rl.training.loops"]
    assert "uavtrack_rl.training.trainer" not in graph["uavtrack_rl.training.sweep"]


def test_a_cycle_is_found_and_printed():
    cycle = find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}})
    assert cycle == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": set(), "c": {"a", "b"}}) is None
