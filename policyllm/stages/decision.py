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
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, create_model

from ..behaviours import BehaviourSpec, BoundBehaviour, ConditionResult, Evaluation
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
from ..prompts import render_decision_prompt, render_template
from ..prompts.render import Example
from ..spec import Profile
from ..state import StateWindow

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

DecisionMode = Literal["compiled", "llm"]
PROMPT_VERSION = "behaviour_choice-2"  # part of the cache key: change it when the prompt changes
CHOICE_MAX_TOKENS = 64  # a choice is ~15-35 tokens; the schema ends well before this
WORDS_MAX_CHARS = 40  # the answer first repeats the instruction (bounded)
LEXICAL_WEIGHT = 0.3  # weight of word overlap next to the embedding similarity
# words that say nothing about which behaviour is meant (overlap on them is ignored)
_FILLER = frozenset(
    "the a an to of on in at and or is be it its your you car drive driving keep stay go "
    "please than with for by from as like just m s mps".split()
)
DECISION_MAX_TOKENS = 64  # the decision grammar ends within ~40 tokens
EXAMPLES_PER_CANDIDATE = 2

_NUMBER_WORDS = {
    "zero": 0, "one": 1, "two": 2, "three": 3, "four": 4, "five": 5, "six": 6, "seven": 7,
    "eight": 8, "nine": 9, "ten": 10, "half": 0.5,
}


def numbers_in(text: str) -> list[float]:
    """The numbers written in an instruction, in order and without repeats.

    Digits with an optional sign and decimal point (``-1``, ``4.5``, ``3m/s``) and the number
    words zero…ten. A ``-`` between two numbers ("2-4 m/s") is a range, not a sign.
    """
    found: list[float] = []
    i, n = 0, len(text)
    while i < n:
        ch = text[i]
        signed = ch in "+-" and i + 1 < n and (text[i + 1].isdigit() or text[i + 1] == ".")
        after_number = i > 0 and (text[i - 1].isdigit() or text[i - 1].isalpha())
        starts = ch.isdigit() or (ch == "." and i + 1 < n and text[i + 1].isdigit())
        if starts or (signed and not after_number):
            j = i + 1 if signed else i
            seen_dot = False
            while j < n and (text[j].isdigit() or (text[j] == "." and not seen_dot
                                                   and j + 1 < n and text[j + 1].isdigit())):
                seen_dot = seen_dot or text[j] == "."
                j += 1
            value = float(text[i:j])
            if value not in found:
                found.append(value)
            i = j
            continue
        if ch.isalpha() and (i == 0 or not text[i - 1].isalpha()):
            j = i
            while j < n and text[j].isalpha():
                j += 1
            word = text[i:j].lower()
            if word in _NUMBER_WORDS and float(_NUMBER_WORDS[word]) not in found:
                found.append(float(_NUMBER_WORDS[word]))
            i = j
            continue
        i += 1
    return found


def content_words(text: str) -> frozenset[str]:
    """Lower-case words of a text that carry meaning: no filler words, no numbers, crude
    plural folding, and "don't"/"do not"/"no" all become "not"."""
    out = set()
    cleaned = "".join(c.lower() if c.isalnum() or c == "'" else " " for c in text)
    for word in cleaned.split():
        word = word.replace("'", "")
        if word in ("dont", "not", "no", "never"):
            word = "not"
        if word in _FILLER or any(ch.isdigit() for ch in word):
            continue
        if len(word) > 4 and word.endswith("s") and not word.endswith("ss"):
            word = word[:-1]
        out.add(word)
    return frozenset(out)


def _words(instruction: str) -> str:
    """The instruction as the answer's ``words`` field: lower case, JSON-safe, bounded."""
    kept = "".join(c for c in instruction.lower() if c.isprintable() and c not in '"\\')
    return " ".join(kept.split())[:WORDS_MAX_CHARS].strip() or "-"


def _label(name: str) -> str:
    """The behaviour name as the model sees it: words, not an identifier."""
    return name.replace("_", " ")


def _json_number(value: float) -> int | float:
    return int(value) if float(value).is_integer() and abs(value) < 1e15 else float(value)


