"""Self-check: a backend that ignores the constraint is caught on its first output."""

from __future__ import annotations

import pytest

from policyllm.llm import (
    ConstraintNotApplied,
    Decision,
    OutputParseError,
    ScriptedBackend,
    decision_constraint,
    generate_typed,
    self_check,
)
from policyllm.llm.structured import is_verified

GOOD = '{"adhering":true,"action":"continue","instruction":""}'
PROSE = "The car is doing fine, keep going."


def test_non_compliant_backend_raises_constraint_not_applied():
    backend = ScriptedBackend([PROSE])
    with pytest.raises(ConstraintNotApplied) as info:
        generate_typed(backend, "judge", Decision, decision_constraint(backend))
    assert "self-check failed" in str(info.value)
    assert info.value.text == PROSE
    assert not is_verified(backend, decision_constraint(backend), Decision)


def test_later_bad_output_is_a_parse_error_not_a_self_check_failure():
    backend = ScriptedBackend([GOOD, PROSE])
    constraint = decision_constraint(backend)
    first = generate_typed(backend, "judge", Decision, constraint)
    assert first.value.adhering and first.result.text == GOOD
    assert is_verified(backend, constraint, Decision)
    with pytest.raises(OutputParseError) as info:
        generate_typed(backend, "judge", Decision, constraint)
    assert not isinstance(info.value, ConstraintNotApplied)


def test_check_is_per_constraint_and_per_backend():
    constraint = decision_constraint()
    verified = ScriptedBackend([GOOD])
    generate_typed(verified, "judge", Decision, constraint)
    other = ScriptedBackend([PROSE])
    with pytest.raises(ConstraintNotApplied):
        generate_typed(other, "judge", Decision, constraint)
    schema_backend = ScriptedBackend([GOOD, PROSE])
    generate_typed(schema_backend, "judge", Decision)  # default: the model's JSON schema
    with pytest.raises(ConstraintNotApplied):
        generate_typed(schema_backend, "judge", Decision, decision_constraint(explain=True))


def test_explicit_self_check_runs_again():
    backend = ScriptedBackend([GOOD, PROSE])
    constraint = decision_constraint(backend)
    self_check(backend, Decision, constraint, "probe")
    with pytest.raises(ConstraintNotApplied):
        self_check(backend, Decision, constraint, "probe")


def test_typed_generation_passes_the_constraint_to_the_backend():
    backend = ScriptedBackend([GOOD])
    constraint = decision_constraint(backend)
    generate_typed(backend, "judge", Decision, constraint, max_tokens=33, timeout_s=2.0)
    call = backend.calls[0]
    assert call.constraint is constraint and call.max_tokens == 33 and call.timeout_s == 2.0
