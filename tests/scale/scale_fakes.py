"""Fake episode workers for the runner's unit tests (no model, no simulator)."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path


@dataclass(frozen=True)
class FakeEpisode:
    index: int
    value: int


class FakeSquareWorker:
    """Squares the episode's value; fails on a negative value; fails once on value 13
    (the first attempt leaves a marker file in ``marker_dir``, seen by every process)."""

    def __init__(self, marker_dir: str) -> None:
        self.marker_dir = Path(marker_dir)

    def run(self, episode: FakeEpisode) -> dict:
        if episode.value < 0:
            raise ValueError(f"negative value {episode.value}")
        if episode.value == 13:
            marker = self.marker_dir / f"seen-{episode.index}"
            if not marker.exists():
                marker.write_text("1")
                raise RuntimeError("flaky first attempt")
        return {"square": episode.value ** 2, "pid": os.getpid()}
