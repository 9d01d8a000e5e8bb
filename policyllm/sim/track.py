"""A race track: centerline, walls, racing line and reference speed profile.

Frenet coordinates of the *centerline* are the track's own coordinates (``s_pos``/``d_pos``
of the robot state, metric ``E_C``). The racing line is a second :class:`ReferenceLine`
with its own arc length; the MPC works in the racing line's Frenet frame.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np

from .geometry import ReferenceLine, closed_spline_resample
from .raceline import racing_line, speed_profile
from .track_checks import MAX_TRACK_LENGTH_M, RowName, TrackError, check_inputs, check_line
from .track_fit import WALL_CLIP_FRACTION, WallClip, clip_walls, fit_centerline

__all__ = ["Track", "TrackError", "SpeedLimits", "build_track", "MAX_TRACK_LENGTH_M",
           "WALL_CLIP_FRACTION", "REFERENCE_SPEED_MODES"]

log = logging.getLogger(__name__)

REFERENCE_SPEED_MODES = ("profile", "constant")
RACELINE_CLEARANCE_M = 0.3  # a map's racing line closer to a (clipped) wall is replaced [m]
_KAPPA_CHECK_WINDOW_M = 1.0  # a given curvature must turn the heading as the points do ...
_KAPPA_CHECK_TOLERANCE_RAD = 0.1  # ... within this (rms over windows of the length above)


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
    walls_original: tuple[np.ndarray, np.ndarray] | None = None  # centerline (left, right)
    wall_clip: WallClip = field(default_factory=lambda: WallClip(WALL_CLIP_FRACTION, 0, 0.0))
    raceline_clip: WallClip = field(default_factory=lambda: WallClip(WALL_CLIP_FRACTION, 0, 0.0))
    fit: dict[str, float | str] = field(default_factory=lambda: {"method": "given"})
    speed_from_map: bool = False  # v_ref is the map's own profile (e.g. ForzaETH vx_mps)

    def reference_speed(self, mode: str, top_speed_mps: float) -> np.ndarray:
        """Reference speed [m/s] per racing-line sample for the MPC, before its own limits.

        ``profile``: the map's velocity profile scaled so that its top speed is ``top_speed_mps``
        (as the race stack scales its racing line); a profile computed from
        :class:`SpeedLimits` is used as it is. ``constant``: the top speed everywhere, so only
        the tunables shape the speed.
        """
        if mode not in REFERENCE_SPEED_MODES:
            raise ValueError(f"unknown reference speed mode {mode!r}")
        if mode == "constant":
            return np.full_like(self.v_ref, self.limits.v_top_mps)
        if self.speed_from_map:
            return self.v_ref * (max(float(top_speed_mps), 0.0) / float(self.v_ref.max()))
        return self.v_ref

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

    def walls(self, original: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """(left, right) wall polylines, each of shape (n, 2) [m].

        ``original``: as the data gave them, before the inner walls were clipped to the turn
        radius (the same as the clipped walls where nothing was clipped).
        """
        c = self.centerline
        left, right = (self.walls_original if original and self.walls_original is not None
                       else (c.d_left, c.d_right))
        lx, ly = c.to_cartesian(c.s, left)
        rx, ry = c.to_cartesian(c.s, -right)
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
            "speed_profile": "map" if self.speed_from_map else "computed",
            "points_clipped": self.wall_clip.points,
            "largest_clip_m": round(self.wall_clip.largest_m, 4),
            "raceline_points_clipped": self.raceline_clip.points,
            "clip_fraction": self.wall_clip.fraction,
            "fit_method": str(self.fit.get("method", "")),
            "fit_residual_rms_m": float(self.fit.get("residual_rms_m", 0.0)),
            "fit_residual_max_m": float(self.fit.get("residual_max_m", 0.0)),
        }


def _point(i: int) -> str:
    return f"point {i}"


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
    raceline_kappa: np.ndarray | None = None,
    raceline_walls: tuple[np.ndarray, np.ndarray] | None = None,
    centerline_kappa: np.ndarray | None = None,
    smooth: bool = False,
    raceline_buffer_m: float = 0.35,
    spacing_m: float = 0.05,
    wall_clip_fraction: float = WALL_CLIP_FRACTION,
    row: RowName = _point,
) -> Track:
    """Build a :class:`Track` from a closed centerline (first point not repeated) and widths.

    The centerline is an interpolating spline through the points, or with ``smooth`` a
    smoothing spline (measured data; its residual is in ``Track.fit``). ``centerline_kappa``
    (a map's own curvature per point) is used when it agrees with the points' headings.
    Inner walls beyond ``wall_clip_fraction`` of the turn radius are clipped (logged once).

    Without ``raceline_xy`` a minimum-curvature racing line is computed, kept
    ``raceline_buffer_m`` from the walls. Without ``raceline_speed`` the speed profile comes
    from the racing line's curvature and ``limits``; with it (e.g. a ForzaETH file's vx_mps),
    the given speeds are used, resampled along the line. ``row(i)`` names input point ``i``
    in error messages (e.g. ``"line 12"``).
    """
    limits = limits or SpeedLimits()
    xy = np.column_stack([np.asarray(x, float), np.asarray(y, float)])
    w_right = np.asarray(w_right, float)
    w_left = np.asarray(w_left, float)
    check_inputs(source, xy, w_right, w_left, row)
    try:
        centerline, fit = _centerline(source, xy, w_left, w_right, centerline_kappa,
                                      smooth, spacing_m)
    except ValueError as exc:
        raise TrackError(source, f"unusable centerline: {exc}") from exc
    check_line(source, centerline)
    original = (centerline.d_left.copy(), centerline.d_right.copy())
    centerline, clip = clip_walls(centerline, wall_clip_fraction)
    if clip.points:
        log.info("%s: %d centerline points have an inner wall beyond %.0f %% of the turn "
                 "radius; clipped, by at most %.3f m", source, clip.points,
                 100 * clip.fraction, clip.largest_m)
    raceline = None
    if raceline_xy is not None:
        raceline = _given_raceline(source, centerline, np.asarray(raceline_xy, float),
                                   raceline_kappa, raceline_walls, spacing_m)
    if raceline is None:
        try:
            raceline = racing_line(centerline, raceline_buffer_m, output_spacing_m=spacing_m)
        except ValueError as exc:
            raise TrackError(source, f"no racing line can be computed: {exc}") from None
        if raceline_xy is not None and raceline_speed is not None:  # keep the map's speeds
            raceline_xy, raceline_speed = _speeds_by_centerline(
                source, centerline, np.asarray(raceline_xy, float),
                np.asarray(raceline_speed, float), raceline)
    raceline, race_clip = clip_walls(raceline, wall_clip_fraction)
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
    return Track(name, centerline, raceline, v_ref, source=source, limits=limits,
                 walls_original=original, wall_clip=clip, raceline_clip=race_clip,
                 fit=fit, speed_from_map=raceline_speed is not None)


def _centerline(
    source: str, xy: np.ndarray, w_left: np.ndarray, w_right: np.ndarray,
    kappa: np.ndarray | None, smooth: bool, spacing_m: float,
) -> tuple[ReferenceLine, dict[str, float | str]]:
    if kappa is not None:
        xy_u, wl_u, wr_u, k_u = closed_spline_resample(xy, spacing_m, w_left, w_right,
                                                       np.asarray(kappa, float))
        line = ReferenceLine(xy_u[:, 0], xy_u[:, 1], wl_u, wr_u, given_kappa=k_u)
        mismatch = _heading_mismatch(line)
        if mismatch <= _KAPPA_CHECK_TOLERANCE_RAD:
            return line, {"method": "file", "residual_rms_m": 0.0, "residual_max_m": 0.0,
                          "kappa_mismatch_rad": round(mismatch, 4)}
        log.warning("%s: the file's curvature does not match its points (heading off by "
                    "%.2f rad rms per %.1f m); fitting the points instead", source, mismatch,
                    _KAPPA_CHECK_WINDOW_M)
        smooth = True
    if smooth:
        fit = fit_centerline(xy, w_left, w_right, spacing_m)
        log.info("%s: smoothing spline through %d points, residual rms %.4f m, max %.4f m",
                 source, len(xy), fit.residual_rms_m, fit.residual_max_m)
        floor = 0.05 * min(float(w_left.min()), float(w_right.min()))
        line = ReferenceLine(fit.xy[:, 0], fit.xy[:, 1], np.maximum(fit.w_left, floor),
                             np.maximum(fit.w_right, floor), given_kappa=fit.kappa)
        return line, fit.report()
    xy_u, wl_u, wr_u = closed_spline_resample(xy, spacing_m, w_left, w_right)
    return (ReferenceLine(xy_u[:, 0], xy_u[:, 1], wl_u, wr_u),
            {"method": "interpolating spline", "residual_rms_m": 0.0, "residual_max_m": 0.0})


def _heading_mismatch(line: ReferenceLine) -> float:
    """RMS difference [rad] between the heading change of the points and the integral of the
    line's curvature over windows of ``_KAPPA_CHECK_WINDOW_M``."""
    count = len(line.s)
    window = min(max(int(round(_KAPPA_CHECK_WINDOW_M / line.ds)), 1), count - 1)
    heading = np.unwrap(np.append(line.psi, line.psi[:window]), period=2 * np.pi)
    turned = heading[window:window + count] - heading[:count]
    integral = np.cumsum(np.concatenate([line.kappa, line.kappa[:window]])) * line.ds
    integrated = integral[window:window + count] - integral[:count]
    return float(np.sqrt(np.mean((turned - integrated) ** 2)))


