"""On-disk cache of embeddings keyed by the hash of (embedder id, text)."""

from __future__ import annotations

import hashlib
import logging
import os
from pathlib import Path

import numpy as np

__all__ = ["default_cache_dir", "EmbeddingCache", "CACHE_ENV"]

CACHE_ENV = "POLICYLLM_CACHE_DIR"
log = logging.getLogger(__name__)


def default_cache_dir() -> Path:
    """``$POLICYLLM_CACHE_DIR`` or ``~/.cache/policyllm``."""
    override = os.environ.get(CACHE_ENV)
    if override:
        return Path(override).expanduser()
    return Path.home() / ".cache" / "policyllm"


class EmbeddingCache:
    """One ``.npy`` file per text under ``<root>/embeddings/<model>/``; writes are atomic."""

    def __init__(self, model_id: str, root: Path | None = None) -> None:
        slug = "".join(c if c.isalnum() or c in "-_." else "_" for c in model_id)
        self.dir = (root or default_cache_dir()) / "embeddings" / slug
        self.model_id = model_id

    def key(self, text: str) -> str:
        return hashlib.sha256(f"{self.model_id}\0{text}".encode()).hexdigest()

    def _path(self, key: str) -> Path:
        return self.dir / key[:2] / f"{key}.npy"

    def get(self, text: str) -> np.ndarray | None:
        """The cached vector, or None (a damaged file counts as missing and is logged)."""
        path = self._path(self.key(text))
        if not path.is_file():
            return None
        try:
            vector = np.load(path, allow_pickle=False)
        except (OSError, ValueError) as exc:
            log.warning("ignoring unreadable embedding cache file %s: %s", path, exc)
            return None
        return vector if vector.ndim == 1 else None

    def put(self, text: str, vector: np.ndarray) -> None:
        """Store a vector; a read-only or full disk only logs a warning."""
        path = self._path(self.key(text))
        tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            with open(tmp, "wb") as handle:
                np.save(handle, np.asarray(vector, dtype=np.float32), allow_pickle=False)
            os.replace(tmp, path)
        except OSError as exc:
            log.warning("cannot write the embedding cache at %s: %s", path, exc)
            tmp.unlink(missing_ok=True)
