"""Top-k retrieval over memories (or any texts) by cosine similarity of embeddings."""

from __future__ import annotations

import threading
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Generic, TypeVar

import numpy as np

from ..spec import MemorySettings, ParameterSpace
from .embedder import Embedder, default_embedder
from .memory import MEMORY_KINDS, Memory, MemoryKind, load_memories

__all__ = ["Retrieved", "VectorIndex", "MemoryStore"]

T = TypeVar("T")


@dataclass(frozen=True)
class Retrieved(Generic[T]):
    """A retrieved item and its cosine similarity to the query (higher is closer)."""

    item: T
    score: float

    @property
    def memory(self) -> T:
        """Alias of ``item`` for memory searches."""
        return self.item


class VectorIndex(Generic[T]):
    """Items with one or more texts each; ``search`` returns the k items nearest to a query.

    An item scores the best cosine similarity over its texts. The embeddings are computed on
    first search (from the disk cache when it has them).
    """

    def __init__(self, items: Sequence[T], texts: Sequence[str | Sequence[str]],
                 embedder: Embedder) -> None:
        if len(items) != len(texts):
            raise ValueError("items and texts must have the same length")
        self.items = list(items)
        self.texts: list[tuple[str, ...]] = [(t,) if isinstance(t, str) else tuple(t)
                                             for t in texts]
        if any(not t for t in self.texts):
            raise ValueError("every item needs at least one text")
        self.embedder = embedder
        self._flat = [text for group in self.texts for text in group]
        self._owner = np.repeat(np.arange(len(self.texts)), [len(g) for g in self.texts])
        self._matrix: np.ndarray | None = None
        self._lock = threading.Lock()

    def _ensure(self) -> np.ndarray:
        with self._lock:
            if self._matrix is None:
                self._matrix = self.embedder.embed(self._flat)
            return self._matrix

    def warm(self) -> None:
        """Embed the items now (load the model, fill the cache)."""
        self._ensure()

    def search(self, query: str, k: int = 3) -> list[Retrieved[T]]:
        if k <= 0 or not self.items:
            return []
        matrix = self._ensure()
        per_text = matrix @ self.embedder.embed_query(query)
        scores = np.full(len(self.items), -np.inf, dtype=np.float32)
        np.maximum.at(scores, self._owner, per_text)
        k = min(k, len(self.items))
        top = np.argpartition(-scores, k - 1)[:k]
        top = top[np.argsort(-scores[top], kind="stable")]
        return [Retrieved(self.items[i], float(scores[i])) for i in top]


class MemoryStore:
    """Hints and MPC memories with one index per kind."""

    def __init__(self, memories: Sequence[Memory], embedder: Embedder | None = None) -> None:
        self.embedder = embedder if embedder is not None else default_embedder()
        self._by_kind = {kind: [m for m in memories if m.kind == kind] for kind in MEMORY_KINDS}
        self._indexes = {
            kind: VectorIndex(items, [m.search_texts for m in items], self.embedder)
            for kind, items in self._by_kind.items()
        }

    @classmethod
    def from_settings(
        cls,
        settings: MemorySettings | None = None,
        space: ParameterSpace | None = None,
        embedder: Embedder | None = None,
    ) -> MemoryStore:
        """Built-in memories plus the profile's files (moves checked against ``space``)."""
        return cls(load_memories(settings, space), embedder)

    def memories(self, kind: MemoryKind | None = None) -> list[Memory]:
        if kind is None:
            return [m for k in MEMORY_KINDS for m in self._by_kind[k]]
        return list(self._by_kind[kind])

    def warm(self) -> None:
        """Load the embedder and embed every memory now."""
        for index in self._indexes.values():
            index.warm()

    def search(self, query: str, kind: MemoryKind | None = None, k: int = 3
               ) -> list[Retrieved[Memory]]:
        """The k memories nearest to ``query`` (of one kind, or of all kinds)."""
        if kind is not None:
            if kind not in self._indexes:
                raise ValueError(f"unknown memory kind {kind!r}; known: {', '.join(MEMORY_KINDS)}")
            return self._indexes[kind].search(query, k)
        hits = [h for index in self._indexes.values() for h in index.search(query, k)]
        return sorted(hits, key=lambda h: -h.score)[:k]
