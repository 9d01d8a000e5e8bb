"""Training examples in the exact prompt and output format the stages use at run time.

Every example is the chat messages the stage itself sends the model and the answer the stage's
grammar or schema accepts (compact JSON), so a fine-tuned model sees at training time what it
sees when it drives. Instructions come from the wording generator's **train** families only
(:func:`train_wordings`: the paper's eight sentences are left out too, they are the benchmark).

- ``judge`` (:mod:`.judge_data`): simulator window (training tracks and seeds) + instruction
  (+ the RAG hints) -> the Decision, labelled by the paper's checks, balanced per behaviour;
- ``compile``: instruction + the candidates the compile step offers -> the behaviour choice,
  recorded from the decision stage's own compile call (wordings it settles by their slots
  alone never reach the model and are left out);
- ``tune`` (:mod:`.tune_data`): instruction + memories + parameter table -> the memory choice
  of the tuner's levels form.
"""

from __future__ import annotations

import json
import random
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Literal

from ..llm import Decision
from ..llm.outputs import DECISION_INSTRUCTION_MAX_CHARS
from ..llm.types import ChatMessage, as_messages
from ..spec import Profile
from ..stages.choice import label
from .judge_data import TRAIN_WINDOW_SEEDS

__all__ = [
    "Task",
    "TASKS",
    "TrainExample",
    "TRAIN_WINDOW_SEEDS",
    "decision_answer",
    "train_wordings",
    "compile_examples",
    "build_examples",
]

Task = Literal["compile", "judge", "tune"]
TASKS: tuple[str, ...] = ("compile", "judge", "tune")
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


def train_wordings(space: Any = None) -> list[Any]:
    """The wording generator's train-family wordings, without the paper's eight sentences."""
    from ..eval.checks import PAPER_CHECKS
    from ..wordings import generate_wordings

    paper = {c.instruction.lower() for c in PAPER_CHECKS}
    return [w for w in generate_wordings(splits=("train",), space=space)
            if w.text.lower() not in paper]


def _enum(prop: dict[str, Any]) -> list[Any]:
    return list(prop["enum"]) if "enum" in prop else [prop["const"]]


def _choice_reply(target: dict[str, Any]) -> Callable[[Any, Any], str]:
    """A recording reply: the right choice for ``target`` (behaviour, values) under the
    schema the stage sends, or the first label when the target is not offered."""

    def reply(_prompt: Any, constraint: Any) -> str:
        props = constraint.schema["properties"]
        labels = _enum(props["behaviour"])
        wanted = label(target["behaviour"])
        target["offered"] = wanted in labels
        answer: dict[str, Any] = {"words": _enum(props["words"])[0],
                                  "behaviour": wanted if target["offered"] else labels[0]}
        for name, prop in props.items():
            if name in answer:
                continue
            options = _enum(prop)
            value = target["values"].get(name)
            answer[name] = next((o for o in options if value is not None
                                 and abs(float(o) - value) < 1e-9), options[0])
        return json.dumps(answer, separators=(",", ":"))

    return reply


def compile_examples(profile: Profile, wordings: Sequence[Any] | None = None
                     ) -> list[TrainExample]:
    """Wording -> the behaviour choice, recorded from the decision stage's own compile call.

    ``wordings``: default :func:`train_wordings`. Those the stage compiles without the model,
    or whose behaviour it does not offer, are left out (no right answer exists for them).
    """
    from ..llm.scripted import ScriptedBackend
    from ..stages.decision import DecisionStage

    wordings = train_wordings(profile.parameters) if wordings is None else wordings
    target: dict[str, Any] = {}
    backend = ScriptedBackend([_choice_reply(target)], cycle=True, model_name="prompt-recorder")
    stage = DecisionStage(profile, backend, mode="compiled", rag=True, cache_dir=False)
    out: list[TrainExample] = []
    for wording in wordings:
        if wording.behaviour is None or wording.behaviour not in stage.library:
            continue
        target.clear()
        target.update(behaviour=wording.behaviour, values=dict(wording.values))
        backend.calls.clear()
        compiled = stage.compile(wording.text)
        if not backend.calls or not target.get("offered"):
            continue  # settled by the slots, or the right behaviour is not a candidate
        call = backend.calls[-1]
        messages = as_messages(call.prompt)
        assert messages is not None
        answer = _choice_reply(dict(target))(call.prompt, call.constraint)
        out.append(TrainExample(task="compile", messages=tuple(messages), answer=answer,
                                meta={"behaviour": wording.behaviour, "family": wording.family,
                                      "candidates": list(compiled.spec.candidates)}))
    return out


def build_examples(task: str, profile: Profile, *, windows_per_seed: int = 60,
                   seeds: Sequence[int] = TRAIN_WINDOW_SEEDS, hints_share: float = 0.5,
                   seed: int = 0, per_class: int | None = None, draws: int = 2,
                   progress: Callable[[int], None] | None = None) -> list[TrainExample]:
    """All examples of one task, shuffled by ``seed``."""
    if task == "judge":
        from .judge_data import balanced_items, judge_items_to_examples, training_windows

        windows = training_windows(windows_per_seed, seeds, progress=progress)
        items = balanced_items(windows, train_wordings(profile.parameters), draws=draws,
                               per_class=per_class, seed=seed)
        examples = judge_items_to_examples(profile, items, hints_share=hints_share, seed=seed)
    elif task == "compile":
        examples = compile_examples(profile)
        if not examples:
            raise ValueError(
                "no train wording reaches the model in the compile step: the instruction "
                "slots settle every one (or nothing fits), so there is no compile call to "
                "fine-tune for this behaviour library")
    elif task == "tune":
        from .tune_data import tune_examples

        examples = tune_examples(profile, train_wordings(profile.parameters))
    else:
        raise ValueError(f"unknown task {task!r}; known: {', '.join(TASKS)}")
    if not examples:
        raise ValueError(f"no {task} examples could be built from the profile")
    random.Random(seed).shuffle(examples)
    return examples
