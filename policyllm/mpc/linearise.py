"""The MPC's prediction model linearised along a plan (what one RTI step linearises too).

A :class:`HorizonPlan` is a plan of the MPC (its states, inputs and the track data it saw) or a
nominal one built from a car state alone; :func:`linearise` gives the affine model

    y[k+1] = A_k y[k] + B_k u[k] + c_k,    y = [n, dphi, delta, v],  u = [ddelta, a]

(the arc length ``s`` feeds no other state, so it is left out), and the lateral acceleration
``v^2 tan(delta) / L`` linearised at every stage. The guard's horizon feasibility problem is
posed on this model.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

__all__ = ["HorizonPlan", "Linearisation", "corridor_plan", "linearise", "nominal_plan", "NY"]

NY = 4  # reduced state: n, dphi, delta, v


@dataclass(frozen=True)
class HorizonPlan:
    """A plan over the horizon and the track data along it (stage arrays have N+1 rows)."""

    states: np.ndarray  # (N+1, 5): s [m], n [m], dphi [rad], delta [rad], v [m/s]
    inputs: np.ndarray  # (N, 2): steering rate [rad/s], acceleration [m/s^2]
    kappa: np.ndarray  # (N+1,) curvature of the line followed [1/m]
    n_lo: np.ndarray  # (N+1,) right edge of the corridor, before the margin [m]
    n_up: np.ndarray  # (N+1,) left edge of the corridor, before the margin [m]
    # where the plan comes from: "mpc" (the MPC's last solve), "track" (a nominal plan along
    # the track's corridor ahead of the car) or "nominal" (straight walls from one reading)
    source: str = "mpc"

    @property
    def horizon(self) -> int:
        return int(self.inputs.shape[0])


@dataclass(frozen=True)
class Linearisation:
    """The affine model along a plan: dynamics per stage and the lateral acceleration."""

    y0: np.ndarray  # (4,) the first state of the plan (the car's state)
    a: np.ndarray  # (N, 4, 4)
    b: np.ndarray  # (N, 4, 2)
    c: np.ndarray  # (N, 4)
    lat0: np.ndarray  # (N+1,) lateral acceleration = lat0 + lat_delta * delta + lat_v * v
    lat_delta: np.ndarray  # (N+1,)
    lat_v: np.ndarray  # (N+1,)


def nominal_plan(
    lateral_offset_m: float,
    speed_mps: float,
    half_width_left_m: float,
    half_width_right_m: float,
    horizon: int,
    dt_s: float,
    car_width_m: float = 0.0,
    curvature_radpm: float = 0.0,
) -> HorizonPlan:
    """A plan for a car known only by its state: keep offset and speed on a line of constant
    curvature between straight walls (the corridor is the walls less half the car width)."""
    n1 = horizon + 1
    states = np.zeros((n1, 5))
    states[:, 0] = speed_mps * dt_s * np.arange(n1)
    states[:, 1] = lateral_offset_m
    states[:, 4] = speed_mps
    half = 0.5 * car_width_m
    return HorizonPlan(
        states=states,
        inputs=np.zeros((horizon, 2)),
        kappa=np.full(n1, curvature_radpm),
        n_lo=np.full(n1, -(half_width_right_m - half)),
        n_up=np.full(n1, half_width_left_m - half),
        source="nominal",
    )


def corridor_plan(
    lateral_offset_m: float,
    speed_mps: float | np.ndarray,
    left_m: np.ndarray,
    right_m: np.ndarray,
    kappa_radpm: np.ndarray,
    dt_s: float,
    wheelbase_m: float | None = None,
    max_steer_rad: float = 0.4,
) -> HorizonPlan:
    """A nominal plan along a known corridor: the car keeps its offset at the speed(s)
    ``speed_mps`` (one, or one per stage) while the corridor's half-widths (``left_m``/``right_m``, already less the car's half width and any
    buffer, one per stage, N+1) and the line's curvature change stage by stage, as they do
    ahead of the car on a track. With ``wheelbase_m`` the steering holds the line's curvature
    (``atan(L kappa)``, within ``max_steer_rad``), so the linearisation point of a curved stage
    is the steady turn rather than a straight wheel."""
    left, right = np.asarray(left_m, dtype=float), np.asarray(right_m, dtype=float)
    kappa = np.asarray(kappa_radpm, dtype=float)
    n1 = left.shape[0]
    if right.shape != (n1,) or kappa.shape != (n1,) or n1 < 2:
        raise ValueError("corridor_plan needs N+1 half-widths and curvatures per side")
    speed = np.broadcast_to(np.asarray(speed_mps, dtype=float), (n1,))
    states = np.zeros((n1, 5))
    states[1:, 0] = np.cumsum(0.5 * (speed[1:] + speed[:-1]) * dt_s)
    states[:, 1] = lateral_offset_m
    states[:, 4] = speed
    inputs = np.zeros((n1 - 1, 2))
    inputs[:, 1] = np.diff(speed) / dt_s  # the acceleration that gives these speeds [m/s^2]
    if wheelbase_m is not None:
        states[:, 3] = np.clip(np.arctan(wheelbase_m * kappa), -max_steer_rad, max_steer_rad)
    return HorizonPlan(states=states, inputs=inputs, kappa=kappa,
                       n_lo=-right, n_up=left, source="track")


_STAGE_ROWS = 4 + 16 + 8  # per stage: next reduced state, d next / d y (4x4), d next / d u (4x2)


@lru_cache(maxsize=16)
def _stage_jacobians(horizon: int, dt_s: float, wheelbase_m: float):
    """CasADi function: plan (5 x N, 2 x N, 1 x N) -> per stage (a column), the next reduced
    state and its Jacobians, dense and stacked (``_STAGE_ROWS`` x N, column-major blocks)."""
    import casadi as ca

    from .model import rk4_step

    x = ca.SX.sym("x", 5)
    u = ca.SX.sym("u", 2)
    kappa = ca.SX.sym("kappa")
    nxt = rk4_step(x, u, kappa, dt_s, wheelbase_m)[1:]
    y = x[1:]
    stacked = ca.vertcat(nxt, ca.vec(ca.densify(ca.jacobian(nxt, y))),
                         ca.vec(ca.densify(ca.jacobian(nxt, u))))
    return ca.Function("stage_jac", [x, u, kappa], [stacked]).map(horizon)


def _evaluate(fn, xs: np.ndarray, us: np.ndarray, kappa: np.ndarray) -> np.ndarray:
    """``fn`` on numpy arrays through CasADi's buffer interface: no DM is built (a third of
    the time of a plain call with its conversions)."""
    args = [np.asfortranarray(xs), np.asfortranarray(us), np.asfortranarray(kappa)]
    out = np.empty(fn.size_out(0), order="F")
    buffer, trigger = fn.buffer()
    for i, arg in enumerate(args):
        buffer.set_arg(i, memoryview(arg))
    buffer.set_res(0, memoryview(out))
    trigger()
    return out


def linearise(plan: HorizonPlan, dt_s: float, wheelbase_m: float) -> Linearisation:
    """The affine model of the MPC's RK4 Frenet kinematics along ``plan``."""
    n = plan.horizon
    xs = np.asarray(plan.states, dtype=float)
    us = np.asarray(plan.inputs, dtype=float)
    fn = _stage_jacobians(n, float(dt_s), float(wheelbase_m))
    out = _evaluate(fn, xs[:-1].T, us.T, np.asarray(plan.kappa[:-1], dtype=float)[None, :])
    nxt = out[:4].T  # (N, 4)
    a = out[4:20].reshape(4, 4, n, order="F").transpose(2, 0, 1)  # (N, 4, 4)
    b = out[20:_STAGE_ROWS].reshape(4, 2, n, order="F").transpose(2, 0, 1)  # (N, 4, 2)
    y = xs[:-1, 1:]
    c = nxt - np.einsum("kij,kj->ki", a, y) - np.einsum("kij,kj->ki", b, us)
    delta, v = xs[:, 3], xs[:, 4]
    lat = v**2 * np.tan(delta) / wheelbase_m
    lat_delta = v**2 / (wheelbase_m * np.cos(delta) ** 2)
    lat_v = 2.0 * v * np.tan(delta) / wheelbase_m
    lat0 = lat - lat_delta * delta - lat_v * v
    return Linearisation(xs[0, 1:].copy(), a, b, c, lat0, lat_delta, lat_v)
