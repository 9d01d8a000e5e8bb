"""Dynamic single-track (bicycle) car with tyre slip, load transfer and friction.

The state is the pose ``(x, y, yaw)`` and the body-frame velocities ``vx`` (forward), ``vy``
(left) and the yaw rate ``r``. Each axle's lateral tyre force comes from its slip angle
through a linear tyre saturated at the friction limit ``mu * Fz`` (or a Pacejka magic formula
with the same initial slope and peak), and the vertical loads shift with the longitudinal
acceleration through the height of the centre of gravity. The defaults are the published
1:10 F1TENTH-gym vehicle parameters (mass, axle distances, yaw inertia, cornering stiffness per
unit load, friction, steering and speed limits).

At low speed the slip angles become ill-conditioned (the tyre model divides by the wheel
speed), so below ``blend_low_mps`` the car moves as a kinematic bicycle about its centre of
gravity, above ``blend_high_mps`` as the dynamic model, and in between as a linear blend of the
two steps. That keeps it stable from standstill and when reversing slowly.

The kinematic MPC does not know any of this: the model mismatch is real.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from .geometry import wrap_angle
from .track import Track
from .vehicle import StartPose, Vehicle, VehicleParams

__all__ = ["SingleTrackParams", "SingleTrackVehicle", "GRAVITY_MPS2"]

GRAVITY_MPS2 = 9.81


@dataclass(frozen=True)
class SingleTrackParams(VehicleParams):
    """Dynamic single-track car; defaults are the F1TENTH-gym 1:10 vehicle."""

    mass_kg: float = 3.74
    lf_m: float = 0.15875  # centre of gravity to front axle [m]
    lr_m: float = 0.17145  # centre of gravity to rear axle [m]
    inertia_z_kgm2: float = 0.04712  # yaw moment of inertia [kg m^2]
    cornering_stiffness_front: float = 4.718  # C_Sf: lateral force per load per slip [1/rad]
    cornering_stiffness_rear: float = 5.4562  # C_Sr [1/rad]
    friction_mu: float = 1.0489  # tyre-road friction coefficient [-]
    cg_height_m: float = 0.074  # height of the centre of gravity [m]
    tyre_model: Literal["linear", "pacejka"] = "linear"
    pacejka_shape: float = 1.3  # Pacejka C (lateral); B follows from the cornering stiffness
    pacejka_curvature: float = 0.0  # Pacejka E
    accel_switch_speed_mps: float = 7.319  # above it the motor's force limit caps acceleration
    blend_low_mps: float = 0.5  # below |vx|: kinematic [m/s]
    blend_high_mps: float = 1.0  # above |vx|: dynamic [m/s]
    substeps: int = 4  # RK4 sub-steps per sim step
    # F1TENTH-gym actuator limits (steering angle and rate, acceleration, speed)
    wheelbase_m: float = 0.15875 + 0.17145
    width_m: float = 0.31
    max_steer_rad: float = 0.4189
    max_steer_rate_radps: float = 3.2
    max_accel_mps2: float = 9.51
    max_brake_mps2: float = 9.51
    max_speed_mps: float = 20.0
    max_reverse_speed_mps: float = 5.0

    def __post_init__(self) -> None:
        super().__post_init__()
        positive = ("mass_kg", "lf_m", "lr_m", "inertia_z_kgm2", "cornering_stiffness_front",
                    "cornering_stiffness_rear", "friction_mu", "pacejka_shape",
                    "accel_switch_speed_mps")
        for name in positive:
            value = getattr(self, name)
            if not math.isfinite(value) or value <= 0:
                raise ValueError(f"{name} must be a positive number, got {value!r}")
        if self.cg_height_m < 0:
            raise ValueError("cg_height_m must not be negative [m]")
        if not 0 <= self.blend_low_mps < self.blend_high_mps:
            raise ValueError("need 0 <= blend_low_mps < blend_high_mps [m/s]")
        if self.substeps < 1:
            raise ValueError("substeps must be at least 1")
        if self.tyre_model not in ("linear", "pacejka"):
            raise ValueError(f"unknown tyre model {self.tyre_model!r}")

    @property
    def axle_distance_m(self) -> float:
        """lf + lr [m]."""
        return self.lf_m + self.lr_m


class SingleTrackVehicle(Vehicle):
    """A simulated car with the dynamic single-track model (see the module docstring)."""

    params: SingleTrackParams

    def __init__(self, track: Track, params: SingleTrackParams | None = None,
                 start: StartPose | None = None) -> None:
        super().__init__(track, params or SingleTrackParams(), start)

    # ------------------------------------------------------------------ state
    def _reset_dynamics(self) -> None:
        self._vx = self._v
        self._vy, self._r = self._kinematic_lateral(self._vx)

    def _stop(self) -> None:
        super()._stop()
        self._vx = self._vy = self._r = 0.0

    def _kinematic_lateral(self, vx: float) -> tuple[float, float]:
        """Side speed [m/s] and yaw rate [rad/s] of the kinematic bicycle at the CoG."""
        p = self.params
        tan_delta = math.tan(self._steer)
        return vx * p.lr_m * tan_delta / p.axle_distance_m, vx * tan_delta / p.axle_distance_m

    def _blend_weight(self) -> float:
        """0: kinematic, 1: dynamic, linear in |vx| between the blend speeds."""
        p = self.params
        span = p.blend_high_mps - p.blend_low_mps
        return min(max((abs(self._vx) - p.blend_low_mps) / span, 0.0), 1.0)

    def _lateral_accel(self) -> float:
        """Body-frame lateral acceleration vy' + vx r [m/s^2] (the tyre forces over the mass
        when dynamic; vx r when kinematic)."""
        kinematic = self._vx * self._r
        weight = self._blend_weight()
        if weight <= 0.0:
            return kinematic
        z = np.array([self._x, self._y, self._yaw, self._vx, self._vy, self._r])
        dynamic = float(self._derivatives(z, self._last_accel)[4]) + kinematic
        return weight * dynamic + (1.0 - weight) * kinematic

    @property
    def yaw_rate(self) -> float:
        """Yaw rate r [rad/s]."""
        return self._r

    @property
    def side_speed(self) -> float:
        """Body-frame lateral velocity vy [m/s, + left]."""
        return self._vy

    # ------------------------------------------------------------------ integration
    def _limited_accel(self, accel: float) -> float:
        """Above the switch speed the motor's force limit caps forward acceleration."""
        p = self.params
        if self._vx > p.accel_switch_speed_mps and accel > 0:
            accel = min(accel, p.max_accel_mps2 * p.accel_switch_speed_mps / self._vx)
        return accel

    def _integrate(self, accel: float, dt: float) -> None:
        p = self.params
        accel = self._limited_accel(accel)
        v_old = self._v
        state = np.array([self._x, self._y, self._yaw, self._vx, self._vy, self._r])
        weight = self._blend_weight()
        if weight >= 1.0:
            new = self._dynamic_step(state, accel, dt)
        elif weight <= 0.0:
            new = self._kinematic_step(state, accel, dt)
        else:
            dyn = self._dynamic_step(state, accel, dt)
            kin = self._kinematic_step(state, accel, dt)
            new = weight * dyn + (1.0 - weight) * kin
            new[2] = kin[2] + weight * float(wrap_angle(dyn[2] - kin[2]))
        vx = min(max(float(new[3]), -p.max_reverse_speed_mps), p.max_speed_mps)
        self._x, self._y = float(new[0]), float(new[1])
        self._yaw = float(wrap_angle(new[2]))
        self._vx, self._vy, self._r = vx, float(new[4]), float(new[5])
        self._v = math.copysign(math.hypot(self._vx, self._vy), self._vx)
        self._last_accel = (self._v - v_old) / dt

    def _kinematic_step(self, state: np.ndarray, accel: float, dt: float) -> np.ndarray:
        """Kinematic bicycle about the CoG (midpoint rule); vy and r follow the steering."""
        p = self.params
        x, y, yaw, vx = state[0], state[1], state[2], state[3]
        vx_new = vx + accel * dt
        vx_mid = 0.5 * (vx + vx_new)
        beta = math.atan(p.lr_m * math.tan(self._steer) / p.axle_distance_m)
        yaw_rate = vx_mid * math.tan(self._steer) / p.axle_distance_m
        yaw_mid = yaw + 0.5 * yaw_rate * dt
        speed = vx_mid / math.cos(beta)
        vy_new, r_new = self._kinematic_lateral(vx_new)
        return np.array([
            x + speed * math.cos(yaw_mid + beta) * dt,
            y + speed * math.sin(yaw_mid + beta) * dt,
            yaw + yaw_rate * dt,
            vx_new,
            vy_new,
            r_new,
        ])

    def _dynamic_step(self, state: np.ndarray, accel: float, dt: float) -> np.ndarray:
        """Classic RK4 over ``substeps`` sub-steps of the dynamic model."""
        h = dt / self.params.substeps
        z = state.copy()
        for _ in range(self.params.substeps):
            k1 = self._derivatives(z, accel)
            k2 = self._derivatives(z + 0.5 * h * k1, accel)
            k3 = self._derivatives(z + 0.5 * h * k2, accel)
            k4 = self._derivatives(z + h * k3, accel)
            z = z + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        return z

    def _derivatives(self, z: np.ndarray, accel: float) -> np.ndarray:
        p = self.params
        _, _, yaw, vx, vy, r = z
        delta = self._steer
        cos_d, sin_d = math.cos(delta), math.sin(delta)
        length = p.axle_distance_m
        # vertical loads with longitudinal load transfer [N]
        load_front = max(p.mass_kg * (GRAVITY_MPS2 * p.lr_m - accel * p.cg_height_m) / length, 0.0)
        load_rear = max(p.mass_kg * (GRAVITY_MPS2 * p.lf_m + accel * p.cg_height_m) / length, 0.0)
        # slip angles from the wheels' own velocity (valid forward and backward)
        side_front = vy + p.lf_m * r
        u_front = vx * cos_d + side_front * sin_d
        w_front = -vx * sin_d + side_front * cos_d
        slip_front = -math.atan2(w_front, abs(u_front))
        slip_rear = -math.atan2(vy - p.lr_m * r, abs(vx))
        force_front = self._tyre(slip_front, load_front, p.cornering_stiffness_front)
        force_rear = self._tyre(slip_rear, load_rear, p.cornering_stiffness_rear)
        return np.array([
            vx * math.cos(yaw) - vy * math.sin(yaw),
            vx * math.sin(yaw) + vy * math.cos(yaw),
            r,
            accel - force_front * sin_d / p.mass_kg + vy * r,
            (force_front * cos_d + force_rear) / p.mass_kg - vx * r,
            (p.lf_m * force_front * cos_d - p.lr_m * force_rear) / p.inertia_z_kgm2,
        ])

    def _tyre(self, slip_rad: float, load_n: float, stiffness: float) -> float:
        """Lateral tyre force [N] at a slip angle and vertical load."""
        p = self.params
        peak = p.friction_mu * load_n
        if p.tyre_model == "linear":
            return min(max(stiffness * p.friction_mu * load_n * slip_rad, -peak), peak)
        shape, curv = p.pacejka_shape, p.pacejka_curvature
        stiff = stiffness / shape  # B, so that B*C*D = C_S * mu * Fz
        bx = stiff * slip_rad
        return peak * math.sin(shape * math.atan(bx - curv * (bx - math.atan(bx))))
