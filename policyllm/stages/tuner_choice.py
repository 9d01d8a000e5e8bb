"""The tuner's levels form with memories: the model picks one advice phrase of the offered
memories and, when a memory takes a number from the instruction, one of the instruction's
numbers; the answer type is built per call from exactly those choices."""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, create_model

from ..llm import JsonSchemaConstraint
from ..rag.memory import FROM_INSTRUCTION
from .compile import slot_numbers
from .instruction import InstructionParseError, parse_slots
from .tuner_result import RetrievedMemory
from .wording_text import json_number

__all__ = ["MemoryChoice", "instruction_numbers", "choice_phrases", "memory_choice"]

log = logging.getLogger("policyllm.stages.tuner")


@dataclass(frozen=True)
class MemoryChoice:
    """The levels form's answer type for one call: which advice phrase, which number."""

    model: type[BaseModel]
    constraint: JsonSchemaConstraint
    numbers: tuple[float, ...]
    ids: tuple[str, ...]
    owners: dict[str, str]  # advice phrase -> memory id
    wants_number: bool

    def determined(self) -> dict[str, Any] | None:
        """The only possible answer when there is nothing to choose, else None."""
        if len(self.ids) != 1:
            return None
        if self.wants_number and len(self.numbers) > 1:
            return None
        answer: dict[str, Any] = {"advice": next(iter(self.owners))}
        if self.wants_number:
            answer["number"] = self.numbers[0]
        return answer


def instruction_numbers(instruction: str) -> list[float]:
    """The numbers of an instruction's parsed slots (speeds [m/s], then distances [m])."""
    try:
        return slot_numbers(parse_slots(instruction))
    except InstructionParseError as exc:
        log.warning("tuner: %s; no numbers taken from it", exc)
        return []


def choice_phrases(offered: Sequence[RetrievedMemory]) -> dict[str, str]:
    """Advice phrase -> memory id: the behaviour phrases of the offered memories (what each
    memory says it serves; its advice text when it names none), in retrieval order."""
    owners: dict[str, str] = {}
    for memory in offered:
        phrases = [p.strip() for p in memory.behaviour.split(";") if p.strip()] or [memory.text]
        for phrase in phrases:
            owners.setdefault(phrase, memory.id)
    return owners


def memory_choice(retrieved: Sequence[RetrievedMemory], numbers: Sequence[float]) -> MemoryChoice:
    """Schema and typed model of a memory choice: ``advice`` (one of the behaviour phrases
    of the offered memories, which names the memory) and, when an offered memory takes a
    number from the instruction and the instruction holds numbers, ``number`` (one of exactly
    those numbers)."""
    owners = choice_phrases(retrieved)
    if not owners:
        raise ValueError("a memory choice needs at least one retrieved memory")
    ids = tuple(dict.fromkeys(owners.values()))
    phrases = tuple(owners)
    fields: dict[str, Any] = {"advice": (Literal[phrases], ...)}  # type: ignore[valid-type]
    wants_number = bool(numbers) and any(
        move == FROM_INSTRUCTION for m in retrieved for move in m.moves.values())
    if wants_number:
        number_enum = tuple(json_number(v) for v in numbers)
        fields["number"] = (Literal[number_enum], ...)  # type: ignore[valid-type]
    model = create_model("MemoryChoice", __config__=ConfigDict(extra="forbid"), **fields)
    schema = model.model_json_schema()  # the schema is the model's: one source
    return MemoryChoice(model, JsonSchemaConstraint(schema, name="MemoryChoice"),
                   tuple(float(v) for v in numbers), ids, owners, wants_number)
