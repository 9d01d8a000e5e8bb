"""The MPC cannot be infeasible: soft track and speed constraints with exact L1 slack, the slack
and solver status of every step, zero weights, and the guard refusing sets with slack."""

from __future__ import annotations

import logging

import pytest

from policyllm.guard import Guard
from policyllm.guard.context import context_from_car
from policyllm.mpc import KinematicMPC
from policyllm.sim import StartPose, Vehicle, get_track, vehicle_params_for
from policyllm.sim.vehicle import Command
from policyllm.spec import default_profile


@pytest.fixture(scope="module")
def profile():
    return default_profile()


def _drive(mpc, car, steps):
    infos = []
    for _ in range(steps):
        control, info = mpc.step(car.state)
        infos.append(info)
        car.command(Command(control.steer_rad, control.accel_mps2))
        car.advance(0.05)
    return infos


# sets an earlier note found to make every solve fail (or fail, then brake)
HOSTILE = [
    ("twisty", {"qn": 0.0}),
    ("twisty", {"track_safety_margin": 0.8}),
    ("hairpin", {"track_safety_margin": 1.0}),
    ("oval", {"v_min": -1.5, "v_max": -1.0}),
    ("twisty", {"qv": 0.0, "qn": 0.0, "qalpha": 0.0, "qac": 0.0, "qddelta": 0.0}),
]


@pytest.mark.parametrize("track_name, update", HOSTILE)
def test_hostile_sets_never_fail_a_solve_and_report_their_slack(profile, track_name, update):
    track = get_track(track_name)
    mpc = KinematicMPC(track, profile.mpc, profile.parameters)
    car = Vehicle(track, vehicle_params_for(profile.mpc), StartPose(s_m=3.0, speed_mps=3.0))
    _drive(mpc, car, 20)
    mpc.set_parameters(update)  # mid-drive, at speed
    infos = _drive(mpc, car, 40)
    assert all(info.success for info in infos), [i.status for i in infos if not i.success]
    assert not any(info.status.startswith("fallback") for info in infos)
    assert all(info.slack is not None and info.slack_1s is not None for info in infos)
    assert not car.state.crashed


def test_slack_is_zero_with_the_defaults_and_positive_when_the_corridor_closes(profile):
    track = get_track("hairpin")
    mpc = KinematicMPC(track, profile.mpc, profile.parameters)
    car = Vehicle(track, vehicle_params_for(profile.mpc), StartPose(s_m=3.0, speed_mps=2.0))
    infos = _drive(mpc, car, 10)
    assert infos[-1].slack_1s.max < 1e-3
    closed = mpc.probe(car.state, {"track_safety_margin": 1.0})
    assert closed.success and closed.slack.corridor_m > 0.05
    assert not closed.zero_slack


def test_probe_leaves_the_controller_as_it_was(profile, caplog):
    track = get_track("twisty")
    mpc = KinematicMPC(track, profile.mpc, profile.parameters)
    car = Vehicle(track, vehicle_params_for(profile.mpc), StartPose(s_m=3.0, speed_mps=3.0))
    _drive(mpc, car, 5)
    before = mpc.parameters, mpc.horizon_plan()
    with caplog.at_level(logging.WARNING, logger="policyllm.mpc.controller"):
        result = mpc.probe(car.state, {"v_max": 1.0, "qn": 0.0}, seconds=1.0)
    assert result.success and result.slack.stages == 20
    assert mpc.parameters == before[0]
    assert (mpc.horizon_plan().states == before[1].states).all()
    _, info = mpc.step(car.state)
    assert info.success


def test_guard_repairs_a_margin_the_mpc_would_need_slack_for(profile):
    """From the MPC's own plan, a margin that closes the corridor is repaired to one the MPC
    drives with (next to) zero slack over the next second."""
    track = get_track("twisty")
    mpc = KinematicMPC(track, profile.mpc, profile.parameters)
    car = Vehicle(track, vehicle_params_for(profile.mpc), StartPose(s_m=3.0, speed_mps=3.0))
    _drive(mpc, car, 30)
    guard = Guard(profile.parameters, mpc=profile.mpc)
    # 0.8 m closes the corridor where twisty is narrowest (the tube only eases the first
    # 1.5 s, so the MPC would need slack there); the guard trims it to what the track allows
    context = context_from_car(car.state, profile.mpc, track, plan=mpc.horizon_plan())
    verdict = guard.review({"track_safety_margin": 0.8}, profile.parameters.defaults(), context)
    assert verdict.status == "repaired"
    assert verdict.feasibility.horizon is not None and verdict.feasibility.horizon.planned
    probe = mpc.probe(car.state, verdict.committed)
    assert probe.success and probe.slack.corridor_m < 0.01  # linearisation error only
