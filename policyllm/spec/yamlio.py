"""YAML reading that remembers the line of every key, for error messages."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from .errors import Problem, SpecError

__all__ = ["read_yaml", "LineMap"]

LineMap = dict[str, int]  # dotted path -> 1-based line


def _walk(node: yaml.Node, path: str, lines: LineMap) -> None:
    lines.setdefault(path, node.start_mark.line + 1)
    if isinstance(node, yaml.MappingNode):
        for key_node, value_node in node.value:
            key = str(key_node.value)
            child = f"{path}.{key}" if path else key
            lines[child] = key_node.start_mark.line + 1
            _walk(value_node, child, lines)
    elif isinstance(node, yaml.SequenceNode):
        for index, item in enumerate(node.value):
            child = f"{path}.{index}" if path else str(index)
            _walk(item, child, lines)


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
    try:
        node = yaml.compose(text, Loader=yaml.SafeLoader)
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        line = mark.line + 1 if mark is not None else None
        problem = getattr(exc, "problem", None) or str(exc)
        raise SpecError([Problem("", f"not valid YAML: {problem}", line)], path) from None
    lines: LineMap = {}
    if node is not None:
        _walk(node, "", lines)
    return data, lines
