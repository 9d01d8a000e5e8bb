"""Typed outputs: the decision, proposals generated from the space, and strict parsing."""

from __future__ import annotations

import pytest

from policyllm.llm import (
    Decision,
    OutputParseError,
    parse_output,
    proposal_json_schema,
    proposal_model,
    proposal_values,
)
from policyllm.llm.schemas import generated_schemas, stale_schemas, write_schemas
from policyllm.spec import default_profile

SPACE = default_profile().parameters


def test_decision_parses_and_checks_consistency():
    ok = parse_output('{"adhering":false,"action":"change","instruction":"slow down"}', Decision)
    assert ok.action == "change" and ok.instruction == "slow down" and ok.explanation is None
    with pytest.raises(OutputParseError, match="action must be"):
        parse_output('{"adhering":true,"action":"change","instruction":""}', Decision)
    with pytest.raises(OutputParseError, match="instruction"):
        parse_output('{"adhering":false,"action":"change","instruction":"' + "x" * 65 + '"}',
                     Decision)


@pytest.mark.parametrize(
    "text",
    [
        'Sure! {"adhering":true,"action":"continue","instruction":""}',  # no salvage of prose
        '{"adhering":true,"action":"continue","instruction":""',  # cut off
        "{'adhering': True}",  # python literal, not JSON
        '{"adhering":"yes","action":"continue","instruction":""}',
        '{"adhering":true,"action":"continue","instruction":"","mood":"good"}',
        "",
    ],
)
def test_parse_output_never_salvages(text):
    with pytest.raises(OutputParseError):
        parse_output(text, Decision)


def test_cut_off_output_names_max_tokens():
    with pytest.raises(OutputParseError, match="max_tokens") as info:
        parse_output('{"adhering":tr', Decision, finish_reason="length")
    assert info.value.text == '{"adhering":tr'


def test_numeric_proposal_model_bounds_and_keys():
    model = proposal_model(SPACE, "numeric")
    assert set(model.model_fields) == set(SPACE.names)
    assert parse_output('{"v_max":1.25,"qv":8}', model).model_dump(exclude_none=True) == {
        "qv": 8.0, "v_max": 1.25}
    for bad in ('{"v_max":9}', '{"qv":-1}', '{"speed":1}', "{}", '{"qv":"high"}'):
        with pytest.raises(OutputParseError):
            parse_output(bad, model)


def test_levels_proposal_accepts_levels_and_numbers():
    model = proposal_model(SPACE, "levels")
    proposal = parse_output('{"track_safety_margin":"high","v_max":-1,"qv":"low"}', model)
    assert proposal_values(proposal, SPACE) == {
        "track_safety_margin": SPACE.parameters["track_safety_margin"].levels["high"],
        "v_max": -1.0,
        "qv": SPACE.parameters["qv"].levels["low"],
    }
    for bad in ('{"v_max":"high"}', '{"qv":"extreme"}', '{"qn":500}'):
        with pytest.raises(OutputParseError):
            parse_output(bad, model)


def test_proposal_model_is_cached_per_space_and_form():
    assert proposal_model(SPACE, "levels") is proposal_model(SPACE, "levels")
    assert proposal_model(SPACE, "levels") is not proposal_model(SPACE, "numeric")
    with pytest.raises(ValueError):
        proposal_model(SPACE, "free")  # type: ignore[arg-type]


def test_proposal_schema_follows_the_space():
    schema = proposal_json_schema(SPACE, "numeric")
    assert list(schema["properties"]) == list(SPACE.names)
    assert schema["additionalProperties"] is False and schema["minProperties"] == 1
    for name, spec in SPACE.parameters.items():
        prop = schema["properties"][name]
        assert (prop["minimum"], prop["maximum"]) == (spec.min, spec.max)
        assert spec.unit in prop["description"]
    levels = proposal_json_schema(SPACE, "levels")["properties"]
    assert levels["qv"]["anyOf"][0]["enum"] == list(SPACE.parameters["qv"].levels)
    assert "anyOf" not in levels["v_max"]


def test_proposal_values_rejects_unknown_names_and_levels():
    with pytest.raises(KeyError):
        proposal_values({"speed": 1.0}, SPACE)
    with pytest.raises(ValueError):
        proposal_values({"v_max": "high"}, SPACE)


def test_checked_in_schemas_are_current():
    stale = stale_schemas()
    assert not stale, f"regenerate with: python -m policyllm.llm.schemas (stale: {stale})"


def test_stale_check_notices_a_changed_file(tmp_path):
    write_schemas(tmp_path)
    assert stale_schemas(tmp_path) == []
    (tmp_path / "decision.json").write_text("{}\n")
    (tmp_path / "proposal_levels.json").unlink()
    assert stale_schemas(tmp_path) == ["decision.json", "proposal_levels.json"]
    assert set(generated_schemas()) == {"decision.json", "proposal_numeric.json",
                                        "proposal_levels.json"}


def test_proposals_are_limited_in_keys():
    model = proposal_model(SPACE, "levels", max_keys=2)
    parse_output('{"qv":"high","v_max":2}', model)
    with pytest.raises(OutputParseError, match="at most 2"):
        parse_output('{"qv":"high","qn":"low","v_max":2}', model)
    assert proposal_json_schema(SPACE, "levels", max_keys=2)["maxProperties"] == 2
    with pytest.raises(ValueError):
        proposal_model(SPACE, "levels", max_keys=0)
