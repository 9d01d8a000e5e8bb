"""A closed reference line (centerline or racing line) and Frenet conversions along it.

The line is a periodic cubic spline parametrised by arc length ``s`` [m] on a uniform grid.
Frenet coordinates are ``(s, d)``: ``s`` the arc length of the nearest point on the line,
``d`` the signed lateral offset [m], positive to the LEFT of the direction of travel.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.interpolate import CubicSpline

__all__ = ["ReferenceLine", "wrap_angle", "closed_spline_resample"]

_SEARCH_WINDOW_M = 2.5  # half-width of the local projection search around a hint [m]


def wrap_angle(angle: float | np.ndarray) -> float | np.ndarray:
    """Wrap an angle [rad] to [-pi, pi)."""
    if isinstance(angle, np.ndarray):
        return (angle + np.pi) % (2.0 * np.pi) - np.pi
    return (float(angle) + math.pi) % (2.0 * math.pi) - math.pi


def _chord_param(xy: np.ndarray) -> np.ndarray:
    seg = np.hypot(*np.diff(np.vstack([xy, xy[:1]]), axis=0).T)
    if np.any(seg <= 1e-9):
        raise ValueError("the closed polyline has repeated consecutive points")
    return np.concatenate([[0.0], np.cumsum(seg)])


def closed_spline_resample(
    xy: np.ndarray, spacing_m: float, *extra: np.ndarray
) -> tuple[np.ndarray, ...]:
    """Resample a closed polyline (first point not repeated) to near-uniform arc length.

    Returns ``(xy_new, *extra_new)`` where each extra per-point array is interpolated
    periodically (linear in arc length). Two passes make the spacing uniform in arc length.
    """
    pts = np.asarray(xy, dtype=float)
    extras = [np.asarray(e, dtype=float) for e in extra]
    for _ in range(2):
        t = _chord_param(pts)
        closed = np.vstack([pts, pts[:1]])
        spline = CubicSpline(t, closed, bc_type="periodic")
        dense_t = np.linspace(0.0, t[-1], max(8 * len(pts), 400), endpoint=False)
        dense = spline(dense_t)
        arc = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(dense, axis=0).T))])
        total = arc[-1] + float(np.hypot(*(dense[0] - dense[-1])))
        count = max(int(round(total / spacing_m)), 16)
        target = np.linspace(0.0, total, count, endpoint=False)
        new_t = np.interp(target, np.append(arc, total), np.append(dense_t, t[-1]))
        extras = [np.interp(new_t, t, np.append(e, e[:1])) for e in extras]
        pts = spline(new_t)
    return (pts, *extras)


@dataclass
class ReferenceLine:
    """A closed, smooth line with heading, curvature and wall distances along it.

    ``d_left`` / ``d_right`` are the distances [m] from the line to the left / right wall
    (both positive when the line lies inside the track).
    """

    x: np.ndarray
    y: np.ndarray
    d_left: np.ndarray
    d_right: np.ndarray
    given_kappa: np.ndarray | None = field(default=None, repr=False)  # e.g. a map's own [1/m]
    length: float = field(init=False)
    ds: float = field(init=False)
    s: np.ndarray = field(init=False)
    psi: np.ndarray = field(init=False)
    kappa: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        self.x = np.asarray(self.x, dtype=float)
        self.y = np.asarray(self.y, dtype=float)
        self.d_left = np.asarray(self.d_left, dtype=float)
        self.d_right = np.asarray(self.d_right, dtype=float)
        count = len(self.x)
        if count < 16 or not (len(self.y) == len(self.d_left) == len(self.d_right) == count):
            raise ValueError("a reference line needs >= 16 points and equal-length arrays")
        xy = np.column_stack([self.x, self.y])
        seg = np.hypot(*np.diff(np.vstack([xy, xy[:1]]), axis=0).T)
        self.length = float(seg.sum())
        self.ds = self.length / count
        self.s = np.arange(count) * self.ds
        closed = np.vstack([xy, xy[:1]])
        grid = np.append(self.s, self.length)
        self._spline = CubicSpline(grid, closed, bc_type="periodic")
        # cubic coefficients per interval: p(t) = c3 t^3 + c2 t^2 + c1 t + c0, t = s - s_i
        self._coef = np.asarray(self._spline.c)  # shape (4, count, 2)
        d1 = self._spline(self.s, 1)
        d2 = self._spline(self.s, 2)
        self.psi = np.arctan2(d1[:, 1], d1[:, 0])
        speed = np.hypot(d1[:, 0], d1[:, 1])
        self.kappa = (d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]) / speed**3
        if self.given_kappa is not None:
            given = np.asarray(self.given_kappa, dtype=float)
            if given.shape != (count,) or not np.all(np.isfinite(given)):
                raise ValueError("the given curvature must be one finite number per point")
            self.kappa = given
        self._grid_closed = np.append(self.s, self.length)
        self._kappa_closed = np.append(self.kappa, self.kappa[:1])
        self._left_closed = np.append(self.d_left, self.d_left[:1])
        self._right_closed = np.append(self.d_right, self.d_right[:1])
        self._local_rows = np.column_stack([self.kappa, self.d_left, self.d_right]).tolist()
        # per-interval coefficients as plain floats: fast scalar evaluation in to_frenet
        self._coef_rows = self._coef.transpose(1, 0, 2).reshape(count, 8).tolist()

    def with_walls(self, d_left: np.ndarray, d_right: np.ndarray) -> ReferenceLine:
        """The same line (curvature included) with other wall distances [m]."""
        return ReferenceLine(self.x, self.y, d_left, d_right, given_kappa=self.kappa)

    # ---------------------------------------------------------------- evaluation along s
    def wrap_s(self, s: float | np.ndarray) -> float | np.ndarray:
        """Arc length [m] wrapped into [0, length)."""
        return np.mod(s, self.length)

    def _interp_periodic(self, values: np.ndarray, s: float | np.ndarray) -> np.ndarray:
        grid = self._grid_closed
        return np.interp(np.mod(s, self.length), grid, np.append(values, values[:1]))

    def lerp_weights(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Sample indices (i0, i1) and weight of i1 for periodic linear interpolation at s."""
        pos = np.mod(np.asarray(s, dtype=float), self.length) / self.ds
        i0 = np.floor(pos).astype(int)
        frac = pos - i0
        i0 %= len(self.s)
        return i0, (i0 + 1) % len(self.s), frac

    def interp_stack(self, stack: np.ndarray, s: np.ndarray) -> np.ndarray:
        """Interpolate several per-sample arrays (rows of ``stack``) at once; (rows, len(s))."""
        i0, i1, frac = self.lerp_weights(s)
        return stack[:, i0] * (1.0 - frac) + stack[:, i1] * frac

    def position(self, s: float | np.ndarray) -> np.ndarray:
        """Point(s) on the line [m]; shape (2,) or (n, 2)."""
        return self._spline(np.mod(s, self.length))

    def tangent(self, s: float | np.ndarray) -> np.ndarray:
        """Unit tangent(s)."""
        d1 = self._spline(np.mod(s, self.length), 1)
        return d1 / np.linalg.norm(d1, axis=-1, keepdims=True)

    def heading(self, s: float | np.ndarray) -> float | np.ndarray:
        """Heading of the line [rad] at s."""
        t = self.tangent(s)
        return np.arctan2(t[..., 1], t[..., 0])

    def curvature(self, s: float | np.ndarray) -> np.ndarray:
        """Curvature [1/m] at s (positive: turning left)."""
        return np.interp(np.mod(s, self.length), self._grid_closed, self._kappa_closed)

    def width_left(self, s: float | np.ndarray) -> np.ndarray:
        """Distance from the line to the left wall [m] at s."""
        return np.interp(np.mod(s, self.length), self._grid_closed, self._left_closed)

    def width_right(self, s: float | np.ndarray) -> np.ndarray:
        """Distance from the line to the right wall [m] at s."""
        return np.interp(np.mod(s, self.length), self._grid_closed, self._right_closed)

    def local(self, s: float) -> tuple[float, float, float]:
        """(curvature [1/m], left width [m], right width [m]) at one s, as plain floats."""
        s = s % self.length
        i = min(int(s / self.ds), len(self.s) - 1)
        frac = s / self.ds - i
        j = (i + 1) % len(self.s)
        k, dl, dr = self._local_rows[i]
        k1, dl1, dr1 = self._local_rows[j]
        return k + (k1 - k) * frac, dl + (dl1 - dl) * frac, dr + (dr1 - dr) * frac

    def interp(self, values: np.ndarray, s: float | np.ndarray) -> np.ndarray:
        """Periodic linear interpolation of any per-sample array at arc length s."""
        return self._interp_periodic(np.asarray(values, dtype=float), s)

    # ---------------------------------------------------------------- Frenet conversions
    def to_cartesian(
        self, s: float | np.ndarray, d: float | np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Frenet (s, d) -> Cartesian (x, y) [m]."""
        s_arr = np.asarray(s, dtype=float)
        d_arr = np.asarray(d, dtype=float)
        p = self.position(s_arr)
        t = self.tangent(s_arr)
        x = p[..., 0] - d_arr * t[..., 1]
        y = p[..., 1] + d_arr * t[..., 0]
        return x, y

    def to_frenet(self, x: float, y: float, s_hint: float | None = None) -> tuple[float, float]:
        """Cartesian (x, y) -> Frenet (s, d) by projection onto the line.

        With ``s_hint`` (e.g. the previous s) the search is local, which keeps the answer on
        the right part of a track whose parts lie close together; it falls back to a global
        search when the local minimum sits at the edge of the search window.
        """
        index = self._nearest_index(x, y, s_hint)
        s = self._refine(x, y, index * self.ds)
        px, py, tx, ty, _, _ = self._eval_scalar(s)
        d = (tx * (y - py) - ty * (x - px)) / math.hypot(tx, ty)
        return s, d

    def _eval_scalar(self, s: float) -> tuple[float, float, float, float, float, float]:
        """Position, first and second derivative of the spline at one s (plain floats)."""
        s = s % self.length
        i = min(int(s / self.ds), len(self._coef_rows) - 1)
        t = s - i * self.ds
        a3x, a3y, a2x, a2y, a1x, a1y, a0x, a0y = self._coef_rows[i]
        px = ((a3x * t + a2x) * t + a1x) * t + a0x
        py = ((a3y * t + a2y) * t + a1y) * t + a0y
        dx = (3.0 * a3x * t + 2.0 * a2x) * t + a1x
        dy = (3.0 * a3y * t + 2.0 * a2y) * t + a1y
        ddx = 6.0 * a3x * t + 2.0 * a2x
        ddy = 6.0 * a3y * t + 2.0 * a2y
        return px, py, dx, dy, ddx, ddy

    def to_frenet_many(
        self, x: np.ndarray, y: np.ndarray, s_hint: float | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Project a sequence of points, each using the previous answer as its hint."""
        s_out = np.empty(len(x))
        d_out = np.empty(len(x))
        hint = s_hint
        for i, (xi, yi) in enumerate(zip(x, y, strict=True)):
            s_out[i], d_out[i] = self.to_frenet(float(xi), float(yi), hint)
            hint = s_out[i]
        return s_out, d_out

    def _nearest_index(self, x: float, y: float, s_hint: float | None) -> int:
        count = len(self.x)
        if s_hint is not None and math.isfinite(s_hint):
            half = max(int(_SEARCH_WINDOW_M / self.ds), 3)
            center = int(round((s_hint % self.length) / self.ds))
            idx = np.arange(center - half, center + half + 1) % count
            dist2 = (self.x[idx] - x) ** 2 + (self.y[idx] - y) ** 2
            local = int(np.argmin(dist2))
            if 0 < local < len(idx) - 1:
                return int(idx[local])
        dist2 = (self.x - x) ** 2 + (self.y - y) ** 2
        return int(np.argmin(dist2))

    def _refine(self, x: float, y: float, s0: float) -> float:
        """Newton iterations on (p(s) - q) . p'(s) = 0, kept within two samples of s0."""
        s = s0
        low, high = s0 - 2.0 * self.ds, s0 + 2.0 * self.ds
        for _ in range(8):
            px, py, dx, dy, ddx, ddy = self._eval_scalar(s)
            ex, ey = px - x, py - y
            grad = ex * dx + ey * dy
            hess = dx * dx + dy * dy + ex * ddx + ey * ddy
            if hess <= 1e-12:
                break
            s_new = min(max(s - grad / hess, low), high)
            done = abs(s_new - s) < 1e-11
            s = s_new
            if done:
                break
        return s % self.length

    def heading_error(self, s: float, yaw: float) -> float:
        """Heading of a body [rad] relative to the line at s, wrapped to [-pi, pi)."""
        _, _, dx, dy, _, _ = self._eval_scalar(s)
        return float(wrap_angle(yaw - math.atan2(dy, dx)))

    def progress(self, s_prev: float, s_new: float) -> float:
        """Signed arc length travelled from s_prev to s_new, across the start line too [m]."""
        delta = (s_new - s_prev) % self.length
        return delta - self.length if delta > 0.5 * self.length else delta
