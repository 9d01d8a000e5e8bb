"""The one builder of the guard's feasibility context.

Every road to a review builds its :class:`FeasibilityContext` here: ``policyllm drive`` (the
pipeline, from the state window it judges), ``policyllm tune --state`` (a state file),
``eval control`` (the start state) and the safety soak (which drives through the pipeline).
The caution is the same on every road:

- the car reports its speed along the line (``s_speed``), its offset from the centerline
  (``d_pos``, left positive) and its distances to the walls (``d_left``/``d_right``), so the
  half-widths of the track where it is are ``d_left + d_pos`` and ``d_right - d_pos``;
- the half-widths shrink by half the car's width and :data:`CORRIDOR_BUFFER_M`, since the car
  touches the wall with its side, not with its centre;
- with a track known and the car's arc length ``s_pos`` given, the horizon problem is posed
  along the track's own corridor ahead of the car (:func:`track_corridor_plan`: the half-widths
  and curvature of the centerline at the stages the car reaches at its speed), not along
  straight walls; and the track's limits (:func:`track_limits`) come along, among them the
  largest margin that still leaves :data:`MIN_CORRIDOR_WIDTH_M` of corridor at the track's
  narrowest point, so a committed ``track_safety_margin`` leaves a corridor everywhere on the
  track, not only here;
- the car's grip (``MPCSettings.max_lateral_accel_mps2``, mu * g of the simulated car unless the
  profile says otherwise) bounds ``lateral_accel_upper``: a plan that corners harder than the
  tyres allow slides into the wall;
- with ``rollout`` (for a judged window, the road of ``drive``, as the profile's
  ``mpc.rollout_check`` says; opt-in for a bare car state, whose callers review thousands of
  proposals) the context also carries the car's pose
  (:class:`~policyllm.guard.rollout.CarStart`) and the track's shared
  :class:`~policyllm.guard.rollout.RolloutCheck`: the guard then drives a candidate set in
  closed loop on the simulated dynamic car before it commits it.

An explicit context object in JSON (``speed_mps``, ``half_width_left_m`` ...) is the guard's
own input and is taken as given.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np

from ..spec import MPCSettings, SimSettings
from ..state import StateWindow, windows_from_json
from .feasibility import FLOOR_CORRIDOR_WIDTH_M, MIN_CORRIDOR_WIDTH_M, FeasibilityContext
from .rollout import CarStart, rollout_check_for

if TYPE_CHECKING:  # policyllm.sim imports the MPC; the context only reads its fields
    from ..mpc.linearise import HorizonPlan
    from ..sim.track import Track
    from ..sim.vehicle import CarState

__all__ = [
    "context_from_reading",
    "context_from_window",
    "context_from_car",
    "context_from_json",
    "car_start",
    "track_limits",
    "track_corridor_plan",
    "CONTEXT_FIELDS",
    "CORRIDOR_BUFFER_M",
    "MIN_BRAKE_MPS2",
    "MIN_MARGIN_M",
    "MIN_CORRIDOR_WIDTH_M",
    "narrow_track_corridor_m",
]

CONTEXT_FIELDS = ("speed_mps", "lateral_offset_m", "half_width_left_m", "half_width_right_m")
_OPTIONAL_FIELDS = ("horizon", "dt_s", "max_lateral_speed_mps")
CORRIDOR_BUFFER_M = 0.05  # corridor the guard leaves beyond half the car's width [m]
MIN_HALF_WIDTH_M = 1e-3  # a shrunk half-width never goes below this [m]
MIN_BRAKE_MPS2 = 1.0  # braking a committed set must keep available [m/s^2]
MIN_MARGIN_M = 0.10  # smallest wall margin: the plan never runs along the wall; the real
# car tracks the kinematic plan with errors of several cm (the eval safety soak on the
# single-track car crashed with 0.05 m and zero lateral weights) [m]
MARGIN_PER_SPEED_S = 0.01  # the smallest margin grows by 1 cm per m/s allowed [m per m/s]
REVERSE_PLAN_MPS = 1.0  # the speed a reverse nominal plan backs up at [m/s]
PLAN_RAMP_MPS2 = 1.0  # how a slow car's nominal plan speeds up [m/s^2]


def _shrink_m(mpc: MPCSettings) -> float:
    """What the guard takes off each wall: half the car's width and the buffer [m]."""
    return 0.5 * mpc.car_width_m + CORRIDOR_BUFFER_M


