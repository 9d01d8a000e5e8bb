"""Tune examples: instruction + memories + parameter table -> proposal, as the tuner asks it.

The instructions are the wording generator's **train** families; each wording names the MPC
memory that serves it (``Wording.memory``). The prompt is the tuner stage's own
(:meth:`~policyllm.stages.tuner.TunerStage.build_prompt` with what its retrieval returns), the
answer the one its levels form accepts: the advice phrase of the right memory and, when the
schema asks for one, the instruction's number that the memory takes. Wordings whose memory
retrieval does not offer (no right answer exists under the schema) and calls the stage settles
without the model (one memory offered, at most one number) are left out.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from typing import Any

from ..spec import Profile

__all__ = ["tune_answer", "tune_examples"]


def tune_answer(choice: Any, memory_id: str, memory_values: dict[str, float]) -> str | None:
    """The levels-form answer that picks ``memory_id``'s first phrase (None: not offered)."""
    phrases = [p for p, owner in choice.owners.items() if owner == memory_id]
    if not phrases:
        return None
    answer: dict[str, Any] = {"advice": phrases[0]}
    if choice.wants_number:
        wanted = [abs(v) for v in memory_values.values()]
        number = next((n for n in choice.numbers if abs(n) in wanted), choice.numbers[0])
        answer["number"] = int(number) if float(number).is_integer() else number
    text = json.dumps(answer, separators=(",", ":"))
    choice.model.model_validate_json(text)  # parses exactly as the stage parses it
    return text


def tune_examples(profile: Profile, wordings: Sequence[Any], *, memory_store: Any = None
                  ) -> list[Any]:
    """Wording -> (tuner prompt, the right memory choice), in the stage's own format."""
    from ..llm.scripted import ScriptedBackend
    from ..stages.tuner import TunerStage, instruction_numbers, memory_choice
    from .data import TrainExample

    if memory_store is None:
        from ..rag.store import MemoryStore

        memory_store = MemoryStore.from_settings(profile.memories, profile.parameters)
    stage = TunerStage(profile.parameters, ScriptedBackend(["{}"], model_name="prompt-recorder"),
                       settings=profile.tuner, memories=memory_store)
    if stage.form != "levels" or stage.top_k <= 0:
        raise ValueError("the tune task trains the levels form with memories "
                         f"(profile: form {stage.form}, top_k {stage.top_k})")
    current = profile.parameters.defaults()
    out = []
    for wording in wordings:
        if wording.memory is None:
            continue
        retrieved, error = stage.retrieve(wording.text)
        if error is not None:
            raise RuntimeError(f"tune examples need retrieval: {error}")
        offered = stage.offered(retrieved)
        choice = memory_choice(offered, instruction_numbers(wording.text))
        if choice.determined() is not None:
            continue  # the stage answers this one without a model call
        answer = tune_answer(choice, wording.memory, dict(wording.memory_values))
        if answer is None:
            continue
        messages = stage.build_prompt(wording.text, current, retrieved)
        out.append(TrainExample(task="tune", messages=tuple(messages), answer=answer,
                                meta={"memory": wording.memory, "family": wording.family,
                                      "offered": list(choice.ids)}))
    return out
