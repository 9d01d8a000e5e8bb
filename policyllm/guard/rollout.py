"""Closed-loop rollout: does the MPC, with a candidate set, drive the *dynamic* car safely?

The interval pre-filter and the horizon problem (:mod:`policyllm.guard.horizon`) check the
MPC's own kinematic model. The car is not that model (the simulator's default car, like the
real one, slides, transfers load and lags its commands), and the soak's crashes came from
sets that pass both: fast sets in narrow corridors, sets that pull the car hard across the
track, reversing sets. So before a commit the guard can drive the candidate set in closed loop:
a private :class:`~policyllm.mpc.KinematicMPC` (the same settings and space as the car's)
over the simulator's car model (:func:`~policyllm.sim.loop.vehicle_params_for`, the dynamic
single-track car by default), from

- the car's state in the context (:class:`CarStart`), for :attr:`RolloutSettings.seconds`
  and on until it has covered :attr:`RolloutSettings.state_min_distance_m` (at most
  :attr:`RolloutSettings.state_max_seconds`), so a slow set is driven over some ground too;
- the entries of the track's sharpest corners and of its narrowest point
  (:func:`corner_arcs`), on the racing line at
  the reference speed the set itself gives there, for :attr:`RolloutSettings.corner_seconds`
  each: a committed set stays in force until the next commit, so it must also get through
  the corners the car meets later, not only the next seconds;
- the start line, on the racing line at the set's reference speed there, for one lap (the
  centerline's length; at most :attr:`RolloutSettings.lap_max_seconds`), when the drives above are
  safe: a snippet starts every corner on the racing line at the set's speed, but a fast set
  *arrives* at a corner (or at the end of a long straight) with the tracking error and the
  speed it built up on the way, which only a chained drive reproduces.

A rollout is *safe* when the car never comes closer than
:attr:`RolloutSettings.min_clearance_m` to a wall (body edge) and no MPC step fails. The
corner and lap results depend on the set only, so they are cached per set. This runs in the
guard's worker, not in the control loop: its cost (hundreds of ms for the snippets, about a
second more for a new set's lap) is in ``bench guard``.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections import OrderedDict
from collections.abc import Mapping
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any

import numpy as np

from ..spec import MPCSettings, ParameterSpace, SimSettings

if TYPE_CHECKING:  # policyllm.sim imports the MPC, which imports sim modules
    from ..mpc.controller import KinematicMPC
    from ..sim.track import Track

__all__ = ["CarStart", "RolloutSettings", "RolloutResult", "RolloutCheck", "corner_arcs",
           "rollout_check_for"]

log = logging.getLogger(__name__)

_CACHE_SETS = 512  # corner results kept per check (sets repeat: extremes, levels)


@dataclass(frozen=True)
class CarStart:
    """Where a rollout starts: the car in the centerline's Frenet frame."""

    s_m: float  # centerline arc length [m]
    d_m: float  # offset from the centerline, left positive [m]
    heading_offset_rad: float  # yaw minus the centerline's heading [rad]
    speed_mps: float  # signed speed along the car's heading [m/s]
    steer_rad: float = 0.0  # steering angle [rad]
    # the command in flight (the MPC's last output: steering target [rad], acceleration
    # [m/s^2]); None: the car starts with none (steering target 0, no acceleration)
    command: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        if self.command is not None:
            if len(self.command) != 2 or not all(
                    isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
                    for v in self.command):
                raise ValueError(f"command must be two finite numbers, got {self.command!r}")
        for name in ("s_m", "d_m", "heading_offset_rad", "speed_mps", "steer_rad"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float) or not \
                    math.isfinite(value):
                raise ValueError(f"{name} must be a finite number, got {value!r}")


@dataclass(frozen=True)
class RolloutSettings:
    """How the rollout check drives a candidate set."""

    seconds: float = 2.0  # from the car's state [s] (the horizon of the MPC)
    # ... and on until the car has covered this much of the centerline [m], at most
    # state_max_seconds [s]: a slow set covers little ground in 2 s, and the soak's slow sets
    # without a lateral cost drifted into a wall 2.1-2.6 s after their commit
    state_min_distance_m: float = 4.0
    state_max_seconds: float = 6.0
    corners: int = 2  # sharpest corners driven from their entry, and the narrowest point
    # (0: none; see corner_arcs)
    corner_lead_s: float = 1.0  # the car starts this long before the corner's apex [s]
    corner_seconds: float = 2.0  # driven from each corner entry [s]
    # the body edge keeps this off the walls [m]: the buffer the guard's corridor leaves
    # beyond half the car's width (context.CORRIDOR_BUFFER_M); the rollout starts the car
    # without the side slip and yaw rate a state window cannot report, so it needs a margin
    min_clearance_m: float = 0.05
    # one lap from the start line when the other drives are safe (False: snippets only)
    lap: bool = True
    # a lap drive stops here if the lap is not done [s]: long enough for a slow set (about
    # 0.8 m/s) to cover a 60 m map, whose drift toward a wall grows with time, not distance
    lap_max_seconds: float = 90.0

    def __post_init__(self) -> None:
        for name in ("seconds", "corner_lead_s", "corner_seconds", "min_clearance_m",
                     "lap_max_seconds", "state_min_distance_m", "state_max_seconds"):
            value = getattr(self, name)
            if not math.isfinite(value) or value < 0:
                raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
        if self.corners < 0:
            raise ValueError("corners must be >= 0")


