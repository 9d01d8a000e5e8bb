"""Racing line (minimum curvature, approximately) and reference speed profiles.

The racing line shifts each centerline point along its normal by ``alpha_i`` so that the sum of
squared second differences of the points (a stand-in for curvature on a uniform grid) is
smallest, with ``alpha_i`` kept inside the walls minus a buffer. That is a bounded linear least
squares problem; a couple of re-linearisations around the new line tighten it.
"""

from __future__ import annotations

import math

import numpy as np
import osqp
from scipy.sparse import diags, identity, triu

from .geometry import ReferenceLine, closed_spline_resample

__all__ = ["min_curvature_offsets", "racing_line", "speed_profile"]


def _second_difference(count: int):
    main = -2.0 * np.ones(count)
    off = np.ones(count - 1)
    d2 = diags([main, off, off], [0, 1, -1], format="lil")
    d2[0, count - 1] = 1.0
    d2[count - 1, 0] = 1.0
    return d2.tocsr()


def min_curvature_offsets(
    x: np.ndarray,
    y: np.ndarray,
    normal_x: np.ndarray,
    normal_y: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    iterations: int = 4,
    regularisation: float = 1e-6,
) -> np.ndarray:
    """Offsets alpha [m] along the normals that make sum(kappa^2 ds) approximately smallest.

    Squared second differences ``|P[i-1] - 2 P[i] + P[i+1]|^2`` equal ``kappa^2 ds^4``; rows are
    weighted by ``ds^-1.5`` of the previous iterate, so the sum approximates the integral of
    ``kappa^2`` and points bunched on the inside of a turn are not favoured.
    """
    count = len(x)
    d2 = _second_difference(count)
    lo = np.minimum(lower, upper - 1e-6)
    alpha = np.zeros(count)
    nx, ny = diags(normal_x), diags(normal_y)
    for _ in range(iterations):
        px, py = x + alpha * normal_x, y + alpha * normal_y
        seg = np.hypot(np.diff(np.append(px, px[0])), np.diff(np.append(py, py[0])))
        local = 0.5 * (seg + np.roll(seg, 1))
        weight = diags((local / local.mean()) ** -1.5)
        ax = weight @ d2 @ nx
        ay = weight @ d2 @ ny
        bx = weight @ (d2 @ x)
        by = weight @ (d2 @ y)
        hessian = (ax.T @ ax + ay.T @ ay + regularisation * identity(count)).tocsc()
        gradient = ax.T @ bx + ay.T @ by
        alpha = _box_qp(hessian, gradient, lo, upper, alpha)
    return alpha


def _box_qp(
    hessian, gradient: np.ndarray, lower: np.ndarray, upper: np.ndarray, start: np.ndarray
) -> np.ndarray:
    """min 1/2 a'Ha + g'a subject to lower <= a <= upper (OSQP, polished)."""
    solver = osqp.OSQP()
    try:
        solver.setup(
            triu(hessian, format="csc"),
            gradient,
            identity(len(gradient), format="csc"),
            lower,
            upper,
            eps_abs=1e-8,
            eps_rel=1e-8,
            max_iter=20000,
            polishing=True,
            verbose=False,
        )
        solver.warm_start(x=start)
        result = solver.solve(raise_error=False)
    except osqp.OSQPException as exc:  # invalid data (e.g. absurd bounds): OSQP's own error
        raise ValueError(f"the racing-line QP could not be set up (OSQP error {exc})") from None
    if result.x is None or not np.all(np.isfinite(result.x)):
        raise ValueError("the racing-line QP failed")
    return np.clip(result.x, lower, upper)


def racing_line(
    centerline: ReferenceLine,
    buffer_m: float,
    spacing_m: float = 0.25,
    output_spacing_m: float = 0.05,
) -> ReferenceLine:
    """A smooth minimum-curvature-like line inside the walls less ``buffer_m``.

    The wall distances of the returned line are measured from the line itself (along the
    centerline normal, which differs from the racing line normal by a small angle).
    """
    count = max(int(round(centerline.length / spacing_m)), 32)
    s_grid = np.linspace(0.0, centerline.length, count, endpoint=False)
    base = centerline.position(s_grid)
    tangent = centerline.tangent(s_grid)
    nx, ny = -tangent[:, 1], tangent[:, 0]
    w_left = centerline.width_left(s_grid)
    w_right = centerline.width_right(s_grid)
    lower = -(w_right - buffer_m)
    upper = w_left - buffer_m
    narrow = lower > upper  # narrower than two buffers: stay in the middle
    middle = 0.5 * (w_left - w_right)
    lower = np.where(narrow, middle - 1e-6, lower)
    upper = np.where(narrow, middle + 1e-6, upper)
    alpha = min_curvature_offsets(base[:, 0], base[:, 1], nx, ny, lower, upper)
    xy = np.column_stack([base[:, 0] + alpha * nx, base[:, 1] + alpha * ny])
    dl = w_left - alpha
    dr = w_right + alpha
    xy, dl, dr = closed_spline_resample(xy, output_spacing_m, dl, dr)
    line = ReferenceLine(xy[:, 0], xy[:, 1], dl, dr)
    return _walls_from_centerline(line, centerline)


def _walls_from_centerline(line: ReferenceLine, centerline: ReferenceLine) -> ReferenceLine:
    """Recompute a line's wall distances from its centerline Frenet offsets."""
    s_c, d_c = centerline.to_frenet_many(line.x, line.y, s_hint=None)
    d_left = centerline.width_left(s_c) - d_c
    d_right = centerline.width_right(s_c) + d_c
    return ReferenceLine(line.x, line.y, d_left, d_right)


def speed_profile(
    kappa: np.ndarray,
    ds: float,
    lateral_accel_max: float,
    accel_max: float,
    brake_max: float,
    v_top: float,
    v_floor: float = 0.3,
) -> np.ndarray:
    """Reference speed [m/s] along a closed line from curvature and acceleration limits.

    ``v = sqrt(alat / |kappa|)`` capped at ``v_top``, then a forward pass limits acceleration
    and a backward pass limits braking; the available longitudinal acceleration shrinks with
    the lateral acceleration in use (friction circle). All limits are positive numbers.
    """
    if min(lateral_accel_max, accel_max, brake_max, v_top) <= 0:
        raise ValueError("speed profile limits must be positive")
    k_abs = np.maximum(np.abs(np.asarray(kappa, dtype=float)), 1e-6)
    v_limit = np.minimum(np.sqrt(lateral_accel_max / k_abs), v_top)
    v_limit = np.maximum(v_limit, min(v_floor, v_top))
    count = len(v_limit)
    start = int(np.argmin(v_limit))
    order = (np.arange(count) + start) % count
    v = v_limit.copy()
    for limit, sign in ((accel_max, 1), (brake_max, -1)):
        seq = order if sign > 0 else order[::-1]
        for _ in range(2):  # two rounds close the loop across the start point
            prev = v[seq[0]]
            for idx in seq[1:]:
                used = min((prev * prev * k_abs[idx]) / lateral_accel_max, 1.0)
                available = limit * math.sqrt(max(1.0 - used * used, 0.0))
                reachable = math.sqrt(prev * prev + 2.0 * max(available, 0.05 * limit) * ds)
                if v[idx] > reachable:
                    v[idx] = reachable
                prev = v[idx]
            v[seq[0]] = min(v[seq[0]], math.sqrt(prev * prev + 2.0 * limit * ds))
    return v
