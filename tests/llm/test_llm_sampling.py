"""Token choice of the llama.cpp backend (no model needed without a grammar)."""

from __future__ import annotations

import numpy as np

from policyllm.llm.llamacpp_sampling import TokenChooser


def logits() -> np.ndarray:
    values = np.full(50, -5.0, dtype=np.float32)
    values[[3, 7, 11]] = [4.0, 3.9, 3.8]
    return values


def test_greedy_takes_the_best_token():
    with TokenChooser(None, 50, None, temperature=0.0, seed=0) as chooser:
        assert chooser.choose(logits()) == 3
        assert chooser.allows(49)  # no grammar: everything is allowed


def test_sampling_is_seeded_and_stays_in_the_top_k():
    def draws(seed: int) -> list[int]:
        with TokenChooser(None, 50, None, temperature=1.0, seed=seed, top_k=3) as chooser:
            return [chooser.choose(logits()) for _ in range(200)]

    first = draws(1)
    assert first == draws(1)
    assert set(first) <= {3, 7, 11} and len(set(first)) == 3


def test_top_p_keeps_the_nucleus():
    values = np.full(50, -20.0, dtype=np.float32)
    values[5] = 10.0
    with TokenChooser(None, 50, None, temperature=1.0, seed=3, top_p=0.9) as chooser:
        assert {chooser.choose(values) for _ in range(50)} == {5}