# ------------------------------------------------------------------------- typed results
class CompiledSpec(BaseModel):
    """What an instruction compiled to (this is what the cache stores)."""

    model_config = ConfigDict(extra="forbid")

    instruction: str
    behaviour: str | None = Field(description="library behaviour; None: no behaviour fits")
    values: dict[str, float] = Field(default_factory=dict)
    candidates: list[str] = Field(default_factory=list)
    scores: list[float] = Field(default_factory=list)
    how: Literal["model", "clear_match", "retrieval_fallback", "no_match"]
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


# ------------------------------------------------------------------------- the stage
@dataclass
class _Compiled:
    spec: CompiledSpec
    bound: BoundBehaviour | None
    model_calls: int = 0
    model_ms: float = 0.0


@dataclass
class StageStats:
    """Counters over the life of a stage."""

    model_calls: int = 0
    compile_calls: int = 0  # model calls made to compile instructions
    judge_calls: int = 0  # model calls made to judge windows
    fallbacks: int = 0
    model_ms: list[float] = field(default_factory=list)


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
    ) -> None:
        """``backend``: made from the profile on first need when None. ``cache_dir``: the
        on-disk spec cache (default: the profile's ``decision.cache_dir`` or
        ``~/.cache/policyllm/compiled``; ``False``: memory only)."""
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

    def examples_for(self, name: str, instruction: str, count: int) -> list[str]:
        """The behaviour's examples nearest to the instruction by shared content words."""
        query = content_words(instruction)
        examples = self.library[name].examples
        ordered = sorted(examples, key=lambda e: -len(query & content_words(e)))
        return ordered[:count]

    def candidates(self, instruction: str) -> tuple[list[str], list[float], float]:
        """Behaviours offered to the model (best first), their scores, and the best score.

        Behaviours needing more numbers than the instruction holds are left out. With RAG,
        those within ``choice_margin`` of the best match remain (at most ``top_k``); a single
        one left is a clear winner. Without RAG all of them remain, in library order.
        """
        numbers = numbers_in(instruction)

        def fits(name: str) -> bool:
            return len(self.library[name].parameters) <= len(numbers)

        if self.rag:
            ranked = [(n, s) for n, s in self.rank(instruction) if fits(n)]
            if not ranked:
                return [], [], 0.0
            best = ranked[0][1]
            close = [(n, s) for n, s in ranked if best - s <= self.settings.choice_margin]
            top = close[: max(self.settings.top_k, 1)]
            return [n for n, _ in top], [round(s, 4) for _, s in top], best
        names = [n for n in self.library if fits(n)]
        return names, [], 1.0

    def _choice_schema(self, instruction: str, names: Sequence[str], numbers: Sequence[float]
                       ) -> tuple[dict[str, Any], type[BaseModel]]:
        """The answer's schema: the instruction's words (fixed: the model writes them out, so
        the choice comes right after them, as in the examples), then an enum of the candidate
        labels, then for each number the behaviours need an enum of the instruction's numbers.
        """
        params: list[str] = []
        for name in names:
            for p in self.library[name].parameters:
                if p not in params:
                    params.append(p)
        number_enum = [_json_number(v) for v in numbers]
        labels = tuple(_label(n) for n in names)
        words = _words(instruction)
        properties: dict[str, Any] = {
            "words": {"const": words},
            "behaviour": {"enum": list(labels)},
        }
        fields: dict[str, Any] = {
            "words": (Literal[words], ...),  # type: ignore[valid-type]
            "behaviour": (Literal[labels], ...),  # type: ignore[valid-type]
        }
        for p in params:
            properties[p] = {"enum": number_enum}
            fields[p] = (float, ...)
        schema = {
            "title": "BehaviourChoice",
            "type": "object",
            "properties": properties,
            "required": list(properties),
            "additionalProperties": False,
        }
        model = create_model("BehaviourChoice", __config__=ConfigDict(extra="forbid"), **fields)
        return schema, model

    def _choice_prompt(self, instruction: str, names: Sequence[str], numbers: Sequence[float]
                       ) -> list[Any]:
        """Behaviours (best match first), worked examples (best match last, nearest the
        question), the instruction. Each answer first copies the instruction's key words."""
        behaviours = [
            {"name": _label(n), "description": self.library[n].description,
             "parameters": list(self.library[n].parameters)}
            for n in names
        ]
        examples: list[Example] = []
        if self.rag:
            for n in reversed(names):
                spec = self.library[n]
                # the best match shows its examples nearest the instruction; the others their
                # first ones (a look-alike example of a wrong candidate misleads a small model)
                chosen = (self.examples_for(n, instruction, EXAMPLES_PER_CANDIDATE)
                          if n == names[0] else spec.examples[:EXAMPLES_PER_CANDIDATE])
                for text in chosen:
                    answer: dict[str, Any] = {"words": _words(text), "behaviour": _label(n)}
                    example_numbers = numbers_in(text)
                    for p, v in zip(spec.parameters, example_numbers, strict=False):
                        answer[p] = _json_number(v)
                    if len(answer) == 2 + len(spec.parameters):
                        examples.append(Example(text, json.dumps(answer, separators=(",", ":"))))
        return render_template("behaviour_choice", instruction=instruction.strip(),
                               behaviours=behaviours, examples=examples, numbers=list(numbers))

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
        names, scores, best = self.candidates(instruction)
        numbers = numbers_in(instruction)
        base = {"instruction": instruction, "candidates": names, "scores": scores,
                "model": self.model_name}
        if not names or (self.rag and best < self.settings.min_match):
            spec = CompiledSpec(**base, behaviour=None, how="no_match",
                                note=f"best retrieval similarity {best:.2f} < "
                                     f"min_match {self.settings.min_match:g}")
            log.info("no behaviour matches %r (%s); the model judges each window",
                     instruction, spec.note)
            return _Compiled(spec, None)
        needs_choice = len(names) > 1 or (
            self.library[names[0]].parameters and len(numbers) > 1)
        if not needs_choice:
            values = dict(zip(self.library[names[0]].parameters, numbers, strict=False))
            spec = CompiledSpec(**base, behaviour=names[0], values=values, how="clear_match")
            return _Compiled(spec, self._bind(spec))
        schema, model = self._choice_schema(instruction, names, numbers)
        prompt = self._choice_prompt(instruction, names, numbers)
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
            chosen = names[0]
            values = dict(zip(self.library[chosen].parameters, numbers, strict=False))
            spec = CompiledSpec(**base, behaviour=chosen, values=values,
                                how="retrieval_fallback",
                                note=f"model failed ({type(exc).__name__}: {exc}); "
                                     "took the best retrieval match")
            log.warning("compiling %r: %s", instruction, spec.note)
            return _Compiled(spec, self._bind(spec), 1, model_ms)
        model_ms = (time.perf_counter() - start) * 1000.0
        self._count_call(model_ms, compile_call=True)
        answer = typed.value.model_dump()
        chosen = names[[_label(n) for n in names].index(str(answer.pop("behaviour")))]
        values = {p: float(answer[p]) for p in self.library[chosen].parameters}
        spec = CompiledSpec(**base, behaviour=chosen, values=values, how="model")
        return _Compiled(spec, self._bind(spec), 1, model_ms)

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
                               compiled.model_ms, compiled_spec=compiled.spec)
        eval_start = time.perf_counter()
        evaluation = compiled.bound.evaluate(clean.window)
        eval_ms = (time.perf_counter() - eval_start) * 1000.0
        outcome = self._compiled_outcome(compiled, evaluation, base, instruction)
        outcome.eval_ms = sanitize_ms + eval_ms
        return _timed(outcome, start)

    def evaluate_window(self, bound: BoundBehaviour, window: StateWindow) -> Evaluation:
        """Sanitize and evaluate (the per-window work of compiled mode, for benchmarks)."""
        clean = window.sanitize()
        if clean.window is None:
            raise ValueError("state window unusable: " + "; ".join(clean.problems))
        return bound.evaluate(clean.window)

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
            fallback=compiled.spec.note if compiled.spec.how == "retrieval_fallback" else None,
            **base,
        )

    def _judge(self, window: StateWindow, instruction: str, base: dict[str, Any],
               start: float, calls: int, model_ms: float,
               compiled_spec: CompiledSpec | None = None) -> DecisionOutcome:
        """llm mode: the model reads the window and answers with the Decision."""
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
        except LLMError as exc:
            self.stats.fallbacks += 1
            decision = _keep("model failed; keeping parameters")
            fallback = f"model failed ({type(exc).__name__}: {exc}); kept the parameters"
            log.warning("decision for %r: %s", instruction, fallback)
        call_ms = (time.perf_counter() - call_start) * 1000.0
        self._count_call(call_ms, compile_call=False)
        outcome = DecisionOutcome(
            decision=decision, mode="llm", model_calls=calls + 1, model_ms=model_ms + call_ms,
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

