"""Judge examples: simulator window + instruction (+ hints) -> Decision, balanced per instruction.

The prompt of every example is the one the decision stage itself sends in llm mode: a
:class:`StagePromptRecorder` runs a real :class:`~policyllm.stages.decision.DecisionStage` on a
backend that records what it is asked, so training follows the stage's run-time renderer (and
its RAG hints) whatever that renderer is. The answer is the Decision as the decision grammar
writes it, labelled by the paper's checks.

Data and splits:

- instructions: the wording generator's **train** families only (the paper's eight sentences,
  the dev and the locked test families are never trained on);
- windows: the simulator (:func:`~policyllm.eval.dataset.generate_windows`) on the training
  tracks :data:`TRAIN_TRACKS` with the training seeds; the evaluation windows come from another
  track and seed (:mod:`policyllm.train.evaluate`);
- balance: for each target behaviour the same number of adhering and not-adhering examples
  (the rarer class sets the count), so a constant answer scores 50 %.
"""

from __future__ import annotations

import random
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from ..llm.scripted import ScriptedBackend
from ..llm.types import ChatMessage, as_messages
from ..spec import Profile
from ..state import StateWindow

__all__ = [
    "TRAIN_TRACKS",
    "TRAIN_WINDOW_SEEDS",
    "JudgeItem",
    "StagePromptRecorder",
    "training_windows",
    "balanced_items",
    "judge_items_to_examples",
]

TRAIN_TRACKS: tuple[str, ...] = ("oval", "twisty")  # the evaluation track is hairpin (locked)
TRAIN_WINDOW_SEEDS: tuple[int, ...] = (101, 202, 303, 404)
_RECORDER_ANSWER = '{"adhering":true,"action":"continue","instruction":""}'


@dataclass(frozen=True)
class JudgeItem:
    """One labelled (window, instruction) pair before rendering."""

    window: StateWindow
    window_index: int
    instruction: str
    behaviour: str  # the wording's target behaviour (the balance group)
    family: str
    label: bool  # adhering, by the paper's check for the wording's target


class StagePromptRecorder:
    """A decision stage in llm mode on a recording backend: ``messages`` returns exactly the
    chat messages the stage sends the model for a window and an instruction."""

    def __init__(self, profile: Profile, *, rag: bool, memory_store: Any = None) -> None:
        from ..stages.decision import DecisionStage

        self.backend = ScriptedBackend([_RECORDER_ANSWER], cycle=True,
                                       model_name="prompt-recorder")
        self.stage = DecisionStage(profile, self.backend, mode="llm", rag=rag,
                                   memory_store=memory_store, cache_dir=False)

    def messages(self, window: StateWindow, instruction: str) -> tuple[ChatMessage, ...]:
        self.backend.calls.clear()
        self.stage.decide(window, instruction)
        if len(self.backend.calls) != 1:
            raise RuntimeError(f"the decision stage made {len(self.backend.calls)} model calls "
                               f"for {instruction!r}; expected exactly one in llm mode")
        messages = as_messages(self.backend.calls[0].prompt)
        if messages is None:
            raise RuntimeError("the decision stage sent a raw text prompt, not chat messages")
        return tuple(messages)


def training_windows(per_seed: int, seeds: Sequence[int] = TRAIN_WINDOW_SEEDS,
                     tracks: Sequence[str] = TRAIN_TRACKS,
                     progress: Callable[[int], None] | None = None) -> list[StateWindow]:
    """Usable simulator windows of the training tracks and seeds."""
    from ..eval.dataset import generate_windows

    windows: list[StateWindow] = []
    for seed in seeds:
        for window in generate_windows(per_seed, seed=seed, tracks=tuple(tracks),
                                       progress=progress):
            clean = window.sanitize().window
            if clean is not None:
                windows.append(clean)
    return windows


def balanced_items(windows: Sequence[StateWindow], wordings: Sequence[Any], *,
                   checks: str = "paper", draws: int = 2, per_class: int | None = None,
                   seed: int = 0) -> list[JudgeItem]:
    """Pair each window ``draws`` times with a random wording of every target behaviour, label
    the pairs with the checks, and keep per behaviour as many adhering as not-adhering pairs
    (the rarer class's count, at most ``per_class``)."""
    from ..eval.checks import wording_checks

    rng = random.Random(seed)
    by_behaviour: dict[str, list[tuple[Any, Any]]] = {}
    for wording in wordings:
        found = wording_checks([wording], checks)
        if found:
            by_behaviour.setdefault(str(wording.behaviour), []).append((wording, found[0]))
    out: list[JudgeItem] = []
    for behaviour in sorted(by_behaviour):
        pool = by_behaviour[behaviour]
        classes: dict[bool, list[JudgeItem]] = {True: [], False: []}
        seen: set[tuple[int, str]] = set()
        for index, window in enumerate(windows):
            for _ in range(draws):
                wording, check = pool[rng.randrange(len(pool))]
                if (index, wording.text) in seen:
                    continue
                seen.add((index, wording.text))
                label = bool(check(window))
                classes[label].append(JudgeItem(window, index, wording.text, behaviour,
                                                wording.family, label))
        count = min(len(classes[True]), len(classes[False]))
        if per_class is not None:
            count = min(count, per_class)
        for label in (True, False):
            out.extend(rng.sample(classes[label], count))
    return out


def judge_items_to_examples(profile: Profile, items: Sequence[JudgeItem], *,
                            hints_share: float = 0.5, seed: int = 0,
                            memory_store: Any = None) -> list[Any]:
    """Render the items with the stage's own prompt (``hints_share`` of them with RAG hints)
    and answer them as the decision grammar writes the Decision."""
    from .data import TrainExample, decision_answer

    rng = random.Random(seed)
    plain = StagePromptRecorder(profile, rag=False)
    with_hints: StagePromptRecorder | None = None
    out = []
    for item in items:
        rag = hints_share > 0 and rng.random() < hints_share
        if rag and with_hints is None:
            if memory_store is None:
                from ..rag.store import MemoryStore

                memory_store = MemoryStore.from_settings(profile.memories, profile.parameters)
            with_hints = StagePromptRecorder(profile, rag=True, memory_store=memory_store)
        recorder = with_hints if rag and with_hints is not None else plain
        messages = recorder.messages(item.window, item.instruction)
        out.append(TrainExample(
            task="judge", messages=messages,
            answer=decision_answer(item.label, item.instruction),
            meta={"window": item.window_index, "behaviour": item.behaviour,
                  "family": item.family, "label": item.label, "hints": rag,
                  "situation": item.window.extras.get("situation")},
        ))
    return out
