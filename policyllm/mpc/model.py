"""The kinematic bicycle in Frenet coordinates of a reference line (CasADi, symbolic).

State ``x = [s, n, dphi, delta, v]``: arc length [m], lateral offset to the line [m, + left],
heading error to the line [rad], steering angle [rad], speed [m/s] (negative: backwards).
Input ``u = [ddelta, a]``: steering rate [rad/s] and longitudinal acceleration [m/s^2].

    s'    = v cos(dphi) / (1 - kappa n)
    n'    = v sin(dphi)
    dphi' = v tan(delta) / L - kappa s'
    delta' = ddelta
    v'    = a
"""

from __future__ import annotations

import casadi as ca

__all__ = ["STATE_NAMES", "INPUT_NAMES", "frenet_ode", "rk4_step"]

STATE_NAMES = ("s", "n", "dphi", "delta", "v")
INPUT_NAMES = ("ddelta", "a")


def frenet_ode(x: ca.SX, u: ca.SX, kappa: ca.SX, wheelbase_m: float) -> ca.SX:
    """Time derivative of the Frenet state for curvature ``kappa`` of the line [1/m]."""
    n, dphi, delta, v = x[1], x[2], x[3], x[4]
    s_dot = v * ca.cos(dphi) / (1.0 - kappa * n)
    return ca.vertcat(
        s_dot,
        v * ca.sin(dphi),
        v * ca.tan(delta) / wheelbase_m - kappa * s_dot,
        u[0],
        u[1],
    )


def rk4_step(x: ca.SX, u: ca.SX, kappa: ca.SX, dt_s: float, wheelbase_m: float) -> ca.SX:
    """One explicit Runge-Kutta-4 step of length ``dt_s`` with ``u`` and ``kappa`` held."""
    k1 = frenet_ode(x, u, kappa, wheelbase_m)
    k2 = frenet_ode(x + 0.5 * dt_s * k1, u, kappa, wheelbase_m)
    k3 = frenet_ode(x + 0.5 * dt_s * k2, u, kappa, wheelbase_m)
    k4 = frenet_ode(x + dt_s * k3, u, kappa, wheelbase_m)
    return x + dt_s / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
