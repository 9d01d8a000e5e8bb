"""Training examples in the exact prompt and output format the stages use at run time.

Every example is a list of chat messages rendered by the stage's own prompt renderer and the
answer the stage's grammar accepts (compact JSON), so a fine-tuned model sees at training time
what it sees when it drives.

- ``judge``: a simulator window (:mod:`policyllm.eval.dataset`) + an instruction (+ the hints
  retrieval gives it) -> the Decision, labelled by the paper's checks (:mod:`policyllm.eval.checks`).
- ``compile``: an instruction + the candidate behaviours -> the choice and its numbers.
  The instructions are the behaviour library's own examples (the seam: a wording generator with
  a family split plugs in as ``instructions=``), the candidates are what retrieval offers.

The windows come from their own seeds (:data:`TRAIN_WINDOW_SEEDS`), never the evaluation
dataset's (``policyllm dataset decision`` uses seed 0 by default).
"""

from __future__ import annotations

import json
import random
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Literal

from ..llm import Decision
from ..llm.outputs import DECISION_INSTRUCTION_MAX_CHARS
from ..llm.types import ChatMessage
from ..prompts import render_decision_prompt
from ..spec import Profile
from ..stages.choice import answer_words, choice_prompt, choice_schema, label
from ..state import StateWindow

__all__ = [
    "Task",
    "TASKS",
    "TrainExample",
    "TRAIN_WINDOW_SEEDS",
    "decision_answer",
    "judge_examples",
    "compile_examples",
    "build_examples",
]

Task = Literal["compile", "judge", "tune"]
TASKS: tuple[str, ...] = ("compile", "judge", "tune")
TRAIN_WINDOW_SEEDS = (101, 202, 303, 404)  # evaluation datasets use seed 0 (the default)
MIN_CHANGE_CHARS = 4  # the decision grammar's shortest change instruction


@dataclass(frozen=True)
class TrainExample:
    """One supervised example: chat messages and the answer text the grammar accepts."""

    task: str
    messages: tuple[ChatMessage, ...]
    answer: str
    meta: dict[str, Any]


def _tuner_instruction(instruction: str) -> str:
    """What the tuner should do when the car does not follow ``instruction``: the request
    itself, in the characters and length the decision grammar allows."""
    kept = "".join(c for c in instruction if c.isprintable() and c not in '"\\').strip()
    kept = " ".join(kept.split())[:DECISION_INSTRUCTION_MAX_CHARS]
    return kept if len(kept) >= MIN_CHANGE_CHARS else (kept + " now")[:MIN_CHANGE_CHARS]


def decision_answer(adhering: bool, instruction: str) -> str:
    """The Decision as the decision grammar writes it (compact JSON, action agreeing)."""
    decision = Decision(adhering=adhering, action="continue" if adhering else "change",
                        instruction="" if adhering else _tuner_instruction(instruction))
    text = json.dumps(decision.model_dump(exclude_none=True), separators=(",", ":"))
    Decision.model_validate_json(text)  # the answer parses exactly as the stage parses it
    return text


def judge_examples(
    profile: Profile,
    windows: Sequence[StateWindow],
    *,
    checks: Sequence[Any] | None = None,
    hints_share: float = 0.75,
    hints_for: Callable[[str], list[Any]] | None = None,
    seed: int = 0,
) -> list[TrainExample]:
    """Window x instruction -> Decision, labelled by the checks.

    ``hints_share`` of the examples carry the hints retrieval gives the instruction (the
    stage's RAG mode), the others none; ``hints_for(instruction)`` returns them (default: the
    profile's memory store, top_k hints).
    """
    from ..eval.checks import PAPER_CHECKS
    from ..stages.decision import prompt_channels, prompt_flags

    checks = PAPER_CHECKS if checks is None else checks
    if hints_for is None and hints_share > 0:
        hints_for = _memory_hints(profile)
    cached: dict[str, list[Any]] = {}
    rng = random.Random(seed)
    out: list[TrainExample] = []
    for index, window in enumerate(windows):
        clean = window.sanitize().window
        if clean is None:
            continue
        for check in checks:
            with_hints = hints_for is not None and rng.random() < hints_share
            hints: list[Any] = []
            if with_hints:
                if check.instruction not in cached:
                    cached[check.instruction] = hints_for(check.instruction)
                hints = cached[check.instruction]
            label = bool(check(clean))
            messages = render_decision_prompt(check.instruction, prompt_channels(clean),
                                              flags=prompt_flags(clean), hints=hints)
            out.append(TrainExample(
                task="judge", messages=tuple(messages),
                answer=decision_answer(label, check.instruction),
                meta={"window": index, "check": check.key, "label": label,
                      "hints": bool(hints), "situation": clean.extras.get("situation")},
            ))
    return out


