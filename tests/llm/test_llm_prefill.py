"""The llama.cpp prompt schedule: fixed aligned chunks, and reuse of whole earlier chunks only,
so a prompt's key/value cache is the one a fresh context computes (checked on a fake context
that records how each position was computed; the real model: test_llm_determinism)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from policyllm.llm.llamacpp_prefill import PrefixCache

BLOCK = 8


class FakeLlamaContext:
    """Unit-test fake of the three things PrefixCache uses of a ``llama_cpp.Llama``: the token
    record, ``eval`` and the cache removal. Each position records the chunk that computed it
    and the tokens the context held up to that chunk's end."""

    def __init__(self, n_ctx: int = 512) -> None:
        self.input_ids = np.zeros(n_ctx, dtype=np.intc)
        self.n_tokens = 0
        self.records: dict[int, tuple[int, int, tuple[int, ...]]] = {}
        self.chunks: list[tuple[int, int]] = []
        self._ctx = SimpleNamespace(kv_cache_seq_rm=self._remove)

    def _remove(self, _seq: int, p0: int, _p1: int) -> bool:
        for position in [p for p in self.records if p >= p0]:
            del self.records[position]
        return True

    def eval(self, tokens: list[int]) -> None:
        self._remove(0, self.n_tokens, -1)
        start, end = self.n_tokens, self.n_tokens + len(tokens)
        self.input_ids[start:end] = tokens
        held = tuple(int(t) for t in self.input_ids[:end])
        for position in range(start, end):
            self.records[position] = (start, end, held)
        self.chunks.append((start, end))
        self.n_tokens = end


def as_fresh_context_computes(llm: FakeLlamaContext, prompt: list[int]) -> bool:
    """Every prompt position was computed in its aligned chunk, over the prompt's own tokens."""
    for position in range(len(prompt)):
        start, end, held = llm.records[position]
        if start != position // BLOCK * BLOCK or end != min(start + BLOCK, len(prompt)):
            return False
        if held[:end] != tuple(prompt[:end]):
            return False
    return True


def never() -> None:
    return None


def test_chunks_are_aligned_and_only_whole_blocks_are_reused():
    llm, cache = FakeLlamaContext(), PrefixCache(block=BLOCK, capacity=0)
    first = list(range(1, 21))  # 20 tokens
    stats = cache.prefill(llm, first, never)
    assert llm.chunks == [(0, 8), (8, 16), (16, 20)] and stats.evaluated_tokens == 20
    llm.eval([99])  # a generated token
    second = first[:18] + [7, 7, 7]  # shares 18 tokens: two whole blocks
    stats = cache.prefill(llm, second, never)
    assert stats.reused_tokens == 16 and llm.chunks[-1] == (16, 21)
    assert as_fresh_context_computes(llm, second)


def test_the_chunk_with_the_last_token_is_always_evaluated():
    llm, cache = FakeLlamaContext(), PrefixCache(block=BLOCK, capacity=0)
    prompt = list(range(1, 17))  # exactly two blocks
    cache.prefill(llm, prompt, never)
    stats = cache.prefill(llm, prompt, never)
    assert stats.reused_tokens == 8 and llm.chunks[-1] == (8, 16)


def test_a_stop_between_chunks_leaves_a_consistent_context():
    llm, cache = FakeLlamaContext(), PrefixCache(block=BLOCK, capacity=0)
    calls = []

    def stop_after_two() -> None:
        calls.append(1)
        if len(calls) > 2:
            raise TimeoutError

    prompt = list(range(1, 30))
    try:
        cache.prefill(llm, prompt, stop_after_two)
    except TimeoutError:
        pass
    else:
        raise AssertionError("the check did not stop the prefill")
    assert llm.n_tokens == 16 and cache.canonical == 16
    cache.prefill(llm, prompt, never)
    assert as_fresh_context_computes(llm, prompt)


prompts = st.lists(st.integers(1, 3), min_size=1, max_size=40)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(prompts, st.integers(0, 5)), min_size=1, max_size=6))
def test_any_history_gives_the_fresh_context_schedule(history):
    """Prompts from a 3-token alphabet share prefixes often; generated tokens follow each."""
    llm, cache = FakeLlamaContext(), PrefixCache(block=BLOCK, capacity=0)
    for prompt, generated in history:
        cache.prefill(llm, prompt, never)
        assert as_fresh_context_computes(llm, prompt)
        for token in range(generated):
            llm.eval([token + 1])
