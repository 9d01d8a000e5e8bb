"""The backend contract, run against every backend: scripted, and (slow) the real ones:
llama.cpp with the built-in model under each constraint engine (llama.cpp grammars, outlines),
and the openai client against llama-cpp-python's own server on the built-in model."""

from __future__ import annotations

import statistics
import time
from collections.abc import Iterator
from contextlib import contextmanager

import pytest

from policyllm.llm import (
    Backend,
    BackendTimeout,
    ChatMessage,
    ConstraintNotApplied,
    Decision,
    GenerationResult,
    ScriptedBackend,
    decision_constraint,
    generate_typed,
    make_backend,
    proposal_constraint,
    proposal_model,
    self_check,
)
from policyllm.llm.outlines_backend import outlines_available
from policyllm.spec import BackendSettings, default_profile

GOOD_DECISION = '{"adhering":false,"action":"change","instruction":"move to the centerline"}'
MESSAGES = [
    ChatMessage("system", "You check whether a car does what was asked. Answer in JSON."),
    ChatMessage("user", "Instruction: stay on the centerline\nd_pos [m]: 0.80 0.90 0.95\n"
                        "Does the car follow the instruction?"),
]
GOOD_PROPOSAL = '{"v_max":1.25}'
FREE_TEXT = "The car drifts to the left of the centerline."
SPACE = default_profile().parameters

_no_outlines = outlines_available()
BACKENDS = [
    "scripted",
    pytest.param("llamacpp", marks=pytest.mark.slow),
    pytest.param("outlines", marks=[pytest.mark.slow, pytest.mark.skipif(
        _no_outlines is not None, reason=f"the [outlines] extra is missing: {_no_outlines}")]),
    pytest.param("openai", marks=pytest.mark.slow),
]


@pytest.fixture
def make(request: pytest.FixtureRequest):
    @contextmanager
    def build(kind: str, delay_s: float = 0.0) -> Iterator[Backend]:
        if kind == "scripted":
            yield ScriptedBackend([GOOD_DECISION, GOOD_PROPOSAL, FREE_TEXT], cycle=True,
                                  delay_s=delay_s)
        elif kind == "openai":
            url = request.getfixturevalue("llama_server")
            # the grammar form (llama-cpp-python's json_object form applies the same kind of
            # constraint, 6x slower); negotiation itself: test_llm_openai
            backend = make_backend(BackendSettings(kind="openai", model="builtin", base_url=url,
                                                   timeout_s=600, structured_output="grammar"))
            self_check(backend, Decision, decision_constraint(backend), MESSAGES)
            yield backend
        else:
            yield make_backend(BackendSettings(n_ctx=2048, timeout_s=600,
                                               constraint_engine=kind))
    return build


@pytest.mark.parametrize("kind", BACKENDS)
def test_generate_returns_text_counts_and_timings(kind, make):
    with make(kind) as backend:
        result = backend.generate(MESSAGES, constraint=decision_constraint(backend),
                                  max_tokens=80)
    assert isinstance(result, GenerationResult)
    assert result.text and result.backend == backend.kind
    assert result.output_tokens > 0
    assert result.prompt_tokens > 0 or not result.extra.get("usage_reported", True)
    assert 0.0 <= result.ttft_s <= result.latency_s
    assert result.finish_reason in ("stop", "length")
    assert result.constrained
    assert result.tokens_per_s >= 0.0


@pytest.mark.parametrize("kind", BACKENDS)
def test_typed_decision_and_proposal_parse(kind, make):
    with make(kind) as backend:
        typed = generate_typed(backend, MESSAGES, Decision, decision_constraint(backend))
        model = proposal_model(SPACE, "levels")
        proposal = generate_typed(backend, "Propose MPC parameters for driving slower. JSON:",
                                  model, proposal_constraint(SPACE, "levels"))
    assert isinstance(typed.value, Decision)
    assert typed.value.adhering == (typed.value.action == "continue")
    assert 1 <= len(proposal.value.model_dump(exclude_none=True)) <= 4


@pytest.mark.parametrize("kind", BACKENDS)
def test_raw_text_prompt_is_accepted(kind, make):
    with make(kind) as backend:
        result = backend.generate("The car is on the centerline. Answer:", max_tokens=8)
    assert result.output_tokens >= 1 and not result.constrained


def _short_call_s(backend: Backend) -> float:
    """Wall time of one short call (a two-chunk prompt read afresh, one token) right now."""
    reset = getattr(backend, "reset_cache", None)
    if callable(reset):
        reset()
    start = time.perf_counter()
    backend.generate(MESSAGES, max_tokens=1, timeout_s=600)
    return time.perf_counter() - start


@pytest.mark.parametrize("kind", BACKENDS)
def test_timeout_bounds_the_call(kind, make):
    """The overshoot past the limit is at most about one prompt chunk or one token, so the bound
    is relative to a short call timed on the same machine at the same load (a shared CPU can be
    10x slower than an idle one). Without a working timeout the call reads ~450 prompt tokens
    and writes 400: dozens of short calls, far past the bound."""
    limit = 0.3  # [s]
    with make(kind) as quick:
        before = [_short_call_s(quick) for _ in range(2)]
    with make(kind, delay_s=3.0) as backend:
        start = time.perf_counter()
        with pytest.raises(BackendTimeout) as info:
            # a real model is not artificially slow: 0.3 s cannot fit 400 free tokens on a CPU
            backend.generate(MESSAGES * 8, max_tokens=400, timeout_s=limit)
        elapsed = time.perf_counter() - start
    with make(kind) as quick:
        baseline = statistics.median([*before, _short_call_s(quick)])  # [s]
    assert elapsed < limit + max(3.0 * baseline, 1.0), (elapsed, baseline)
    assert info.value.timeout_s == limit and info.value.elapsed_s >= limit * 0.9


@pytest.mark.parametrize("kind", BACKENDS)
def test_stop_strings_end_the_text(kind, make):
    with make(kind) as backend:
        result = backend.generate(MESSAGES, max_tokens=40, stop=["centerline", "\n", "."])
    for marker in ("centerline", "\n", "."):
        assert marker not in result.text


@pytest.mark.slow
@pytest.mark.skipif(_no_outlines is not None, reason=f"the [outlines] extra is missing: "
                                                     f"{_no_outlines}")
def test_outlines_engine_that_drops_the_constraint_fails_its_self_check(monkeypatch):
    from policyllm.llm.outlines_backend import OutlinesBackend

    backend = OutlinesBackend("builtin", n_ctx=2048, timeout_s=600)
    monkeypatch.setattr(backend, "processor_for", lambda constraint: None)  # engine ignores it
    prose = [ChatMessage("user", "Describe in two sentences how the car drives.")]
    with pytest.raises(ConstraintNotApplied, match="self-check failed"):
        generate_typed(backend, prose, Decision, decision_constraint(backend))
