"""Read and write LLMxRobot robot-state files (a JSON list of window objects)."""

from __future__ import annotations

import json
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from .window import StateFormatError, StateWindow

__all__ = ["windows_from_json", "read_windows", "write_windows"]


def windows_from_json(data: Any, source: str = "<data>") -> list[StateWindow]:
    """Windows from parsed JSON: a list of robot-state objects, or a single one."""
    items = data if isinstance(data, list) else [data]
    return [StateWindow.from_dict(item, f"{source}[{i}]") for i, item in enumerate(items)]


def read_windows(path: str | Path) -> list[StateWindow]:
    """Read a LLMxRobot robot-state file; a malformed file raises StateFormatError naming it."""
    file = Path(path)
    try:
        text = file.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise StateFormatError(f"{file}: cannot read the file: {exc}") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise StateFormatError(
            f"{file}: not valid JSON (line {exc.lineno}, column {exc.colno}): {exc.msg}"
        ) from None
    except RecursionError:
        raise StateFormatError(f"{file}: not usable JSON: nested too deeply") from None
    if not isinstance(data, list | dict):
        raise StateFormatError(f"{file}: expected a JSON list of robot-state objects")
    return windows_from_json(data, str(file))


def write_windows(path: str | Path, windows: Iterable[StateWindow]) -> Path:
    """Write windows as a LLMxRobot robot-state file (a JSON list); returns the path."""
    file = Path(path)
    file.parent.mkdir(parents=True, exist_ok=True)
    payload = [w.to_dict() for w in windows]
    file.write_text(json.dumps(payload, indent=1) + "\n", encoding="utf-8")
    return file
