"""The corridor tube (issue 14): the wall margin closes in from the car's clearance, the same
in the MPC and in the guard's horizon problem, so a margin wider than the car's present
clearance is neither refused nor paid for with slack."""

from __future__ import annotations

import numpy as np
import pytest

from policyllm.guard import Guard
from policyllm.guard.context import context_from_car
from policyllm.mpc import KinematicMPC
from policyllm.mpc.tube import TUBE_S, tube_corridor, tube_margins, tube_weights
from policyllm.sim import StartPose, Vehicle, get_track, vehicle_params_for
from policyllm.spec import default_profile


def test_the_weights_start_at_one_and_close_within_the_tube():
    w = tube_weights(41, 0.05)
    assert w[0] == 1.0 and np.all(np.diff(w) <= 0)
    assert np.all(w[np.arange(41) * 0.05 >= TUBE_S - 1e-9] == 0.0)
    short = tube_weights(11, 0.05)  # a 0.5 s horizon: the margin still holds at its end
    assert short[-1] == 0.0


def test_a_car_inside_the_margin_band_meets_the_plain_margin():
    w = tube_weights(41, 0.05)
    assert np.allclose(tube_margins(0.2, 0.5, w), 0.2)
    lo, up = tube_corridor(np.full(41, -1.0), np.full(41, 1.0), 0.0, 0.2, 0.05)
    assert np.allclose(lo, -1.0) and np.allclose(up, 1.0)


def test_a_car_outside_the_band_is_met_where_it_is_and_the_margin_closes_in():
    lo, up = tube_corridor(np.full(41, -1.0), np.full(41, 1.0), 0.9, 0.5, 0.05)
    assert up[0] - 0.5 >= 0.9 - 1e-5  # the car sits inside the first stage's corridor
    assert np.allclose(up[-1], 1.0) and np.allclose(lo, -1.0)  # the far side is untouched
    assert np.all(np.diff(up - 0.5) <= 1e-12)  # the left edge only closes in


@pytest.mark.parametrize("track_name", ["twisty", "hairpin"])
def test_a_standing_car_off_centre_gets_a_wide_margin_and_the_mpc_drives_it_without_slack(
        track_name):
    profile = default_profile()
    track = get_track(track_name)
    car = Vehicle(track, vehicle_params_for(profile.mpc), StartPose(s_m=0.0))
    ctx = context_from_car(car.state, profile.mpc, track)
    guard = Guard(profile.parameters, mpc=profile.mpc)
    verdict = guard.review({"track_safety_margin": 0.4, "qn": 1.0},
                           profile.parameters.defaults(), ctx)
    assert verdict.accepted, verdict.reason
    margin = verdict.committed["track_safety_margin"]
    assert margin > min(car.state.d_left, car.state.d_right) - 0.5 * profile.mpc.car_width_m
    mpc = KinematicMPC(track, profile.mpc, profile.parameters)
    probe = mpc.probe(car.state, verdict.committed)
    assert probe.success and probe.slack.corridor_m < 0.02  # linearisation error only


def test_the_tube_closes_on_the_clock_of_the_commit_not_of_each_step():
    """A receding horizon must not put the margin off for ever: once TUBE_S has passed since
    the margin was set, the MPC's corridor is the plain one again."""
    lo, up = tube_corridor(np.full(41, -1.0), np.full(41, 1.0), 0.9, 0.5, 0.05,
                           elapsed_s=TUBE_S)
    assert np.allclose(lo, -1.0) and np.allclose(up, 1.0)
    later = tube_weights(41, 0.05, elapsed_s=0.5 * TUBE_S)
    assert later[0] < 1.0 and np.all(later <= tube_weights(41, 0.05))
