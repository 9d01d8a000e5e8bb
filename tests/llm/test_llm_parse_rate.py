"""Acceptance: with the built-in GGUF, 100 % of outputs over >= 50 varied decision and tuner
prompts parse into the typed models (slow)."""

from __future__ import annotations

import pytest

from policyllm.llm import (
    Decision,
    GrammarConstraint,
    decision_constraint,
    generate_typed,
    proposal_constraint,
    proposal_model,
)
from policyllm.llm.lark_gbnf import lark_parser
from policyllm.llm.llamacpp import LlamaCppBackend
from policyllm.prompts.samples import decision_prompts, tuner_prompts
from policyllm.spec import default_profile

pytestmark = pytest.mark.slow

SPACE = default_profile().parameters
HINTS = ("The car counts as stopped when the mean of |s_speed| is below 0.1 m/s.",
         "On the centerline |d_left - d_right| stays below 0.3 m.")
ADVICE = ("Raise track_safety_margin to keep away from the walls (track_safety_margin: high)",
          "Put v_max at the asked speed and raise qv (v_max: from_instruction, qv: high)")


def test_every_output_parses_into_its_typed_model():
    backend = LlamaCppBackend("builtin", n_ctx=2048, temperature=0.0)
    cases = []
    for prompt in decision_prompts(16, seed=11) + decision_prompts(12, seed=12, hints=HINTS):
        cases.append((prompt, Decision, decision_constraint(backend)))
    cases.append((decision_prompts(1, seed=13)[0], Decision, decision_constraint(explain=True)))
    for form in ("levels", "numeric"):
        for i, prompt in enumerate(tuner_prompts(SPACE, 11, seed=21 if form == "levels" else 22,
                                                 form=form)):
            memories = ADVICE if i % 2 else ()
            if memories:
                from policyllm.prompts import render_tuner_prompt

                prompt = type(prompt)(prompt.kind, prompt.instruction, render_tuner_prompt(
                    prompt.instruction, SPACE, None, memories, form, descriptions=False))
            cases.append((prompt, proposal_model(SPACE, form), proposal_constraint(SPACE, form)))
    assert len(cases) >= 50
    failures = []
    tokens = []
    lark_checked = 0
    for prompt, model, constraint in cases:
        typed = generate_typed(backend, prompt.messages, model, constraint, timeout_s=900)  # busy CPU
        assert isinstance(typed.value, model)
        if isinstance(constraint, GrammarConstraint):
            lark_parser(constraint.lark).parse(typed.result.text)  # lark itself accepts it
            lark_checked += 1
        if model is Decision:
            tokens.append(typed.result.output_tokens)
        if typed.result.finish_reason != "stop":
            failures.append(typed.result.text)
    assert failures == []
    assert lark_checked >= 29  # every decision, including the explained grammar
    assert max(tokens) <= 40, tokens  # the decision answer stays short
