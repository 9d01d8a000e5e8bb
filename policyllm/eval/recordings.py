"""Labelled windows sliced out of recorded drives (real robot-stack streams, 10 Hz).

A recording is one JSON object of equal-length arrays (``s_pos``, ``d_pos``, ``s_speed``,
``d_speed``, ``d_left``, ``d_right``), as in ``../shared/data/robot_states/``. Windows of 0.5,
1.0, 1.5 and 2.0 s (5, 10, 15, 20 samples, in turn) are cut one after the other; ``reversing``
is set when the window's mean s_speed is below -0.1 m/s, as the reference project did. Each
window keeps the recording's name as its ``situation``; labels come from the checks at
evaluation time, like every LLMxRobot dataset.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..state import CHANNELS, StateFormatError, StateWindow, write_windows
from .checks import PAPER_CHECKS, PROJECT_CHECKS

__all__ = ["RECORDING_RATE_HZ", "WINDOW_SAMPLES", "slice_recording", "write_from_recordings"]

RECORDING_RATE_HZ = 10.0  # [Hz]
WINDOW_SAMPLES = (5, 10, 15, 20)  # samples per window, used in turn (0.5-2 s at 10 Hz)
REVERSING_SPEED = -0.1  # [m/s] mean s_speed below this sets the reversing flag


def slice_recording(path: Path, samples: Sequence[int] = WINDOW_SAMPLES) -> list[StateWindow]:
    """Consecutive windows of one recording; StateFormatError names a malformed file."""
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise StateFormatError(f"{path}: cannot read the recording: {exc}") from None
    if not isinstance(data, dict) or any(name not in data for name in CHANNELS):
        raise StateFormatError(f"{path}: needs an object with arrays {', '.join(CHANNELS)}")
    lengths = {len(data[name]) for name in CHANNELS}
    if len(lengths) != 1:
        raise StateFormatError(f"{path}: channels have different lengths {sorted(lengths)}")
    total = lengths.pop()
    windows: list[StateWindow] = []
    start, turn = 0, 0
    while start + samples[turn % len(samples)] <= total:
        n = samples[turn % len(samples)]
        channels = {name: [float(v) for v in data[name][start:start + n]] for name in CHANNELS}
        reversing = bool(np.mean(channels["s_speed"]) < REVERSING_SPEED)
        windows.append(StateWindow(n / RECORDING_RATE_HZ, channels, reversing=reversing,
                                   extras={"situation": path.stem, "start_sample": start}))
        start += n
        turn += 1
    return windows


def write_from_recordings(source: Path, out_dir: Path) -> dict[str, Any]:
    """Slice every ``*.json`` recording of ``source`` into ``out_dir/<name>.json`` and write a
    manifest with the counts and how often each check holds (paper and project)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    files: dict[str, int] = {}
    every: list[StateWindow] = []
    for path in sorted(source.glob("*.json")):
        windows = slice_recording(path)
        if windows:
            write_windows(out_dir / path.name, windows)
            files[path.name] = len(windows)
            every.extend(windows)
    if not every:
        raise StateFormatError(f"{source}: no recordings (*.json) with enough samples")
    manifest = {
        "source": str(source), "windows": len(every), "files": files,
        "positive_rate": {
            checks: {c.key: round(sum(c(w) for w in every) / len(every), 4) for c in chosen}
            for checks, chosen in (("paper", PAPER_CHECKS), ("project", PROJECT_CHECKS))},
    }
    (out_dir / "manifest.json").write_text(json.dumps(manifest, indent=2) + "\n",
                                           encoding="utf-8")
    return manifest
