"""The tuner stage: an instruction becomes a guarded parameter commit.

One call of :meth:`TunerStage.run`:

1. retrieval: the top-k MPC memories nearest to the instruction (cosine similarity of the
   packaged sentence embedder); when the embedder cannot load, the stage logs it once and goes
   on without memories (``retrieval_error`` says so);
2. prompt: the parameter table generated from the parameter space (unit, range, default, the
   value in force, the levels in the levels form), worked examples, the retrieved memories with
   their declarative moves, optionally the state window, and the request last;
3. constrained proposal: the model answers under the JSON schema of the proposal form and the
   answer is parsed with ``json.loads`` + pydantic, nothing else:

   - ``numeric``: a number inside its range per parameter it changes;
   - ``levels`` (the typed form for small models): with retrieved memories, the model picks
     one *advice phrase*, a behaviour phrase of one of the memories scoring within
     ``tuner.choice_margin`` of the best (so the phrase names the memory), and copies a
     number from the instruction (the schema offers exactly the numbers written in it). The
     memory's declarative moves (``track_safety_margin: high``, ``v_max: from_instruction``,
     ``min``/``max``/``default``) are turned into numbers by the parameter space (its
     ``levels`` and ranges). When a single memory is offered and at most one number is
     written, there is nothing to pick and no model call is made. Without memories
     (``top_k = 0`` or retrieval unavailable) the levels form falls back to a level name or a
     number per parameter.

4. guard: the proposal is reviewed against the set in force (and the car's state when a
   :class:`~policyllm.guard.FeasibilityContext` is given) and, with a
   :class:`~policyllm.guard.ParameterStore`, committed atomically.

Nothing here raises for a bad model: timeouts, backend errors and unparsable outputs end in a
:class:`TunerResult` with ``error`` set and nothing committed.
"""

from __future__ import annotations

import json
import logging
import time
from collections.abc import Collection, Mapping, Sequence
from typing import Any

from ..guard import FeasibilityContext, Guard, ParameterStore
from ..llm import (
    Backend,
    BackendTimeout,
    ChatMessage,
    ConstraintNotApplied,
    LLMError,
    OutputParseError,
    generate_typed,
    proposal_constraint,
    proposal_model,
    proposal_values,
)
from ..prompts import render_channels, render_current, render_parameter_table, render_template
from ..prompts.render import Example
from ..rag.memory import FROM_INSTRUCTION, resolve_move
from ..spec import ParameterSpace, TunerSettings
from .memory_intent import rank_memories
from .tuner_choice import MemoryChoice, choice_phrases, instruction_numbers, memory_choice
from .tuner_result import (
    ErrorKind,
    RetrievedMemory,
    TunerForm,
    TunerLatency,
    TunerResult,
    explain_verdict,
)

__all__ = [
    "TunerForm",
    "RetrievedMemory",
    "TunerLatency",
    "TunerResult",
    "TunerStage",
    "default_examples",
    "explain_verdict",
    "TUNER_TEMPLATE",
    "MemoryChoice",
    "memory_choice",
    "choice_phrases",
    "instruction_numbers",
]

log = logging.getLogger(__name__)

TUNER_TEMPLATE = "tuner_stage"
SEARCH_WIDTH = 4  # memories searched per offered one, before the slots rank them
WINDOW_CHANNELS = ("s_speed", "d_pos", "d_left", "d_right")  # shown when a window is given
WINDOW_SAMPLES = 5  # evenly spaced samples of each channel in the prompt


def default_examples(space: ParameterSpace, form: TunerForm) -> list[Example]:
    """Worked examples over ``space`` that teach the answer format. Each names the MPC slots it
    moves and takes the names of the parameters ``space`` binds to them; an example over a slot
    the space leaves unbound is left out."""
    level = form == "levels"
    raw: list[tuple[str, dict[str, Any]]] = [
        ("Brake harder", {"accel_lower": "high" if level else -8.0}),  # [m/s^2]
        ("Do not exceed 3 m/s", {"speed_upper": 3.0}),  # [m/s]
        ("Follow the racing line closely",
         {"lateral_weight": "high" if level else 100.0,
          "heading_weight": "high" if level else 40.0}),
    ]
    out = []
    for request, by_slot in raw:
        if not all(space.has_slot(slot) for slot in by_slot):
            continue
        answer = {space.slot(slot): value for slot, value in by_slot.items()}
        if level and not all(
            isinstance(v, float) or v in (space.parameters[k].levels or {})
            for k, v in answer.items()
        ):
            continue
        out.append(Example(request, json.dumps(answer, separators=(",", ":"))))
    return out


