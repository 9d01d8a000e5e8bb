"""What an MPC memory is for: the behaviours it serves, and the ones it works against.

A memory declares, in words, the requests it serves (its ``behaviour`` phrases) and, in moves,
what it does to the parameters. A behaviour of the library declares its intent (slots) and its
wordings (description, correction, examples). :class:`MemoryTargets` reads both with the same
slot parser the decision stage compiles instructions with, and judges every memory against the
behaviour an instruction was compiled to:

- a phrase **serves** the behaviour when nothing in it conflicts (below) and it compiles to
  that behaviour, on its own or read in the instruction's context (the side, direction,
  motion, speeds and distances the instruction gives fill what the phrase leaves open) while
  saying every word the behaviour is about (:func:`behaviour_words`);
- a phrase **conflicts** with the behaviour when its slots contradict the behaviour's declared
  direction, side or motion; it negates a word the behaviour is about; it says a word whose
  opposite (:data:`OPPOSITE_WORDS`) the behaviour's wordings say; or it states a comparison
  opposite to the behaviour's (``above`` against ``below``/``at most``);
- a memory **contradicts** the behaviour when none of its phrases serves it and either every
  phrase conflicts, or it moves a parameter the opposite way from a memory that serves the
  behaviour (above against below the parameter's default, or a positive against a negative
  value when the range spans zero; ``from_instruction`` moves take the instruction's number
  and the memory's declared default and sign, as the tuner resolves them; a parameter the
  serving memories themselves move different ways is not compared).

The post-commit intent check leaves the contradicting memories out of its retries, so a
wall-hugging memory is never tried for a centerline request, nor a forward one for reverse.
"""

from __future__ import annotations

import logging
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from functools import lru_cache

from ..behaviours import BehaviourSpec
from ..spec import ParameterSpace
from .memory import FROM_INSTRUCTION, Memory, resolve_move

__all__ = ["OPPOSITE_WORDS", "OPPOSITE_COMPARISONS", "MemoryVerdict", "MemoryTargets"]

log = logging.getLogger(__name__)

# slot words (policyllm.intent.CONCEPTS) that mean the opposite of each other
OPPOSITE_WORDS: dict[str, str] = {
    "near": "away", "away": "near", "fast": "slow", "slow": "fast", "stop": "move",
    "move": "stop", "forward": "backward", "backward": "forward",
}
# a comparison stated in a phrase -> the comparisons it goes against
OPPOSITE_COMPARISONS: dict[str, frozenset[str]] = {
    "above": frozenset({"below", "at_most"}), "at_least": frozenset({"below", "at_most"}),
    "below": frozenset({"above", "at_least"}), "at_most": frozenset({"above", "at_least"}),
}
WORDING_SHARE = 0.5  # a word said by at least this share of a behaviour's wordings is its own


@dataclass(frozen=True)
class MemoryVerdict:
    """One memory judged against one compiled behaviour."""

    memory: str
    serves: bool
    contradicts: str | None = None  # why it works against the behaviour (None: it does not)


class MemoryTargets:
    """Judges MPC memories against compiled behaviours (see the module docstring)."""

    def __init__(self, memories: Iterable[Memory], library: Mapping[str, BehaviourSpec],
                 space: ParameterSpace | None = None) -> None:
        self.memories = [m for m in memories if m.kind == "mpc"]
        self.library = library
        self.space = space

    @classmethod
    def builtin(cls, library: Mapping[str, BehaviourSpec]) -> MemoryTargets:
        """The built-in memory files over the built-in parameter space."""
        from ..spec import builtin_parameter_space
        from .memory import load_memories

        return cls(load_memories(), library, builtin_parameter_space())

    def warm(self) -> MemoryTargets:
        """Parse every memory phrase and behaviour wording now (later judging is matching
        only: a few ms instead of ~100 ms at the first retry)."""
        for memory in self.memories:
            for phrase in memory.behaviours:
                _slots(phrase)
        for spec in self.library.values():
            behaviour_words(spec)
        return self

    # ------------------------------------------------------------------ judging
    def judge(self, behaviour: str, instruction: str) -> dict[str, MemoryVerdict]:
        """Every memory's verdict for ``instruction`` compiled to ``behaviour`` (by id)."""
        spec = self.library.get(behaviour)
        if spec is None:
            return {m.id: MemoryVerdict(m.id, serves=False) for m in self.memories}
        context = _slots(instruction)
        words = behaviour_words(spec)
        phrases: dict[str, list[tuple[bool, str | None]]] = {}
        for memory in self.memories:
            phrases[memory.id] = [self._phrase(p, behaviour, spec, words, context)
                                  for p in memory.behaviours]
        serving = [m for m in self.memories if any(s for s, _ in phrases[m.id])]
        number = _first_number(context)
        out: dict[str, MemoryVerdict] = {}
        for memory in self.memories:
            verdicts = phrases[memory.id]
            if any(s for s, _ in verdicts):
                out[memory.id] = MemoryVerdict(memory.id, serves=True)
                continue
            reason = None
            if verdicts and all(c is not None for _, c in verdicts):
                reason = str(verdicts[0][1])
            else:
                reason = self._opposed(memory, serving, number)
            out[memory.id] = MemoryVerdict(memory.id, serves=False, contradicts=reason)
        return out

    def contradicting(self, behaviour: str, instruction: str) -> dict[str, str]:
        """The memories that work against ``behaviour`` for ``instruction``: id -> why."""
        return {k: v.contradicts for k, v in self.judge(behaviour, instruction).items()
                if v.contradicts is not None}

    def _phrase(self, phrase: str, name: str, spec: BehaviourSpec, words: frozenset[str],
                context: object) -> tuple[bool, str | None]:
        """(serves, conflict) of one behaviour phrase of a memory."""
        from ..stages.compile import contradiction, match_intent

        own = _slots(phrase)
        completed = _complete(own, context)
        why = contradiction(spec.intent, completed)
        if why is not None:
            why = why.replace("the instruction", "the phrase")
        else:
            why = _word_conflict(own, spec, words)
        if why is not None:
            return False, f"{phrase!r}: {why}"
        if name in match_intent(self.library, own).names:
            return True, None
        # read in the instruction's context, the phrase must still say what the behaviour is
        # about itself (a bare "drive faster" is not a left-wall phrase once "left" is added)
        says = bool(own.concepts or own.comparison or own.direction or own.side or own.motion)
        return (says and words <= set(own.concepts)
                and name in match_intent(self.library, completed).names), None

    def _opposed(self, memory: Memory, serving: Sequence[Memory], number: float | None
                 ) -> str | None:
        """Why ``memory`` moves a parameter against the memories that serve the behaviour
        (None: it does not). A parameter the serving memories move different ways has no
        agreed direction and is not compared."""
        if self.space is None or not serving:
            return None
        agreed: dict[str, tuple[str, float, tuple[int, int]]] = {}
        split: set[str] = set()
        for other in serving:
            for name, (value, sense) in self._senses(other, number).items():
                if name in agreed and _against(agreed[name][2], sense):
                    split.add(name)
                agreed.setdefault(name, (other.id, value, sense))
        for name, (value, sense) in self._senses(memory, number).items():
            if name in agreed and name not in split and _against(agreed[name][2], sense):
                other_id, theirs, _ = agreed[name]
                return (f"moves {name} to {value:g} where {other_id}, which serves the "
                        f"behaviour, moves it to {theirs:g}")
        return None

    def _senses(self, memory: Memory, number: float | None
                ) -> dict[str, tuple[float, tuple[int, int]]]:
        """parameter -> (value, (side of the default, sign when the range spans zero))."""
        assert self.space is not None
        out: dict[str, tuple[float, tuple[int, int]]] = {}
        for name, move in memory.moves.items():
            spec = self.space.parameters.get(name)
            if spec is None:
                continue
            try:
                value = resolve_move(name, move, self.space, number)
            except ValueError as exc:
                log.warning("memory %s: %s; not compared", memory.id, exc)
                continue
            default = memory.defaults.get(name)
            if move == FROM_INSTRUCTION and default is not None:
                value = float(default) if value is None else (
                    -abs(value) if default < 0 else value)
            if value is None:
                continue
            spans_zero = spec.min < 0 < spec.max
            out[name] = (value, (_sign(value - spec.default),
                                 _sign(value) if spans_zero else 0))
        return out


