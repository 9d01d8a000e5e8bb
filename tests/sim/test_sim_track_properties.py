"""Property tests over synthetic track files: circles and ovals with noisy, coarse or dense
points, hairpins whose walls lie beyond the turn radius, and shapes that bend both ways.

Every file goes through the TUMFTM CSV reader (smoothing spline, wall clipping). Curvature is
compared with the analytic value; a few examples drive a lap with the default parameters.
"""

from __future__ import annotations

import math
import tempfile
from pathlib import Path

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from policyllm.sim import Track, load_tumftm_csv, simulate
from policyllm.sim.track_io import CSV_HEADER
from policyllm.spec import default_profile

SHAPES = settings(max_examples=10, deadline=None,
                  suppress_health_check=[HealthCheck.too_slow])
LAPS = settings(max_examples=2, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def _even_points(curve, spacing_m: float, dense: int = 6000) -> np.ndarray:
    """Points of a closed parametric curve(t), t in [0, 2 pi), spaced evenly in arc length."""
    t = np.linspace(0.0, 2.0 * math.pi, dense, endpoint=False)
    xy = curve(t)
    arc = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(np.vstack([xy, xy[:1]]),
                                                                axis=0).T))])
    count = max(int(arc[-1] / spacing_m), 12)
    t_even = np.interp(np.linspace(0.0, arc[-1], count, endpoint=False), arc,
                       np.append(t, 2.0 * math.pi))
    return curve(t_even)


def _load(xy: np.ndarray, w_left: float, w_right: float) -> Track:
    rows = [CSV_HEADER] + [f"{x:.5f},{y:.5f},{w_right:.4f},{w_left:.4f}" for x, y in xy]
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "synthetic.csv"
        path.write_text("\n".join(rows) + "\n", encoding="utf-8")
        return load_tumftm_csv(path)


def _ellipse(a: float, b: float):
    return lambda t: np.column_stack([a * np.cos(t), b * np.sin(t)])


def _ellipse_curvature(track: Track, a: float, b: float) -> np.ndarray:
    line = track.centerline
    t = np.arctan2(line.y / b, line.x / a)
    return a * b / (a**2 * np.sin(t) ** 2 + b**2 * np.cos(t) ** 2) ** 1.5


# semi-axis a [m], b / a, point spacing [m], point noise [m], seed; the tightest turn of the
# oval, b^2 / a, is at least 2.5 m (a 1:10 track's sweepers; hairpins are tested below)
ovals = st.tuples(st.floats(2.5, 8.0), st.floats(0.8, 1.0), st.floats(0.05, 0.5),
                  st.floats(0.0, 0.02), st.integers(0, 2**16)
                  ).filter(lambda p: p[0] * p[1] ** 2 >= 2.5)


@SHAPES
@given(ovals)
def test_circles_and_ovals_load_with_the_analytic_curvature(params) -> None:
    a, aspect, spacing, noise, seed = params
    b = a * aspect
    xy = _even_points(_ellipse(a, b), spacing)
    xy = xy + np.random.default_rng(seed).uniform(-noise, noise, xy.shape)  # up to 2 cm
    track = _load(xy, 0.9, 0.9)
    relative = np.abs(track.centerline.kappa / _ellipse_curvature(track, a, b) - 1.0)
    # within 5 % along the lap (rms); single samples of coarse noisy files may reach 10 %
    assert float(np.sqrt(np.mean(relative**2))) <= 0.05, relative.max()
    assert relative.max() <= 0.10
    assert track.fit["method"] == "smoothing spline"
    assert track.fit["residual_rms_m"] <= 0.05  # a few cm at most, noise included
    assert track.wall_clip.points == 0  # 0.9 m walls never reach a 2+ m radius


@SHAPES
@given(ovals.filter(lambda p: p[3] <= 0.005))
def test_ovals_with_up_to_5_mm_noise_meet_5_percent_everywhere(params) -> None:
    a, aspect, spacing, noise, seed = params
    b = a * aspect
    xy = _even_points(_ellipse(a, b), spacing)
    xy = xy + np.random.default_rng(seed).uniform(-noise, noise, xy.shape)
    track = _load(xy, 0.9, 0.9)
    relative = np.abs(track.centerline.kappa / _ellipse_curvature(track, a, b) - 1.0)
    assert relative.max() <= 0.05


