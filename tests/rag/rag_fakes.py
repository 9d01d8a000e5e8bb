"""A deterministic bag-of-words embedder so store tests run without torch."""

from __future__ import annotations

import hashlib
from collections.abc import Sequence

import numpy as np

from policyllm.rag import Embedder


class WordEmbedder(Embedder):
    """Each word hashes to one of 64 dimensions; counts calls to encode_batch."""

    model_id = "fake-words"

    def __init__(self, **kwargs) -> None:
        super().__init__(**kwargs)
        self.encoded: list[str] = []

    def encode_batch(self, texts: Sequence[str]) -> np.ndarray:
        self.encoded.extend(texts)
        out = np.zeros((len(texts), 64), dtype=np.float32)
        for row, text in enumerate(texts):
            for word in text.lower().replace(",", " ").replace(".", " ").split():
                out[row, int(hashlib.md5(word.encode()).hexdigest(), 16) % 64] += 1.0
        return out