class TunerStage:
    """Instruction + parameters in force (+ state window) -> guarded proposal (see module)."""

    def __init__(
        self,
        space: ParameterSpace,
        backend: Backend,
        *,
        settings: TunerSettings | None = None,
        memories: Any = None,
        guard: Guard | None = None,
        form: TunerForm | None = None,
        top_k: int | None = None,
        examples: Sequence[Example] | None = None,
        include_window: bool = False,
        choice_margin: float | None = None,
        rank_by_slots: bool = True,
    ) -> None:
        """``memories``: a :class:`~policyllm.rag.MemoryStore` (None: no retrieval).
        ``examples``: worked examples (None: :func:`default_examples`; ``[]``: none).
        ``include_window``: show the state window in the prompt when one is given.
        ``rank_by_slots``: rank the retrieved memories by the instruction's parsed slots
        (:mod:`~policyllm.stages.memory_intent`); False: similarity order alone."""
        self.space = space
        self.backend = backend
        self.settings = settings or TunerSettings()
        self.form: TunerForm = form or self.settings.form
        if self.form not in ("numeric", "levels"):
            raise ValueError(f"unknown tuner form {self.form!r}; use numeric or levels")
        self.top_k = self.settings.top_k if top_k is None else top_k
        self.memories = memories
        self.guard = guard or Guard(space)
        if self.guard.space != space:
            raise ValueError("the guard reviews another parameter space than the tuner's")
        self.examples = list(default_examples(space, self.form) if examples is None else examples)
        self.include_window = include_window
        self.rank_by_slots = rank_by_slots
        self.choice_margin = self.settings.choice_margin if choice_margin is None \
            else choice_margin
        self._model = proposal_model(space, self.form)
        self._constraint = proposal_constraint(space, self.form)
        self._retrieval_disabled: str | None = None

    @property
    def model_name(self) -> str:
        return str(getattr(self.backend, "model_name", "unknown"))

    # ---------------------------------------------------------------- retrieval
    def retrieve(self, instruction: str, exclude: Collection[str] = ()
                 ) -> tuple[list[RetrievedMemory], str | None]:
        """Top-k MPC memories for the instruction (none of ``exclude``; ranked by the slots,
        :func:`~policyllm.stages.memory_intent.rank_memories`), or ([], reason) when
        retrieval is off or failed (a failure is logged once and switches retrieval off for
        this stage)."""
        if self.top_k <= 0 or self.memories is None:
            return [], None
        if self._retrieval_disabled is not None:
            return [], self._retrieval_disabled
        try:  # a wider search: the slot ranking may drop memories the instruction rules out
            hits = self.memories.search(instruction, kind="mpc", k=self.top_k * SEARCH_WIDTH)
        except Exception as exc:  # noqa: BLE001 - any embedder failure: go on without memories
            self._retrieval_disabled = f"retrieval unavailable ({type(exc).__name__}: {exc})"
            log.warning("tuner: %s; proposing without memories", self._retrieval_disabled)
            return [], self._retrieval_disabled
        found = [
            RetrievedMemory(
                id=hit.item.id, score=float(hit.score), text=hit.item.render(),
                behaviour=hit.item.behaviour, moves=dict(hit.item.moves),
                defaults=dict(hit.item.defaults),
            )
            for hit in hits if hit.item.id not in exclude
        ]
        if not self.rank_by_slots:
            return found[: self.top_k], None
        ranked, excluded = rank_memories(instruction, found)
        if excluded:
            log.info("tuner: memories set aside by the instruction's slots: %s", excluded)
        return ranked[: self.top_k], None

    # ---------------------------------------------------------------- prompt
    def build_prompt(
        self,
        instruction: str,
        current: Mapping[str, float],
        retrieved: Sequence[RetrievedMemory] = (),
        window: Any = None,
    ) -> list[ChatMessage]:
        """The chat messages of one proposal (see ``prompts/templates/tuner_stage.j2``)."""
        channels: list[str] = []
        if self.include_window and window is not None:
            channels = render_channels(_window_channels(window), max_samples=WINDOW_SAMPLES)
        choosing = self.form == "levels" and bool(retrieved)
        return render_template(
            TUNER_TEMPLATE,
            instruction=" ".join(instruction.split()),
            form="choice" if choosing else self.form,
            parameters=render_parameter_table(
                self.space, form="numeric" if self.form == "numeric" else "levels",
                descriptions=False),
            current=render_current(self.space, current),
            memories=[m.text for m in retrieved],
            phrases=list(choice_phrases(self.offered(retrieved))) if choosing else [],
            channels=channels,
            examples=[] if choosing else self.examples,
        )

    # ---------------------------------------------------------------- the typed choice
    def offered(self, retrieved: Sequence[RetrievedMemory]) -> list[RetrievedMemory]:
        """The memories the levels form offers: those within ``choice_margin`` of the best
        retrieval score (the retrieval order is kept; a clear winner is offered alone)."""
        if not retrieved:
            return []
        best = max(m.score for m in retrieved)
        return [m for m in retrieved if best - m.score <= self.choice_margin]

    def _choice(self, instruction: str, retrieved: Sequence[RetrievedMemory]) -> MemoryChoice | None:
        """The memory-choice schema of the levels form (None: no memories to choose from)."""
        if self.form != "levels" or not retrieved:
            return None
        return memory_choice(self.offered(retrieved), instruction_numbers(instruction))

    def _resolve_choice(self, result: TunerResult, choice: MemoryChoice) -> dict[str, float]:
        """Numbers of the picked memories' moves (the first memory wins a shared parameter)."""
        assert result.parsed is not None
        phrase = str(result.parsed.get("advice", ""))
        if phrase not in choice.owners:
            raise ValueError(f"{phrase!r} is not one of the offered advice phrases")
        picked = [choice.owners[phrase]]
        number = result.parsed.get("number")
        if number is not None and float(number) not in choice.numbers:
            raise ValueError(f"number {number!r} is not written in the instruction")
        result.chosen = picked
        by_id = {m.id: m for m in result.retrieved}
        values: dict[str, float] = {}
        for memory_id in picked:
            memory = by_id[memory_id]
            for name, move in memory.moves.items():
                if name not in self.space.parameters:
                    result.notes.append(f"{memory_id}: {name} is not a parameter here; skipped")
                    continue
                if name in values:
                    result.notes.append(f"{memory_id}: {name} already set by an earlier pick")
                    continue
                value = resolve_move(name, move, self.space,
                                     None if number is None else float(number))
                default = memory.defaults.get(name)
                if move == FROM_INSTRUCTION and default is not None:
                    if value is None:
                        value = float(default)
                        result.notes.append(f"{memory_id}: no number given; {name} takes the "
                                            f"memory's default {value:g}")
                    elif default < 0:
                        value = -abs(value)  # the memory drives backwards: 1 m/s means -1
                if value is None:
                    result.notes.append(
                        f"{memory_id}: {name} takes its number from the instruction, "
                        "which gives none; skipped")
                    continue
                values[name] = value
                result.notes.append(f"{memory_id}: {name} = {move} -> {value:g}")
        if not values:
            raise ValueError("the picked memories move no parameter")
        return values

    # ---------------------------------------------------------------- proposing
    def propose(
        self,
        instruction: str,
        current: Mapping[str, float] | None = None,
        window: Any = None,
        exclude: Collection[str] = (),
        query: str | None = None,
    ) -> TunerResult:
        """Retrieve, prompt and parse one proposal (no guard yet; ``verdict`` stays None).
        ``exclude``: memory ids left out of the retrieved ones (the post-commit intent check's
        memories that did not produce the behaviour); with none left the model is asked.
        ``query``: what retrieval looks up instead of the instruction (the intent check's
        compiled behaviour); the prompt keeps the instruction and its numbers."""
        start = time.perf_counter()
        now = dict(current if current is not None else self.space.defaults())
        result = TunerResult(instruction=instruction, form=self.form, top_k=self.top_k,
                             current=now, model=self.model_name)
        t = time.perf_counter()
        result.retrieved, result.retrieval_error = self.retrieve(query or instruction, exclude)
        if query:
            result.notes.append(f"retrieval looked up {query!r}")
        if exclude:
            result.notes.append("left out (did not produce the behaviour): "
                                + ", ".join(sorted(exclude)))
        result.latency.retrieval_ms = _ms(t)
        t = time.perf_counter()
        result.prompt = self.build_prompt(instruction, now, result.retrieved, window)
        result.latency.prompt_ms = _ms(t)
        choice = self._choice(instruction, result.retrieved)
        if choice is not None:
            result.offered = list(choice.ids)
        model, constraint = (choice.model, choice.constraint) if choice is not None else (
            self._model, self._constraint)
        t = time.perf_counter()
        determined = choice.determined() if choice is not None else None
        if determined is not None:  # one memory offered, at most one number: nothing to pick
            result.parsed = determined
            result.model_called = False
            result.notes.append("determined by retrieval: one memory offered"
                                + (", the instruction's only number" if "number" in determined
                                   else ""))
            try:
                result.proposal = self._resolve_choice(result, choice)
            except (KeyError, ValueError) as exc:
                _fail(result, "proposal", exc)
            result.latency.parse_ms = _ms(t)
            result.latency.total_ms = _ms(start)
            return result
        try:
            typed = generate_typed(
                self.backend, result.prompt, model, constraint,
                max_tokens=self.settings.max_tokens, timeout_s=self.settings.timeout_s,
            )
        except BackendTimeout as exc:
            _fail(result, "timeout", exc)
        except ConstraintNotApplied as exc:
            result.raw_output = exc.text
            _fail(result, "constraint", exc)
        except OutputParseError as exc:
            result.raw_output = exc.text
            result.finish_reason = exc.finish_reason or None
            _fail(result, "parse", exc)
        except LLMError as exc:
            _fail(result, "backend", exc)
        except Exception as exc:  # noqa: BLE001 - a backend bug must not reach the car
            log.exception("tuner: the backend raised")
            _fail(result, "backend", exc)
        else:
            result.latency.llm_ms = _ms(t)
            t = time.perf_counter()
            generation = typed.result
            result.raw_output = generation.text
            result.finish_reason = generation.finish_reason
            result.prompt_tokens = generation.prompt_tokens
            result.output_tokens = generation.output_tokens
            result.parsed = typed.value.model_dump(exclude_none=True)
            try:
                if choice is not None:
                    result.proposal = self._resolve_choice(result, choice)
                else:
                    result.proposal = proposal_values(typed.value, self.space)
            except (KeyError, ValueError) as exc:
                _fail(result, "proposal", exc)
            result.latency.parse_ms = _ms(t)
        if result.error is not None and not result.latency.llm_ms:
            result.latency.llm_ms = _ms(t)
        result.latency.total_ms = _ms(start)
        return result

    def review(
        self,
        result: TunerResult,
        target: ParameterStore | Mapping[str, float],
        context: FeasibilityContext | None = None,
        commit: bool = True,
    ) -> TunerResult:
        """Put a proposal through the guard; with a store (and ``commit``) commit it."""
        if result.proposal is None:
            return result
        t = time.perf_counter()
        if isinstance(target, ParameterStore):
            if target.guard is not self.guard:
                raise ValueError("the store's guard is not the tuner's guard")
            result.verdict = target.review(result.proposal, context)
            if commit and result.verdict.accepted and result.verdict.changed():
                result.committed = target.commit(result.verdict)
        else:
            result.verdict = self.guard.review(result.proposal, dict(target), context)
        result.latency.guard_ms = _ms(t)
        result.latency.total_ms += result.latency.guard_ms
        for line in result.explanation():
            log.info("tuner guard: %s", line)
        return result

    def run(
        self,
        instruction: str,
        target: ParameterStore | Mapping[str, float] | None = None,
        context: FeasibilityContext | None = None,
        window: Any = None,
        commit: bool = True,
    ) -> TunerResult:
        """Propose from the set in force and review it (and commit it into a store)."""
        if target is None:
            target = self.space.defaults()
        current = target.values if isinstance(target, ParameterStore) else target
        result = self.propose(instruction, current, window)
        return self.review(result, target, context, commit)


def _window_channels(window: Any) -> dict[str, Sequence[float]]:
    """Channels of a StateWindow or of a mapping channel -> samples, for the prompt."""
    channels = getattr(window, "channels", window)
    if not isinstance(channels, Mapping):
        raise TypeError(f"a state window or a mapping of channels is needed, got {window!r}")
    return {name: channels[name] for name in WINDOW_CHANNELS if name in channels}


def _fail(result: TunerResult, kind: ErrorKind, exc: BaseException) -> None:
    result.error_kind = kind
    result.error = f"{type(exc).__name__}: {exc}"
    log.warning("tuner (%s): %s", kind, result.error)


def _ms(since: float) -> float:
    return (time.perf_counter() - since) * 1e3
