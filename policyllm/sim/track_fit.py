"""Geometry from measured track data: smoothing-spline fit, self-intersection, wall clipping.

- :func:`fit_centerline` fits a periodic smoothing spline through a measured centerline and
  resamples it uniformly, as TUMFTM's track preparation does; the smoothing is tied to the
  point spacing and to the point noise estimated from the data (robust spread of third
  differences). The fit residual is reported.
- :func:`find_self_intersection` names the first segment of a closed polyline that crosses
  another one (shapely).
- :func:`clip_walls` limits each wall on the inside of a turn to
  :data:`WALL_CLIP_FRACTION` of the turn radius: beyond the centre of curvature the Frenet
  frame is singular (``1 - kappa d <= 0``). The clipped wall meets the data's wall with a
  slope of at most :data:`WALL_CLIP_SLOPE`, so a sharp kink gives a wedge, not a spike.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.interpolate import make_smoothing_spline
from scipy.ndimage import gaussian_filter1d
from shapely import LinearRing, LineString, STRtree

from .geometry import ReferenceLine

__all__ = [
    "SMOOTHING_PER_SPACING",
    "WALL_CLIP_FRACTION",
    "CenterlineFit",
    "WallClip",
    "fit_centerline",
    "find_self_intersection",
    "clip_walls",
    "slope_limited",
]

SMOOTHING_PER_SPACING = 0.5  # smallest smoothing length, in point spacings ...
SMOOTHING_MIN_M = 0.1  # ... and in metres (rounding noise of dense files) [m]
NOISE_BANDWIDTH = 6.0  # smoothing length per (noise^2 x spacing)^(1/5)
KAPPA_AVERAGING = 2.0  # the curvature is averaged over this many smoothing lengths ...
KAPPA_AVERAGING_PER_RADIUS = 0.25  # ... but over at most this fraction of the turn radius
WALL_CLIP_FRACTION = 0.9  # inner walls are kept within this fraction of the turn radius
WALL_CLIP_SLOPE = 1.0  # a clipped wall returns to the data at most this steeply [m/m]
_NOISE_FROM_THIRD_DIFF = 1.4826 / np.sqrt(20.0)  # MAD -> sigma for a third difference


@dataclass(frozen=True)
class CenterlineFit:
    """A fitted, uniformly resampled centerline and how far it lies from the data."""

    xy: np.ndarray  # (n, 2) resampled points [m]
    kappa: np.ndarray  # curvature of the fitted spline at those points [1/m]
    w_left: np.ndarray  # wall distances from the fitted line [m]
    w_right: np.ndarray
    residual_rms_m: float  # distance of the data points from the fit, rms [m]
    residual_max_m: float  # the same, largest [m]
    bandwidth_m: float  # smoothing length [m]
    method: str  # "smoothing spline" | "interpolating spline" | "file"

    def report(self) -> dict[str, float | str]:
        """The figures for logs and summaries."""
        return {
            "method": self.method,
            "residual_rms_m": round(self.residual_rms_m, 5),
            "residual_max_m": round(self.residual_max_m, 5),
            "smoothing_length_m": round(self.bandwidth_m, 4),
        }


@dataclass(frozen=True)
class WallClip:
    """What :func:`clip_walls` changed on one line."""

    fraction: float  # of the turn radius
    points: int  # samples whose inner wall was moved in
    largest_m: float  # largest distance a wall was moved [m]

    def report(self) -> dict[str, float | int]:
        return {"fraction": self.fraction, "points": self.points,
                "largest_m": round(self.largest_m, 4)}


def _noise_sigma(points: np.ndarray) -> float:
    """Point noise [m] from the robust spread of periodic third differences."""
    d3 = np.roll(points, -3, 0) - 3 * np.roll(points, -2, 0) + 3 * np.roll(points, -1, 0) - points
    return float(_NOISE_FROM_THIRD_DIFF * np.median(np.abs(d3)))


def _average_curvature(kappa: np.ndarray, width_m: float, ds: float) -> np.ndarray:
    """Gaussian average of the curvature over ``width_m``, narrowed where the line turns
    tightly (at most :data:`KAPPA_AVERAGING_PER_RADIUS` of the local radius)."""
    if width_m < ds:
        return kappa
    widths = width_m * 0.5 ** np.arange(6)
    levels = np.array([gaussian_filter1d(kappa, w / ds, mode="wrap") for w in widths])
    allowed = KAPPA_AVERAGING_PER_RADIUS / np.maximum(np.abs(levels[0]), 1e-9)
    choice = np.minimum(np.searchsorted(-widths, -allowed), len(widths) - 1)
    return levels[choice, np.arange(len(kappa))]


def fit_centerline(
    xy: np.ndarray, w_left: np.ndarray, w_right: np.ndarray, spacing_m: float
) -> CenterlineFit:
    """Periodic smoothing spline through a closed centerline (first point not repeated).

    Each coordinate is a cubic smoothing spline (``scipy.interpolate.make_smoothing_spline``)
    over arc length, made periodic by wrapping a few smoothing lengths of points around the
    start. The smoothing length ``b`` [m] follows the point noise and spacing:
    ``b = max(NOISE_BANDWIDTH (sigma^2 h)^(1/5), SMOOTHING_PER_SPACING h, SMOOTHING_MIN_M)``;
    the curvature is
    then averaged over ``b`` again (a circle keeps its curvature, noise does not). The walls
    stay where the data put them: each width is corrected by the fit's normal displacement at
    its point. Raises ``ValueError`` when the fit is impossible.
    """
    pts = np.asarray(xy, dtype=float)
    seg = np.hypot(*np.diff(np.vstack([pts, pts[:1]]), axis=0).T)
    if np.any(seg <= 1e-9):
        raise ValueError("the closed polyline has repeated consecutive points")
    count = len(pts)
    spacing = float(np.median(seg))
    sigma = _noise_sigma(pts)
    bandwidth = max(NOISE_BANDWIDTH * (sigma**2 * spacing) ** 0.2,
                    SMOOTHING_PER_SPACING * spacing, SMOOTHING_MIN_M)
    t = np.concatenate([[0.0], np.cumsum(seg)])
    total = float(t[-1])
    pad = min(count, max(20, int(4.0 * bandwidth / spacing) + 4))
    arc = np.concatenate([t[count - pad:count] - total, t[:count], t[:pad] + total])
    wrapped = np.vstack([pts[count - pad:], pts, pts[:pad]])
    lam = bandwidth**4 / spacing
    sx = make_smoothing_spline(arc, wrapped[:, 0], lam=lam)
    sy = make_smoothing_spline(arc, wrapped[:, 1], lam=lam)
    dense_t = np.linspace(0.0, total, max(10 * count, 2000), endpoint=False)
    dense = np.column_stack([sx(dense_t), sy(dense_t)])
    dense_arc = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(dense, axis=0).T))])
    length = dense_arc[-1] + float(np.hypot(*(dense[0] - dense[-1])))
    n_out = max(int(round(length / spacing_m)), 16)
    new_t = np.interp(np.linspace(0.0, length, n_out, endpoint=False),
                      np.append(dense_arc, length), np.append(dense_t, total))
    out = np.column_stack([sx(new_t), sy(new_t)])
    dx, dy, ddx, ddy = sx(new_t, 1), sy(new_t, 1), sx(new_t, 2), sy(new_t, 2)
    kappa = (dx * ddy - dy * ddx) / np.hypot(dx, dy) ** 3
    kappa = _average_curvature(kappa, KAPPA_AVERAGING * bandwidth, length / n_out)
    # residuals and the width correction at the data points
    fitted = np.column_stack([sx(t[:-1]), sy(t[:-1])])
    normal = np.column_stack([-sy(t[:-1], 1), sx(t[:-1], 1)])
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    residual = pts - fitted
    shift = np.einsum("ij,ij->i", residual, normal)  # data point left of the fit [m]
    wl = np.interp(new_t, t, np.append(w_left + shift, w_left[0] + shift[0]))
    wr = np.interp(new_t, t, np.append(w_right - shift, w_right[0] - shift[0]))
    if not (np.all(np.isfinite(out)) and np.all(np.isfinite(kappa))):
        raise ValueError("the smoothing spline is not finite")
    distance = np.hypot(residual[:, 0], residual[:, 1])
    return CenterlineFit(out, kappa, wl, wr, float(np.sqrt(np.mean(distance**2))),
                         float(distance.max()), bandwidth, "smoothing spline")


def find_self_intersection(xy: np.ndarray) -> tuple[int, int] | None:
    """Indices (i, j) of two non-adjacent segments of a closed polyline that cross, or None.

    Segment ``i`` joins point ``i`` to point ``i + 1`` (the last one closes the loop).
    """
    pts = np.asarray(xy, dtype=float)
    if LinearRing(pts).is_simple:
        return None
    ends = np.roll(pts, -1, axis=0)
    segments = [LineString([a, b]) for a, b in zip(pts, ends, strict=True)]
    count = len(segments)
    left, right = STRtree(segments).query(segments, predicate="intersects")
    gap = np.abs(left - right)
    crossing = (gap > 1) & (gap < count - 1)
    if not np.any(crossing):  # e.g. a segment folding back onto its neighbour
        overlap = [(int(i), int(j)) for i, j in zip(left, right, strict=True)
                   if i != j and segments[i].overlaps(segments[j])]
        return min(overlap) if overlap else (0, 0)
    pairs = sorted((int(min(a, b)), int(max(a, b)))
                   for a, b in zip(left[crossing], right[crossing], strict=True))
    return pairs[0]


def slope_limited(limit: np.ndarray, step: float) -> np.ndarray:
    """Largest function below ``limit`` that changes by at most ``step`` per sample (closed)."""
    out = limit.copy()
    count = len(out)
    for order in (range(2 * count), range(2 * count, 0, -1)):  # twice round, both ways
        prev = np.inf
        for k in order:
            i = k % count
            prev = min(out[i], prev + step)
            out[i] = prev
    return out


def clip_walls(line: ReferenceLine, fraction: float = WALL_CLIP_FRACTION
               ) -> tuple[ReferenceLine, WallClip]:
    """Move inner walls in to ``fraction`` of the turn radius where they lie beyond it."""
    if not 0.0 < fraction < 1.0:
        raise ValueError("the wall clip fraction must lie in (0, 1)")
    kappa = line.kappa
    with np.errstate(divide="ignore"):
        limit_left = np.where(kappa > 0, fraction / np.abs(kappa), np.inf)
        limit_right = np.where(kappa < 0, fraction / np.abs(kappa), np.inf)
    limit_left = slope_limited(limit_left, WALL_CLIP_SLOPE * line.ds)
    limit_right = slope_limited(limit_right, WALL_CLIP_SLOPE * line.ds)
    d_left = np.minimum(line.d_left, limit_left)
    d_right = np.minimum(line.d_right, limit_right)
    moved = np.maximum(line.d_left - d_left, line.d_right - d_right)
    clipped = moved > 0
    if not np.any(clipped):
        return line, WallClip(fraction, 0, 0.0)
    return line.with_walls(d_left, d_right), WallClip(fraction, int(clipped.sum()),
                                                      float(moved.max()))
