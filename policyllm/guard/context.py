"""The guard's feasibility context: built from the simulator's car state and track, from a
state window, or from a JSON object; and the track-level limits a context carries."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np

from ..spec import MPCSettings, Profile
from ..state import StateWindow, windows_from_json
from .feasibility import FeasibilityContext

if TYPE_CHECKING:  # policyllm.sim imports the MPC; the context only reads its fields
    from ..mpc.linearise import HorizonPlan
    from ..sim.track import Track
    from ..sim.vehicle import CarState

__all__ = [
    "context_from_window",
    "context_from_json",
    "feasibility_context",
    "track_limits",
    "CONTEXT_FIELDS",
    "CORRIDOR_BUFFER_M",
    "MIN_BRAKE_MPS2",
    "MIN_MARGIN_M",
]

CONTEXT_FIELDS = ("speed_mps", "lateral_offset_m", "half_width_left_m", "half_width_right_m")
_OPTIONAL_FIELDS = ("horizon", "dt_s", "max_lateral_speed_mps")
CORRIDOR_BUFFER_M = 0.05  # corridor the guard leaves at the narrowest point of the track [m]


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


MIN_BRAKE_MPS2 = 1.0  # braking a committed set must keep available [m/s^2]
MIN_MARGIN_M = 0.05  # smallest wall margin: the plan never runs along the wall [m]


def track_limits(track: Track) -> dict[str, float]:
    """The guard's track-level limits: the slowest speed of the track's reference profile
    (the MPC never plans faster than that profile unless v_min lifts it), the braking a set
    must keep, the racing line's sharpest curvature and the smallest safety margin (see
    :class:`~policyllm.guard.FeasibilityContext`). Without them the declared space admits
    sets that cannot brake or that force a corner speed the car cannot hold."""
    return {"speed_limit_mps": float(np.min(track.v_ref)), "min_brake_mps2": MIN_BRAKE_MPS2,
            "max_curvature_radpm": float(np.max(np.abs(track.raceline.kappa))),
            "min_margin_m": MIN_MARGIN_M}


def feasibility_context(profile: Profile, track: Track, state: CarState,
                        limits: bool = True, plan: HorizonPlan | None = None
                        ) -> FeasibilityContext:
    """The guard's view of the car: its speed and offset now, and the *narrowest* half-widths
    of the whole track, shrunk by half the car and :data:`CORRIDOR_BUFFER_M`.

    The narrowest widths make the check conservative on purpose: a committed
    ``track_safety_margin`` then leaves a corridor everywhere on the track, not only here.
    ``limits`` adds :func:`track_limits` (on by default); ``plan`` (the MPC's
    ``horizon_plan()``) lets the horizon feasibility problem linearise along the MPC's plan.
    """
    center = track.centerline
    shrink = 0.5 * profile.mpc.car_width_m + CORRIDOR_BUFFER_M
    left = max(float(np.min(center.d_left)) - shrink, 1e-3)
    right = max(float(np.min(center.d_right)) - shrink, 1e-3)
    speed = state.v if math.isfinite(state.v) else 0.0
    offset = state.d_pos if math.isfinite(state.d_pos) else 0.0
    return FeasibilityContext.from_mpc(
        profile.mpc, speed_mps=float(speed), lateral_offset_m=float(offset),
        half_width_left_m=left, half_width_right_m=right,
        **(track_limits(track) if limits else {}), plan=plan,
    )
