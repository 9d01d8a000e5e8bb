"""Build a :class:`FeasibilityContext` from what the car reports (a state window or a dict)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from ..spec import MPCSettings
from ..state import StateWindow, windows_from_json
from .feasibility import FeasibilityContext

__all__ = ["context_from_window", "context_from_json", "CONTEXT_FIELDS"]

CONTEXT_FIELDS = ("speed_mps", "lateral_offset_m", "half_width_left_m", "half_width_right_m")
_OPTIONAL_FIELDS = ("horizon", "dt_s", "max_lateral_speed_mps")


def context_from_window(window: StateWindow, mpc: MPCSettings) -> FeasibilityContext:
    """The context at the window's latest clean sample.

    ``d_pos`` is the offset from the centerline (left positive) and ``d_left``/``d_right`` the
    car's distances to the walls, so the half-widths are ``d_left + d_pos`` and
    ``d_right - d_pos``. Raises ValueError when no sample is usable or the widths are not
    positive (the car reports itself beyond a wall).
    """
    clean = window.sanitize(min_samples=1)
    if clean.window is None:
        raise ValueError("the state window has no usable sample: " + "; ".join(clean.problems))
    last = clean.window
    d_pos = last.d_pos[-1]
    return FeasibilityContext.from_mpc(
        mpc,
        speed_mps=last.s_speed[-1],
        lateral_offset_m=d_pos,
        half_width_left_m=last.d_left[-1] + d_pos,
        half_width_right_m=last.d_right[-1] - d_pos,
    )


def context_from_json(data: Any, mpc: MPCSettings) -> FeasibilityContext:
    """A context from parsed JSON: an object with the context's own fields
    (``speed_mps``, ``lateral_offset_m``, ``half_width_left_m``, ``half_width_right_m``, and
    optionally ``horizon``, ``dt_s``, ``max_lateral_speed_mps``), or LLMxRobot state windows
    (the last sample of the last window is used). Raises ValueError on anything else."""
    if isinstance(data, Mapping) and any(name in data for name in CONTEXT_FIELDS):
        missing = [name for name in CONTEXT_FIELDS if name not in data]
        if missing:
            raise ValueError(f"the context lacks {', '.join(missing)}")
        unknown = sorted(set(data) - set(CONTEXT_FIELDS) - set(_OPTIONAL_FIELDS))
        if unknown:
            raise ValueError(f"unknown context field(s): {', '.join(unknown)}")
        fields = {name: data[name] for name in CONTEXT_FIELDS}
        extra = {name: data[name] for name in ("max_lateral_speed_mps",) if name in data}
        context = FeasibilityContext.from_mpc(mpc, **fields, **extra)
        if "horizon" in data or "dt_s" in data:
            context = FeasibilityContext(
                **{**context.__dict__, **{k: data[k] for k in ("horizon", "dt_s") if k in data}}
            )
        return context
    windows = windows_from_json(data)
    if not windows:
        raise ValueError("the state file holds no window")
    return context_from_window(windows[-1], mpc)
