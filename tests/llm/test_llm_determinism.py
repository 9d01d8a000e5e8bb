"""The llama.cpp backend gives byte-identical outputs for a call whatever ran before it: the
same calls in two orders, with unrelated calls in between and prefix states saved and
restored, give the same text and the same logits (the real built-in model)."""

from __future__ import annotations

import hashlib
import time

import numpy as np
import pytest

from policyllm.llm import decision_constraint
from policyllm.prompts.samples import BENCH_HINTS, decision_prompts, tuner_prompts
from policyllm.spec import default_profile

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def backend():
    from policyllm.llm.llamacpp import LlamaCppBackend

    return LlamaCppBackend("builtin", n_ctx=2048, timeout_s=600)


def _logits_digest(backend, messages) -> str:
    """Digest of the logits after the prompt, evaluated through the backend's own schedule."""
    import llama_cpp

    tokens = backend._prompt_tokens(messages)
    llm = backend._loaded.llm
    with backend._loaded.lock:
        start = time.perf_counter()
        backend._prefill(tokens, start, start + 600, 600)
        logits = np.ctypeslib.as_array(llama_cpp.llama_get_logits_ith(llm._ctx.ctx, -1),
                                       shape=(llm.n_vocab(),))
        return hashlib.sha256(logits.tobytes()).hexdigest()


def test_same_calls_in_other_orders_give_identical_bytes(backend):
    judge = decision_prompts(3, seed=5, hints=BENCH_HINTS, instructions=("Stay on the centerline",))
    other = decision_prompts(1, seed=6, instructions=("Reverse the car",))[0]
    tuner = tuner_prompts(default_profile().parameters, 1, seed=3)[0]
    grammar = decision_constraint(backend)

    def judged(index: int) -> tuple[str, str, str]:
        greedy = backend.generate(judge[index].messages, constraint=grammar, max_tokens=40)
        sampled = backend.generate(judge[index].messages, max_tokens=12, temperature=0.9,
                                   seed=11)
        return greedy.text, sampled.text, _logits_digest(backend, judge[index].messages)

    backend.reset_cache()
    fresh = [judged(i) for i in range(3)]  # in order: each shares the prefix of the one before

    backend.reset_cache()
    backend.generate(tuner.messages, max_tokens=6)
    again = {2: judged(2), 0: judged(0)}  # the second one saves the shared prefix state
    backend.generate(other.messages, max_tokens=6)  # other prompts replace the context
    backend.generate(tuner.messages, max_tokens=6)
    restored = backend.generate(judge[1].messages, constraint=grammar, max_tokens=40)
    again[1] = judged(1)
    assert restored.extra["prefix_restored_tokens"] >= 64  # system text, hints, instruction
    assert [again[i] for i in range(3)] == fresh
