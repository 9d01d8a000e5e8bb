"""Every string a compiled grammar accepts parses into its typed model (and the bounds hold)."""

from __future__ import annotations

import json
import re

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from policyllm.llm import (
    ConstraintUnsupported,
    Decision,
    decision_json_schema,
    grammar_names,
    load_grammar,
    parse_output,
    proposal_json_schema,
    proposal_model,
)
from policyllm.llm.lark_gbnf import lark_parser, lark_to_gbnf, lark_to_grammar
from policyllm.llm.schema_grammar import schema_to_gbnf, schema_to_grammar
from policyllm.spec import default_profile

SPACE = default_profile().parameters


def language(grammar) -> re.Pattern:
    return re.compile(grammar.to_regex())


DECISION_LARK = language(lark_to_grammar(load_grammar("decision").lark))
DECISION_EXPLAINED_LARK = language(lark_to_grammar(load_grammar("decision_explained").lark))
DECISION_SCHEMA = language(schema_to_grammar(decision_json_schema()))
NUMERIC = language(schema_to_grammar(proposal_json_schema(SPACE, "numeric")))
LEVELS = language(schema_to_grammar(proposal_json_schema(SPACE, "levels")))


@settings(max_examples=150, deadline=None)
@given(st.from_regex(DECISION_LARK, fullmatch=True))
def test_decision_grammar_outputs_always_parse(text):
    decision = parse_output(text, Decision)
    assert decision.adhering == (decision.action == "continue")
    if decision.adhering:
        assert decision.instruction == ""


@settings(max_examples=100, deadline=None)
@given(st.from_regex(DECISION_EXPLAINED_LARK, fullmatch=True))
def test_explained_decision_grammar_outputs_always_parse(text):
    assert parse_output(text, Decision).explanation


@settings(max_examples=100, deadline=None)
@given(st.from_regex(DECISION_SCHEMA, fullmatch=True))
def test_decision_schema_grammar_outputs_parse_when_consistent(text):
    data = json.loads(text)
    if data["adhering"] == (data["action"] == "continue"):
        parse_output(text, Decision)


@settings(max_examples=150, deadline=None)
@given(st.from_regex(NUMERIC, fullmatch=True))
def test_numeric_proposal_grammar_outputs_always_parse(text):
    proposal = parse_output(text, proposal_model(SPACE, "numeric"))
    values = proposal.model_dump(exclude_none=True)
    assert values
    for name, value in values.items():
        spec = SPACE.parameters[name]
        assert spec.min <= value <= spec.max


@settings(max_examples=150, deadline=None)
@given(st.from_regex(LEVELS, fullmatch=True))
def test_levels_proposal_grammar_outputs_always_parse(text):
    proposal = parse_output(text, proposal_model(SPACE, "levels"))
    assert proposal.model_dump(exclude_none=True)


def test_grammars_reject_out_of_range_and_unknown_keys():
    assert NUMERIC.fullmatch('{"qv":3.5,"v_max":1.25}')
    assert not NUMERIC.fullmatch('{"qv":25}')  # above max 20
    assert not NUMERIC.fullmatch('{"v_max":-3}')  # below min -2.5
    assert not NUMERIC.fullmatch('{"speed":3}')
    assert not NUMERIC.fullmatch("{}")
    assert not NUMERIC.fullmatch('{"v_max":1,"qv":2}')  # keys come in space order
    assert LEVELS.fullmatch('{"track_safety_margin":"high"}')
    assert LEVELS.fullmatch('{"v_max":-1}')
    assert not LEVELS.fullmatch('{"v_max":"high"}')  # v_max has no levels
    assert not DECISION_LARK.fullmatch('{"adhering":true,"action":"change","instruction":"x"}')


def test_decision_grammar_length_matches_the_model():
    long_text = "a" * Decision.model_fields["instruction"].metadata[0].max_length
    text = json.dumps({"adhering": False, "action": "change", "instruction": long_text},
                      separators=(",", ":"))
    assert DECISION_LARK.fullmatch(text)
    assert not DECISION_LARK.fullmatch(text.replace(long_text, long_text + "a"))