def behaviour_words(spec: BehaviourSpec) -> frozenset[str]:
    """The slot words a behaviour is about: its intent's words, and those said by at least
    ``WORDING_SHARE`` of its wordings (description, correction, examples)."""
    texts = [spec.description, spec.correction, *spec.examples]
    texts = [t for t in texts if t.strip()]
    counts: dict[str, int] = {}
    for text in texts:
        for word in set(_slots(text.replace("{", "").replace("}", "")).concepts):
            counts[word] = counts.get(word, 0) + 1
    words = {w for w, n in counts.items() if n >= WORDING_SHARE * len(texts)}
    if spec.intent is not None:
        words |= set(spec.intent.concepts) | set(spec.intent.any_concepts)
    return frozenset(words)


def _word_conflict(own: object, spec: BehaviourSpec, words: frozenset[str]) -> str | None:
    said = set(getattr(own, "concepts", ()))
    negated = set(getattr(own, "negated_concepts", ())) & words
    if negated:
        return f"rules out {', '.join(sorted(negated))}, which the behaviour is about"
    for word in sorted(said):
        opposite = OPPOSITE_WORDS.get(word)
        if opposite is not None and opposite in words and word not in words:
            return f"says {word}, the behaviour {opposite}"
    comparison = getattr(own, "comparison", None)
    allowed = set(spec.intent.comparisons) if spec.intent is not None else set()
    if comparison in OPPOSITE_COMPARISONS and allowed and comparison not in allowed \
            and allowed & OPPOSITE_COMPARISONS[comparison]:
        return f"says {comparison.replace('_', ' ')}, the behaviour " + " or ".join(
            sorted(c.replace("_", " ") for c in allowed & OPPOSITE_COMPARISONS[comparison]))
    return None


@lru_cache(maxsize=4096)
def _slots(text: str):  # noqa: ANN202 - Slots (imported late: rag must not import stages)
    from ..stages.instruction import InstructionParseError, Slots, parse_slots

    try:
        return parse_slots(text)
    except InstructionParseError as exc:
        log.warning("memory targets: %s; read with no slots", exc)
        return Slots()


def _complete(own, context):  # noqa: ANN001, ANN202 - Slots in, Slots out
    """A phrase's slots with what it leaves open taken from the instruction's."""
    update = {}
    for name in ("side", "direction", "motion"):
        if getattr(own, name) is None and getattr(context, name) is not None:
            update[name] = getattr(context, name)
    for name in ("speeds_mps", "distances_m"):
        if not getattr(own, name) and getattr(context, name):
            update[name] = list(getattr(context, name))
    return own.model_copy(update=update) if update else own


def _first_number(context) -> float | None:  # noqa: ANN001 - Slots
    numbers = [*context.speeds_mps, *context.distances_m]
    return float(numbers[0]) if numbers else None


def _against(a: tuple[int, int], b: tuple[int, int]) -> bool:
    return any(x * y < 0 for x, y in zip(a, b, strict=True))


def _sign(x: float, tolerance: float = 1e-9) -> int:
    return 0 if abs(x) <= tolerance else (1 if x > 0 else -1)