def track_limits(track: Track, mpc: MPCSettings | None = None) -> dict[str, float]:
    """The guard's track-level limits: the slowest speed of the track's reference profile
    (the MPC never plans faster than that profile unless v_min lifts it), the braking a set
    must keep, the racing line's sharpest curvature, the smallest safety margin and, with
    ``mpc`` (for the car's width), the largest margin that leaves
    :data:`MIN_CORRIDOR_WIDTH_M` of corridor where the track is narrowest (see
    :class:`~policyllm.guard.FeasibilityContext`). Without them the declared space admits
    sets that cannot brake, that force a corner speed the car cannot hold, or whose margin
    closes the track somewhere ahead."""
    limits = {"speed_limit_mps": float(np.min(track.v_ref)), "min_brake_mps2": MIN_BRAKE_MPS2,
              "max_curvature_radpm": float(np.max(np.abs(track.raceline.kappa))),
              "min_margin_m": MIN_MARGIN_M, "margin_per_speed_s": MARGIN_PER_SPEED_S}
    if mpc is not None:
        center = track.centerline
        width = float(np.min(center.d_left + center.d_right))  # narrowest wall to wall [m]
        corridor = narrow_track_corridor_m(width, _shrink_m(mpc), float(np.max(track.v_ref)))
        limits["max_margin_m"] = max(0.5 * (width - corridor) - _shrink_m(mpc), 0.0)
        if corridor < MIN_CORRIDOR_WIDTH_M:
            limits["corridor_m"] = corridor
    return limits


def narrow_track_corridor_m(width_m: float, shrink_m: float, top_speed_mps: float) -> float:
    """The corridor [m] the guard asks a margin to leave on a track whose narrowest point is
    ``width_m`` wide: :data:`MIN_CORRIDOR_WIDTH_M`, unless the smallest margin the guard allows
    at the track's top reference speed (``MIN_MARGIN_M`` plus ``MARGIN_PER_SPEED_S`` per m/s)
    would then leave less; then what that margin leaves, but never below
    :data:`FLOOR_CORRIDOR_WIDTH_M`. Without this, a track narrower than about 0.9 m at one
    point (for a 0.3 m car) refused every set, the profile's own defaults included."""
    smallest_margin = MIN_MARGIN_M + MARGIN_PER_SPEED_S * max(top_speed_mps, 0.0)
    room = width_m - 2.0 * (shrink_m + smallest_margin)
    return float(min(MIN_CORRIDOR_WIDTH_M, max(room, FLOOR_CORRIDOR_WIDTH_M)))


def track_corridor_plan(track: Track, mpc: MPCSettings, *, s_pos: float, d_pos: float,
                        s_speed: float, reverse: bool = False) -> HorizonPlan:
    """A nominal plan along the track ahead of the car (centerline frame): the car keeps its
    offset ``d_pos`` [m] from arc length ``s_pos`` [m], and every stage carries the
    centerline's half-widths there (less :func:`_shrink_m`) and its curvature. A car slower
    than the track's slowest reference speed speeds up towards it at :data:`PLAN_RAMP_MPS2`
    (the MPC drives off too; and a plan linearised at standstill has no lateral motion at all:
    ``dn/dt = v sin(dphi)`` has no first-order term at ``v = 0``); a faster or reversing car
    keeps its speed (a reversing car looks behind itself). ``reverse``: the plan of a car
    that backs up instead, its speed ramping to -:data:`REVERSE_PLAN_MPS` at the same rate."""
    from ..mpc.linearise import corridor_plan

    center = track.centerline
    t = mpc.dt_s * np.arange(mpc.horizon + 1)  # [s]
    cap = float(np.min(track.v_ref))  # [m/s]
    if reverse:
        target = min(-REVERSE_PLAN_MPS, s_speed)
        speed = s_speed + np.clip(target - s_speed, -PLAN_RAMP_MPS2 * t, PLAN_RAMP_MPS2 * t)
    elif 0.0 <= s_speed < cap:
        speed = np.minimum(s_speed + PLAN_RAMP_MPS2 * t, cap)
    else:
        speed = np.full_like(t, s_speed)
    travelled = np.concatenate([[0.0], np.cumsum(0.5 * (speed[1:] + speed[:-1]) * mpc.dt_s)])
    s = center.wrap_s(s_pos + travelled)
    shrink = _shrink_m(mpc)
    left = np.maximum(np.asarray(center.width_left(s), dtype=float) - shrink, MIN_HALF_WIDTH_M)
    right = np.maximum(np.asarray(center.width_right(s), dtype=float) - shrink, MIN_HALF_WIDTH_M)
    return corridor_plan(d_pos, speed, left, right, np.asarray(center.curvature(s), dtype=float),
                         mpc.dt_s, wheelbase_m=mpc.wheelbase_m, max_steer_rad=mpc.max_steer_rad)


