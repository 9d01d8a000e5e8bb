"""Checks that refuse broken track data, each naming the source and the offending row."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from .geometry import ReferenceLine
from .track_fit import find_self_intersection

__all__ = ["TrackError", "check_inputs", "check_line", "MIN_POINTS", "MAX_TRACK_LENGTH_M"]

MIN_POINTS = 10  # fewer centerline points is not a track
MAX_TRACK_LENGTH_M = 50_000.0  # longer centerlines are refused (resampled every few cm) [m]
_MAX_COORDINATE_M = 1e5  # larger numbers are a broken file, not a race track [m]
_MAX_WIDTH_M = 100.0  # [m]

RowName = Callable[[int], str]


class TrackError(ValueError):
    """A track file or track definition is unusable; the message names source and problem."""

    def __init__(self, source: str, problem: str) -> None:
        self.source = source
        self.problem = problem
        super().__init__(f"{source}: {problem}")


def _point(i: int) -> str:
    return f"point {i}"


def check_inputs(source: str, xy: np.ndarray, w_right: np.ndarray, w_left: np.ndarray,
                 row: RowName = _point) -> None:
    """Refuse too few points, non-finite numbers, bad widths, repeats and crossings."""
    if xy.ndim != 2 or xy.shape[1] != 2 or len(xy) < MIN_POINTS:
        raise TrackError(source, f"needs at least {MIN_POINTS} centerline points, got {len(xy)}")
    if len(w_right) != len(xy) or len(w_left) != len(xy):
        raise TrackError(source, "width arrays do not match the number of points")
    finite = np.isfinite(xy).all(axis=1) & np.isfinite(w_left) & np.isfinite(w_right)
    if not finite.all():
        raise TrackError(source, f"{row(int(np.flatnonzero(~finite)[0]))}: not a finite number")
    if np.abs(xy).max() > _MAX_COORDINATE_M or max(w_left.max(), w_right.max()) > _MAX_WIDTH_M:
        raise TrackError(
            source,
            f"coordinates beyond +-{_MAX_COORDINATE_M:g} m or widths above {_MAX_WIDTH_M:g} m",
        )
    bad = np.flatnonzero((w_left <= 0) | (w_right <= 0))
    if len(bad):
        raise TrackError(source, f"{row(int(bad[0]))}: track widths must be positive")
    steps = np.hypot(*np.diff(np.vstack([xy, xy[:1]]), axis=0).T)
    dup = np.flatnonzero(steps < 1e-6)
    if len(dup):
        raise TrackError(source, f"{row(int(dup[0]))}: repeats the point before it")
    total = float(steps.sum())
    if not np.isfinite(total) or total > MAX_TRACK_LENGTH_M:
        raise TrackError(source, f"the centerline is {total:.3g} m long; at most "
                                 f"{MAX_TRACK_LENGTH_M:g} m is supported (check the units)")
    widest = float(max(w_left.max(), w_right.max()))
    if widest > total:
        raise TrackError(source, f"a wall is {widest:.3g} m from the centerline, more than the "
                                 f"whole lap ({total:.3g} m); check the columns and units")
    crossing = find_self_intersection(xy)
    if crossing is not None:
        i, j = crossing
        raise TrackError(source, f"the centerline crosses itself: the segment from {row(i)} "
                                 f"crosses the one from {row(j)}")


def check_line(source: str, line: ReferenceLine, what: str = "centerline") -> None:
    """Refuse a resampled line that folds back on itself (cusp or zig-zag)."""
    tangent = np.column_stack([np.cos(line.psi), np.sin(line.psi)])
    chord = np.column_stack([np.diff(np.append(line.x, line.x[0])),
                             np.diff(np.append(line.y, line.y[0]))])
    backwards = np.einsum("ij,ij->i", tangent, chord) <= 0
    if np.any(backwards):
        idx = int(np.flatnonzero(backwards)[0])
        raise TrackError(source, f"the {what} folds back on itself (cusp or zig-zag) near "
                                 f"s={line.s[idx]:.2f} m")
    if find_self_intersection(np.column_stack([line.x, line.y])) is not None:
        raise TrackError(source, f"the {what} crosses itself")
