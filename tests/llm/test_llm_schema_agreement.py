"""Every JSON schema a model is held to rejects nothing that its pydantic model accepts.

The schemas are ``model_json_schema()`` of the typed models; here hypothesis writes JSON that
is close to valid (the schema's keys and enum values, numbers around the bounds, strings around
the length limits, nulls, unknown keys, too many keys), ``jsonschema`` judges it, and whenever
the schema says no, parsing with the model (``parse_output``: ``json.loads`` + strict
``model_validate``) must say no too.
"""

from __future__ import annotations

import json
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from policyllm.llm import (
    Decision,
    OutputParseError,
    decision_json_schema,
    parse_output,
    proposal_json_schema,
    proposal_model,
)
from policyllm.spec import default_profile
from policyllm.stages.tuner import RetrievedMemory, memory_choice

jsonschema = pytest.importorskip("jsonschema", reason="jsonschema is in the [dev] extra")

SPACE = default_profile().parameters


def _memory_choice() -> tuple[type, dict[str, Any]]:
    retrieved = [RetrievedMemory("reverse", 0.9, "t", "drive backwards; back up",
                                 {"v_max": "from_instruction"}),
                 RetrievedMemory("stop", 0.5, "t", "stop the car", {"v_max": 0.25})]
    choice = memory_choice(retrieved, [-1.0, 2.5])
    return choice.model, dict(choice.constraint.schema)


HELD: dict[str, tuple[type, dict[str, Any]]] = {
    "decision": (Decision, decision_json_schema()),
    "numeric": (proposal_model(SPACE, "numeric"), proposal_json_schema(SPACE, "numeric")),
    "levels": (proposal_model(SPACE, "levels"), proposal_json_schema(SPACE, "levels")),
    "levels_2_keys": (proposal_model(SPACE, "levels", max_keys=2),
                      proposal_json_schema(SPACE, "levels", max_keys=2)),
    "memory_choice": _memory_choice(),
}


def _leaves(schema: dict[str, Any]) -> list[Any]:
    """Values near the edges of a property schema (and of its anyOf branches)."""
    out: list[Any] = [None, True, False, "", "x", 0, 1, -1, [], {}]
    for branch in [schema, *schema.get("anyOf", [])]:
        out += list(branch.get("enum", []))
        if "const" in branch:
            out += [branch["const"], branch["const"] + "!"]
        for key in ("minimum", "maximum"):
            if key in branch:
                bound = branch[key]
                out += [bound, bound - 1e-9, bound + 1e-9, bound - 1, bound + 1, int(bound)]
        if "maxLength" in branch:
            n = branch["maxLength"]
            out += ["a" * n, "a" * (n + 1), "a" * max(n - 1, 0)]
    return out


@st.composite
def near_valid(draw: Any, schema: dict[str, Any]) -> Any:
    props: dict[str, Any] = schema.get("properties", {})
    if draw(st.integers(0, 19)) == 0:  # now and then not an object at all
        return draw(st.one_of(st.none(), st.integers(), st.text(max_size=5), st.lists(
            st.integers(), max_size=2)))
    names = draw(st.lists(st.sampled_from(sorted(props)), unique=True,
                          max_size=min(len(props), 6)))
    obj: dict[str, Any] = {}
    for name in names:
        obj[name] = draw(st.sampled_from(_leaves(props[name])))
    if draw(st.integers(0, 9)) == 0:
        obj[draw(st.sampled_from(["speed", "V_MAX", "extra"]))] = 1.0
    return obj


@pytest.mark.parametrize("name", sorted(HELD))
def test_schema_rejections_are_model_rejections(name):
    model, schema = HELD[name]
    validator = jsonschema.Draft202012Validator(schema)
    rejected = []

    @settings(max_examples=250, deadline=None)
    @given(near_valid(schema))
    def check(candidate: Any) -> None:
        text = json.dumps(candidate)
        if validator.is_valid(candidate):
            return
        rejected.append(text)
        with pytest.raises(OutputParseError):
            parse_output(text, model)

    check()
    assert len(rejected) >= 40, "the strategy should produce many schema violations"


@pytest.mark.parametrize("name, bad", [
    ("decision", {"adhering": True, "action": "maybe", "instruction": ""}),
    ("decision", {"adhering": "yes", "action": "continue", "instruction": ""}),
    ("decision", {"adhering": False, "action": "change", "instruction": "a" * 65}),
    ("numeric", {"v_max": None}),
    ("numeric", {"v_max": 1e9}),
    ("numeric", {}),
    ("levels", {"track_safety_margin": "medium"}),
    ("levels_2_keys", {"qv": 1, "qn": 1, "v_max": 1}),
    ("memory_choice", {"advice": "back up", "number": 3.0}),
    ("memory_choice", {"advice": "fly", "number": 2.5}),
])
def test_known_violations_are_refused_by_both(name, bad):
    model, schema = HELD[name]
    assert not jsonschema.Draft202012Validator(schema).is_valid(bad)
    with pytest.raises(OutputParseError):
        parse_output(json.dumps(bad), model)
