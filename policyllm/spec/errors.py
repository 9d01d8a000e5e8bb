"""Problems found in a spec file, and the error that carries all of them."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

__all__ = ["Problem", "SpecError"]


@dataclass(frozen=True)
class Problem:
    """One thing wrong with a spec: where (dotted YAML path) and a plain sentence."""

    location: str
    message: str
    line: int | None = None  # 1-based line in the YAML file, when known
    file: str | None = None

    def __str__(self) -> str:
        return self.describe()

    def describe(self, source: str | None = None) -> str:
        """``file: location (line N): message``; the file is left out when it is ``source``."""
        where = self.location or "<top level>"
        if self.line is not None:
            where = f"{where} (line {self.line})"
        if self.file and self.file != source:
            where = f"{self.file}: {where}"
        return f"{where}: {self.message}"


class SpecError(ValueError):
    """A spec file (profile, parameter space ...) is invalid; ``problems`` lists every issue."""

    def __init__(self, problems: list[Problem], source: str | Path | None = None) -> None:
        self.problems = list(problems)
        self.source = str(source) if source is not None else None
        head = f"{self.source}: " if self.source else ""
        lines = "\n".join(f"  - {p}" for p in self.problems)
        super().__init__(f"{head}{len(self.problems)} problem(s)\n{lines}")
