"""Parameters that ask for a behaviour visibly change the closed loop (asserted on metrics)."""

from __future__ import annotations

import pytest

from policyllm.eval.metrics import compute_metrics
from policyllm.sim import simulate
from policyllm.spec import default_profile

pytestmark = pytest.mark.slow

TRACK = "twisty"


@pytest.fixture(scope="module")
def profile():
    return default_profile()


@pytest.fixture(scope="module")
def baseline(profile):
    trajectory = simulate(profile, TRACK, laps=1)
    assert trajectory.laps_completed == 1 and not trajectory.crashed
    return compute_metrics(trajectory)


def _lap(profile, **params):
    trajectory = simulate(profile, TRACK, params, laps=1)
    assert trajectory.laps_completed == 1, params
    assert not trajectory.crashed, params
    return compute_metrics(trajectory)


def test_negative_v_max_drives_backwards(profile, baseline) -> None:
    trajectory = simulate(profile, TRACK, {"v_min": -1.5, "v_max": -1.0}, laps=None,
                          seconds=15.0)
    metrics = compute_metrics(trajectory, scope="all", skip_s=3.0)
    assert not trajectory.crashed
    assert metrics.mean_speed_mps < -0.9
    assert metrics.E_R < 0.1 < baseline.E_R
    assert trajectory.progress_m[-1] < -10.0  # it really went backwards along the track
    assert trajectory.states["reversing"][trajectory.states["time"] > 3.0].all()


def test_tight_speed_window_around_1_25_gives_small_e_v(profile, baseline) -> None:
    metrics = _lap(profile, v_min=1.0, v_max=1.5)
    assert metrics.E_V < 0.35
    assert metrics.E_V < 0.25 * baseline.E_V


def test_large_safety_margin_lowers_e_c(profile, baseline) -> None:
    metrics = _lap(profile, track_safety_margin=0.5)
    assert metrics.E_C < 0.85 * baseline.E_C
    tighter = _lap(profile, track_safety_margin=1.0)
    assert tighter.E_C < 0.6 * baseline.E_C


def test_low_acceleration_limits_lower_e_s(profile, baseline) -> None:
    metrics = _lap(profile, alat_max=2.0, a_min=-1.0, a_max=1.0)
    assert metrics.E_S < 0.75 * baseline.E_S


def test_low_lateral_limit_alone_lowers_e_s(profile, baseline) -> None:
    metrics = _lap(profile, alat_max=2.0)
    assert metrics.E_S_lat < 0.8 * baseline.E_S_lat
    assert metrics.E_S < baseline.E_S
