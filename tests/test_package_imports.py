"""The package's import graph: every module imports, and no module-level import circle.

The graph is read from the source with ``ast``: an edge for every import of a ``policyllm``
module that runs when the module is imported (module level, ``if``/``try`` blocks included;
``if TYPE_CHECKING:`` blocks and imports inside functions excluded, since they do not run at
import time). A package's own ``__init__`` is not an implicit edge of its submodules.
"""

from __future__ import annotations

import ast
import importlib
import re
import tomllib
from pathlib import Path

import pytest

import policyllm

PACKAGE_DIR = Path(policyllm.__file__).parent


def module_name(root: Path, path: Path, package: str) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join([package, *parts])


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def _runtime_imports(body: list[ast.stmt]):
    for node in body:
        if isinstance(node, ast.Import | ast.ImportFrom):
            yield node
        elif isinstance(node, ast.If):
            if not _is_type_checking(node.test):
                yield from _runtime_imports(node.body)
            yield from _runtime_imports(node.orelse)
        elif isinstance(node, ast.Try):
            for block in (node.body, node.orelse, node.finalbody,
                          *(h.body for h in node.handlers)):
                yield from _runtime_imports(block)


def import_graph(root: Path, package: str) -> dict[str, set[str]]:
    """Module -> the package modules it imports at import time."""
    files = {module_name(root, p, package): p for p in root.rglob("*.py")}
    graph: dict[str, set[str]] = {name: set() for name in files}
    for name, path in files.items():
        is_package = path.name == "__init__.py"
        here = name if is_package else name.rpartition(".")[0]
        for node in _runtime_imports(ast.parse(path.read_text(encoding="utf-8")).body):
            if isinstance(node, ast.Import):
                targets = [alias.name for alias in node.names]
            else:
                if node.level:
                    base = here.split(".")
                    base = base[: len(base) - (node.level - 1)]
                    source = ".".join(base + ([node.module] if node.module else []))
                else:
                    source = node.module or ""
                targets = [source] + [f"{source}.{alias.name}" for alias in node.names]
            for target in targets:
                if target in graph and target != name:
                    graph[name].add(target)
    return graph


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import circle as a list of modules (first == last), or None."""
    state: dict[str, int] = {}  # 1: on the stack, 2: done
    stack: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        stack.append(node)
        for nxt in sorted(graph[node]):
            if state.get(nxt) == 1:
                return stack[stack.index(nxt):] + [nxt]
            if nxt not in state:
                found = visit(nxt)
                if found:
                    return found
        stack.pop()
        state[node] = 2
        return None

    for node in sorted(graph):
        if node not in state:
            found = visit(node)
            if found:
                return found
    return None


def test_the_package_has_no_import_circle() -> None:
    graph = import_graph(PACKAGE_DIR, "policyllm")
    assert len(graph) > 50  # the walk found the package
    assert "policyllm.guard.context" in graph["policyllm.stages.pipeline"]
    cycle = find_cycle(graph)
    assert cycle is None, "import circle: " + " -> ".join(cycle)


def test_the_check_finds_a_circle(tmp_path: Path) -> None:
    pkg = tmp_path / "pkg"
    (pkg / "sub").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "sub" / "__init__.py").write_text("from .b import thing\n")
    (pkg / "a.py").write_text("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n"
                              "    from .sub import b\n")
    (pkg / "sub" / "b.py").write_text("def f():\n    from ..a import x\nthing = 1\n")
    graph = import_graph(pkg, "pkg")
    assert find_cycle(graph) is None  # type-checking and function-level imports do not count
    (pkg / "sub" / "b.py").write_text("from .. import a\nthing = 1\n")
    (pkg / "a.py").write_text("from .sub.b import thing\n")
    cycle = find_cycle(import_graph(pkg, "pkg"))
    assert cycle is not None and cycle[0] == cycle[-1] and "pkg.a" in cycle


def _optional_modules() -> set[str]:
    """Top-level import names of the optional extras (``pyproject.toml``), and rospy (ROS)."""
    data = tomllib.loads((PACKAGE_DIR.parent / "pyproject.toml").read_text(encoding="utf-8"))
    names = {"rospy", "rosbag", "genpy"}
    for requirements in data["project"].get("optional-dependencies", {}).values():
        for requirement in requirements:
            dist = re.split(r"[<>=!~\[; ]", requirement, maxsplit=1)[0]
            names.add(dist.lower().replace("-", "_"))
    return names


@pytest.mark.parametrize("name", sorted(import_graph(PACKAGE_DIR, "policyllm")))
def test_every_module_imports(name: str) -> None:
    try:
        importlib.import_module(name)
    except ModuleNotFoundError as exc:
        missing = (exc.name or "").partition(".")[0]
        if missing.lower() in _optional_modules():
            pytest.skip(f"{name} needs {missing}, an optional extra that is not installed")
        raise
