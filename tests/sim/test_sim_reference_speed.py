"""``mpc: {reference_speed: profile|constant}``: a map's velocity profile under the tunables."""

from __future__ import annotations

import numpy as np
import pytest

from policyllm.mpc import KinematicMPC
from policyllm.sim import get_track
from policyllm.sim.track_io import save_forzaeth_json
from policyllm.spec import MPCSettings, default_profile


@pytest.fixture(scope="module")
def map_track(tmp_path_factory):
    """The oval written as a ForzaETH map whose vx_mps profile tops out at 7 m/s."""
    path = tmp_path_factory.mktemp("maps") / "oval.json"
    save_forzaeth_json(get_track("oval"), path)
    return get_track(str(path))


def test_the_map_profile_is_scaled_to_v_max(map_track) -> None:
    assert map_track.speed_from_map
    scaled = map_track.reference_speed("profile", 3.5)
    assert scaled.max() == pytest.approx(3.5)
    assert np.allclose(scaled / map_track.v_ref, 3.5 / map_track.v_ref.max())
    assert np.all(map_track.reference_speed("constant", 3.5) == map_track.limits.v_top_mps)
    with pytest.raises(ValueError, match="unknown reference speed mode"):
        map_track.reference_speed("fast", 3.5)


def test_a_computed_profile_is_used_as_it_is() -> None:
    track = get_track("oval")
    assert not track.speed_from_map
    assert np.array_equal(track.reference_speed("profile", 2.0), track.v_ref)


@pytest.mark.parametrize("mode", ["profile", "constant"])
def test_the_mpc_follows_the_mode_with_the_tunables_on_top(map_track, mode: str) -> None:
    profile = default_profile()
    settings = MPCSettings(**{**profile.mpc.model_dump(), "reference_speed": mode})
    mpc = KinematicMPC(map_track, settings, profile.parameters)
    s = map_track.raceline.s
    v = mpc.reference_speed(s)
    v_max = mpc.parameters["v_max"]
    assert v.max() <= v_max + 1e-9
    shape = map_track.v_ref / map_track.v_ref.max()
    if mode == "profile":  # slower where the map is slower: the map's shape survives
        slow = shape < 0.8
        assert v[slow].mean() < v[~slow].mean() - 0.2
    else:  # only the tunables (v_max, alat_max) shape it: flat at v_max on the straights
        assert np.mean(np.isclose(v, v_max)) > 0.5
    mpc.set_parameters({"v_max": 2.0})
    assert mpc.reference_speed(s).max() == pytest.approx(2.0)
