"""Built-in tracks, racing line, speed profile and the track registry."""

from __future__ import annotations

import numpy as np
import pytest

from policyllm.sim import TrackError, get_track, list_tracks
from policyllm.sim.raceline import speed_profile


@pytest.mark.parametrize("name", list_tracks())
def test_builtin_track_is_a_1_10_scale_circuit(name: str) -> None:
    track = get_track(name)
    width = track.centerline.d_left + track.centerline.d_right
    assert 30.0 <= track.length <= 100.0
    assert width.min() >= 1.5 - 1e-9 and width.max() <= 3.0 + 1e-9
    # the car (wheelbase 0.33 m, 0.4 rad steering) can take every turn of the racing line
    assert np.abs(track.raceline.kappa).max() < np.tan(0.4) / 0.33


@pytest.mark.parametrize("name", list_tracks())
def test_racing_line_differs_from_centerline_and_stays_inside(name: str) -> None:
    track = get_track(name)
    s, d = track.centerline.to_frenet_many(track.raceline.x, track.raceline.y)
    assert np.abs(d).max() > 0.3  # a real racing line, not the centerline
    inside_left = track.centerline.width_left(s) - d
    inside_right = track.centerline.width_right(s) + d
    assert min(inside_left.min(), inside_right.min()) > 0.3
    assert track.raceline.length < track.centerline.length  # it cuts the corners
    assert np.all(track.raceline.d_left > 0) and np.all(track.raceline.d_right > 0)


def test_builtin_tracks_differ() -> None:
    lengths = {name: get_track(name).length for name in list_tracks()}
    assert len(lengths) >= 2
    assert len({round(v, 1) for v in lengths.values()}) == len(lengths)


def test_speed_profile_respects_limits() -> None:
    track = get_track("twisty")
    line = track.raceline
    v = track.v_ref
    limits = track.limits
    assert v.max() <= limits.v_top_mps + 1e-9
    lateral = v**2 * np.abs(line.kappa)
    assert lateral.max() <= limits.lateral_accel_mps2 * 1.001
    # along s: v dv/ds = a, so (v[i+1]^2 - v[i]^2) / (2 ds) is bounded by the limits
    dv2 = (np.roll(v, -1) ** 2 - v**2) / (2.0 * line.ds)
    assert dv2.max() <= limits.accel_mps2 * 1.001
    assert dv2.min() >= -limits.brake_mps2 * 1.001
    assert v.min() < 0.8 * v.max()  # slows down for corners


def test_speed_profile_of_a_circle_is_constant() -> None:
    kappa = np.full(200, 0.5)
    v = speed_profile(kappa, 0.1, lateral_accel_max=2.0, accel_max=1.0, brake_max=1.0, v_top=9)
    assert np.allclose(v, 2.0)
    with pytest.raises(ValueError):
        speed_profile(kappa, 0.1, lateral_accel_max=0.0, accel_max=1.0, brake_max=1.0, v_top=9)


def test_registry_names_prefix_and_cache() -> None:
    assert {"oval", "twisty"} <= set(list_tracks())
    assert get_track("builtin:oval") is get_track("oval")
    assert get_track(None).name == "twisty"


def test_registry_unknown_name_is_a_clear_error() -> None:
    with pytest.raises(TrackError, match="no such built-in track"):
        get_track("monza")


def test_summary_has_key_figures() -> None:
    summary = get_track("oval").summary()
    assert summary["name"] == "oval"
    assert summary["width_min_m"] == pytest.approx(2.4)
    assert summary["v_ref_max_mps"] > summary["v_ref_min_mps"] > 0
