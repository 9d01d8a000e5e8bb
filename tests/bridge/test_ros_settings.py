"""The profile's ``ros:`` section: defaults, name mapping, and the mistakes it refuses."""

from __future__ import annotations

import pytest

from policyllm.spec import RosSettings, SpecError, default_profile, profile_from_dict


def _profile(ros: dict):
    return profile_from_dict({"name": "t", "parameters": "builtin:parameters",
                              "behaviours": "builtin:behaviours", "ros": ros}, None)


def test_defaults_follow_the_forzaeth_stack() -> None:
    ros = default_profile().ros
    assert ros.topics.odometry == "/car_state/odom_frenet" and ros.frame == "raceline"
    assert ros.their_name("v_max") == "v_max"


def test_parameter_names_map_both_ways() -> None:
    ros = _profile({"parameters": {"v_max": "max_speed"}, "stale_odometry_s": 0.3}).ros
    assert ros.to_theirs({"v_max": 1.0, "qv": 2.0}) == {"max_speed": 1.0, "qv": 2.0}
    assert ros.to_ours({"max_speed": 1.5, "qv": 2, "flag": True, "name": "x"},
                       ["v_max", "qv", "flag"]) == {"v_max": 1.5, "qv": 2.0}


@pytest.mark.parametrize("ros, words", [
    ({"parameters": {"not_a_tunable": "x"}}, "does not declare"),
    ({"parameters": {"v_max": "speed", "v_min": "speed"}}, "same controller name"),
    ({"stale_odometry_s": 0}, "greater than 0"),
    ({"topics": {"odometry": ""}}, "at least 1"),
    ({"tick_hz": 5, "unknown": 1}, "unknown field"),
])
def test_mistakes_are_refused_with_a_reason(ros, words) -> None:
    with pytest.raises(SpecError) as info:
        _profile(ros)
    assert words in str(info.value) or any(words in p.describe(None)
                                           for p in info.value.problems)


def test_settings_work_alone() -> None:
    assert RosSettings().reconfigure_timeout_s > 0
