"""Kinematic bicycle in Cartesian coordinates, with actuator limits, delay and optional noise.

The car takes a :class:`Command` (steering angle target, acceleration), applies it after the
actuation delay, moves the steering toward the target no faster than the steering-rate limit,
and integrates the bicycle at ``sim_dt_s`` (100 Hz by default). After every step it reports a
:class:`CarState`: the pose plus the track-relative quantities of the LLMxRobot robot state.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import asdict, dataclass

import numpy as np

from .geometry import wrap_angle
from .track import Track

__all__ = ["VehicleParams", "Command", "CarState", "Vehicle", "StartPose", "ROBOT_STATE_FIELDS"]

ROBOT_STATE_FIELDS = (
    "time",
    "s_pos",
    "d_pos",
    "s_speed",
    "d_speed",
    "d_left",
    "d_right",
    "reversing",
    "crashed",
    "facing_wall",
)


@dataclass(frozen=True)
class VehicleParams:
    """Physical car and simulation settings (1:10 scale)."""

    wheelbase_m: float = 0.33
    width_m: float = 0.30
    max_steer_rad: float = 0.4
    max_steer_rate_radps: float = 3.2
    max_accel_mps2: float = 10.0
    max_brake_mps2: float = 10.0
    max_speed_mps: float = 10.0
    max_reverse_speed_mps: float = 4.0
    delay_s: float = 0.02  # actuation delay [s]
    sim_dt_s: float = 0.01  # integration step [s] (100 Hz)
    accel_noise_std: float = 0.0  # actuator noise on the acceleration [m/s^2]
    steer_noise_std: float = 0.0  # actuator noise on the steering angle [rad]
    seed: int = 0
    facing_wall_distance_m: float = 1.0  # nose-ray distance to a wall that counts as facing it
    reversing_speed_mps: float = 0.05  # below -this the car counts as reversing [m/s]

    def __post_init__(self) -> None:
        if self.sim_dt_s <= 0 or self.sim_dt_s > 0.01 + 1e-12:
            raise ValueError("sim_dt_s must be in (0, 0.01] s (integration at >= 100 Hz)")
        if self.delay_s < 0:
            raise ValueError("delay_s must not be negative")


@dataclass(frozen=True)
class Command:
    """Actuator command: steering angle target [rad] and longitudinal acceleration [m/s^2]."""

    steer_rad: float
    accel_mps2: float


@dataclass(frozen=True)
class StartPose:
    """Where a run starts, in centerline Frenet coordinates."""

    s_m: float = 0.0
    d_m: float | None = None  # None: on the racing line
    heading_offset_rad: float = 0.0  # relative to the centerline heading
    speed_mps: float = 0.0
    steer_rad: float = 0.0  # steering angle at the start (e.g. a rolling car in a turn) [rad]
    # the command in force at the start (steering target [rad], acceleration [m/s^2]), e.g.
    # the controller's last output for a car picked up mid-drive; None: none (0, 0)
    command: tuple[float, float] | None = None


@dataclass(frozen=True)
class CarState:
    """One sample of the car: pose, actuators, IMU-like accelerations, track-relative state.

    Track-relative fields (centerline Frenet frame) follow the LLMxRobot robot state:
    ``s_pos`` [m] arc length, ``d_pos`` [m] lateral offset (+ left), ``s_speed``/``d_speed``
    [m/s] their rates, ``d_left``/``d_right`` [m] distance from the car's centre to the left /
    right wall, ``reversing`` (driving backwards), ``crashed`` (the body touched a wall),
    ``facing_wall`` (a wall within ``facing_wall_distance_m`` straight ahead of the nose).
    """

    time: float  # [s]
    x: float  # [m]
    y: float  # [m]
    yaw: float  # [rad]
    v: float  # [m/s], negative when driving backwards
    steer: float  # [rad]
    a_long: float  # [m/s^2]
    a_lat: float  # [m/s^2]
    s_pos: float
    d_pos: float
    s_speed: float
    d_speed: float
    d_left: float
    d_right: float
    reversing: bool
    crashed: bool
    facing_wall: bool
    d_race: float = 0.0  # lateral offset to the racing line [m, + left]

    def robot_state(self) -> dict[str, float | bool]:
        """The LLMxRobot robot-state fields of this sample."""
        data = asdict(self)
        return {name: data[name] for name in ROBOT_STATE_FIELDS}


class Vehicle:
    """A simulated car on a track."""

    def __init__(
        self, track: Track, params: VehicleParams | None = None, start: StartPose | None = None
    ) -> None:
        self.track = track
        self.params = params or VehicleParams()
        self.reset(start or StartPose())

    def reset(self, start: StartPose) -> CarState:
        """Place the car at ``start`` (standing or rolling) and clear crash and delay state."""
        track = self.track
        s = start.s_m % track.length
        if start.d_m is None:
            s_r, _ = track.raceline.to_frenet(*map(float, track.centerline.position(s)))
            xy = track.raceline.position(s_r)
            x, y = float(xy[0]), float(xy[1])
            s, d = track.to_frenet(x, y, s)
        else:
            d = start.d_m
            xa, ya = track.to_cartesian(s, d)
            x, y = float(xa), float(ya)
        self._rng = np.random.default_rng(self.params.seed)
        self._x, self._y = x, y
        self._yaw = float(track.centerline.heading(s)) + start.heading_offset_rad
        self._v = float(start.speed_mps)
        self._steer = min(max(float(start.steer_rad), -self.params.max_steer_rad),
                          self.params.max_steer_rad)
        self._time = 0.0
        self._crashed = False
        self._s_hint: float | None = s
        self._race_hint: float | None = None
        self._pending: deque[tuple[float, Command]] = deque()
        self._active = Command(0.0, 0.0) if start.command is None else Command(
            float(start.command[0]), float(start.command[1]))
        self._last_accel = 0.0
        self._reset_dynamics()
        self.state = self._observe()
        return self.state

    def _stop(self) -> None:
        """Bring the car to rest at once (a crash)."""
        self._v = 0.0
        self._last_accel = 0.0

    def _reset_dynamics(self) -> None:
        """Clear model-specific state after a reset (the kinematic bicycle has none)."""

    @property
    def time(self) -> float:
        return self._time

    def command(self, cmd: Command) -> None:
        """Queue a command; it takes effect after the actuation delay."""
        self._pending.append((self._time + self.params.delay_s - 1e-9, cmd))

    def advance(self, duration_s: float) -> list[CarState]:
        """Integrate for ``duration_s`` seconds; returns the state after every sim step."""
        steps = max(int(round(duration_s / self.params.sim_dt_s)), 1)
        return [self.step() for _ in range(steps)]

    def step(self) -> CarState:
        """One integration step of ``sim_dt_s``."""
        p = self.params
        dt = p.sim_dt_s
        while self._pending and self._pending[0][0] <= self._time:
            self._active = self._pending.popleft()[1]
        if self._crashed:
            self._stop()
        else:
            steer_target = self._active.steer_rad
            accel = self._active.accel_mps2
            if p.steer_noise_std > 0:
                steer_target += float(self._rng.normal(0.0, p.steer_noise_std))
            if p.accel_noise_std > 0:
                accel += float(self._rng.normal(0.0, p.accel_noise_std))
            steer_target = min(max(steer_target, -p.max_steer_rad), p.max_steer_rad)
            max_change = p.max_steer_rate_radps * dt
            self._steer += min(max(steer_target - self._steer, -max_change), max_change)
            accel = min(max(accel, -p.max_brake_mps2), p.max_accel_mps2)
            self._integrate(accel, dt)
        self._time += dt
        self.state = self._observe()
        return self.state

    def _integrate(self, accel: float, dt: float) -> None:
        """Move the car by ``dt`` with acceleration ``accel`` [m/s^2] at the current steering
        (kinematic bicycle, midpoint rule); subclasses put other vehicle models here."""
        p = self.params
        v_new = min(max(self._v + accel * dt, -p.max_reverse_speed_mps), p.max_speed_mps)
        v_mid = 0.5 * (self._v + v_new)
        yaw_rate = v_mid * math.tan(self._steer) / p.wheelbase_m
        yaw_mid = self._yaw + 0.5 * yaw_rate * dt
        self._x += v_mid * math.cos(yaw_mid) * dt
        self._y += v_mid * math.sin(yaw_mid) * dt
        self._yaw = float(wrap_angle(self._yaw + yaw_rate * dt))
        self._last_accel = (v_new - self._v) / dt
        self._v = v_new

    def _lateral_accel(self) -> float:
        """Lateral acceleration reported in the state [m/s^2]."""
        return self._v * self._v * math.tan(self._steer) / self.params.wheelbase_m

    def _observe(self) -> CarState:
        p = self.params
        center = self.track.centerline
        s, d = center.to_frenet(self._x, self._y, self._s_hint)
        self._s_hint = s
        kappa, w_left, w_right = center.local(s)
        d_left, d_right = w_left - d, w_right + d
        half = 0.5 * p.width_m
        if min(d_left, d_right) <= half and not self._crashed:
            self._crashed = True
            self._stop()
        heading_error = center.heading_error(s, self._yaw)
        s_speed = self._v * math.cos(heading_error) / max(1.0 - kappa * d, 0.05)
        d_speed = self._v * math.sin(heading_error)
        sin_e = math.sin(heading_error)
        if sin_e > 1e-3:
            ray = (d_left - half) / sin_e
        elif sin_e < -1e-3:
            ray = (d_right - half) / -sin_e
        else:
            ray = math.inf
        s_race, d_race = self.track.raceline.to_frenet(self._x, self._y, self._race_hint)
        self._race_hint = s_race
        return CarState(
            time=self._time,
            x=self._x,
            y=self._y,
            yaw=self._yaw,
            v=self._v,
            steer=self._steer,
            a_long=self._last_accel,
            a_lat=self._lateral_accel(),
            s_pos=s,
            d_pos=d,
            s_speed=s_speed,
            d_speed=d_speed,
            d_left=d_left,
            d_right=d_right,
            reversing=self._v < -p.reversing_speed_mps,
            crashed=self._crashed,
            facing_wall=ray < p.facing_wall_distance_m,
            d_race=d_race,
        )
