"""Token selection for the llama.cpp backend, with the grammar checked lazily.

llama-cpp-python's sampler chain runs the grammar over the whole vocabulary (49 k tokens for
SmolLM2) at every step; measured here that costs about 20 ms per token, more than the model's
own decode step on a small CPU. Like llama.cpp's own ``common_sampler``, this picks the
model's preferred token first and asks the grammar about that one token only; the full
vocabulary goes through the grammar only when that token is rejected. The result is the same
token the full-vocabulary grammar sampler would choose.
"""

from __future__ import annotations

import ctypes
import math

import numpy as np

__all__ = ["TokenChooser"]

_TOKEN_DATA = np.dtype([("id", "<i4"), ("logit", "<f4"), ("p", "<f4")], align=False)


class TokenChooser:
    """Greedy or temperature sampling over raw logits, optionally under a GBNF grammar."""

    def __init__(self, vocab: object, n_vocab: int, gbnf: str | None, temperature: float,
                 seed: int, top_k: int = 40, top_p: float = 0.95) -> None:
        import llama_cpp

        self._lib = llama_cpp
        self.n_vocab = n_vocab
        self.temperature = temperature
        self.top_k = top_k
        self.top_p = top_p
        self.rng = np.random.default_rng(seed)
        self.full_checks = 0  # steps where the whole vocabulary went through the grammar
        self.steps = 0
        self._grammar = None
        if gbnf is not None:
            self._grammar = llama_cpp.llama_sampler_init_grammar(
                vocab, gbnf.encode("utf-8"), b"root"
            )
            if not self._grammar:
                raise ValueError("llama.cpp rejected the grammar")
        self._one = np.zeros(1, dtype=_TOKEN_DATA)
        self._all = np.zeros(n_vocab, dtype=_TOKEN_DATA)
        self._all["id"] = np.arange(n_vocab, dtype=np.int32)

    def close(self) -> None:
        if self._grammar:
            self._lib.llama_sampler_free(self._grammar)
            self._grammar = None

    def __enter__(self) -> TokenChooser:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------ grammar calls
    def _apply(self, data: np.ndarray) -> None:
        lib = self._lib
        array = lib.llama_token_data_array(
            data=ctypes.cast(data.ctypes.data, lib.llama_token_data_p),
            size=len(data), selected=-1, sorted=False,
        )
        lib.llama_sampler_apply(self._grammar, ctypes.byref(array))

    def _allowed(self, token: int, logit: float) -> bool:
        self._one["id"][0] = token
        self._one["logit"][0] = logit
        self._apply(self._one)
        return math.isfinite(float(self._one["logit"][0]))

    def _grammar_mask(self, logits: np.ndarray) -> np.ndarray:
        self.full_checks += 1
        self._all["logit"] = logits
        self._apply(self._all)
        masked = self._all["logit"].copy()
        if not np.isfinite(masked).any():
            raise RuntimeError("the grammar allows no token here")
        return masked

    # ------------------------------------------------------------------ selection
    def _pick(self, logits: np.ndarray) -> int:
        if self.temperature <= 0:
            return int(np.argmax(logits))
        scaled = logits.astype(np.float64) / self.temperature
        k = min(self.top_k, int(np.isfinite(scaled).sum())) if self.top_k > 0 else len(scaled)
        top = np.argpartition(-scaled, k - 1)[:k]
        top = top[np.argsort(-scaled[top])]
        probs = np.exp(scaled[top] - scaled[top[0]])
        probs /= probs.sum()
        keep = int(np.searchsorted(np.cumsum(probs), self.top_p) + 1)
        probs = probs[:keep] / probs[:keep].sum()
        return int(top[self.rng.choice(len(probs), p=probs)])

    def choose(self, logits: np.ndarray) -> int:
        """The next token: the model's pick if the grammar allows it, else the best allowed."""
        self.steps += 1
        token = self._pick(logits)
        if self._grammar is None or self._allowed(token, float(logits[token])):
            return token
        return self._pick(self._grammar_mask(logits))

    def allows(self, token: int) -> bool:
        """Whether the grammar allows ``token`` next (always true without a grammar)."""
        return self._grammar is None or self._allowed(token, 0.0)

    def accept(self, token: int) -> None:
        """Advance the grammar past ``token``."""
        if self._grammar is not None:
            self._lib.llama_sampler_accept(self._grammar, token)
