"""The inputs of a drive: instructions at simulated times and scheduled profile reloads."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from ..spec import Profile

__all__ = ["ScheduledInstruction", "ProfileReload", "parse_instruction", "DEFAULT_INSTRUCTIONS"]

# The default drive script: two instructions the behaviour library knows, one it has no
# behaviour for (unmatched: the model judges each window, so the summary shows model calls),
# and a reverse.
DEFAULT_INSTRUCTIONS = ("t=0:Drive normally", "t=8:Stay in the middle of the track",
                        "t=16:Steer smoothly through the corners",
                        "t=24:Reverse the car at -1 m/s")


@dataclass(frozen=True)
class ScheduledInstruction:
    """A person's instruction that arrives at simulated time ``t_s``."""

    t_s: float  # [s]
    text: str


def parse_instruction(spec: str) -> ScheduledInstruction:
    """``"t=20:Reverse the car"`` -> (20 s, "Reverse the car"); plain text arrives at t = 0.

    Raises ValueError for an empty text or a time that is not a finite, non-negative number.
    """
    text = spec.strip()
    t_s = 0.0
    if text.lower().startswith("t="):
        head, sep, rest = text[2:].partition(":")
        if not sep:
            raise ValueError(f"{spec!r}: write t=SECONDS:INSTRUCTION, e.g. 't=20:Reverse the car'")
        try:
            t_s = float(head.strip().rstrip("s"))
        except ValueError:
            raise ValueError(f"{spec!r}: {head!r} is not a time in seconds") from None
        text = rest.strip()
    if not math.isfinite(t_s) or t_s < 0:
        raise ValueError(f"{spec!r}: the time must be a finite number of seconds >= 0")
    if not text:
        raise ValueError(f"{spec!r}: the instruction text is empty")
    return ScheduledInstruction(t_s, text)


@dataclass(frozen=True)
class ProfileReload:
    """Reload the profile at simulated time ``t_s``: a file (None: the built-in default),
    read through the pipeline's ``profile_loader``, or a callable that returns a Profile (or
    raises SpecError)."""

    t_s: float
    source: str | Path | Callable[[], Profile] | None = None
