"""State windows from the simulator's car states (the decision stage's input)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..sim.track import Track
from ..sim.vehicle import CarState
from ..state import StateWindow

__all__ = ["window_from_states", "clean_window"]


def window_from_states(states: Sequence[CarState], samples: int, track: Track | None = None
                       ) -> StateWindow:
    """A LLMxRobot state window of ``samples`` evenly spaced states (oldest first).

    ``d_pos`` is the centerline offset; with ``track`` the racing-line offset goes to
    ``d_race``. Flags hold when any chosen sample has them.
    """
    if len(states) < 1:
        raise ValueError("no states to build a window from")
    count = min(samples, len(states))
    index = np.unique(np.linspace(0, len(states) - 1, count).round().astype(int))
    picked = [states[i] for i in index]
    channels: dict[str, list[float]] = {
        "s_pos": [s.s_pos for s in picked],
        "d_pos": [s.d_pos for s in picked],
        "s_speed": [s.s_speed for s in picked],
        "d_speed": [s.d_speed for s in picked],
        "d_left": [s.d_left for s in picked],
        "d_right": [s.d_right for s in picked],
    }
    if track is not None:
        channels["d_race"] = [float(track.raceline.to_frenet(s.x, s.y)[1]) for s in picked]
    return StateWindow(
        picked[-1].time - picked[0].time,
        channels,
        reversing=any(s.reversing for s in picked),
        crashed=any(s.crashed for s in picked),
        facing_wall=any(s.facing_wall for s in picked),
    )


def clean_window(states: Sequence[CarState], window_s: float, samples: int,
                 track: Track | None = None) -> StateWindow | None:
    """The sanitized window of ``states`` (the last ``window_s`` seconds of a drive), or None
    while the drive is shorter than one window or the window is unusable."""
    if not states or states[-1].time < window_s - 1e-9:
        return None
    return window_from_states(states, samples, track).sanitize(min_samples=2).window
