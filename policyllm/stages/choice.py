"""The model's choice among candidate behaviours: its prompt and its per-call JSON schema.

The answer first copies the instruction's words (a constant), then names one candidate label
(an enum), then, for each number a candidate needs, one of the instruction's slot numbers (an
enum), so the model can neither invent a behaviour nor a number.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, create_model

from ..behaviours import BehaviourSpec
from ..prompts import render_template
from ..prompts.render import Example
from .wording_text import content_words, json_number, numbers_in

__all__ = ["choice_schema", "choice_prompt", "examples_for", "label", "answer_words"]

WORDS_MAX_CHARS = 40  # the answer first repeats the instruction (bounded)
EXAMPLES_PER_CANDIDATE = 2


def _words(instruction: str) -> str:
    """The instruction as the answer's ``words`` field: lower case, JSON-safe, bounded."""
    kept = "".join(c for c in instruction.lower() if c.isprintable() and c not in '"\\')
    return " ".join(kept.split())[:WORDS_MAX_CHARS].strip() or "-"


def _label(name: str) -> str:
    """The behaviour name as the model sees it: words, not an identifier."""
    return name.replace("_", " ")


def label(name: str) -> str:
    """The behaviour name as the model sees it."""
    return _label(name)


def answer_words(instruction: str) -> str:
    """The instruction as the answer's ``words`` field."""
    return _words(instruction)


def examples_for(spec: BehaviourSpec, instruction: str, count: int) -> list[str]:
    """The behaviour's examples nearest to the instruction by shared content words."""
    query = content_words(instruction)
    examples = spec.examples
    ordered = sorted(examples, key=lambda e: -len(query & content_words(e)))
    return ordered[:count]


def choice_schema(library: Mapping[str, BehaviourSpec], instruction: str,
                  names: Sequence[str], numbers: Sequence[float]
                  ) -> tuple[dict[str, Any], type[BaseModel]]:
    """The answer's schema: the instruction's words (fixed: the model writes them out, so
    the choice comes right after them, as in the examples), then an enum of the candidate
    labels, then for each number the behaviours need an enum of the instruction's numbers.
    """
    params: list[str] = []
    for name in names:
        for p in library[name].parameters:
            if p not in params:
                params.append(p)
    number_enum = tuple(json_number(v) for v in numbers)
    labels = tuple(_label(n) for n in names)
    words = _words(instruction)
    fields: dict[str, Any] = {
        "words": (Literal[words], ...),  # type: ignore[valid-type]
        "behaviour": (Literal[labels], ...),  # type: ignore[valid-type]
    }
    for p in params:
        fields[p] = (Literal[number_enum], ...)  # type: ignore[valid-type]
    model = create_model("BehaviourChoice", __config__=ConfigDict(extra="forbid"), **fields)
    schema = model.model_json_schema()  # the schema is the model's: one source
    return schema, model


def choice_prompt(library: Mapping[str, BehaviourSpec], rag: bool, instruction: str,
                  names: Sequence[str], numbers: Sequence[float]) -> list[Any]:
    """Behaviours (best match first), worked examples (best match last, nearest the
    question), the instruction. Each answer first copies the instruction's key words."""
    behaviours = [
        {"name": _label(n), "description": library[n].description,
         "parameters": list(library[n].parameters)}
        for n in names
    ]
    examples: list[Example] = []
    if rag:
        for n in reversed(names):
            spec = library[n]
            # the best match shows its examples nearest the instruction; the others their
            # first ones (a look-alike example of a wrong candidate misleads a small model)
            chosen = (examples_for(library[n], instruction, EXAMPLES_PER_CANDIDATE)
                      if n == names[0] else spec.examples[:EXAMPLES_PER_CANDIDATE])
            for text in chosen:
                answer: dict[str, Any] = {"words": _words(text), "behaviour": _label(n)}
                example_numbers = numbers_in(text)
                for p, v in zip(spec.parameters, example_numbers, strict=False):
                    answer[p] = json_number(v)
                if len(answer) == 2 + len(spec.parameters):
                    examples.append(Example(text, json.dumps(answer, separators=(",", ":"))))
    return render_template("behaviour_choice", instruction=instruction.strip(),
                           behaviours=behaviours, examples=examples, numbers=list(numbers))
