"""The decision stage: does the car do what the person asked, and if not, what should change?

Two modes return the same typed :class:`DecisionOutcome` (the ``Decision`` of
``policyllm.llm`` plus evidence and costs):

``compiled``
    The instruction is compiled once into one of the profile's named behaviours: retrieval over
    the behaviour descriptions and examples narrows the choice to a few candidates (``top_k``),
    and one model call picks among them under a JSON schema built for that call — an enum of
    the candidate names, and for each number the behaviour needs, an enum of the numbers that
    occur in the instruction (so numbers are copied, never invented). The result is cached per
    instruction (an LRU in memory and a JSON file on disk). Every window is then judged by
    evaluating the bound behaviour deterministically (microseconds); on a failure the tuner's
    instruction is built from the failed conditions. When no behaviour matches the instruction
    (retrieval similarity below ``min_match``), the stage falls back to model judgement.
``llm``
    The model reads the rendered window (with retrieved hints when RAG is on) and answers with
    the Decision under the decision grammar: one model call per window.

Safe fallbacks, all logged: an unusable state window (NaN/inf or too few samples) gives
"continue" (never tune on garbage); a model error in llm mode gives "continue" (keep the last
known-good parameters); a model error while compiling falls back to the best retrieval match.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import time
from pathlib import Path
from typing import Any, Literal

from ..behaviours import BehaviourSpec, BoundBehaviour, Evaluation
from ..llm import (
    DECISION_EXPLANATION_MAX_CHARS,
    DECISION_INSTRUCTION_MAX_CHARS,
    Backend,
    Decision,
    JsonSchemaConstraint,
    LLMError,
    decision_constraint,
    generate_typed,
    make_backend,
)
from ..prompts import render_decision_prompt
from ..spec import Profile
from ..state import StateWindow
from .choice import _label, choice_prompt, choice_schema
from .compile import contradiction, match_intent, slot_numbers, values_from_slots
from .decision_records import CompiledInstruction as _Compiled
from .decision_records import (
    CompiledSpec,
    DecisionMode,
    DecisionOutcome,
    EvidenceItem,
    SpecCache,
    StageStats,
)
from .instruction import InstructionParseError, Slots, correct_typos, parse_slots
from .neighbours import NEIGHBOURS_VERSION, WordingNeighbours, train_references
from .wording_text import content_words, numbers_in

__all__ = [
    "DecisionMode",
    "CompiledSpec",
    "EvidenceItem",
    "DecisionOutcome",
    "DecisionStage",
    "numbers_in",
    "SpecCache",
]

log = logging.getLogger(__name__)

PROMPT_VERSION = "behaviour_choice-4"  # part of the cache key: change it when the prompt changes
CHOICE_MAX_TOKENS = 64  # a choice is ~15-35 tokens; the schema ends well before this
LEXICAL_WEIGHT = 0.3  # weight of word overlap next to the embedding similarity
DECISION_MAX_TOKENS = 64  # the decision grammar ends within ~40 tokens


class DecisionStage:
    """Judge state windows against instructions, compiled or by the model (see module doc)."""

    def __init__(
        self,
        profile: Profile,
        backend: Backend | None = None,
        *,
        mode: DecisionMode | None = None,
        rag: bool | None = None,
        embedder: Any = None,
        memory_store: Any = None,
        cache_dir: Path | None | Literal[False] = None,
        neighbours: bool | WordingNeighbours = False,
    ) -> None:
        """``backend``: made from the profile on first need when None. ``cache_dir``: the
        on-disk spec cache (default: the profile's ``decision.cache_dir`` or
        ``~/.cache/policyllm/compiled``; ``False``: memory only). ``neighbours``: the labelled
        wordings consulted when no behaviour's slots fit (:mod:`.neighbours`; ``True``: the
        library's texts and the train split's wordings, with RAG on; default ``False``: none,
        as it bound unmatched wordings of the fresh held-out families)."""
        self.profile = profile
        self.settings = profile.decision
        self.mode: DecisionMode = mode or self.settings.mode
        self.rag = self.settings.rag if rag is None else rag
        self.library: dict[str, BehaviourSpec] = dict(profile.behaviours)
        if self.mode == "compiled" and not self.library:
            raise ValueError("compiled decisions need behaviours in the profile (behaviours:)")
        self._backend = backend
        self._embedder = embedder
        self._memory_store = memory_store
        self._index: Any = None
        self._neighbours: Any = neighbours
        if cache_dir is False:
            directory = None
        elif cache_dir is not None:
            directory = Path(cache_dir)
        elif self.settings.cache_dir is not None:
            directory = Path(self.settings.cache_dir)
        else:
            from ..rag.cache import default_cache_dir

            directory = default_cache_dir() / "compiled"
        self.cache = SpecCache(directory)
        self._bound: dict[str, BoundBehaviour | None] = {}  # cache key -> bound behaviour
        self._keys: dict[str, str] = {}  # instruction -> cache key
        library = json.dumps({k: v.model_dump(mode="json", by_alias=True)
                              for k, v in sorted(self.library.items())}, sort_keys=True)
        self._library_hash = hashlib.sha256(library.encode()).hexdigest()
        self.stats = StageStats()

    # ---------------------------------------------------------------- collaborators
    @property
    def backend(self) -> Backend:
        if self._backend is None:
            self._backend = make_backend(self.profile.backend)
        return self._backend

    @property
    def model_name(self) -> str:
        if self._backend is not None:
            return self._backend.model_name
        return f"{self.profile.backend.kind}:{self.profile.backend.model}"

    def _behaviour_index(self) -> Any:
        if self._index is None:
            from ..rag.store import VectorIndex

            if self._embedder is None:
                from ..rag.embedder import default_embedder

                self._embedder = default_embedder()
            items, texts = [], []
            for name, spec in self.library.items():
                for text in (spec.description, *spec.examples):
                    items.append((name, text))
                    texts.append(text)
            self._index = VectorIndex(items, texts, self._embedder)
        return self._index

    def _hints(self, instruction: str) -> list[Any]:
        if not self.rag or self.settings.top_k == 0:
            return []
        if self._memory_store is None:
            from ..rag.store import MemoryStore

            self._memory_store = MemoryStore.from_settings(
                self.profile.memories, self.profile.parameters, self._embedder
            )
        return self._memory_store.search(instruction, kind="hints", k=self.settings.top_k)

    # ---------------------------------------------------------------- compiling
    def _cache_key(self, instruction: str) -> str:
        known = self._keys.get(instruction)
        if known is not None:
            return known
        payload = json.dumps({
            "instruction": " ".join(instruction.split()).lower(),
            "library": self._library_hash,
            "model": self.model_name,
            "rag": self.rag,
            "top_k": self.settings.top_k,
            "min_match": self.settings.min_match,
            "choice_margin": self.settings.choice_margin,
            "prompt": PROMPT_VERSION,
            "neighbours": NEIGHBOURS_VERSION if self._neighbours is not False else None,
        }, sort_keys=True)
        key = hashlib.sha256(payload.encode()).hexdigest()[:32]
        if len(self._keys) < 4096:
            self._keys[instruction] = key
        return key

    def rank(self, instruction: str) -> list[tuple[str, float]]:
        """Every behaviour with its best match to the instruction, best first.

        A match scores a description or example of the behaviour: cosine similarity of the
        embeddings plus ``LEXICAL_WEIGHT`` times the share of the instruction's content words
        it contains (embeddings alone put antonyms such as faster/slower very close).
        """
        index = self._behaviour_index()
        query = content_words(instruction)
        best: dict[str, float] = {}
        for hit in index.search(instruction, k=len(index.items)):
            name, text = hit.item
            overlap = len(query & content_words(text)) / len(query) if query else 0.0
            score = hit.score + LEXICAL_WEIGHT * overlap
            if score > best.get(name, -math.inf):
                best[name] = score
        return sorted(best.items(), key=lambda kv: -kv[1])

    def slots_of(self, instruction: str) -> Slots:
        """The instruction's parsed slots (empty slots, logged, when it cannot be read)."""
        try:
            return parse_slots(instruction)
        except InstructionParseError as exc:
            log.warning("%s; compiling without slots", exc)
            return Slots()

    def candidates(self, instruction: str, slots: Slots | None = None
                   ) -> tuple[list[str], list[float], float]:
        """Behaviours offered to the model (best first), their scores, and the best score.

        Behaviours the slots contradict (direction, side, motion) or whose numbers the slots
        do not hold are left out. With RAG, those within ``choice_margin`` of the best match
        remain (at most ``top_k``); a single one left is a clear winner. Without RAG all of them
        remain, in library order. Retrieval ranks the instruction with its typos corrected
        (:func:`~.instruction.correct_typos`), the text the slots were read from.
        """
        slots = self.slots_of(instruction) if slots is None else slots

        def fits(name: str) -> bool:
            spec = self.library[name]
            return (contradiction(spec.intent, slots) is None
                    and values_from_slots(spec, slots) is not None)

        if self.rag:  # retrieval reads the words as the slots did, typos corrected
            ranked = [(n, s) for n, s in self.rank(correct_typos(instruction)) if fits(n)]
            if not ranked:
                return [], [], 0.0
            best = ranked[0][1]
            close = [(n, s) for n, s in ranked if best - s <= self.settings.choice_margin]
            top = close[: max(self.settings.top_k, 1)]
            return [n for n, _ in top], [round(s, 4) for _, s in top], best
        names = [n for n in self.library if fits(n)]
        return names, [], 1.0

    def compile(self, instruction: str) -> _Compiled:
        """The compiled behaviour for an instruction (cached; at most one model call)."""
        key = self._cache_key(instruction)
        cached = self.cache.get(key)
        if cached is not None:
            if key not in self._bound:
                self._bound[key] = self._bind(cached)
            return _Compiled(cached, self._bound[key])
        compiled = self._compile_fresh(instruction)
        self.cache.put(key, compiled.spec)
        self._bound[key] = compiled.bound
        return compiled

    def _bind(self, spec: CompiledSpec) -> BoundBehaviour | None:
        if spec.behaviour is None:
            return None
        behaviour = self.library.get(spec.behaviour)
        if behaviour is None:
            log.warning("compiled behaviour %r is not in the library; judging by the model",
                        spec.behaviour)
            return None
        try:
            return behaviour.bind(spec.behaviour, spec.values)
        except ValueError as exc:
            log.warning("cannot bind %r for %r: %s; judging by the model", spec.behaviour,
                        spec.instruction, exc)
            return None

    def _compile_fresh(self, instruction: str) -> _Compiled:
        """Slots first: a unique intent match needs no model. Ties go to the model as the
        candidates; with no intent match, retrieval offers the slot-consistent behaviours.
        When no behaviour's slots fit and the stage was given ``neighbours``, the nearest
        labelled wordings may still name one (:mod:`.neighbours`: a concept in words the
        grammar lacks, never a direction, side or motion). Nothing is bound when nothing fits (``no_match``: the
        model judges each window)."""
        slots = self.slots_of(instruction)
        numbers = slot_numbers(slots)
        match = match_intent(self.library, slots)
        base: dict[str, Any] = {"instruction": instruction, "model": self.model_name,
                                "slots": slots.model_dump(exclude_defaults=True)}
        if len(match.names) == 1:
            chosen = match.names[0]
            doubt = self._unconfirmed_catch_all(instruction, chosen, slots)
            if doubt is not None:
                return self._unmatched(base, doubt)
            values = values_from_slots(self.library[chosen], slots) or {}
            spec = CompiledSpec(**base, behaviour=chosen, values=values, candidates=[chosen],
                                how="slots")
            return _Compiled(spec, self._bind(spec))
        if match.names:
            names, scores, best = match.names, [], 1.0
        elif any(spec.intent is None for spec in self.library.values()):
            # behaviours without a declared intent can only be found by retrieval
            names, scores, best = self.candidates(instruction, slots)
            names = [n for n in names if self.library[n].intent is None]
        else:
            return self._by_neighbours(instruction, slots, base)
        base.update(candidates=names, scores=scores)
        if not names or (not match.names and self.rag and best < self.settings.min_match):
            return self._unmatched(base, f"no behaviour's slots fit; best retrieval similarity "
                                         f"{best:.2f} < min_match {self.settings.min_match:g}")
        if len(names) == 1:
            values = values_from_slots(self.library[names[0]], slots) or {}
            spec = CompiledSpec(**base, behaviour=names[0], values=values, how="clear_match")
            return _Compiled(spec, self._bind(spec))
        schema, model = choice_schema(self.library, instruction, names, numbers)
        prompt = choice_prompt(self.library, self.rag, instruction, names, numbers)
        start = time.perf_counter()
        try:
            typed = generate_typed(
                self.backend, prompt, model, JsonSchemaConstraint(schema, "BehaviourChoice"),
                max_tokens=CHOICE_MAX_TOKENS, timeout_s=self.settings.timeout_s,
            )
        except LLMError as exc:
            model_ms = (time.perf_counter() - start) * 1000.0
            self._count_call(model_ms, compile_call=True)
            self.stats.fallbacks += 1
            compiled = self._unmatched(base, f"model failed ({type(exc).__name__}: {exc}) "
                                             "choosing among the candidates")
            return _Compiled(compiled.spec, None, 1, model_ms)
        model_ms = (time.perf_counter() - start) * 1000.0
        self._count_call(model_ms, compile_call=True)
        answer = typed.value.model_dump()
        chosen = names[[_label(n) for n in names].index(str(answer.pop("behaviour")))]
        values = values_from_slots(self.library[chosen], slots) or {}
        spec = CompiledSpec(**base, behaviour=chosen, values=values, how="model")
        return _Compiled(spec, self._bind(spec), 1, model_ms, typed.result.prompt_tokens,
                         typed.result.output_tokens)

    def neighbours(self) -> Any:
        """The labelled wordings of :mod:`.neighbours` (None: off, or RAG off)."""
        if self._neighbours is False or self._neighbours is None or not self.rag:
            return None
        if self._neighbours is True:
            if self._embedder is None:
                from ..rag.embedder import default_embedder

                self._embedder = default_embedder()
            self._neighbours = WordingNeighbours(self.library, self._embedder,
                                                 train_references(self.library))
        return self._neighbours

    def _by_neighbours(self, instruction: str, slots: Slots, base: dict[str, Any]
                       ) -> _Compiled:
        """No behaviour's slots fit: the behaviour the nearest labelled wordings agree on
        (:mod:`.neighbours`), else unmatched."""
        neighbours = self.neighbours()
        found = neighbours.match(instruction, slots) if neighbours is not None else None
        if found is None:
            return self._unmatched(base, "no behaviour's slots fit the instruction")
        values = values_from_slots(self.library[found.behaviour], slots) or {}
        spec = CompiledSpec(**base, behaviour=found.behaviour, values=values,
                            candidates=[found.behaviour], scores=[found.similarity],
                            how="neighbours", note=found.note())
        return _Compiled(spec, self._bind(spec))

    def _unconfirmed_catch_all(self, instruction: str, chosen: str, slots: Slots) -> str | None:
        """Why a match on motion alone is not trusted (None: it is).

        A behaviour whose intent needs only the motion ("drive forward" for any moving
        instruction) is a catch-all. When the instruction also holds words the grammar did not
        read ("roll along like a pendulum", say), those words may carry what is meant, so retrieval
        must confirm the catch-all; otherwise nothing is bound and the model judges the windows.
        """
        intent = self.library[chosen].intent
        if (not self.rag or not slots.unread or intent is None or intent.needs != ["motion"]
                or intent.concepts or intent.any_concepts or intent.comparisons
                or intent.speeds or intent.distances):
            return None
        names, _, best = self.candidates(instruction, slots)
        if names and names[0] == chosen:
            return None
        other = names[0] if names else "nothing"
        return (f"the slots only say it moves ({chosen}); the unread words "
                f"{', '.join(slots.unread)} retrieve {other} ({best:.2f})")

    def _unmatched(self, base: dict[str, Any], note: str) -> _Compiled:
        """Unmatched is an outcome: logged, counted, nothing bound."""
        self.stats.unmatched += 1
        spec = CompiledSpec(**base, behaviour=None, how="no_match", note=note)
        log.info("no behaviour matches %r (%s); the model judges each window",
                 spec.instruction, note)
        return _Compiled(spec, None)

    def _count_call(self, model_ms: float, compile_call: bool) -> None:
        self.stats.model_calls += 1
        self.stats.model_ms.append(model_ms)
        if compile_call:
            self.stats.compile_calls += 1
        else:
            self.stats.judge_calls += 1

    # ---------------------------------------------------------------- deciding
    def decide(self, window: StateWindow, instruction: str) -> DecisionOutcome:
        """Judge one window against an instruction (see the module docstring for the modes)."""
        start = time.perf_counter()
        clean = window.sanitize()
        sanitize_ms = (time.perf_counter() - start) * 1000.0
        base: dict[str, Any] = {
            "instruction": instruction,
            "window_samples": clean.window.n if clean.window is not None else 0,
            "dropped_samples": list(clean.dropped),
            "window_problems": list(clean.problems),
        }
        if clean.window is None:
            self.stats.fallbacks += 1
            outcome = DecisionOutcome(
                decision=_keep("state window unusable"), mode=self.mode,
                fallback="state window unusable: " + "; ".join(clean.problems), **base)
            return _timed(outcome, start)
        if self.mode == "llm":
            return self._judge(clean.window, instruction, base, start, 0, 0.0)
        compiled = self.compile(instruction)
        if compiled.bound is None:
            return self._judge(clean.window, instruction, base, start, compiled.model_calls,
                               compiled.model_ms, compiled_spec=compiled.spec,
                               tokens=(compiled.prompt_tokens, compiled.completion_tokens))
        eval_start = time.perf_counter()
        evaluation = compiled.bound.evaluate(clean.window)
        eval_ms = (time.perf_counter() - eval_start) * 1000.0
        outcome = self._compiled_outcome(compiled, evaluation, base, instruction)
        outcome.eval_ms = sanitize_ms + eval_ms
        return _timed(outcome, start)

    def _compiled_outcome(self, compiled: _Compiled, evaluation: Evaluation,
                          base: dict[str, Any], instruction: str) -> DecisionOutcome:
        bound = compiled.bound
        assert bound is not None
        if evaluation.holds:
            decision = Decision(adhering=True, action="continue", instruction="",
                                explanation=evaluation.explanation(DECISION_EXPLANATION_MAX_CHARS))
        else:
            decision = Decision(
                adhering=False, action="change",
                instruction=bound.correction_instruction(evaluation,
                                                         DECISION_INSTRUCTION_MAX_CHARS),
                explanation=evaluation.explanation(DECISION_EXPLANATION_MAX_CHARS),
            )
        return DecisionOutcome(
            decision=decision, mode="compiled", behaviour=bound.name, values=bound.values,
            evidence=[EvidenceItem.of(r) for r in evaluation.conditions],
            failed=[EvidenceItem.of(r) for r in evaluation.failed],
            model_calls=compiled.model_calls, model_ms=compiled.model_ms,
            prompt_tokens=compiled.prompt_tokens, completion_tokens=compiled.completion_tokens,
            fallback=None,
            **base,
        )

    def _judge(self, window: StateWindow, instruction: str, base: dict[str, Any],
               start: float, calls: int, model_ms: float,
               compiled_spec: CompiledSpec | None = None, tokens: tuple[int, int] = (0, 0)
               ) -> DecisionOutcome:
        """llm mode: the model reads the window and answers with the Decision (``tokens``:
        prompt and completion tokens spent before, on compiling)."""
        prompt_tokens, completion_tokens = tokens
        hints = self._hints(instruction)
        prompt = render_decision_prompt(instruction, prompt_channels(window),
                                        flags=prompt_flags(window), hints=hints)
        fallback = None
        if compiled_spec is not None and compiled_spec.how == "no_match":
            fallback = f"no behaviour matches ({compiled_spec.note}); judged by the model"
        call_start = time.perf_counter()
        try:
            typed = generate_typed(
                self.backend, prompt, Decision, decision_constraint(self.backend),
                max_tokens=DECISION_MAX_TOKENS, timeout_s=self.settings.timeout_s,
            )
            decision = typed.value
            prompt_tokens += typed.result.prompt_tokens
            completion_tokens += typed.result.output_tokens
        except LLMError as exc:
            self.stats.fallbacks += 1
            decision = _keep("model failed; keeping parameters")
            fallback = f"model failed ({type(exc).__name__}: {exc}); kept the parameters"
            log.warning("decision for %r: %s", instruction, fallback)
        call_ms = (time.perf_counter() - call_start) * 1000.0
        self._count_call(call_ms, compile_call=False)
        outcome = DecisionOutcome(
            decision=decision, mode="llm", model_calls=calls + 1, model_ms=model_ms + call_ms,
            prompt_tokens=prompt_tokens, completion_tokens=completion_tokens,
            fallback=fallback, **base,
        )
        return _timed(outcome, start)


def _keep(reason: str) -> Decision:
    return Decision(adhering=True, action="continue", instruction="",
                    explanation=reason[:DECISION_EXPLANATION_MAX_CHARS])


def _timed(outcome: DecisionOutcome, start: float) -> DecisionOutcome:
    outcome.latency_ms = (time.perf_counter() - start) * 1000.0
    return outcome


def prompt_channels(window: StateWindow) -> dict[str, tuple[float, ...]]:
    """The channels shown to the model, in the LLMxRobot sense: ``d_pos`` is the offset from
    the racing line (our ``d_race``; the wall distances give the centerline offset)."""
    return {
        "s_pos": window.s_pos,
        "d_pos": window.d_race,
        "s_speed": window.s_speed,
        "d_speed": window.d_speed,
        "d_left": window.d_left,
        "d_right": window.d_right,
    }


def prompt_flags(window: StateWindow) -> dict[str, bool]:
    return {"reversing": window.reversing, "crashed": window.crashed,
            "facing_wall": window.facing_wall}