def test_schema_compiler_rejects_unsupported_keywords():
    with pytest.raises(ConstraintUnsupported):
        schema_to_gbnf({"type": "string", "pattern": "^a+$"})
    with pytest.raises(ConstraintUnsupported):
        schema_to_gbnf({"type": "object", "additionalProperties": True})
    with pytest.raises(ConstraintUnsupported):
        schema_to_gbnf({"$ref": "https://example.org/schema.json"})


def test_schema_compiler_handles_refs_arrays_and_required():
    schema = {
        "type": "object",
        "properties": {"items": {"type": "array", "items": {"$ref": "#/$defs/Item"},
                                 "maxItems": 2},
                       "flag": {"type": "boolean"}},
        "required": ["flag"],
        "$defs": {"Item": {"type": "integer", "minimum": -3, "maximum": 3}},
    }
    pattern = language(schema_to_grammar(schema))
    assert pattern.fullmatch('{"flag":true}')
    assert pattern.fullmatch('{"items":[1,-3],"flag":false}')
    assert not pattern.fullmatch('{"items":[1,2,3],"flag":false}')
    assert not pattern.fullmatch('{"items":[4],"flag":false}')
    assert not pattern.fullmatch('{"items":[]}')


def test_unbounded_strings_get_a_default_bound():
    pattern = language(schema_to_grammar({"type": "string"}))
    assert pattern.fullmatch('"' + "a" * 128 + '"')
    assert not pattern.fullmatch('"' + "a" * 129 + '"')


def test_lark_translation_subset():
    text = r'''
    // a comment
    start: greeting ("," NAME)? "!"
         | "bye"
    greeting: "hi" | "hello"
    NAME: LETTER ~ 1..4
    LETTER: "a".."z"
    '''
    grammar = lark_to_grammar(text)
    pattern = language(grammar)
    for ok in ("hi!", "hello,abcd!", "bye"):
        assert pattern.fullmatch(ok)
    for bad in ("hi,abcde!", "hello", "hi,A!"):
        assert not pattern.fullmatch(bad)
    assert grammar.to_gbnf().startswith("root ::= ")


def test_lark_translation_follows_lark_imports_and_regexps():
    text = 'start: WORD ("," NUMBER)*\nNUMBER: /-?\\d{1,3}(\\.\\d+)?/\n%import common.WORD'
    pattern = language(lark_to_grammar(text))
    parser = lark_parser(text)
    for ok in ("abc", "Hi,12,-3.25", "x,999"):
        assert pattern.fullmatch(ok)
        parser.parse(ok)  # lark itself accepts what the translation accepts
    for bad in ("", "abc,", "ab,1234", "a,1."):
        assert not pattern.fullmatch(bad)


@pytest.mark.parametrize(
    "source",
    [
        'start: "a"i',
        "start: /a+b/i",
        "start: /^a$/",
        "start: missing_rule",
        "greeting: \"hi\"",
        'start: "a" " "\n%ignore " "',
        "start: /[^\\w]/",
    ],
)
def test_lark_translation_rejects_what_it_cannot_express(source):
    with pytest.raises(ConstraintUnsupported):
        lark_to_gbnf(source)


@pytest.mark.parametrize("name", grammar_names())
def test_every_shipped_grammar_translates_to_bounded_gbnf(name):
    text = load_grammar(name).lark
    gbnf = lark_to_gbnf(text)
    assert gbnf.startswith("root ::= ")
    assert lark_to_grammar(text).longest() is not None  # bounded: max_tokens never cuts it


@settings(max_examples=60, deadline=None)
@given(st.data())
def test_shipped_grammar_languages_agree_with_lark(data):
    name = data.draw(st.sampled_from(grammar_names()))
    text = load_grammar(name).lark
    sample = data.draw(st.from_regex(language(lark_to_grammar(text)), fullmatch=True))
    lark_parser(text).parse(sample)


def test_max_properties_bounds_the_key_count():
    pattern = language(schema_to_grammar(proposal_json_schema(SPACE, "numeric", max_keys=2)))
    assert pattern.fullmatch('{"qv":1,"v_max":2}')
    assert not pattern.fullmatch('{"qv":1,"qn":2,"v_max":2}')