def _given_raceline(
    source: str, centerline: ReferenceLine, xy: np.ndarray, kappa: np.ndarray | None,
    walls: tuple[np.ndarray, np.ndarray] | None, spacing_m: float,
) -> ReferenceLine | None:
    """The given racing line with walls from the centerline (and the file); None (logged)
    when it comes closer than :data:`RACELINE_CLEARANCE_M` to the (clipped) walls, so that
    a racing line is computed inside them instead."""
    extras = [] if kappa is None else [np.asarray(kappa, float)]
    if walls is not None:
        extras += [np.asarray(walls[0], float), np.asarray(walls[1], float)]
    try:
        xy_u, *ex = closed_spline_resample(xy, spacing_m, *extras)
    except ValueError as exc:
        raise TrackError(source, f"unusable racing line: {exc}") from exc
    line = ReferenceLine(xy_u[:, 0], xy_u[:, 1], np.ones(len(xy_u)), np.ones(len(xy_u)))
    if kappa is not None:
        given = ReferenceLine(line.x, line.y, line.d_left, line.d_right, given_kappa=ex[0])
        if _heading_mismatch(given) <= _KAPPA_CHECK_TOLERANCE_RAD:
            line = given
        else:
            log.warning("%s: the racing line's curvature does not match its points; "
                        "using the curvature of its spline", source)
    s_c, d_c = centerline.to_frenet_many(line.x, line.y)
    d_left = centerline.width_left(s_c) - d_c
    d_right = centerline.width_right(s_c) + d_c
    if walls is not None:
        d_left, d_right = np.minimum(d_left, ex[-2]), np.minimum(d_right, ex[-1])
    closest = float(min(d_left.min(), d_right.min()))
    if closest < RACELINE_CLEARANCE_M:
        log.warning("%s: the map's racing line comes within %.2f m of the (clipped) walls; a "
                    "racing line is computed inside them and the map's speeds follow it",
                    source, closest)
        return None
    return line.with_walls(d_left, d_right)


def _speeds_by_centerline(
    source: str, centerline: ReferenceLine, xy: np.ndarray, speed: np.ndarray,
    raceline: ReferenceLine,
) -> tuple[np.ndarray, np.ndarray]:
    """The map's speeds carried over to another racing line at equal centerline progress;
    returned as (points, speeds) of the new line for :func:`_resample_speed`."""
    if len(speed) != len(xy):
        raise TrackError(source, "racing-line speeds do not match the racing-line points")
    s_map, _ = centerline.to_frenet_many(xy[:, 0], xy[:, 1])
    s_new, _ = centerline.to_frenet_many(raceline.x, raceline.y)
    order = np.argsort(s_map)
    length = centerline.length
    grid = np.concatenate([s_map[order] - length, s_map[order], s_map[order] + length])
    values = np.interp(s_new, grid, np.tile(speed[order], 3))
    return np.column_stack([raceline.x, raceline.y]), values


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
