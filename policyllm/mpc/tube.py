"""The corridor tube: the wall margin closes in from where the car is, over :data:`TUBE_S`.

A committed ``wall_margin`` wider than the car's present clearance would put the car outside
the MPC's corridor at the first stages, however it steers: the solve needs slack there. So the
MPC and the guard both use the same tube. At stage ``k`` (time ``t_k``) the margin on each side
is

    m_k = min(margin, (1 - a_k) * margin + a_k * c0),    a_k = max(0, 1 - (t_k / TUBE_S)^3)

where ``c0`` is the car's clearance to that corridor edge (before the margin), now and along
the stages the tube is open (the nearest the edge comes while the car keeps its offset; never
below 0: the tube never lets the plan past the corridor itself). A car inside
the margin band (``c0 >= margin``) meets the plain margin at every stage; a car outside it is
met where it is and must reach the margin within :data:`TUBE_S`. For a fixed margin this is
exact; the guard's repair, where the margin is a variable, uses the affine form
``(1 - a_k) * margin + a_k * c0``, which is never looser (it is the same for ``margin >= c0``).
"""

from __future__ import annotations

import numpy as np

__all__ = ["TUBE_S", "tube_weights", "tube_clearances", "tube_margins", "tube_corridor"]

TUBE_S = 1.5  # time over which the margin closes in from the car's clearance [s]
HORIZON_SHARE = 0.75  # the tube closes within this share of a short horizon [-]
EDGE_EPS_M = 1e-6  # the car sits this far inside the tube's first edge [m]


def tube_weights(stages: int, dt_s: float, tube_s: float | None = None,
                 elapsed_s: float = 0.0) -> np.ndarray:
    """``a_k`` for stages ``k = 0..stages-1``: 1 at the car, ``1 - (t / tube_s)^3`` after it
    and 0 from ``tube_s`` on. The cube matches how a car can first move sideways: from rest
    the offset grows with ``v * dphi``, both of them growing with time, so a tube that closed
    in linearly would already need slack at the first stages. ``elapsed_s``: time since the
    margin was set; the tube keeps closing on that clock, so a receding horizon cannot put the
    margin off for ever."""
    t = elapsed_s + dt_s * np.arange(stages)
    span = TUBE_S if tube_s is None else tube_s
    span = min(span, HORIZON_SHARE * dt_s * max(stages - 1, 1))  # the margin holds at the end
    return np.clip(1.0 - (t / span) ** 3, 0.0, 1.0)


def tube_clearances(n_lo: np.ndarray, n_up: np.ndarray, n_car_m: float,
                    weights: np.ndarray) -> tuple[float, float]:
    """The car's clearance to the right and left corridor edges (before the margin) over the
    stages where the tube is open (``weights > 0``), at its present offset; at least 0 [m]."""
    open_ = weights > 0.0
    right = float(np.min(n_car_m - np.asarray(n_lo, dtype=float)[open_]))
    left = float(np.min(np.asarray(n_up, dtype=float)[open_] - n_car_m))
    return max(right - EDGE_EPS_M, 0.0), max(left - EDGE_EPS_M, 0.0)


def tube_margins(margin: float, clearance_m: float, weights: np.ndarray) -> np.ndarray:
    """Margin per stage on one side (``clearance_m``: from :func:`tube_clearances`) [m]."""
    ramp = (1.0 - weights) * margin + weights * clearance_m
    return np.minimum(margin, ramp)


def tube_corridor(n_lo: np.ndarray, n_up: np.ndarray, n_car_m: float, margin: float,
                  dt_s: float, elapsed_s: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """The corridor edges (before the margin, one per stage from the car's stage 0) widened so
    that ``edge - margin`` follows the tube: what the MPC's constraint ``n_lo + margin <= n <=
    n_up - margin`` then enforces is :func:`tube_margins` on both sides."""
    n_lo, n_up = np.asarray(n_lo, dtype=float), np.asarray(n_up, dtype=float)
    weights = tube_weights(n_up.shape[0], dt_s, elapsed_s=elapsed_s)
    if not np.any(weights > 0.0):
        return n_lo, n_up  # the tube has closed: the plain margin
    clear_right, clear_left = tube_clearances(n_lo, n_up, n_car_m, weights)
    left = tube_margins(margin, clear_left, weights)
    right = tube_margins(margin, clear_right, weights)
    return n_lo - (margin - right), n_up + (margin - left)