@dataclass(frozen=True)
class RolloutResult:
    """What the rollouts of one set found (the worst of its starts)."""

    safe: bool
    reason: str  # empty when safe
    min_clearance_m: float  # smallest body-edge distance to a wall over all rollouts [m]
    failed_steps: int  # MPC steps that failed (fallbacks) over all rollouts
    crashed: bool
    rollouts: int  # rollouts driven (cached corner results not counted)
    simulated_s: float  # [s]
    ms: float  # wall time of the check [ms]


@dataclass(frozen=True)
class _Drive:
    min_clearance_m: float
    failed_steps: int
    crashed: bool
    where: str  # "s=.. m d=.. m" of the closest approach
    simulated_s: float


def corner_arcs(track: Track, count: int, min_gap_m: float = 6.0) -> list[float]:
    """Racing-line arc lengths [m] of the track's hardest places: the ``count`` sharpest
    corners (peaks of |kappa| at least ``min_gap_m`` apart, sharpest first), then the
    narrowest point of the track (where a wide margin leaves the least corridor), unless it
    lies within ``min_gap_m`` of a corner already picked. Empty for ``count`` 0."""
    if count <= 0:
        return []
    race, center = track.raceline, track.centerline
    length = float(race.length)

    def apart(si: float, picked: list[float]) -> bool:
        return all(min(abs(si - p), length - abs(si - p)) >= min_gap_m for p in picked)

    kappa = np.abs(np.asarray(race.kappa, dtype=float))
    s = np.asarray(race.s, dtype=float)
    picked: list[float] = []
    for i in np.argsort(-kappa, kind="stable"):
        if len(picked) >= count:
            break
        if apart(float(s[i]), picked):
            picked.append(float(s[i]))
    width = np.asarray(center.d_left, dtype=float) + np.asarray(center.d_right, dtype=float)
    x, y = (float(v) for v in center.position(float(center.s[int(np.argmin(width))])))
    narrowest, _ = race.to_frenet(x, y)
    if apart(float(narrowest), picked):
        picked.append(float(narrowest))
    return picked


