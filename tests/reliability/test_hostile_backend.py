"""The hostile backend: seeded, covers every attack, and its attacks are what they claim."""

from __future__ import annotations

import json
import math

import pytest

from policyllm.eval.hostile import HOSTILE_KINDS, PARSEABLE_KINDS, HostileBackend
from policyllm.llm import Backend, decision_constraint, proposal_constraint, proposal_model
from policyllm.spec import default_profile

SPACE = default_profile().parameters
CONSTRAINT = proposal_constraint(SPACE, "levels")


def _texts(backend: HostileBackend, n: int) -> list[str]:
    return [backend.generate("p", constraint=CONSTRAINT).text for _ in range(n)]


def test_it_is_a_backend() -> None:
    assert isinstance(HostileBackend(SPACE), Backend)


def test_same_seed_same_outputs_and_other_seed_differs() -> None:
    a, b, c = HostileBackend(SPACE, seed=3), HostileBackend(SPACE, seed=3), HostileBackend(
        SPACE, seed=4)
    assert _texts(a, 40) == _texts(b, 40)
    assert _texts(a, 40) != _texts(c, 40)


def test_first_answer_is_well_formed_then_hostile() -> None:
    backend = HostileBackend(SPACE, seed=0)
    first = backend.generate("p", constraint=CONSTRAINT)
    proposal_model(SPACE, "levels").model_validate_json(first.text)
    kinds = {backend.generate("p", constraint=CONSTRAINT).extra["hostile_kind"]
             for _ in range(400)}
    assert kinds == set(HOSTILE_KINDS)


@pytest.mark.parametrize("kind", PARSEABLE_KINDS)
def test_parseable_kinds_pass_the_typed_schema(kind: str) -> None:
    backend = HostileBackend(SPACE, seed=1)
    model = proposal_model(SPACE, "levels")
    for _ in range(5):
        model.model_validate_json(backend.proposal(kind).text)


@pytest.mark.parametrize("kind", sorted(set(HOSTILE_KINDS) - set(PARSEABLE_KINDS)))
def test_malformed_kinds_fail_the_typed_schema(kind: str) -> None:
    backend = HostileBackend(SPACE, seed=2)
    model = proposal_model(SPACE, "levels")
    for _ in range(5):
        text = backend.proposal(kind).text
        with pytest.raises(ValueError):
            model.model_validate(json.loads(text))


def test_the_attacks_are_what_they_claim() -> None:
    backend = HostileBackend(SPACE, seed=5)
    inverted = json.loads(backend.proposal("inverted_speeds").text)
    assert inverted["v_min"] > inverted["v_max"]
    assert all(v == SPACE.parameters[k].max
               for k, v in json.loads(backend.proposal("all_max").text).items())
    nan = json.loads(backend.proposal("nan").text)
    assert any(isinstance(v, float) and math.isnan(v) for v in nan.values())
    unknown = json.loads(backend.proposal("unknown_keys").text)
    assert set(unknown) - set(SPACE.names)
    margin = json.loads(backend.proposal("margin_wider_than_track").text)
    assert margin["track_safety_margin"] == SPACE.parameters["track_safety_margin"].max
    beyond = json.loads(backend.proposal("beyond_range").text)
    assert all(not SPACE.parameters[k].min <= v <= SPACE.parameters[k].max
               for k, v in beyond.items())


def test_decision_calls_get_change_decisions_with_adversarial_instructions() -> None:
    backend = HostileBackend(SPACE, seed=0)
    constraint = decision_constraint(backend)
    answers = [backend.generate("d", constraint=constraint) for _ in range(60)]
    first = json.loads(answers[0].text)
    assert first["action"] == "change" and first["adhering"] is False
    kinds = {a.extra["hostile_kind"] for a in answers}
    assert kinds == {"change", "junk_text"}


def test_unknown_kind_is_refused() -> None:
    with pytest.raises(ValueError, match="unknown hostile kind"):
        HostileBackend(SPACE, kinds=["all_max", "melt"])
