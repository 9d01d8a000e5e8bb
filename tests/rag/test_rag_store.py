"""Retrieval over memories with a fake embedder; the content-hash disk cache."""

from __future__ import annotations

import numpy as np
import pytest
from rag_fakes import WordEmbedder

from policyllm.rag import (
    EmbedderUnavailable,
    EmbeddingCache,
    Memory,
    MemoryStore,
    SentenceTransformerEmbedder,
    VectorIndex,
    default_cache_dir,
)

MEMORIES = [
    Memory("mpc", "margin", "raise the margin to keep off the walls",
           ("stay away from the walls",), {"track_safety_margin": "high"}),
    Memory("mpc", "speed", "set v_max to the asked speed", ("drive at a given speed",)),
    Memory("mpc", "reverse", "negative v_max drives backwards", ("drive backwards",)),
    Memory("hints", "walls", "below 0.4 m the car is close to a wall", ("close to a wall",)),
]


def store(tmp_path) -> MemoryStore:
    return MemoryStore(MEMORIES, WordEmbedder(cache_dir=tmp_path))


def test_search_ranks_by_similarity_and_filters_kind(tmp_path):
    hits = store(tmp_path).search("stay away from the walls", "mpc", k=2)
    assert [h.item.id for h in hits] == ["margin", hits[1].item.id]
    assert hits[0].score >= hits[1].score
    assert hits[0].score == pytest.approx(1.0, abs=1e-6)  # the phrase itself
    assert all(h.item.kind == "mpc" for h in hits)
    assert store(tmp_path).search("close to a wall", "hints", k=5)[0].item.id == "walls"
    mixed = store(tmp_path).search("walls", None, k=10)
    assert len(mixed) == 4 and mixed == sorted(mixed, key=lambda h: -h.score)


def test_k_zero_and_unknown_kind(tmp_path):
    assert store(tmp_path).search("anything", "mpc", k=0) == []
    with pytest.raises(ValueError, match="unknown memory kind"):
        store(tmp_path).search("x", "rules", 1)  # type: ignore[arg-type]


def test_item_scores_its_best_text():
    embedder = WordEmbedder(use_disk_cache=False)
    index = VectorIndex(["a", "b"], [("red car", "blue boat"), "green tree"], embedder)
    assert index.search("blue boat", 1)[0].item == "a"
    assert index.search("green tree", 1)[0].item == "b"
    with pytest.raises(ValueError):
        VectorIndex(["a"], [()], embedder)


def test_embeddings_are_cached_on_disk_by_content(tmp_path):
    first = WordEmbedder(cache_dir=tmp_path)
    vectors = first.embed(["alpha beta", "gamma"])
    assert first.encoded == ["alpha beta", "gamma"]
    second = WordEmbedder(cache_dir=tmp_path)
    again = second.embed(["gamma", "alpha beta", "delta"])
    assert second.encoded == ["delta"]  # only the new text is computed
    np.testing.assert_allclose(again[1], vectors[0])
    np.testing.assert_allclose(np.linalg.norm(again, axis=1), 1.0, rtol=1e-6)


def test_cache_keys_depend_on_model_and_text(tmp_path):
    a = EmbeddingCache("model-a", tmp_path)
    b = EmbeddingCache("model-b", tmp_path)
    assert a.key("x") != a.key("y") and a.key("x") != b.key("x")
    a.put("x", np.ones(3))
    assert b.get("x") is None
    np.testing.assert_allclose(a.get("x"), np.ones(3))


def test_damaged_cache_file_is_recomputed(tmp_path):
    embedder = WordEmbedder(cache_dir=tmp_path)
    embedder.embed(["alpha"])
    cache = embedder.cache
    path = cache._path(cache.key("alpha"))
    path.write_bytes(b"not numpy")
    embedder.encoded.clear()
    embedder.embed(["alpha"])
    assert embedder.encoded == ["alpha"]


def test_cache_dir_env_override(monkeypatch, tmp_path):
    monkeypatch.setenv("POLICYLLM_CACHE_DIR", str(tmp_path / "c"))
    assert default_cache_dir() == tmp_path / "c"
    monkeypatch.delenv("POLICYLLM_CACHE_DIR")
    assert default_cache_dir().name == "policyllm"


def test_query_vectors_are_memoised(tmp_path):
    embedder = WordEmbedder(cache_dir=tmp_path)
    embedder.embed_query("stop")
    embedder.embed_query("stop")
    assert embedder.encoded == ["stop"]
    embedder.clear_query_cache()
    embedder.embed_query("stop")
    assert embedder.encoded == ["stop", "stop"]


def test_missing_model_directory_is_embedder_unavailable(tmp_path):
    with pytest.raises(EmbedderUnavailable, match="no sentence-transformers model"):
        SentenceTransformerEmbedder(tmp_path)


@pytest.mark.slow  # imports sentence-transformers (torch)
def test_broken_model_files_are_embedder_unavailable(tmp_path):
    (tmp_path / "modules.json").write_text("[not json")
    embedder = SentenceTransformerEmbedder(tmp_path, use_disk_cache=False)
    with pytest.raises(EmbedderUnavailable, match="cannot load"):
        embedder.embed(["x"])
