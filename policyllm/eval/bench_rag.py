"""Retrieval latency: the first load, then per-query time with the query embedded fresh."""

from __future__ import annotations

import statistics
import time
from typing import Any

import numpy as np

from ..rag.store import MemoryStore

__all__ = ["bench_retrieval", "BENCH_QUERIES"]

BENCH_QUERIES = (
    "stay away from the walls",
    "drive on the centerline",
    "reverse the car at -1 m/s",
    "drive smoothly",
    "drive at 1.25 m/s",
    "don't move",
    "follow the racing line",
    "go faster",
    "stop weaving from side to side",
    "is the car close to the left wall",
    "the car seems to be stopped",
    "brake gently",
)


def bench_retrieval(store: MemoryStore, queries: int = 50, k: int = 3) -> dict[str, Any]:
    """Time ``queries`` searches (the in-memory query cache is cleared before each, so every
    query is embedded) after a first, untimed-for-latency load."""
    t0 = time.perf_counter()
    store.warm()
    store.search(BENCH_QUERIES[0], "mpc", k)
    first_load_s = time.perf_counter() - t0
    fresh: list[float] = []
    for i in range(queries):
        text = BENCH_QUERIES[i % len(BENCH_QUERIES)]
        kind = "mpc" if i % 2 == 0 else "hints"
        store.embedder.clear_query_cache()
        start = time.perf_counter()
        store.search(text, kind, k)  # type: ignore[arg-type]
        fresh.append((time.perf_counter() - start) * 1000.0)
    repeat: list[float] = []
    for i in range(queries):
        start = time.perf_counter()
        store.search(BENCH_QUERIES[i % len(BENCH_QUERIES)], "mpc", k)
        repeat.append((time.perf_counter() - start) * 1000.0)
    return {
        "first_load_s": first_load_s,
        "n": queries,
        "k": k,
        "memories": len(store.memories()),
        "mean_ms": statistics.fmean(fresh),
        "p50_ms": float(np.percentile(fresh, 50)),
        "p99_ms": float(np.percentile(fresh, 99)),
        "max_ms": max(fresh),
        "repeat_p50_ms": float(np.percentile(repeat, 50)),
        "embedder": store.embedder.model_id,
    }
