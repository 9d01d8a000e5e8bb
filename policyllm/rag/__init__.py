"""Retrieval: the packaged sentence embedder, memory files, and top-k search with a disk cache."""

from .cache import CACHE_ENV, EmbeddingCache, default_cache_dir
from .embedder import (
    Embedder,
    EmbedderUnavailable,
    SentenceTransformerEmbedder,
    builtin_embedder_path,
    default_embedder,
)
from .memory import (
    FROM_INSTRUCTION,
    MEMORY_KINDS,
    MOVE_KEYWORDS,
    Memory,
    MemoryKind,
    builtin_memory_files,
    load_memories,
    load_memory_file,
    move_problems,
    resolve_move,
)
from .store import MemoryStore, Retrieved, VectorIndex

__all__ = [
    "CACHE_ENV",
    "EmbeddingCache",
    "default_cache_dir",
    "Embedder",
    "EmbedderUnavailable",
    "SentenceTransformerEmbedder",
    "builtin_embedder_path",
    "default_embedder",
    "FROM_INSTRUCTION",
    "MEMORY_KINDS",
    "MOVE_KEYWORDS",
    "Memory",
    "MemoryKind",
    "builtin_memory_files",
    "load_memories",
    "load_memory_file",
    "move_problems",
    "resolve_move",
    "MemoryStore",
    "Retrieved",
    "VectorIndex",
]
