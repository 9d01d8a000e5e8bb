"""Procedurally generated 1:10-scale circuits that ship with the package.

- ``oval``: a stadium with two ~14 m straights and smooth 4.5 m-radius turns, 2.4 m wide.
- ``twisty``: a star-shaped circuit from a few harmonics of the radius, with a tight hairpin,
  a chicane-like S and fast sweepers; width varies between 1.6 m and 2.6 m.
- ``hairpin``: a long narrow circuit (1.5 m wide) with two tight hairpins and a kink.

Every generator is deterministic (fixed harmonics, no random numbers).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from .track import Track, build_track

__all__ = ["BUILTIN_TRACKS", "make_builtin"]


def _stadium(straight_m: float, radius_m: float, points: int = 400) -> np.ndarray:
    """Closed stadium curve with curvature ramps (smoothed by a periodic spline later)."""
    perimeter = 2.0 * straight_m + 2.0 * math.pi * radius_m
    s = np.linspace(0.0, perimeter, points, endpoint=False)
    out = np.empty((points, 2))
    half = straight_m / 2.0
    arc = math.pi * radius_m
    for i, si in enumerate(s):
        if si < straight_m:  # bottom straight, left to right
            out[i] = (-half + si, -radius_m)
        elif si < straight_m + arc:  # right turn-around (counter-clockwise)
            a = (si - straight_m) / radius_m - math.pi / 2.0
            out[i] = (half + radius_m * math.cos(a), radius_m * math.sin(a))
        elif si < 2.0 * straight_m + arc:  # top straight, right to left
            out[i] = (half - (si - straight_m - arc), radius_m)
        else:
            a = (si - 2.0 * straight_m - arc) / radius_m + math.pi / 2.0
            out[i] = (-half + radius_m * math.cos(a), radius_m * math.sin(a))
    return out


def _polar(
    base_m: float,
    harmonics: list[tuple[int, float, float]],
    stretch: tuple[float, float] = (1.0, 1.0),
    points: int = 600,
) -> np.ndarray:
    """Star-shaped closed curve r(theta) = base (1 + sum a_k cos(k theta + phi_k))."""
    theta = np.linspace(0.0, 2.0 * math.pi, points, endpoint=False)
    r = np.ones_like(theta)
    for k, amp, phase in harmonics:
        r += amp * np.cos(k * theta + phase)
    r *= base_m
    return np.column_stack([stretch[0] * r * np.cos(theta), stretch[1] * r * np.sin(theta)])


def _arc_fraction(xy: np.ndarray) -> np.ndarray:
    seg = np.hypot(*np.diff(np.vstack([xy, xy[:1]]), axis=0).T)
    return np.concatenate([[0.0], np.cumsum(seg)[:-1]]) / seg.sum()


def make_oval() -> Track:
    xy = _stadium(straight_m=14.0, radius_m=4.5)
    width = np.full(len(xy), 1.2)
    return build_track("oval", xy[:, 0], xy[:, 1], width, width, source="builtin:oval")


def make_twisty() -> Track:
    xy = _polar(
        7.0,
        [(2, 0.28, 0.3), (3, 0.16, 1.9), (5, 0.07, 0.4)],
        stretch=(1.35, 1.0),
    )
    frac = _arc_fraction(xy)
    half_width = 1.05 + 0.25 * np.cos(2.0 * math.pi * frac * 2.0 + 0.7)
    return build_track("twisty", xy[:, 0], xy[:, 1], half_width, half_width,
                       source="builtin:twisty")


def make_hairpin() -> Track:
    xy = _polar(
        6.0,
        [(2, 0.38, 0.0), (4, 0.10, 0.6), (3, 0.05, 0.2)],
        stretch=(1.6, 0.85),
    )
    width = np.full(len(xy), 0.75)
    return build_track("hairpin", xy[:, 0], xy[:, 1], width, width, source="builtin:hairpin")


BUILTIN_TRACKS: dict[str, Callable[[], Track]] = {
    "oval": make_oval,
    "twisty": make_twisty,
    "hairpin": make_hairpin,
}


def make_builtin(name: str) -> Track:
    """Build the built-in track ``name`` (see :data:`BUILTIN_TRACKS`)."""
    return BUILTIN_TRACKS[name]()
