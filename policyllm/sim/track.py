"""A race track: centerline, walls, racing line and reference speed profile.

Frenet coordinates of the *centerline* are the track's own coordinates (``s_pos``/``d_pos``
of the robot state, metric ``E_C``). The racing line is a second :class:`ReferenceLine`
with its own arc length; the MPC works in the racing line's Frenet frame.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .geometry import ReferenceLine, closed_spline_resample
from .raceline import racing_line, speed_profile

__all__ = ["Track", "TrackError", "SpeedLimits", "build_track", "MAX_TRACK_LENGTH_M"]

MAX_TRACK_LENGTH_M = 50_000.0  # longer centerlines are refused (resampled every few cm) [m]
_MAX_COORDINATE_M = 1e5  # larger numbers are a broken file, not a race track [m]
_MAX_WIDTH_M = 100.0  # [m]


class TrackError(ValueError):
    """A track file or track definition is unusable; the message names source and problem."""

    def __init__(self, source: str, problem: str) -> None:
        self.source = source
        self.problem = problem
        super().__init__(f"{source}: {problem}")


@dataclass(frozen=True)
class SpeedLimits:
    """Limits that shape a track's reference speed profile (positive numbers)."""

    lateral_accel_mps2: float = 4.5  # [m/s^2]
    accel_mps2: float = 3.0  # [m/s^2]
    brake_mps2: float = 4.0  # [m/s^2]
    v_top_mps: float = 7.0  # [m/s]