def _memory_hints(profile: Profile) -> Callable[[str], list[Any]]:
    from ..rag.store import MemoryStore

    store = MemoryStore.from_settings(profile.memories, profile.parameters)
    k = profile.decision.top_k
    return lambda instruction: store.search(instruction, kind="hints", k=k)


def compile_examples(profile: Profile, instructions: Sequence[tuple[str, str]] | None = None
                     ) -> list[TrainExample]:
    """Instruction + candidates -> choice (+ numbers), in the stage's own prompt and schema.

    ``instructions``: (text, behaviour) pairs; default: every example sentence of the profile's
    behaviour library with the behaviour it belongs to (the wording generator's train families
    plug in here). Pairs whose behaviour retrieval does not offer, or whose numbers the
    instruction does not hold, are left out (the model cannot answer them under the schema).
    """
    from ..stages.decision import DecisionStage
    from ..stages.wording_text import numbers_in

    stage = DecisionStage(profile, backend=None, mode="compiled", rag=True, cache_dir=False)
    if instructions is None:
        instructions = [(text, name) for name, spec in profile.behaviours.items()
                        for text in spec.examples]
    out: list[TrainExample] = []
    for text, behaviour in instructions:
        names, _scores, _best = stage.candidates(text)
        numbers = numbers_in(text)
        if behaviour not in names or len(names) < 2:
            continue  # not offered, or a clear match the stage answers without the model
        spec = profile.behaviours[behaviour]
        values = numbers[: len(spec.parameters)]
        if len(values) < len(spec.parameters):
            continue
        schema, model = choice_schema(stage.library, text, names, numbers)
        answer: dict[str, Any] = {"words": answer_words(text), "behaviour": label(behaviour)}
        for name in schema["properties"]:
            if name in ("words", "behaviour"):
                continue
            # parameters of other candidates get the first number (the schema asks for all)
            index = spec.parameters.index(name) if name in spec.parameters else 0
            value = numbers[index]
            answer[name] = int(value) if float(value).is_integer() else value
        answer_text = json.dumps(answer, separators=(",", ":"))
        model.model_validate_json(answer_text)
        messages = choice_prompt(stage.library, stage.rag, text, names, numbers)
        out.append(TrainExample(task="compile", messages=tuple(messages), answer=answer_text,
                                meta={"behaviour": behaviour, "candidates": names}))
    return out


def build_examples(task: str, profile: Profile, *, windows_per_seed: int = 60,
                   seeds: Sequence[int] = TRAIN_WINDOW_SEEDS, hints_share: float = 0.75,
                   seed: int = 0, progress: Callable[[int], None] | None = None
                   ) -> list[TrainExample]:
    """All examples of one task, shuffled by ``seed``."""
    if task == "judge":
        from ..eval.dataset import generate_windows

        windows: list[StateWindow] = []
        for window_seed in seeds:
            windows.extend(generate_windows(windows_per_seed, seed=window_seed,
                                            progress=progress))
        examples = judge_examples(profile, windows, hints_share=hints_share, seed=seed)
    elif task == "compile":
        examples = compile_examples(profile)
    elif task == "tune":
        raise NotImplementedError(
            "tune examples need labelled proposals (instruction -> parameter change); the "
            "wording generator's families are the planned source, not built yet")
    else:
        raise ValueError(f"unknown task {task!r}; known: {', '.join(TASKS)}")
    if not examples:
        raise ValueError(f"no {task} examples could be built from the profile")
    random.Random(seed).shuffle(examples)
    return examples
