"""Prompt evaluation for the llama.cpp backend: a fixed chunk schedule and saved prefix states.

**Same logits for the same prompt, whatever ran before.** llama.cpp's results depend, in the
last bits, on how a prompt is split into batches: a different split changes the floating-point
summation order, and near a tie that changes the chosen token. So a prompt is always evaluated
in the same chunks, aligned to absolute positions: ``[0, B)``, ``[B, 2B)``, ... and the last
partial chunk, with ``B = PREFILL_BLOCK`` (the context's ``n_batch`` and ``n_ubatch``). The key
cache of a full block depends only on the tokens up to its end, so a block evaluated by an
earlier call is exactly what this call would compute, and is reused:

- **in context**: the full blocks of the previous prompt that this prompt shares (never the
  partial last chunk, never generated tokens, and never the chunk holding the last prompt token,
  whose logits are needed);
- **from a saved state**: when two consecutive prompts share a prefix (the decision prompt's
  system text, hints and instruction), the key/value cache of its full blocks is saved
  (``llama_state_seq_get_data``); a later prompt with that prefix restores it
  (``llama_state_seq_set_data``) after other prompts (the tuner's, a compile call) replaced the
  context. A few states are kept, least recently used first out.

Reuse changes how long a call takes, never its result. The timeout is checked between chunks:
a call overshoots it by at most one chunk's evaluation time.
"""

from __future__ import annotations

import ctypes
from collections import OrderedDict
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

__all__ = ["PREFILL_BLOCK", "SAVED_PREFIXES", "PrefillStats", "PrefixCache"]

PREFILL_BLOCK = 32  # [tokens] prompt chunk = n_batch = n_ubatch (fixed: see module doc)
SAVED_PREFIXES = 4  # prefix states kept (~23 kB per token for SmolLM2-135M, f16 cache)
_SEQ = 0  # the one llama.cpp sequence the backend uses


@dataclass
class PrefillStats:
    """Where a prompt's tokens came from in one call."""

    reused_tokens: int = 0  # kept in the context from the previous call
    restored_tokens: int = 0  # restored from a saved prefix state
    evaluated_tokens: int = 0  # evaluated by this call
    saved_tokens: int = 0  # length of the prefix state this call saved (0: none)

    def to_json(self) -> dict[str, int]:
        return {"prefix_reused_tokens": self.reused_tokens,
                "prefix_restored_tokens": self.restored_tokens,
                "prompt_eval_tokens": self.evaluated_tokens,
                "prefix_saved_tokens": self.saved_tokens}


def _common(a: Sequence[int], b: Sequence[int]) -> int:
    n = 0
    for x, y in zip(a, b, strict=False):
        if x != y:
            break
        n += 1
    return n


@dataclass
class PrefixCache:
    """The evaluated-prompt bookkeeping of one llama.cpp context (callers hold its lock)."""

    block: int = PREFILL_BLOCK
    capacity: int = SAVED_PREFIXES
    canonical: int = 0  # leading context positions evaluated as full aligned blocks
    previous: tuple[int, ...] = ()  # the previous call's prompt
    saved: OrderedDict[tuple[int, ...], Any] = field(default_factory=OrderedDict)

    def clear(self, llm: Any) -> None:
        """Forget the context and every saved state: the next call evaluates from scratch."""
        llm.n_tokens = 0
        llm._ctx.kv_cache_seq_rm(-1, 0, -1)
        self.canonical = 0
        self.previous = ()
        self.saved.clear()

    def _floor(self, n: int) -> int:
        return max(n, 0) // self.block * self.block

    # ------------------------------------------------------------------ saved states
    def _save(self, llm: Any, length: int) -> None:
        if self.capacity <= 0:
            return
        import llama_cpp

        ctx = llm._ctx.ctx
        size = llama_cpp.llama_state_seq_get_size(ctx, _SEQ)
        buffer = (ctypes.c_uint8 * size)()
        written = llama_cpp.llama_state_seq_get_data(ctx, buffer, size, _SEQ)
        if written == 0:
            return  # nothing to keep (llama.cpp could not serialise the sequence)
        key = tuple(int(t) for t in llm.input_ids[:length])
        self.saved[key] = (buffer, written)
        self.saved.move_to_end(key)
        while len(self.saved) > self.capacity:
            self.saved.popitem(last=False)

    def _restore(self, llm: Any, key: tuple[int, ...]) -> bool:
        import llama_cpp

        buffer, size = self.saved[key]
        llm._ctx.kv_cache_seq_rm(-1, 0, -1)
        read = llama_cpp.llama_state_seq_set_data(llm._ctx.ctx, buffer, size, _SEQ)
        if read != size:
            llm._ctx.kv_cache_seq_rm(-1, 0, -1)
            llm.n_tokens = 0
            del self.saved[key]
            return False
        llm.input_ids[: len(key)] = key
        llm.n_tokens = len(key)
        self.saved.move_to_end(key)
        return True

    def _best_saved(self, tokens: Sequence[int], limit: int) -> tuple[int, ...] | None:
        best: tuple[int, ...] | None = None
        for key in self.saved:
            if len(key) <= limit and (best is None or len(key) > len(best)) \
                    and tuple(tokens[: len(key)]) == key:
                best = key
        return best

    # ------------------------------------------------------------------ evaluation
    def prefill(self, llm: Any, tokens: Sequence[int], check: Callable[[], None]
                ) -> PrefillStats:
        """Evaluate ``tokens`` so the context's logits are those of the last one.

        ``check()`` runs before every chunk and raises to stop (the timeout).
        """
        stats = PrefillStats()
        last_start = self._floor(len(tokens) - 1)  # the chunk holding the last token runs
        in_context = llm.input_ids[: llm.n_tokens].tolist()
        start = min(self._floor(_common(in_context, tokens)), self.canonical, last_start)
        shared = self._floor(min(_common(self.previous, tokens), len(tokens) - 1))
        self.previous = tuple(tokens)
        llm.n_tokens = start
        llm._ctx.kv_cache_seq_rm(-1, start, -1)
        self.canonical = start
        stats.reused_tokens = start
        key = self._best_saved(tokens, last_start)
        if key is not None and len(key) > start and self._restore(llm, key):
            start = self.canonical = stats.restored_tokens = len(key)
            stats.reused_tokens = 0
        position = start
        if shared and shared == position and tuple(tokens[:shared]) not in self.saved:
            self._save(llm, shared)
            stats.saved_tokens = shared
        while position < len(tokens):
            check()
            end = min(self._floor(position) + self.block, len(tokens))
            llm.eval(tokens[position:end])
            stats.evaluated_tokens += end - position
            position = end
            if position % self.block == 0:
                self.canonical = position
            if shared and position == shared and tuple(tokens[:shared]) not in self.saved:
                self._save(llm, shared)
                stats.saved_tokens = shared
        return stats
