"""Forced text: what the grammar fixes next agrees with every string the grammar accepts."""

from __future__ import annotations

import re

from hypothesis import given, settings
from hypothesis import strategies as st

from policyllm.llm import decision_constraint, proposal_constraint
from policyllm.llm.constraints import constraint_grammar, longest_output_chars
from policyllm.llm.forcing import ForcedText
from policyllm.llm.structured import token_budget
from policyllm.spec import default_profile

SPACE = default_profile().parameters
DECISION = constraint_grammar(decision_constraint())
LEVELS = constraint_grammar(proposal_constraint(SPACE, "levels"))


def check_prefixes(grammar, text):
    forcer = ForcedText(grammar)
    for i, ch in enumerate(text):
        forced = forcer.forced()
        assert text[i:i + len(forced)] == forced, (text, i, forced)
        forcer.feed(ch)
        assert not forcer.failed
    assert forcer.nullable(forcer.state)


@settings(max_examples=60, deadline=None)
@given(st.from_regex(re.compile(DECISION.to_regex()), fullmatch=True))
def test_forced_text_matches_every_decision(text):
    check_prefixes(DECISION, text)


@settings(max_examples=60, deadline=None)
@given(st.from_regex(re.compile(LEVELS.to_regex()), fullmatch=True))
def test_forced_text_matches_every_levels_proposal(text):
    check_prefixes(LEVELS, text)


def test_decision_forcing_after_each_choice():
    forcer = ForcedText(DECISION)
    assert forcer.forced() == '{"adhering":'
    forcer.feed('{"adhering":t')
    assert forcer.forced() == 'rue,"action":"continue","instruction":""}'
    forcer.feed(forcer.forced())
    assert forcer.complete()
    other = ForcedText(DECISION)
    other.feed('{"adhering":false')
    assert other.forced() == ',"action":"change","instruction":"'
    other.feed('x"')
    assert other.failed  # at least four characters of instruction are required


def test_proposal_forcing_completes_key_names_and_closes_at_max_keys():
    forcer = ForcedText(LEVELS)
    forcer.feed('{"track')
    assert forcer.forced() == '_safety_margin":'
    full = ForcedText(LEVELS)
    full.feed('{"qv":"low","qn":"low","qalpha":"low","qac":"low"')
    assert full.forced() == "}"


def test_token_budget_covers_the_longest_answer():
    for constraint in (decision_constraint(), proposal_constraint(SPACE, "levels"),
                       proposal_constraint(SPACE, "numeric")):
        longest = longest_output_chars(constraint)
        assert longest is not None and token_budget(constraint) == longest
    assert longest_output_chars(decision_constraint()) < 120
    assert longest_output_chars(proposal_constraint(SPACE, "levels", max_keys=11)) > \
        longest_output_chars(proposal_constraint(SPACE, "levels"))