def car_start(track: Track, *, s_pos: float, d_pos: float, s_speed: float, d_speed: float,
              plan: HorizonPlan | None = None) -> CarStart:
    """The car's pose for a rollout, from one reading (centerline ``s_pos``/``d_pos`` [m],
    ``s_speed``/``d_speed`` [m/s]). With the MPC's own plan (its first stage is the measured
    state relative to the racing line: arc length 0 at the car, heading error, steering,
    speed) the heading, speed and steering are taken from it, the heading error applied at
    the car's own place on the racing line, and the command in flight is that plan's output;
    otherwise the heading is the direction of motion, the steering straight and no command."""
    center = track.centerline
    kappa = float(center.curvature(s_pos))
    along = s_speed * max(1.0 - kappa * d_pos, 0.05)  # v cos(heading error) [m/s]
    speed = math.copysign(math.hypot(along, d_speed), along if along else 1.0)
    offset = math.atan(d_speed / along) if abs(along) > 0.05 else 0.0
    steer = 0.0
    command: tuple[float, float] | None = None
    if plan is not None and plan.source == "mpc":
        _, _, dphi, delta, v = (float(value) for value in plan.states[0])
        # the plan's arc lengths start at 0 at the car (MPC.step poses the NLP that way)
        x, y = (float(value) for value in track.to_cartesian(s_pos, d_pos))
        s_race, _ = track.raceline.to_frenet(x, y)
        yaw = float(track.raceline.heading(s_race)) + dphi
        offset = yaw - float(center.heading(s_pos))
        offset = math.atan2(math.sin(offset), math.cos(offset))
        speed, steer = v, delta
        # the command the car is executing: the MPC's output of that solve (the steering of
        # its plan's next stage and its first acceleration, as KinematicMPC.step sends them)
        if plan.states.shape[0] > 1 and plan.inputs.shape[0] > 0:
            command = (float(plan.states[1, 3]), float(plan.inputs[0, 1]))
    return CarStart(s_m=float(s_pos), d_m=float(d_pos), heading_offset_rad=float(offset),
                    speed_mps=float(speed), steer_rad=float(steer), command=command)


