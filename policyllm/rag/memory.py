"""Memory files: decision hints and MPC memories, read from YAML with located errors.

A memory file looks like::

    kind: mpc            # or: hints
    memories:
      - id: wall_safety_margin
        behaviour: stay away from the walls
        text: raise track_safety_margin to keep the car away from the walls
        moves: {track_safety_margin: high}      # mpc only, optional

``moves`` is declarative: each value is a level name of that parameter, ``min``, ``max``,
``default``, a number, or ``from_instruction`` (copy the number the instruction gives).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from ..resources import resource_dir
from ..spec import MemorySettings, ParameterSpace, Problem, SpecError
from ..spec.yamlio import read_yaml

__all__ = [
    "MemoryKind",
    "MEMORY_KINDS",
    "MOVE_KEYWORDS",
    "FROM_INSTRUCTION",
    "Memory",
    "load_memory_file",
    "builtin_memory_files",
    "load_memories",
    "move_problems",
    "resolve_move",
]

MemoryKind = Literal["hints", "mpc"]
MEMORY_KINDS: tuple[MemoryKind, ...] = ("hints", "mpc")
FROM_INSTRUCTION = "from_instruction"
MOVE_KEYWORDS = (FROM_INSTRUCTION, "min", "max", "default")


class _Entry(BaseModel):
    model_config = ConfigDict(extra="forbid")

    id: str = Field(min_length=1, max_length=80)
    text: str = Field(min_length=1, max_length=600)
    behaviour: str | list[str] = Field("", description="the behaviour(s) it serves, in words")
    moves: dict[str, str | float] = Field(default_factory=dict)
    defaults: dict[str, float] = Field(
        default_factory=dict,
        description="numbers for from_instruction moves when the instruction gives none; a "
        "negative default also sets the sign of a given number (reverse: -1 m/s)")


class _File(BaseModel):
    model_config = ConfigDict(extra="forbid")

    kind: MemoryKind
    memories: list[_Entry]


@dataclass(frozen=True)
class Memory:
    """One retrievable memory."""

    kind: MemoryKind
    id: str
    text: str
    behaviours: tuple[str, ...] = ()
    moves: Mapping[str, str | float] = field(default_factory=dict)
    source: str = ""
    defaults: Mapping[str, float] = field(default_factory=dict)  # for from_instruction moves

    @property
    def behaviour(self) -> str:
        """The behaviours it serves, as one phrase."""
        return "; ".join(self.behaviours)

    @property
    def search_texts(self) -> tuple[str, ...]:
        """What gets embedded: each behaviour phrase alone, and the phrases with the advice.
        A query scores the best of them."""
        full = f"{self.behaviour}. {self.text}" if self.behaviours else self.text
        return (*self.behaviours, full)

    def render(self) -> str:
        """One prompt line."""
        if not self.moves:
            return self.text
        moves = ", ".join(f"{k}: {v}" for k, v in self.moves.items())
        return f"{self.text} ({moves})"


def load_memory_file(path: str | Path) -> list[Memory]:
    """Read one memory file; raise SpecError listing every problem (with lines)."""
    file_path = Path(path)
    data, lines = read_yaml(file_path)
    try:
        parsed = _File.model_validate(data)
    except ValidationError as exc:
        problems = []
        for err in exc.errors():
            loc = ".".join(str(p) for p in err["loc"])
            line = lines.get(loc)
            parent = loc
            while line is None and "." in parent:
                parent = parent.rsplit(".", 1)[0]
                line = lines.get(parent)
            problems.append(Problem(loc, str(err["msg"]), line, str(file_path)))
        raise SpecError(problems, file_path) from None
    seen: dict[str, int] = {}
    problems = []
    for index, entry in enumerate(parsed.memories):
        if entry.id in seen:
            loc = f"memories.{index}.id"
            problems.append(Problem(loc, f"id {entry.id!r} is used twice (first at entry "
                                         f"{seen[entry.id]})", lines.get(loc), str(file_path)))
        seen.setdefault(entry.id, index)
        if entry.moves and parsed.kind != "mpc":
            loc = f"memories.{index}.moves"
            problems.append(Problem(loc, "only mpc memories can move parameters",
                                    lines.get(loc), str(file_path)))
    if problems:
        raise SpecError(problems, file_path)
    return [
        Memory(parsed.kind, e.id, e.text, _phrases(e.behaviour), dict(e.moves), str(file_path),
               dict(e.defaults))
        for e in parsed.memories
    ]


def _phrases(behaviour: str | list[str]) -> tuple[str, ...]:
    items = [behaviour] if isinstance(behaviour, str) else behaviour
    return tuple(p.strip() for p in items if p.strip())


def builtin_memory_files() -> list[Path]:
    """The memory files shipped with the package."""
    return sorted(resource_dir("memories").glob("*.yaml"))


def move_problems(memories: Iterable[Memory], space: ParameterSpace) -> list[Problem]:
    """Moves that name unknown parameters, unknown levels, or numbers outside the range."""
    problems: list[Problem] = []
    for memory in memories:
        for name, move in memory.moves.items():
            where = f"{memory.id}.moves.{name}"
            spec = space.parameters.get(name)
            if spec is None:
                problems.append(Problem(where, f"{name!r} is not a parameter", file=memory.source))
            elif isinstance(move, str):
                if move not in MOVE_KEYWORDS and move not in (spec.levels or {}):
                    allowed = [*(spec.levels or {}), *MOVE_KEYWORDS]
                    problems.append(Problem(where, f"{move!r} is not one of {allowed}",
                                            file=memory.source))
            elif not spec.min <= float(move) <= spec.max:
                problems.append(Problem(where, f"{move:g} is outside [{spec.min:g}, "
                                               f"{spec.max:g}] {spec.unit}", file=memory.source))
    return problems


def load_memories(
    settings: MemorySettings | None = None, space: ParameterSpace | None = None
) -> list[Memory]:
    """Built-in memories (unless switched off) plus the profile's own files, checked against
    ``space`` when given. Ids must be unique per kind."""
    settings = settings or MemorySettings()
    memories: list[Memory] = []
    files: list[tuple[Path, MemoryKind | None]] = []
    if settings.include_builtin:
        files += [(p, None) for p in builtin_memory_files()]
    files += [(Path(p), "hints") for p in settings.hints]
    files += [(Path(p), "mpc") for p in settings.mpc]
    problems: list[Problem] = []
    for path, expected in files:
        loaded = load_memory_file(path)
        if expected is not None and loaded and loaded[0].kind != expected:
            problems.append(Problem("kind", f"listed under memories.{expected} but the file "
                                            f"declares kind {loaded[0].kind!r}", file=str(path)))
        memories += loaded
    seen: set[tuple[str, str]] = set()
    for m in memories:
        if (m.kind, m.id) in seen:
            problems.append(Problem("memories", f"{m.kind} memory id {m.id!r} is defined twice",
                                    file=m.source))
        seen.add((m.kind, m.id))
    if space is not None:
        problems += move_problems(memories, space)
    if problems:
        raise SpecError(problems)
    return memories


def resolve_move(
    name: str, move: str | float, space: ParameterSpace, number: float | None = None
) -> float | None:
    """The number a move stands for; None for ``from_instruction`` when no number is given."""
    spec = space.parameters[name]
    if not isinstance(move, str):
        return float(move)
    if move == FROM_INSTRUCTION:
        return None if number is None else float(number)
    if move == "min":
        return spec.min
    if move == "max":
        return spec.max
    if move == "default":
        return spec.default
    if spec.levels and move in spec.levels:
        return float(spec.levels[move])
    raise ValueError(f"{name}: unknown move {move!r}")

