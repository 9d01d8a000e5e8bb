"""Frenet odometry <-> car states, without ROS.

The ForzaETH race stack publishes the car as a ``nav_msgs/Odometry`` in Frenet coordinates:
``pose.pose.position.x`` is the arc length s [m], ``.y`` the lateral offset d [m, + left],
``twist.twist.linear.x`` / ``.y`` their rates [m/s], all measured along the racing line of the
map's global waypoints (``frame="raceline"``) or, for other stacks, along the centerline. This
module turns such a sample into the :class:`~policyllm.sim.vehicle.CarState` the pipeline's
state windows are built from (centerline s/d, wall distances from the map, racing-line offset,
the reversing / crashed / facing-wall flags), and a simulated car state back into a sample.

Flags computed from odometry alone (no pose): ``reversing`` when the speed along the line is
below ``-reversing_speed_mps``; ``crashed`` when the body (half the car's width) touches a wall;
``facing_wall`` when a wall lies within ``facing_wall_distance_m`` along the direction the nose
points (the direction of travel, turned round when reversing).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

from ..sim.track import Track
from ..sim.vehicle import CarState

__all__ = ["Frame", "FrenetSample", "FrenetConverter"]

Frame = Literal["raceline", "centerline"]


@dataclass(frozen=True)
class FrenetSample:
    """One Frenet odometry message's content."""

    time_s: float  # stamp [s]
    s_m: float  # arc length along the frame's line [m]
    d_m: float  # lateral offset from the line [m, + left]
    vs_mps: float  # ds/dt [m/s]
    vd_mps: float  # dd/dt [m/s]
    yaw_rad: float = 0.0  # map heading when the publisher knows it (informational)

    def finite(self) -> bool:
        return all(math.isfinite(v) for v in (self.time_s, self.s_m, self.d_m, self.vs_mps,
                                               self.vd_mps))


class FrenetConverter:
    """Converts between Frenet samples on ``frame`` and centerline car states of ``track``."""

    def __init__(self, track: Track, frame: Frame = "raceline", *, car_width_m: float = 0.30,
                 facing_wall_distance_m: float = 1.0, reversing_speed_mps: float = 0.05) -> None:
        if frame not in ("raceline", "centerline"):
            raise ValueError(f"unknown Frenet frame {frame!r}; use raceline or centerline")
        self.track = track
        self.frame: Frame = frame
        self.line = track.raceline if frame == "raceline" else track.centerline
        self.half_width_m = 0.5 * car_width_m
        self.facing_wall_distance_m = facing_wall_distance_m
        self.reversing_speed_mps = reversing_speed_mps
        self._center_hint: float | None = None
        self._race_hint: float | None = None

    # ------------------------------------------------------------ sample -> state
    def to_car_state(self, sample: FrenetSample) -> CarState:
        """The car state of one odometry sample (raises ValueError for non-finite values)."""
        if not sample.finite():
            raise ValueError(f"odometry sample with a non-finite value: {sample}")
        line, center = self.line, self.track.centerline
        s_line = float(line.wrap_s(sample.s_m))
        x, y = (float(v) for v in line.to_cartesian(s_line, sample.d_m))
        heading_line = float(line.heading(s_line))
        kappa_line = float(line.curvature(s_line))
        # velocity in the map frame, from the rates along the line
        along = sample.vs_mps * (1.0 - kappa_line * sample.d_m)
        speed = math.hypot(along, sample.vd_mps)
        travel = heading_line + math.atan2(sample.vd_mps, along) if speed > 1e-6 else heading_line
        reversing = sample.vs_mps < -self.reversing_speed_mps
        yaw = travel + math.pi if reversing else travel
        v = -speed if reversing else speed
        if self.frame == "centerline":
            s_c, d_c = s_line, sample.d_m
        else:
            s_c, d_c = center.to_frenet(x, y, self._center_hint)
        self._center_hint = s_c
        kappa, w_left, w_right = center.local(s_c)
        d_left, d_right = float(w_left - d_c), float(w_right + d_c)
        heading_error = float(center.heading_error(s_c, yaw))
        s_speed = v * math.cos(heading_error) / max(1.0 - kappa * d_c, 0.05)
        d_speed = v * math.sin(heading_error)
        if self.frame == "raceline":
            d_race = float(sample.d_m)
        else:
            _, d_race = self.track.raceline.to_frenet(x, y, self._race_hint)
        return CarState(
            time=float(sample.time_s), x=x, y=y, yaw=float(yaw), v=float(v), steer=0.0,
            a_long=0.0, a_lat=0.0, s_pos=float(s_c), d_pos=float(d_c), s_speed=float(s_speed),
            d_speed=float(d_speed), d_left=d_left, d_right=d_right, reversing=reversing,
            crashed=min(d_left, d_right) <= self.half_width_m,
            facing_wall=self._facing_wall(d_left, d_right, math.sin(heading_error)
                                          * (1.0 if v >= 0 else -1.0)),
            d_race=float(d_race),
        )

    def _facing_wall(self, d_left: float, d_right: float, sin_nose: float) -> bool:
        """A wall within reach along the nose (``sin_nose``: sine of the nose's angle to the
        centerline, + towards the left wall)."""
        half = self.half_width_m
        if sin_nose > 1e-3:
            ray = (d_left - half) / sin_nose
        elif sin_nose < -1e-3:
            ray = (d_right - half) / -sin_nose
        else:
            return False
        return ray < self.facing_wall_distance_m

    # ------------------------------------------------------------ state -> sample
    def to_sample(self, state: CarState) -> FrenetSample:
        """The odometry a race stack would publish for a simulated car state."""
        if self.frame == "centerline":
            s_line, d_line = state.s_pos, state.d_pos
        else:
            s_line, d_line = self.line.to_frenet(state.x, state.y, self._race_hint)
            self._race_hint = s_line
        kappa = float(self.line.curvature(s_line))
        error = float(self.line.heading_error(s_line, state.yaw))
        vs = state.v * math.cos(error) / max(1.0 - kappa * d_line, 0.05)
        vd = state.v * math.sin(error)
        return FrenetSample(float(state.time), float(s_line), float(d_line), float(vs),
                            float(vd), float(state.yaw))
