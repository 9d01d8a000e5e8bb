"""The backend contract, run against every backend: scripted, openai (local stand-in server)
and llama.cpp with the built-in model (slow)."""

from __future__ import annotations

import time
from collections.abc import Iterator
from contextlib import contextmanager

import pytest
from llm_standin import GOOD_DECISION, StandinServer

from policyllm.llm import (
    Backend,
    BackendTimeout,
    ChatMessage,
    Decision,
    GenerationResult,
    ScriptedBackend,
    decision_constraint,
    generate_typed,
)
from policyllm.llm.openai_backend import OpenAIBackend

MESSAGES = [
    ChatMessage("system", "You check whether a car does what was asked. Answer in JSON."),
    ChatMessage("user", "Instruction: stay on the centerline\nd_pos [m]: 0.80 0.90 0.95\n"
                        "Does the car follow the instruction?"),
]
FREE_TEXT = "The car drifts to the left of the centerline."

BACKENDS = ["scripted", "openai", pytest.param("llamacpp", marks=pytest.mark.slow)]


@contextmanager
def make(kind: str, delay_s: float = 0.0) -> Iterator[Backend]:
    if kind == "scripted":
        yield ScriptedBackend([GOOD_DECISION, FREE_TEXT], cycle=True, delay_s=delay_s)
    elif kind == "openai":
        with StandinServer(delay_s=delay_s) as server:
            yield OpenAIBackend(server.url, "stand-in")
    else:
        from policyllm.llm.llamacpp import LlamaCppBackend

        yield LlamaCppBackend("builtin", n_ctx=2048, timeout_s=600)


@pytest.mark.parametrize("kind", BACKENDS)
def test_generate_returns_text_counts_and_timings(kind):
    with make(kind) as backend:
        result = backend.generate(MESSAGES, constraint=decision_constraint(backend),
                                  max_tokens=40)
    assert isinstance(result, GenerationResult)
    assert result.text and result.backend == backend.kind
    assert result.prompt_tokens > 0 and result.output_tokens > 0
    assert 0.0 <= result.ttft_s <= result.latency_s
    assert result.finish_reason in ("stop", "length")
    assert result.constrained
    assert result.tokens_per_s >= 0.0


@pytest.mark.parametrize("kind", BACKENDS)
def test_typed_decision_parses(kind):
    with make(kind) as backend:
        typed = generate_typed(backend, MESSAGES, Decision, decision_constraint(backend),
                               max_tokens=40)
    assert isinstance(typed.value, Decision)
    assert typed.value.adhering == (typed.value.action == "continue")


@pytest.mark.parametrize("kind", BACKENDS)
def test_raw_text_prompt_is_accepted(kind):
    with make(kind) as backend:
        result = backend.generate("The car is on the centerline. Answer:", max_tokens=8)
    assert result.output_tokens >= 1 and not result.constrained


@pytest.mark.parametrize("kind", BACKENDS)
def test_timeout_bounds_the_call(kind):
    limit = 0.3  # [s]
    with make(kind, delay_s=3.0) as backend:
        start = time.perf_counter()
        with pytest.raises(BackendTimeout) as info:
            # llama.cpp is not artificially slow: 0.3 s cannot fit 400 free tokens on a CPU
            backend.generate(MESSAGES * 8, max_tokens=400, timeout_s=limit)
        elapsed = time.perf_counter() - start
    # checked between prompt chunks (sized to ~0.1 s) and tokens: one slice past the limit,
    # which a busy shared CPU can stretch
    assert elapsed < limit + 1.5
    assert info.value.timeout_s == limit and info.value.elapsed_s >= limit * 0.9


@pytest.mark.parametrize("kind", BACKENDS)
def test_stop_strings_end_the_text(kind):
    with make(kind) as backend:
        result = backend.generate(MESSAGES, max_tokens=40, stop=["centerline", "\n", "."])
    for marker in ("centerline", "\n", "."):
        assert marker not in result.text
