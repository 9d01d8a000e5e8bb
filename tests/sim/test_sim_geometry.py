"""Frenet conversions of a reference line: round trips, hints, wrap-around."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from policyllm.sim import get_track
from policyllm.sim.geometry import ReferenceLine, wrap_angle


@pytest.fixture(scope="module")
def twisty():
    return get_track("twisty")


def _circle(radius: float = 5.0, count: int = 400) -> ReferenceLine:
    t = np.linspace(0.0, 2.0 * math.pi, count, endpoint=False)
    return ReferenceLine(radius * np.cos(t), radius * np.sin(t), np.ones(count), np.ones(count))


def test_circle_length_heading_and_curvature() -> None:
    line = _circle()
    assert line.length == pytest.approx(2.0 * math.pi * 5.0, rel=1e-3)
    assert np.allclose(line.kappa, 0.2, rtol=1e-3)
    # counter-clockwise: heading = angle + 90 deg
    assert float(line.heading(0.0)) == pytest.approx(math.pi / 2.0, abs=1e-3)


def test_point_left_of_a_counter_clockwise_circle_is_inside() -> None:
    line = _circle()
    s, d = line.to_frenet(4.0, 0.0)
    assert d == pytest.approx(1.0, abs=1e-6)
    assert s == pytest.approx(0.0, abs=1e-6) or s == pytest.approx(line.length, abs=1e-6)


@settings(max_examples=150, deadline=None)
@given(
    s=st.floats(min_value=0.0, max_value=1.0),
    frac=st.floats(min_value=-0.85, max_value=0.85),
)
def test_round_trip_frenet_cartesian_frenet(twisty, s: float, frac: float) -> None:
    line = twisty.centerline
    s_m = s * line.length
    width = float(line.width_left(s_m) if frac > 0 else line.width_right(s_m))
    d = frac * width
    x, y = line.to_cartesian(s_m, d)
    s_back, d_back = line.to_frenet(float(x), float(y), s_hint=s_m)
    gap = abs((s_back - s_m + line.length / 2) % line.length - line.length / 2)
    assert gap < 1e-6
    assert d_back == pytest.approx(d, abs=1e-6)


@settings(max_examples=100, deadline=None)
@given(x=st.floats(-12.0, 12.0), y=st.floats(-7.0, 7.0))
def test_round_trip_cartesian_frenet_cartesian_near_the_line(twisty, x: float, y: float) -> None:
    line = twisty.raceline
    s, d = line.to_frenet(x, y)
    if abs(d) > 0.8:  # far from the line the projection is not unique; not our contract
        return
    xb, yb = line.to_cartesian(s, d)
    assert float(xb) == pytest.approx(x, abs=1e-6)
    assert float(yb) == pytest.approx(y, abs=1e-6)


def test_hint_keeps_the_projection_local_and_matches_global(twisty) -> None:
    line = twisty.centerline
    s_true = 0.37 * line.length
    x, y = line.to_cartesian(s_true, 0.3)
    with_hint = line.to_frenet(float(x), float(y), s_hint=s_true - 0.5)
    without = line.to_frenet(float(x), float(y))
    assert with_hint == pytest.approx(without, abs=1e-9)
    # a wrong hint far away falls back to the global search
    far = line.to_frenet(float(x), float(y), s_hint=s_true + line.length / 2)
    assert far[0] == pytest.approx(s_true, abs=1e-6)


def test_projection_across_the_start_line(twisty) -> None:
    line = twisty.centerline
    x, y = line.to_cartesian(line.length - 0.01, 0.0)
    s, _ = line.to_frenet(float(x), float(y), s_hint=0.02)
    assert s == pytest.approx(line.length - 0.01, abs=1e-6)
    assert line.progress(line.length - 0.1, 0.1) == pytest.approx(0.2)
    assert line.progress(0.1, line.length - 0.1) == pytest.approx(-0.2)


def test_wrap_angle() -> None:
    assert wrap_angle(3.0 * math.pi) == pytest.approx(-math.pi)
    assert wrap_angle(0.5) == pytest.approx(0.5)
    assert np.allclose(wrap_angle(np.array([2 * math.pi, -0.1])), [0.0, -0.1])


def test_interp_stack_matches_interp(twisty) -> None:
    line = twisty.raceline
    s = np.linspace(-5.0, 2.0 * line.length, 37)
    stacked = line.interp_stack(np.vstack([line.kappa, line.d_left]), s)
    assert np.allclose(stacked[0], line.curvature(s))
    assert np.allclose(stacked[1], line.width_left(s))