class RolloutCheck:
    """Closed-loop rollouts of candidate sets on one track (thread-safe; one MPC per space)."""

    def __init__(self, track: Track, mpc: MPCSettings, sim: SimSettings | None = None,
                 settings: RolloutSettings | None = None) -> None:
        from ..sim.loop import vehicle_params_for

        self.track = track
        self.mpc_settings = mpc
        self.sim = sim or SimSettings()
        self.settings = settings or RolloutSettings()
        # the simulator's car; its RK4 sub-steps halved (5 ms, well inside the tyre model's
        # stability limit at the blend speed): the rollout costs about half as much
        self.vehicle_params = vehicle_params_for(mpc, self.sim)
        if hasattr(self.vehicle_params, "substeps"):
            self.vehicle_params = replace(
                self.vehicle_params, substeps=max(1, self.vehicle_params.substeps // 2))
        self.corners = corner_arcs(track, self.settings.corners)
        self._lock = threading.Lock()
        self._mpcs: dict[int, tuple[ParameterSpace, KinematicMPC]] = {}
        self._corner_cache: OrderedDict[tuple[int, tuple[float, ...]], _Drive] = OrderedDict()
        self._lap_cache: OrderedDict[tuple[int, tuple[float, ...]], _Drive] = OrderedDict()

    # ---------------------------------------------------------------- public
    def check(self, space: ParameterSpace, values: Mapping[str, float],
              start: CarStart | None) -> RolloutResult:
        """Drive ``values`` (the space's names, a full set) from ``start`` and from the
        corner entries; the worst clearance decides."""
        begin = time.perf_counter()
        with self._lock:
            mpc = self._mpc_for(space)
            key = (id(space), tuple(float(values[name]) for name in space.names))
            drives: list[tuple[str, _Drive]] = []
            rollouts = 0
            if start is not None and self.settings.seconds > 0:
                drives.append(("from the car's state", self._drive(
                    mpc, values, self._pose(start), self.settings.seconds,
                    extend_to_m=self.settings.state_min_distance_m,
                    extend_max_s=self.settings.state_max_seconds)))
                rollouts += 1
            cached = _cached(self._corner_cache, key)
            if cached is None and self.corners and self.settings.corner_seconds > 0:
                cached = self._corner_drives(mpc, values)
                rollouts += len(self.corners)
                _keep(self._corner_cache, key, cached)
            if cached is not None:
                drives.append(("into the track's sharpest corners", cached))
            if self.settings.lap and self.settings.lap_max_seconds > 0 and all(
                    self._drive_safe(d) for _, d in drives):
                lap = _cached(self._lap_cache, key)
                if lap is None:
                    lap = self._lap_drive(mpc, values)
                    rollouts += 1
                    _keep(self._lap_cache, key, lap)
                drives.append(("over a lap from the start line", lap))
        return self._result(drives, rollouts, (time.perf_counter() - begin) * 1e3)

    def _drive_safe(self, drive: _Drive) -> bool:
        return not self._problems("", drive)

    # ---------------------------------------------------------------- internals
    def _mpc_for(self, space: ParameterSpace) -> KinematicMPC:
        from ..mpc.controller import KinematicMPC

        held = self._mpcs.get(id(space))
        if held is None or held[0] is not space:
            mpc = KinematicMPC(self.track, self.mpc_settings, space)
            mpc.run_offline()
            held = (space, mpc)
            self._mpcs[id(space)] = held
        return held[1]

    def _pose(self, start: CarStart) -> Any:
        from ..sim.vehicle import StartPose

        return StartPose(s_m=start.s_m, d_m=start.d_m,
                         heading_offset_rad=start.heading_offset_rad,
                         speed_mps=start.speed_mps, steer_rad=start.steer_rad,
                         command=start.command)

    def _corner_drives(self, mpc: KinematicMPC, values: Mapping[str, float]) -> _Drive:
        """The worst of the drives into each sharpest corner, at the set's own speed there."""

        race = self.track.raceline
        mpc.set_parameters(dict(values))
        worst: _Drive | None = None
        for apex in self.corners:
            speed = float(mpc.reference_speed(apex))
            s_r = float(race.wrap_s(apex - max(speed, 0.0) * self.settings.corner_lead_s))
            drive = self._drive(mpc, values, self._racing_pose(mpc, s_r),
                                self.settings.corner_seconds)
            if worst is None or _worse(drive, worst):
                worst = drive
        assert worst is not None
        return worst

    def _lap_drive(self, mpc: KinematicMPC, values: Mapping[str, float]) -> _Drive:
        """One lap (the centerline's length) from the start line, at the set's own speed
        there (stopped at :attr:`RolloutSettings.lap_max_seconds`)."""
        mpc.set_parameters(dict(values))
        return self._drive(mpc, values, self._racing_pose(mpc, 0.0),
                           self.settings.lap_max_seconds,
                           distance_m=float(self.track.length))

    def _racing_pose(self, mpc: KinematicMPC, s_r: float) -> Any:
        """The car on the racing line at its arc length ``s_r`` [m], heading and steering
        along it, at the reference speed of the set in force in ``mpc``."""
        from ..sim.vehicle import StartPose

        track = self.track
        race, center = track.raceline, track.centerline
        speed = float(mpc.reference_speed(s_r))
        x, y = (float(v) for v in race.position(s_r))
        s_c, d_c = track.to_frenet(x, y, None)
        offset = float(race.heading(s_r)) - float(center.heading(s_c))
        offset = math.atan2(math.sin(offset), math.cos(offset))
        steer = math.atan(self.mpc_settings.wheelbase_m * float(race.curvature(s_r)))
        return StartPose(s_m=float(s_c), d_m=float(d_c), heading_offset_rad=offset,
                         speed_mps=speed, steer_rad=steer)

    def _drive(self, mpc: KinematicMPC, values: Mapping[str, float], pose: Any,
               seconds: float, distance_m: float = math.inf, extend_to_m: float = 0.0,
               extend_max_s: float = 0.0) -> _Drive:
        """One closed loop of ``seconds`` from ``pose`` (or until the car has covered
        ``distance_m`` along the centerline, either way); the closest approach to a wall.
        ``extend_to_m``: after ``seconds``, drive on until the car has covered that much of
        the centerline [m], at most until ``extend_max_s`` [s]."""
        until_s = max(seconds, extend_max_s) if extend_to_m > 0 else seconds
        from ..sim.loop import make_vehicle
        from ..sim.vehicle import Command

        mpc.set_parameters(dict(values))
        mpc.reset()
        car = make_vehicle(self.track, self.vehicle_params, pose)
        half = 0.5 * self.vehicle_params.width_m
        control_dt = 1.0 / self.mpc_settings.rate_hz
        state = car.state
        best = min(state.d_left, state.d_right) - half
        where = f"s={state.s_pos:.2f} m d={state.d_pos:.2f} m"
        failed = 0
        crashed = bool(state.crashed)
        centerline = self.track.centerline
        covered = 0.0  # signed progress along the centerline [m]
        while (not crashed and car.time < until_s - 1e-9 and abs(covered) < distance_m
               and (car.time < seconds - 1e-9 or abs(covered) < extend_to_m)):
            control, info = mpc.step(state)
            failed += not info.success
            car.command(Command(control.steer_rad, control.accel_mps2))
            before = state.s_pos
            for new in car.advance(control_dt):
                covered += centerline.progress(before, new.s_pos)
                before = new.s_pos
                clearance = min(new.d_left, new.d_right) - half
                if clearance < best:
                    best, where = clearance, f"s={new.s_pos:.2f} m d={new.d_pos:.2f} m"
                if new.crashed:
                    crashed = True
                    break
            state = car.state
        return _Drive(float(best), failed, crashed, where, float(car.time))

    def _problems(self, label: str, d: _Drive) -> list[str]:
        """Why drive ``d`` (driven ``label``) is unsafe; empty when it is safe."""
        least = self.settings.min_clearance_m
        reasons = []
        if d.crashed:
            reasons.append(f"driven {label} on the dynamic car it hits a wall at {d.where}")
        elif d.min_clearance_m < least:
            reasons.append(f"driven {label} on the dynamic car it comes within "
                           f"{max(d.min_clearance_m, 0.0):.3f} m of a wall at {d.where} "
                           f"(less than {least:g} m)")
        if d.failed_steps:
            reasons.append(f"driven {label} the MPC fails {d.failed_steps} step(s)")
        return reasons

    def _result(self, drives: list[tuple[str, _Drive]], rollouts: int,
                ms: float) -> RolloutResult:
        if not drives:
            return RolloutResult(True, "", math.inf, 0, False, 0, 0.0, ms)
        reasons = [reason for label, d in drives for reason in self._problems(label, d)]
        return RolloutResult(
            safe=not reasons,
            reason="; ".join(reasons),
            min_clearance_m=min(d.min_clearance_m for _, d in drives),
            failed_steps=sum(d.failed_steps for _, d in drives),
            crashed=any(d.crashed for _, d in drives),
            rollouts=rollouts,
            simulated_s=sum(d.simulated_s for _, d in drives),
            ms=ms,
        )


def _cached(cache: OrderedDict[Any, _Drive], key: Any) -> _Drive | None:
    """The cached drive for ``key`` (marked as recently used), or None."""
    drive = cache.get(key)
    if drive is not None:
        cache.move_to_end(key)
    return drive


def _keep(cache: OrderedDict[Any, _Drive], key: Any, drive: _Drive) -> None:
    """Cache ``drive`` under ``key``, dropping the least recently used beyond the limit."""
    cache[key] = drive
    while len(cache) > _CACHE_SETS:
        cache.popitem(last=False)


def _worse(a: _Drive, b: _Drive) -> bool:
    """Is drive ``a`` worse than ``b`` (crash, then failed steps, then clearance)?"""
    return (a.crashed, a.failed_steps, -a.min_clearance_m) > (b.crashed, b.failed_steps,
                                                              -b.min_clearance_m)


_CHECKS: OrderedDict[tuple[int, str, str], tuple[Any, RolloutCheck]] = OrderedDict()
_CHECKS_LOCK = threading.Lock()


def rollout_check_for(track: Track, mpc: MPCSettings, sim: SimSettings | None = None
                      ) -> RolloutCheck:
    """The process's shared :class:`RolloutCheck` for a track and the car's settings (its
    MPC is built once; the last few tracks are kept)."""
    sim = sim or SimSettings()
    key = (id(track), mpc.model_dump_json(), sim.model_dump_json())
    with _CHECKS_LOCK:
        held = _CHECKS.get(key)
        if held is None or held[0] is not track:
            held = (track, RolloutCheck(track, mpc, sim))
            _CHECKS[key] = held
            while len(_CHECKS) > 8:
                _CHECKS.popitem(last=False)
        else:
            _CHECKS.move_to_end(key)
        return held[1]
