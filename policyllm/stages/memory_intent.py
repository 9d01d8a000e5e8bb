"""Which MPC memories an instruction can mean, from parsed slots on both sides.

Retrieval ranks memories by embedding similarity, which a typo or an unusual verb can fool
("retreat" lands near *stop*, "track the cnter line" near *racing line*). The instruction's slots
(:func:`~policyllm.stages.instruction.parse_slots`) and each memory's own behaviour phrases,
parsed by the same grammar, settle what similarity cannot:

- a memory whose phrases name a direction, side or motion that the instruction contradicts
  (says another one, or negates the memory's) is never offered;
- among the rest, the memories whose concepts (centre, wall, near, faster ...; and *number*
  for an instruction that gives a speed or distance and a memory that takes one from the
  instruction) cover most of the instruction's stay: the cover is the share of the
  instruction's concepts the memory also names, each concept weighted by its rarity among the
  retrieved memories (inverse document frequency), so a specific word (centre) outweighs a
  common one (wall). A speed in the instruction says *speed*. When the instruction gives a
  number, among equal covers the memories that name the fewest concepts the instruction does
  not say (weighted the same way) stay: "travel at 3 m/s" wants the memory that holds a
  speed, not the one that also says *fast*. Ties keep the similarity order.

Nothing here names a memory or a sentence: the memory YAML's behaviour phrases are the only
source, so a user's own memories get the same treatment.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache

from ..rag.memory import FROM_INSTRUCTION
from .instruction import InstructionParseError, Slots, parse_slots
from .tuner_result import RetrievedMemory

__all__ = ["MemoryIntent", "memory_intent", "memory_contradiction", "rank_memories"]

log = logging.getLogger("policyllm.stages.tuner")


@dataclass(frozen=True)
class MemoryIntent:
    """What a memory's behaviour phrases say, slot by slot (the union over its phrases)."""

    directions: frozenset[str]
    sides: frozenset[str]
    motions: frozenset[str]
    concepts: frozenset[str]


@lru_cache(maxsize=512)
def _phrase_intent(behaviour: str) -> MemoryIntent:
    directions: set[str] = set()
    sides: set[str] = set()
    motions: set[str] = set()
    concepts: set[str] = set()
    for phrase in (p.strip() for p in behaviour.split(";")):
        if not phrase:
            continue
        try:
            slots = parse_slots(phrase)
        except InstructionParseError as exc:
            log.warning("memory phrase %r does not parse (%s); it constrains nothing", phrase, exc)
            continue
        if slots.negation:  # "do not get close to the walls": its slots say what it avoids
            continue
        directions.update([slots.direction] if slots.direction else [])
        sides.update([slots.side] if slots.side else [])
        motions.update([slots.motion] if slots.motion else [])
        concepts.update(slots.concepts)
    return MemoryIntent(frozenset(directions), frozenset(sides), frozenset(motions),
                        frozenset(concepts))


def memory_intent(memory: RetrievedMemory) -> MemoryIntent:
    """The slots of ``memory``'s behaviour phrases (cached per phrase list)."""
    return _phrase_intent(memory.behaviour)


def memory_contradiction(slots: Slots, intent: MemoryIntent) -> str | None:
    """Why the instruction's slots rule the memory out (None: they do not)."""
    checks = (("direction", slots.direction, slots.negated_directions, intent.directions),
              ("side", slots.side, slots.negated_sides, intent.sides),
              ("motion", slots.motion, [], intent.motions))
    for name, said, negated, declared in checks:
        if not declared or (name == "side" and "both" in declared):  # "left or right": any
            continue
        if said is not None and said not in declared:
            return f"the instruction's {name} is {said}, the memory's {'/'.join(sorted(declared))}"
        if negated and declared <= set(negated):
            return f"the instruction rules out the memory's {name} {'/'.join(sorted(declared))}"
    return None


def _takes_number(memory: RetrievedMemory) -> bool:
    return any(move == FROM_INSTRUCTION for move in memory.moves.values())


def rank_memories(instruction: str, retrieved: Sequence[RetrievedMemory]
                  ) -> tuple[list[RetrievedMemory], dict[str, str]]:
    """``retrieved`` without the memories the instruction contradicts, and of the rest only
    those that share a concept with it (or take the number it gives) when there are any; and
    the excluded ids with why. An instruction the grammar cannot parse leaves ``retrieved``
    as it is."""
    try:
        slots = parse_slots(instruction)
    except InstructionParseError as exc:
        log.warning("tuner: %s; memories kept in similarity order", exc)
        return list(retrieved), {}
    excluded: dict[str, str] = {}
    kept: list[RetrievedMemory] = []
    for memory in retrieved:
        reason = memory_contradiction(slots, memory_intent(memory))
        if reason is None:
            kept.append(memory)
        else:
            excluded[memory.id] = reason
    said = set(slots.concepts) - set(slots.negated_concepts)
    if slots.speeds_mps or slots.distances_m:
        said.add(NUMBER)
    if slots.speeds_mps:
        said.add("speed")
    if slots.speeds_mps and slots.comparison in COMPARISON_CONCEPTS:  # "exceed 3 m/s": faster
        said.add(COMPARISON_CONCEPTS[slots.comparison])
    concepts = {m.id: _concepts(m) for m in kept}
    weight = _weights(said, list(concepts.values()))
    with_number = NUMBER in said
    keys = {m.id: (round(_weighted_cover(said, concepts[m.id], weight), 9),
                   -round(_extra_weight(said, concepts[m.id], weight), 9) if with_number else 0.0)
            for m in kept}
    best = max(keys.values(), default=(0.0, 0.0))
    if best[0] <= 0.0:
        return kept, excluded
    first = [m for m in kept if keys[m.id] == best]
    for memory in kept:
        if memory not in first:
            cover, extra = keys[memory.id]
            excluded[memory.id] = (f"its concepts match the instruction's less (cover "
                                   f"{cover:.2f} vs {best[0]:.2f}, unsaid {-extra:.2f} vs "
                                   f"{-best[1]:.2f})")
    return first, excluded


NUMBER = "number"  # the pseudo-concept of a number given / taken from the instruction
# a speed comparison says which way the speed should go
COMPARISON_CONCEPTS = {"above": "fast", "at_least": "fast", "below": "slow", "at_most": "slow"}


def _concepts(memory: RetrievedMemory) -> frozenset[str]:
    own = memory_intent(memory).concepts
    return own | {NUMBER} if _takes_number(memory) else own


def _weights(said: set[str], corpus: Sequence[frozenset[str]]) -> dict[str, float]:
    """log((N + 1) / (df + 0.5)) over ``corpus`` for every concept said or named in it
    (rarer concepts weigh more); computed once per ranking."""
    count = len(corpus)
    return {c: math.log((count + 1) / (sum(c in m for m in corpus) + 0.5))
            for c in set(said).union(*corpus)}


def _extra_weight(said: set[str], memory: frozenset[str], weight: dict[str, float]) -> float:
    """Weight of the concepts ``memory`` names that the instruction does not (taking a
    number is no claim: a memory that gets none uses its declared default)."""
    return sum(weight[c] for c in memory - said - {NUMBER})


def _weighted_cover(said: set[str], memory: frozenset[str], weight: dict[str, float]) -> float:
    """Share of the instruction's concepts ``said`` that ``memory`` names, each weighted by
    its rarity (:func:`_weights`)."""
    if not said or not memory:
        return 0.0
    total = sum(weight[c] for c in said)
    return sum(weight[c] for c in said & memory) / total if total > 0 else 0.0
