"""The compact state-window text of the decision prompt (the judge's view of the car).

A small model reads every prompt token at a few hundred tokens/s on a CPU, and digits are single
tokens, so the window is shown as a few aggregates per channel instead of every sample:

    s_speed 1.23, d_speed 0.02, s_pos +3.1
    d_pos -0.05, min -0.41, max 0.38, sign changes 3
    d_left 0.81, d_right 0.79, max |d_left-d_right| 0.25
    Flags: none

The first number on a line is the channel's mean over the window; ``s_pos`` is the distance
driven in it (last minus first sample, negative when going backwards). These are the figures
every decision check reads (mean speeds, the racing-line offset's mean, extremes and sign
changes, the wall distances and their largest difference, the flags), rounded to 2 decimals
with trailing zeros dropped. The system prompt explains the lines once; it never changes, so
llama.cpp reuses its evaluated prefix.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np

from ..state.features import sign_changes

__all__ = ["WINDOW_LEGEND", "window_lines", "compact_number"]

WINDOW_LEGEND = (
    "The state lines give means over the recent window: s_speed (along the track) and "
    "d_speed (sideways) in m/s; s_pos: metres driven in the window (negative: backwards); "
    "d_pos: offset from the racing line in m (left positive) with its min, max and how often "
    "it changed sign; d_left, d_right: distance to the left and right wall in m, and their "
    "largest difference. Flags lists reversing, crashed or facing_wall when set."
)
"""What the window lines mean (part of the fixed system prompt)."""

_SPEEDS = ("s_speed", "d_speed")
_WALLS = ("d_left", "d_right")
_KNOWN = frozenset({"s_pos", "d_pos", *_SPEEDS, *_WALLS})


def compact_number(value: float, decimals: int = 2) -> str:
    """``value`` rounded to ``decimals``, trailing zeros dropped (1.20 -> 1.2, -0.00 -> 0)."""
    if not math.isfinite(value):
        return "nan" if math.isnan(value) else ("inf" if value > 0 else "-inf")
    text = f"{value:.{decimals}f}"
    if "." in text:
        text = text.rstrip("0").rstrip(".")
    return "0" if text in ("-0", "") else text


def _mean(samples: Sequence[float]) -> float:
    return float(np.mean(samples)) if len(samples) else math.nan


def window_lines(window: Mapping[str, Sequence[float]],
                 flags: Mapping[str, bool] | None = None, decimals: int = 2) -> list[str]:
    """The window as a few compact lines (see the module docstring).

    ``window``: channel -> samples, oldest first, in the LLMxRobot names (``s_pos``, ``d_pos``
    = offset from the racing line, ``s_speed``, ``d_speed``, ``d_left``, ``d_right``); any
    other channel gets a line ``name mean, min, max``. Missing channels are left out.
    """
    values = {name: [float(v) for v in samples] for name, samples in window.items()}

    def num(value: float) -> str:
        return compact_number(value, decimals)

    lines: list[str] = []
    motion = [f"{name} {num(_mean(values[name]))}" for name in _SPEEDS if values.get(name)]
    if values.get("s_pos"):
        s = values["s_pos"]
        driven = s[-1] - s[0]
        motion.append("s_pos " + ("+" if driven >= 0 and num(driven) != "0" else "")
                      + num(driven))
    if motion:
        lines.append(", ".join(motion))
    d = values.get("d_pos")
    if d:
        lines.append(f"d_pos {num(_mean(d))}, min {num(min(d))}, max {num(max(d))}, "
                     f"sign changes {sign_changes(d)}")
    walls = [f"{name} {num(_mean(values[name]))}" for name in _WALLS if values.get(name)]
    if values.get("d_left") and values.get("d_right"):
        gap = max(abs(a - b) for a, b in zip(values["d_left"], values["d_right"], strict=False))
        walls.append(f"max |d_left-d_right| {num(gap)}")
    if walls:
        lines.append(", ".join(walls))
    for name, samples in values.items():
        if name not in _KNOWN and samples:
            lines.append(f"{name} {num(_mean(samples))}, min {num(min(samples))}, "
                         f"max {num(max(samples))}")
    if flags is not None:
        raised = [name for name, value in flags.items() if value]
        lines.append("Flags: " + (", ".join(raised) if raised else "none"))
    return lines
