"""YAML reading that remembers the line of every key, for error messages."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from .errors import Problem, SpecError

__all__ = ["read_yaml", "LineMap"]

LineMap = dict[str, int]  # dotted path -> 1-based line


MAX_NODES = 200_000  # a spec file expanding (through aliases) to more nodes is refused
MAX_DEPTH = 100  # deepest nesting accepted


class _Unreadable(Exception):
    """The YAML graph is recursive, nested too deeply or expands too far."""


def _walk(node: yaml.Node, path: str, lines: LineMap, open_nodes: set[int] | None = None,
          count: list[int] | None = None) -> None:
    open_nodes = set() if open_nodes is None else open_nodes
    count = [0] if count is None else count
    count[0] += 1
    if count[0] > MAX_NODES:
        raise _Unreadable(f"the file expands to more than {MAX_NODES} values (through aliases?)")
    if len(open_nodes) > MAX_DEPTH:
        raise _Unreadable(f"nested more than {MAX_DEPTH} levels deep")
    if id(node) in open_nodes:
        raise _Unreadable(f"an alias refers to a value that contains it (at {path or 'top'})")
    lines.setdefault(path, node.start_mark.line + 1)
    open_nodes.add(id(node))
    if isinstance(node, yaml.MappingNode):
        for key_node, value_node in node.value:
            key = str(key_node.value) if isinstance(key_node, yaml.ScalarNode) else "<key>"
            child = f"{path}.{key}" if path else key
            lines[child] = key_node.start_mark.line + 1
            _walk(value_node, child, lines, open_nodes, count)
    elif isinstance(node, yaml.SequenceNode):
        for index, item in enumerate(node.value):
            child = f"{path}.{index}" if path else str(index)
            _walk(item, child, lines, open_nodes, count)
    open_nodes.discard(id(node))


def read_yaml(path: Path) -> tuple[Any, LineMap]:
    """Read a YAML file; return its data and a map from dotted path to line number.

    Raises SpecError (never a yaml traceback) when the file is missing or is not YAML.
    """
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise SpecError([Problem("", f"file not found: {path}")], path) from None
    except (OSError, UnicodeDecodeError, ValueError) as exc:  # ValueError: NUL in the name
        raise SpecError([Problem("", f"cannot read the file: {exc}")], path) from None
    lines: LineMap = {}
    try:
        node = yaml.compose(text, Loader=yaml.SafeLoader)
        if node is not None:
            _walk(node, "", lines)
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        line = mark.line + 1 if mark is not None else None
        problem = getattr(exc, "problem", None) or str(exc)
        raise SpecError([Problem("", f"not valid YAML: {problem}", line)], path) from None
    except _Unreadable as exc:
        raise SpecError([Problem("", f"unusable YAML: {exc}")], path) from None
    except RecursionError:
        raise SpecError([Problem("", "unusable YAML: nested too deeply")], path) from None
    return data, lines
