"""Which behaviour an instruction means, from its parsed slots (no model, no guessing).

Every behaviour of the library may declare an :class:`~policyllm.intent.BehaviourIntent`. A
behaviour *fits* an instruction's :class:`~policyllm.stages.instruction.Slots` when nothing
contradicts it (a parsed direction, side or motion other than the behaviour's, or one the
instruction negates) and everything its intent requires is said. Among the fitting behaviours
the ones requiring the most (then of the highest priority) are the match; the numbers are
copied from the slots, speeds [m/s] into m/s parameters and distances [m] into m parameters.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

from ..behaviours import BehaviourSpec
from ..intent import BehaviourIntent
from .instruction import Slots

__all__ = ["IntentMatch", "contradiction", "fits", "match_intent", "values_from_slots",
           "slot_numbers"]


@dataclass(frozen=True)
class IntentMatch:
    """The behaviours the slots select (best first; one name: a clear match)."""

    names: list[str]
    excluded: dict[str, str] = field(default_factory=dict)  # name -> contradiction


def contradiction(intent: BehaviourIntent | None, slots: Slots) -> str | None:
    """Why the slots rule a behaviour out (None: they do not)."""
    if intent is None:
        return None
    if intent.direction is not None:
        if slots.direction is not None and slots.direction != intent.direction:
            return f"the instruction says {slots.direction}, the behaviour is {intent.direction}"
        if intent.direction in slots.negated_directions:
            return f"the instruction rules out {intent.direction}"
    if intent.side is not None:
        if slots.side is not None and slots.side != intent.side:
            return f"the instruction names the {slots.side} side, the behaviour the {intent.side}"
        if intent.side in slots.negated_sides:
            return f"the instruction rules out the {intent.side} side"
    if intent.motion is not None and slots.motion is not None and slots.motion != intent.motion:
        return f"the instruction says {slots.motion}, the behaviour is {intent.motion}"
    return None


def fits(intent: BehaviourIntent, slots: Slots) -> bool:
    """Whether the slots say everything the intent requires."""
    said = set(slots.concepts)
    if not set(intent.concepts) <= said:
        return False
    if intent.any_concepts and not set(intent.any_concepts) & said:
        return False
    for slot in intent.needs:
        if getattr(slots, slot) != getattr(intent, slot):
            return False
    if intent.comparisons and (slots.comparison or "none") not in intent.comparisons:
        return False
    if intent.speeds and len(slots.speeds_mps) != intent.speeds:
        return False
    if slots.distances_m and not intent.distances:
        return False  # a distance the behaviour has no parameter for would be ignored
    return not (intent.distances and len(slots.distances_m) != intent.distances)


def match_intent(library: Mapping[str, BehaviourSpec], slots: Slots) -> IntentMatch:
    """The behaviours whose intent the slots select, best first, and the excluded ones."""
    excluded: dict[str, str] = {}
    scored: list[tuple[int, int, str]] = []
    for name, spec in library.items():
        reason = contradiction(spec.intent, slots)
        if reason is not None:
            excluded[name] = reason
            continue
        if spec.intent is not None and spec.intent.requirements() and fits(spec.intent, slots):
            scored.append((spec.intent.requirements(), spec.intent.priority, name))
    if not scored:
        return IntentMatch([], excluded)
    best = max((r, p) for r, p, _ in scored)
    return IntentMatch([n for r, p, n in scored if (r, p) == best], excluded)


def slot_numbers(slots: Slots) -> list[float]:
    """Every number of the slots (speeds, then distances), as the model may copy them."""
    out: list[float] = []
    for value in (*slots.speeds_mps, *slots.distances_m):
        if value not in out:
            out.append(value)
    return out


def values_from_slots(spec: BehaviourSpec, slots: Slots) -> dict[str, float] | None:
    """The behaviour's parameters from the slots (None when the slots lack a number)."""
    speeds = list(slots.speeds_mps)
    distances = list(slots.distances_m)
    values: dict[str, float] = {}
    for name, parameter in spec.parameters.items():
        pool = distances if parameter.unit == "m" else speeds
        if not pool:
            return None
        values[name] = pool.pop(0)
    return values