def _stadium(straight_m: float, radius_m: float):
    """A hairpin circuit: two straights joined by two half circles of ``radius_m``."""
    perimeter = 2.0 * straight_m + 2.0 * math.pi * radius_m
    half = straight_m / 2.0

    def curve(t: np.ndarray) -> np.ndarray:
        s = np.asarray(t) / (2.0 * math.pi) * perimeter
        out = np.empty((len(s), 2))
        for i, si in enumerate(s):
            if si < straight_m:
                out[i] = (-half + si, -radius_m)
            elif si < straight_m + math.pi * radius_m:
                a = (si - straight_m) / radius_m - math.pi / 2.0
                out[i] = (half + radius_m * math.cos(a), radius_m * math.sin(a))
            elif si < 2.0 * straight_m + math.pi * radius_m:
                out[i] = (half - (si - straight_m - math.pi * radius_m), radius_m)
            else:
                a = (si - 2.0 * straight_m - math.pi * radius_m) / radius_m + math.pi / 2.0
                out[i] = (-half + radius_m * math.cos(a), radius_m * math.sin(a))
        return out

    return curve


hairpins = st.tuples(st.floats(3.0, 8.0), st.floats(0.8, 1.2), st.floats(1.05, 1.4),
                     st.floats(0.05, 0.2))


def _hairpin(params) -> tuple[Track, float, float]:
    straight, radius, wall_factor, spacing = params
    xy = _even_points(_stadium(straight, radius), spacing, dense=3000)
    return _load(xy, radius * wall_factor, radius * wall_factor), straight, radius


@SHAPES
@given(hairpins)
def test_hairpins_with_walls_beyond_the_radius_load_and_clip(params) -> None:
    track, straight, radius = _hairpin(params)
    line = track.centerline
    for apex_x in (straight / 2.0 + radius, -(straight / 2.0 + radius)):
        apex = int(np.argmin(np.hypot(line.x - apex_x, line.y)))
        assert abs(line.kappa[apex] * radius - 1.0) <= 0.10
    assert track.wall_clip.points > 0  # the inner walls reached past the centre
    inner = line.d_left * np.maximum(line.kappa, 0.0)
    assert inner.max() <= track.wall_clip.fraction + 1e-9
    assert np.all(track.walls_original[0] >= line.d_left - 1e-12)
    assert np.all(track.raceline.d_left > 0) and np.all(track.raceline.d_right > 0)


def _peanut(base_m: float, waist: float):
    """r(theta) = base (1 + waist cos 2 theta): concave at the waist when waist > 0.2."""
    def curve(t: np.ndarray) -> np.ndarray:
        r = base_m * (1.0 + waist * np.cos(2.0 * t))
        return np.column_stack([1.3 * r * np.cos(t), r * np.sin(t)])
    return curve


figures = st.tuples(st.floats(4.0, 6.0), st.floats(0.3, 0.42), st.floats(0.05, 0.3),
                    st.floats(0.0, 0.01), st.integers(0, 2**16))


def _figure(params) -> Track:
    base, waist, spacing, noise, seed = params
    xy = _even_points(_peanut(base, waist), spacing)
    xy = xy + np.random.default_rng(seed).uniform(-noise, noise, xy.shape)
    return _load(xy, 0.8, 0.8)


@SHAPES
@given(figures)
def test_figures_that_bend_both_ways_load(params) -> None:
    track = _figure(params)
    kappa = track.centerline.kappa
    assert kappa.min() < -0.02 and kappa.max() > 0.02  # left and right turns
    assert np.all(np.isfinite(track.v_ref)) and np.all(track.v_ref > 0)


def _lap(track: Track) -> None:
    trajectory = simulate(default_profile(), track, laps=1)
    assert trajectory.laps_completed == 1, trajectory.events[-3:]
    assert not trajectory.crashed


@LAPS
@given(ovals.filter(lambda p: p[0] <= 4.0))
def test_a_lap_with_the_defaults_on_a_noisy_oval(params) -> None:
    a, aspect, spacing, noise, seed = params
    xy = _even_points(_ellipse(a, a * aspect), spacing)
    _lap(_load(xy + np.random.default_rng(seed).uniform(-noise, noise, xy.shape), 0.9, 0.9))


@LAPS
@given(hairpins.filter(lambda p: p[0] <= 5.0))
def test_a_lap_with_the_defaults_on_a_hairpin(params) -> None:
    _lap(_hairpin(params)[0])


@LAPS
@given(figures.filter(lambda p: p[0] <= 4.5))
def test_a_lap_with_the_defaults_on_a_figure(params) -> None:
    _lap(_figure(params))
