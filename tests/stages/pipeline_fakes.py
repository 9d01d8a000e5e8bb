"""Test helpers for the tuner and the pipeline: scripted replies that answer whatever schema
the stage asks with, picking by name (no model needed)."""

from __future__ import annotations

import json

from policyllm.llm.types import JsonSchemaConstraint


def schema_of(constraint) -> dict:
    assert isinstance(constraint, JsonSchemaConstraint), constraint
    return constraint.schema


def pick(behaviour: str | None = None, memory: str | None = None, number_index: int = 0,
         proposal: dict | None = None):
    """A scripted reply: the decision's behaviour choice picks ``behaviour`` (else the first),
    the tuner's memory choice picks an advice phrase of the built-in memory ``memory`` (else
    the first phrase) and the ``number_index``-th number, a parameter proposal answers
    ``proposal``."""

    def reply(prompt, constraint) -> str:
        if constraint is None or not isinstance(constraint, JsonSchemaConstraint):
            raise AssertionError(f"unexpected constraint {constraint!r}")
        props = schema_of(constraint)["properties"]
        if "behaviour" in props:
            names = values_of(props["behaviour"])
            answer = {k: v["const"] if "const" in v else v["enum"][0] for k, v in props.items()}
            for label in (behaviour, (behaviour or "").replace("_", " ")):
                if label in names:
                    answer["behaviour"] = label
            return json.dumps(answer)
        if "advice" in props:
            from policyllm.rag import load_memories

            phrases = values_of(props["advice"])
            wanted = [" ".join(m.behaviours) for m in load_memories() if m.id == memory]
            chosen = next((p for p in phrases if wanted and p in wanted[0]), phrases[0])
            answer = {"advice": chosen}
            if "number" in props:
                answer["number"] = values_of(props["number"])[number_index]
            return json.dumps(answer)
        return json.dumps(proposal if proposal is not None else {"v_max": 2.0})

    return reply


def values_of(prop: dict) -> list:
    """The values a property schema allows: its enum, or its const (a one-value Literal)."""
    return list(prop["enum"]) if "enum" in prop else [prop["const"]]
