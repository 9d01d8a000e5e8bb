"""Typed records of the decision stage: compiled specs (and their cache), evidence, outcomes."""

from __future__ import annotations

import logging
from collections import OrderedDict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from ..behaviours import BoundBehaviour, ConditionResult
from ..llm import Decision

__all__ = ["DecisionMode", "CompiledSpec", "EvidenceItem", "DecisionOutcome", "SpecCache",
           "StageStats", "CompiledInstruction"]

log = logging.getLogger(__name__)

DecisionMode = Literal["compiled", "llm"]

# ------------------------------------------------------------------------- typed results
class CompiledSpec(BaseModel):
    """What an instruction compiled to (this is what the cache stores)."""

    model_config = ConfigDict(extra="forbid")

    instruction: str
    behaviour: str | None = Field(description="library behaviour; None: no behaviour fits")
    values: dict[str, float] = Field(default_factory=dict)
    candidates: list[str] = Field(default_factory=list)
    scores: list[float] = Field(default_factory=list)
    how: Literal["slots", "model", "clear_match", "retrieval_fallback", "neighbours",
                 "no_match"]
    slots: dict[str, Any] = Field(default_factory=dict, description="the parsed slots")
    model: str = ""
    note: str = ""


class EvidenceItem(BaseModel):
    """One condition measured on the window."""

    model_config = ConfigDict(extra="forbid")

    condition: str  # e.g. "mean(s_speed) > 3"
    value: float  # measured, in the feature's unit
    unit: str
    passed: bool
    margin: float  # > 0 passes by this much, < 0 fails by this much
    text: str

    @classmethod
    def of(cls, result: ConditionResult) -> EvidenceItem:
        from ..state import FEATURES

        return cls(
            condition=result.condition.text(),
            value=result.value,
            unit=FEATURES[result.condition.feature].unit,
            passed=result.passed,
            margin=result.margin,
            text=result.describe(),
        )


class DecisionOutcome(BaseModel):
    """The typed decision with its evidence, as both modes return it."""

    model_config = ConfigDict(extra="forbid")

    decision: Decision
    mode: DecisionMode  # how this window was judged (compiled can fall back to llm)
    instruction: str
    behaviour: str | None = None
    values: dict[str, float] = Field(default_factory=dict)
    evidence: list[EvidenceItem] = Field(default_factory=list)
    failed: list[EvidenceItem] = Field(default_factory=list)
    window_samples: int = 0
    dropped_samples: list[int] = Field(default_factory=list)
    window_problems: list[str] = Field(default_factory=list)
    fallback: str | None = Field(None, description="why a safe fallback was used, if one was")
    model_calls: int = 0  # calls made for this decision (compile included)
    latency_ms: float = 0.0  # whole decision [ms]
    model_ms: float = 0.0  # of which spent in the model [ms]
    prompt_tokens: int = 0  # prompt tokens of this decision's model calls
    completion_tokens: int = 0  # tokens the model generated for them
    eval_ms: float = 0.0  # of which spent sanitizing and evaluating the window [ms]


# ------------------------------------------------------------------------- the spec cache
class SpecCache:
    """Compiled specs by key: an LRU in memory and one JSON file per key on disk."""

    def __init__(self, directory: Path | None, size: int = 256) -> None:
        self.directory = directory
        self.size = size
        self._memory: OrderedDict[str, CompiledSpec] = OrderedDict()
        self.hits_memory = 0
        self.hits_disk = 0
        self.misses = 0

    def _path(self, key: str) -> Path | None:
        return None if self.directory is None else self.directory / f"{key}.json"

    def get(self, key: str) -> CompiledSpec | None:
        spec = self._memory.get(key)
        if spec is not None:
            self._memory.move_to_end(key)
            self.hits_memory += 1
            return spec
        path = self._path(key)
        if path is not None and path.is_file():
            try:
                spec = CompiledSpec.model_validate_json(path.read_text(encoding="utf-8"))
            except (OSError, ValueError, ValidationError) as exc:
                log.warning("ignoring unreadable compiled-spec cache file %s: %s", path, exc)
            else:
                self.hits_disk += 1
                self._remember(key, spec)
                return spec
        self.misses += 1
        return None

    def put(self, key: str, spec: CompiledSpec) -> None:
        self._remember(key, spec)
        path = self._path(key)
        if path is None:
            return
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_suffix(".tmp")
            tmp.write_text(spec.model_dump_json(indent=1), encoding="utf-8")
            tmp.replace(path)
        except OSError as exc:
            log.warning("cannot write the compiled-spec cache %s: %s", path, exc)

    def _remember(self, key: str, spec: CompiledSpec) -> None:
        self._memory[key] = spec
        self._memory.move_to_end(key)
        while len(self._memory) > self.size:
            self._memory.popitem(last=False)


@dataclass
class CompiledInstruction:
    """A compiled spec with its bound behaviour and what compiling it cost."""

    spec: CompiledSpec
    bound: BoundBehaviour | None
    model_calls: int = 0
    model_ms: float = 0.0
    prompt_tokens: int = 0
    completion_tokens: int = 0


@dataclass
class StageStats:
    """Counters over the life of a stage."""

    model_calls: int = 0
    compile_calls: int = 0  # model calls made to compile instructions
    judge_calls: int = 0  # model calls made to judge windows
    fallbacks: int = 0
    unmatched: int = 0  # instructions no behaviour fits
    model_ms: list[float] = field(default_factory=list)