@dataclass
class Track:
    """A closed circuit with its centerline, walls, racing line and speed profile."""

    name: str
    centerline: ReferenceLine
    raceline: ReferenceLine
    v_ref: np.ndarray  # reference speed per racing-line sample [m/s]
    source: str = "builtin"
    limits: SpeedLimits = field(default_factory=SpeedLimits)

    @property
    def length(self) -> float:
        """Centerline length [m] (one lap)."""
        return self.centerline.length

    def speed_at(self, s_race: float | np.ndarray) -> np.ndarray:
        """Reference speed [m/s] at racing-line arc length ``s_race``."""
        return self.raceline.interp(self.v_ref, s_race)

    def to_frenet(self, x: float, y: float, s_hint: float | None = None) -> tuple[float, float]:
        """Centerline Frenet coordinates (s [m], d [m], + left) of a point."""
        return self.centerline.to_frenet(x, y, s_hint)

    def to_cartesian(
        self, s: float | np.ndarray, d: float | np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Point(s) at centerline Frenet coordinates."""
        return self.centerline.to_cartesian(s, d)

    def walls(self) -> tuple[np.ndarray, np.ndarray]:
        """(left, right) wall polylines, each of shape (n, 2) [m]."""
        c = self.centerline
        lx, ly = c.to_cartesian(c.s, c.d_left)
        rx, ry = c.to_cartesian(c.s, -c.d_right)
        return np.column_stack([lx, ly]), np.column_stack([rx, ry])

    def summary(self) -> dict[str, float | str]:
        """Key figures of the track (for the CLI and reports)."""
        width = self.centerline.d_left + self.centerline.d_right
        return {
            "name": self.name,
            "source": self.source,
            "length_m": round(self.length, 3),
            "raceline_length_m": round(self.raceline.length, 3),
            "width_min_m": round(float(width.min()), 3),
            "width_max_m": round(float(width.max()), 3),
            "min_radius_m": round(float(1.0 / np.abs(self.centerline.kappa).max()), 3),
            "v_ref_min_mps": round(float(self.v_ref.min()), 3),
            "v_ref_max_mps": round(float(self.v_ref.max()), 3),
        }


def _check_inputs(source: str, xy: np.ndarray, w_right: np.ndarray, w_left: np.ndarray) -> None:
    if xy.ndim != 2 or xy.shape[1] != 2 or len(xy) < 10:
        raise TrackError(source, f"needs at least 10 centerline points, got {len(xy)}")
    if len(w_right) != len(xy) or len(w_left) != len(xy):
        raise TrackError(source, "width arrays do not match the number of points")
    if not (np.all(np.isfinite(xy)) and np.all(np.isfinite(w_left))
            and np.all(np.isfinite(w_right))):
        raise TrackError(source, "contains non-finite numbers")
    if np.abs(xy).max() > _MAX_COORDINATE_M or max(w_left.max(), w_right.max()) > _MAX_WIDTH_M:
        raise TrackError(
            source,
            f"coordinates beyond +-{_MAX_COORDINATE_M:g} m or widths above {_MAX_WIDTH_M:g} m",
        )
    bad = np.flatnonzero((w_left <= 0) | (w_right <= 0))
    if len(bad):
        raise TrackError(source, f"track widths must be positive (point {int(bad[0])})")
    steps = np.hypot(*np.diff(np.vstack([xy, xy[:1]]), axis=0).T)
    dup = np.flatnonzero(steps < 1e-6)
    if len(dup):
        raise TrackError(source, f"repeated consecutive point at index {int(dup[0])}")
    widest = float(max(w_left.max(), w_right.max()))
    if widest > steps.sum():
        raise TrackError(source, f"a wall is {widest:.3g} m from the centerline, more than the "
                                 f"whole lap ({steps.sum():.3g} m); check the columns and units")
    if not np.isfinite(steps.sum()) or steps.sum() > MAX_TRACK_LENGTH_M:
        raise TrackError(source, f"the centerline is {steps.sum():.3g} m long; at most "
                                 f"{MAX_TRACK_LENGTH_M:g} m is supported (check the units)")


def _check_geometry(source: str, line: ReferenceLine) -> None:
    inner_left = line.d_left * np.maximum(line.kappa, 0.0)
    inner_right = line.d_right * np.maximum(-line.kappa, 0.0)
    worst = np.maximum(inner_left, inner_right)
    if worst.max() >= 0.98:
        idx = int(np.argmax(worst))
        raise TrackError(
            source,
            f"a wall is wider than the turn radius at s={line.s[idx]:.2f} m "
            f"(radius {1.0 / abs(line.kappa[idx]):.2f} m); the walls would fold over",
        )
    tangent = np.column_stack([np.cos(line.psi), np.sin(line.psi)])
    chord = np.column_stack([np.diff(np.append(line.x, line.x[0])),
                             np.diff(np.append(line.y, line.y[0]))])
    backwards = np.einsum("ij,ij->i", tangent, chord) <= 0
    if np.any(backwards):
        raise TrackError(source, "the centerline folds back on itself (cusp or zig-zag)")


def build_track(
    name: str,
    x: np.ndarray,
    y: np.ndarray,
    w_right: np.ndarray,
    w_left: np.ndarray,
    *,
    source: str = "builtin",
    limits: SpeedLimits | None = None,
    raceline_xy: np.ndarray | None = None,
    raceline_speed: np.ndarray | None = None,
    raceline_buffer_m: float = 0.35,
    spacing_m: float = 0.05,
) -> Track:
    """Build a :class:`Track` from a closed centerline (first point not repeated) and widths.

    Without ``raceline_xy`` a minimum-curvature racing line is computed, kept
    ``raceline_buffer_m`` from the walls. Without ``raceline_speed`` the speed profile comes
    from the racing line's curvature and ``limits``; with it (e.g. a ForzaETH file's vx_mps),
    the given speeds are used, resampled along the line.
    """
    limits = limits or SpeedLimits()
    xy = np.column_stack([np.asarray(x, float), np.asarray(y, float)])
    w_right = np.asarray(w_right, float)
    w_left = np.asarray(w_left, float)
    _check_inputs(source, xy, w_right, w_left)
    try:
        xy_u, wl_u, wr_u = closed_spline_resample(xy, spacing_m, w_left, w_right)
        centerline = ReferenceLine(xy_u[:, 0], xy_u[:, 1], wl_u, wr_u)
    except ValueError as exc:
        raise TrackError(source, f"unusable centerline: {exc}") from exc
    _check_geometry(source, centerline)
    if raceline_xy is None:
        try:
            raceline = racing_line(centerline, raceline_buffer_m, output_spacing_m=spacing_m)
        except ValueError as exc:
            raise TrackError(source, f"no racing line can be computed: {exc}") from None
    else:
        raceline = _given_raceline(source, centerline, np.asarray(raceline_xy, float), spacing_m)
    if raceline_speed is None:
        v_ref = speed_profile(
            raceline.kappa,
            raceline.ds,
            limits.lateral_accel_mps2,
            limits.accel_mps2,
            limits.brake_mps2,
            limits.v_top_mps,
        )
    else:
        v_ref = _resample_speed(source, raceline_xy, np.asarray(raceline_speed, float), raceline)
    return Track(name, centerline, raceline, v_ref, source=source, limits=limits)


def _given_raceline(
    source: str, centerline: ReferenceLine, xy: np.ndarray, spacing_m: float
) -> ReferenceLine:
    try:
        xy_u, = closed_spline_resample(xy, spacing_m)
    except ValueError as exc:
        raise TrackError(source, f"unusable racing line: {exc}") from exc
    s_c, d_c = centerline.to_frenet_many(xy_u[:, 0], xy_u[:, 1])
    d_left = centerline.width_left(s_c) - d_c
    d_right = centerline.width_right(s_c) + d_c
    if np.any(d_left <= 0) or np.any(d_right <= 0):
        raise TrackError(source, "the racing line leaves the track")
    return ReferenceLine(xy_u[:, 0], xy_u[:, 1], d_left, d_right)


def _resample_speed(
    source: str, xy: np.ndarray | None, speed: np.ndarray, raceline: ReferenceLine
) -> np.ndarray:
    if xy is None or len(speed) != len(xy):
        raise TrackError(source, "racing-line speeds do not match the racing-line points")
    if not np.all(np.isfinite(speed)) or np.any(speed <= 0):
        raise TrackError(source, "racing-line speeds must be positive numbers")
    s_given, _ = raceline.to_frenet_many(xy[:, 0], xy[:, 1])
    order = np.argsort(s_given)
    grid = np.concatenate([s_given[order] - raceline.length, s_given[order],
                           s_given[order] + raceline.length])
    values = np.tile(speed[order], 3)
    return np.interp(raceline.s, grid, values)