def context_from_reading(
    mpc: MPCSettings, *, s_speed: float, d_pos: float, d_left: float, d_right: float,
    track: Track | None = None, limits: bool = True, plan: HorizonPlan | None = None,
    s_pos: float | None = None, d_speed: float | None = None, rollout: bool = False,
    sim: SimSettings | None = None,
) -> FeasibilityContext:
    """The context from one reading of the car (the caution of the module docstring).

    ``s_speed`` [m/s], ``d_pos`` [m] from the centerline (left positive), ``d_left`` /
    ``d_right`` [m] from the car to the walls, ``s_pos`` [m] its arc length (with a track:
    the horizon problem follows the track's corridor ahead). ``limits``: add the track's
    limits when a track is given. ``plan``: the MPC's ``horizon_plan()``, along which the
    horizon feasibility problem is linearised (None: along the track ahead when the track
    and ``s_pos`` are known, else a nominal plan between straight walls). ``rollout`` (with a
    track, ``s_pos`` and ``d_speed`` [m/s]): attach the car's pose and the track's rollout
    check, driven on ``sim``'s car (default: the dynamic single-track car). Raises ValueError
    when a value is not finite or the car reports itself beyond a wall.
    """
    values = {"s_speed": s_speed, "d_pos": d_pos, "d_left": d_left, "d_right": d_right}
    if s_pos is not None:
        values["s_pos"] = s_pos
    if d_speed is not None:
        values["d_speed"] = d_speed
    bad = [f"{name}={value!r}" for name, value in values.items() if not math.isfinite(value)]
    if bad:
        raise ValueError("the car's reading is not finite: " + ", ".join(bad))
    left, right = float(d_left + d_pos), float(d_right - d_pos)
    if left <= 0 or right <= 0:
        raise ValueError(f"the car reports itself beyond a wall (half-widths {left:.3f} m "
                         f"left, {right:.3f} m right)")
    reverse_plan = None
    extra: dict[str, Any] = {}
    if rollout and track is not None and s_pos is not None and d_speed is not None:
        extra["start"] = car_start(track, s_pos=float(s_pos), d_pos=float(d_pos),
                                   s_speed=float(s_speed), d_speed=float(d_speed), plan=plan)
        extra["rollout"] = rollout_check_for(track, mpc, sim)
    if track is not None and plan is None and s_pos is not None:
        plan = track_corridor_plan(track, mpc, s_pos=float(s_pos), d_pos=float(d_pos),
                                   s_speed=float(s_speed))
        reverse_plan = track_corridor_plan(track, mpc, s_pos=float(s_pos), d_pos=float(d_pos),
                                           s_speed=float(s_speed), reverse=True)
    shrink = _shrink_m(mpc)
    if track is not None and limits:
        extra.update(track_limits(track, mpc))
    if mpc.max_lateral_accel_mps2 is not None:
        extra["max_lateral_accel_mps2"] = mpc.max_lateral_accel_mps2
    return FeasibilityContext.from_mpc(
        mpc, speed_mps=float(s_speed), lateral_offset_m=float(d_pos),
        half_width_left_m=max(left - shrink, MIN_HALF_WIDTH_M),
        half_width_right_m=max(right - shrink, MIN_HALF_WIDTH_M), plan=plan,
        reverse_plan=reverse_plan, **extra,
    )


def context_from_window(window: StateWindow, mpc: MPCSettings, track: Track | None = None,
                        limits: bool = True, plan: HorizonPlan | None = None,
                        rollout: bool | None = None, sim: SimSettings | None = None
                        ) -> FeasibilityContext:
    """The context at the window's latest clean sample (see :func:`context_from_reading`;
    ``rollout`` None: as the profile's ``mpc.rollout_check`` says, this being the road of
    ``drive``).

    Raises ValueError when no sample is usable or the reading is unusable.
    """
    clean = window.sanitize(min_samples=1)
    if clean.window is None:
        raise ValueError("the state window has no usable sample: " + "; ".join(clean.problems))
    last = clean.window
    return context_from_reading(
        mpc, s_speed=last.s_speed[-1], d_pos=last.d_pos[-1], d_left=last.d_left[-1],
        d_right=last.d_right[-1], track=track, limits=limits, plan=plan,
        s_pos=float(last.s_pos[-1]), d_speed=float(last.d_speed[-1]),
        rollout=mpc.rollout_check if rollout is None else rollout, sim=sim,
    )


def context_from_car(state: CarState, mpc: MPCSettings, track: Track | None = None,
                     limits: bool = True, plan: HorizonPlan | None = None,
                     rollout: bool = False, sim: SimSettings | None = None
                     ) -> FeasibilityContext:
    """The context at a simulator car state (the same reading a state window carries; the
    rollout check is opt-in here: property tests and soaks review many proposals)."""
    return context_from_reading(
        mpc, s_speed=state.s_speed, d_pos=state.d_pos, d_left=state.d_left,
        d_right=state.d_right, track=track, limits=limits, plan=plan, s_pos=state.s_pos,
        d_speed=state.d_speed, rollout=rollout, sim=sim,
    )


def context_from_json(data: Any, mpc: MPCSettings, track: Track | None = None
                      ) -> FeasibilityContext:
    """A context from parsed JSON: an object with the context's own fields
    (``speed_mps``, ``lateral_offset_m``, ``half_width_left_m``, ``half_width_right_m``, and
    optionally ``horizon``, ``dt_s``, ``max_lateral_speed_mps``), taken as given; or LLMxRobot
    state windows (the last sample of the last window, through :func:`context_from_window`
    with ``track``). Raises ValueError on anything else."""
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
    return context_from_window(windows[-1], mpc, track)
