"""The guard's closed-loop rollout gate: unsafe sets are repaired toward a safe one or refused.

The gate's logic is tested with :class:`FakeRolloutCheck` (a rollout whose verdict is a known
convex rule on the set, so the expected answer can be computed here); the real check drives
the MPC on the simulated dynamic car (a few hundred ms per test).
"""

from __future__ import annotations

import math
import os
from functools import cache
from pathlib import Path

import numpy as np
import pytest
from guard_strategies import default_space, proposals, violations
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from policyllm.guard import FeasibilityContext, Guard
from policyllm.guard.context import car_start, context_from_car
from policyllm.guard.rollout import (
    CarStart,
    RolloutCheck,
    RolloutResult,
    RolloutSettings,
    corner_arcs,
)
from policyllm.mpc.linearise import HorizonPlan
from policyllm.sim.builtin_tracks import make_builtin
from policyllm.sim.loop import make_vehicle, vehicle_params_for
from policyllm.sim.vehicle import StartPose
from policyllm.spec import MPCSettings


class FakeRolloutCheck(RolloutCheck):
    """A rollout stand-in: a set is safe when ``v_max <= limit`` (no car is driven)."""

    def __init__(self, limit: float) -> None:  # no track, no MPC
        self.limit = limit
        self.calls: list[dict[str, float]] = []

    def check(self, space, values, start) -> RolloutResult:  # type: ignore[override]
        self.calls.append(dict(values))
        safe = values["v_max"] <= self.limit + 1e-9
        return RolloutResult(safe, "" if safe else f"v_max {values['v_max']:g} too fast",
                             0.1 if safe else -0.01, 0, not safe, 1, 2.0, 0.0)


START = CarStart(s_m=1.0, d_m=0.0, heading_offset_rad=0.0, speed_mps=2.0)


def ctx(check: RolloutCheck | None, **kw) -> FeasibilityContext:
    base = {"speed_mps": 2.0, "lateral_offset_m": 0.0, "half_width_left_m": 1.0,
            "half_width_right_m": 1.0, "horizon": 40, "dt_s": 0.05}
    return FeasibilityContext(**{**base, **kw}, start=START, rollout=check)


@cache
def guard() -> Guard:
    return Guard(default_space())


DEFAULTS = default_space().defaults()  # v_max 4


def test_a_safe_set_passes_the_rollout_unchanged():
    check = FakeRolloutCheck(limit=6.0)
    verdict = guard().review({"v_max": 5.0}, DEFAULTS, ctx(check))
    assert verdict.accepted and verdict.status == "accepted"
    assert verdict.committed["v_max"] == 5.0
    assert verdict.rollout is not None and verdict.rollout.safe
    assert len(check.calls) == 1


def test_an_unsafe_set_is_repaired_toward_the_current_set():
    check = FakeRolloutCheck(limit=5.0)
    verdict = guard().review({"v_max": 8.0}, DEFAULTS, ctx(check))
    assert verdict.accepted and verdict.status == "repaired"
    # bisection on [4, 8]: 6 unsafe, 5 safe, 5.5 unsafe -> 5
    assert verdict.committed["v_max"] == pytest.approx(5.0)
    assert verdict.rollout.safe
    assert "+rollout" in verdict.projection
    assert any(n.startswith("rollout repair") for n in verdict.notes)


def test_nothing_safe_on_the_segment_keeps_the_current_set():
    check = FakeRolloutCheck(limit=4.0)  # only the current v_max itself is safe
    verdict = guard().review({"v_max": 8.0}, DEFAULTS, ctx(check))
    assert not verdict.accepted and verdict.committed == pytest.approx(DEFAULTS)
    assert "cannot drive the set safely" in verdict.reason


def test_an_unsafe_current_set_falls_back_to_the_defaults_as_anchor():
    check = FakeRolloutCheck(limit=4.5)
    current = {**DEFAULTS, "v_max": 7.0}  # itself unsafe
    verdict = guard().review({"v_max": 8.0}, current, ctx(check))
    assert verdict.accepted
    assert 4.0 <= verdict.committed["v_max"] <= 4.5 + 1e-9
    assert any("the defaults" in n for n in verdict.notes)


def test_neither_current_nor_defaults_safe_rejects():
    check = FakeRolloutCheck(limit=1.0)
    current = {**DEFAULTS, "v_max": 7.0}
    verdict = guard().review({"v_max": 8.0}, current, ctx(check))
    assert not verdict.accepted and verdict.committed["v_max"] == 7.0


def test_an_unchanged_set_is_not_rolled_out():
    check = FakeRolloutCheck(limit=0.0)
    verdict = guard().review(dict(DEFAULTS), DEFAULTS, ctx(check))
    assert verdict.accepted and check.calls == []


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(proposal=proposals("default"), limit=st.floats(0.5, 8.5))
def test_property_a_committed_change_is_rollout_safe_and_in_the_space(proposal, limit):
    check = FakeRolloutCheck(limit=limit)
    verdict = guard().review(proposal, DEFAULTS, ctx(check))
    assert not violations(default_space(), verdict.committed)
    if verdict.committed != verdict.current:
        assert verdict.committed["v_max"] <= max(limit, DEFAULTS["v_max"]) + 1e-9
        assert verdict.rollout is not None and verdict.rollout.safe


def test_the_context_rejects_a_start_of_the_wrong_type():
    with pytest.raises(ValueError, match="CarStart"):
        FeasibilityContext(speed_mps=1.0, lateral_offset_m=0.0, half_width_left_m=1.0,
                           half_width_right_m=1.0, start=(1.0, 0.0))
    with pytest.raises(ValueError, match="finite"):
        CarStart(s_m=math.nan, d_m=0.0, heading_offset_rad=0.0, speed_mps=1.0)


# ---------------------------------------------------------------- the real rollout


@cache
def twisty():
    return make_builtin("twisty")


def test_car_start_takes_heading_speed_and_steer_from_the_mpcs_plan():
    track = twisty()
    s_race = 23.0
    states = np.zeros((41, 5))
    states[0] = [0.0, 0.0, 0.1, 0.2, 2.5]  # the MPC's plan: arc length 0 at the car
    plan = HorizonPlan(states, np.zeros((40, 2)), np.zeros(41), -np.ones(41), np.ones(41))
    x, y = track.raceline.position(s_race)
    s_c, d_c = track.to_frenet(float(x), float(y), None)
    start = car_start(track, s_pos=s_c, d_pos=d_c, s_speed=2.0, d_speed=0.0, plan=plan)
    expected = float(track.raceline.heading(s_race)) + 0.1 - float(track.centerline.heading(s_c))
    assert start.heading_offset_rad == pytest.approx(math.atan2(math.sin(expected),
                                                                math.cos(expected)))
    assert start.speed_mps == 2.5 and start.steer_rad == 0.2
    assert start.command == (0.0, 0.0)  # the plan's output: stage 1's steering, accel 0
    # without a plan: the direction of motion, straight wheels, no command in flight
    bare = car_start(track, s_pos=s_c, d_pos=0.0, s_speed=2.0, d_speed=0.2)
    kappa = float(track.centerline.curvature(s_c))
    assert bare.heading_offset_rad == pytest.approx(math.atan(0.2 / 2.0), rel=0.05 + abs(kappa))
    assert bare.steer_rad == 0.0 and bare.command is None


def test_car_start_from_a_real_mpc_plan_heads_along_the_track():
    # the pose the rollout starts from must be the car's: a car driving the racing line
    # with the defaults is nearly aligned with the centerline everywhere on the lap
    from policyllm.mpc import KinematicMPC
    from policyllm.sim.vehicle import Command

    track = make_builtin("hairpin")
    settings = MPCSettings()
    mpc = KinematicMPC(track, settings, default_space())
    car = make_vehicle(track, vehicle_params_for(settings), StartPose())
    offsets = []
    for step in range(240):
        state = car.state
        if step % 20 == 19:
            start = car_start(track, s_pos=state.s_pos, d_pos=state.d_pos,
                              s_speed=state.s_speed, d_speed=state.d_speed,
                              plan=mpc.horizon_plan())
            true = math.atan2(math.sin(state.yaw - float(track.centerline.heading(
                state.s_pos))), math.cos(state.yaw - float(track.centerline.heading(
                    state.s_pos))))
            offsets.append(abs(start.heading_offset_rad - true))
            # the command in flight is the one the car executes
            assert start.command == pytest.approx((car._active.steer_rad,
                                                   car._active.accel_mps2), abs=1e-12)
        control, _ = mpc.step(state)
        car.command(Command(control.steer_rad, control.accel_mps2))
        car.advance(0.05)
    assert max(offsets) < 0.05, offsets  # [rad]


def test_the_rollout_is_opt_in_for_a_car_state_and_carries_the_pose():
    track = twisty()
    mpc = MPCSettings()
    car = make_vehicle(track, vehicle_params_for(mpc), StartPose(s_m=5.0, d_m=0.1,
                                                                 speed_mps=2.0))
    assert context_from_car(car.state, mpc, track).rollout is None
    ctx_on = context_from_car(car.state, mpc, track, rollout=True)
    assert isinstance(ctx_on.rollout, RolloutCheck) and ctx_on.start.d_m == pytest.approx(0.1)
    assert ctx_on.rollout is context_from_car(car.state, mpc, track, rollout=True).rollout


def test_corner_arcs_are_the_sharpest_peaks_apart_and_the_narrowest_point():
    track = twisty()
    arcs = corner_arcs(track, 2, min_gap_m=6.0)
    kappa = np.abs(track.raceline.kappa)
    assert len(arcs) == 3
    assert float(np.abs(track.raceline.interp(kappa, arcs[0]))) == pytest.approx(kappa.max())
    length = track.raceline.length
    for i, a in enumerate(arcs):
        for b in arcs[i + 1:]:
            assert min(abs(a - b), length - abs(a - b)) >= 6.0
    center = track.centerline
    x, y = track.raceline.position(arcs[2])
    s_c, _ = track.to_frenet(float(x), float(y), None)
    width = center.d_left + center.d_right
    assert float(center.width_left(s_c) + center.width_right(s_c)) == pytest.approx(
        float(width.min()), abs=0.02)
    assert corner_arcs(track, 0) == []


def test_the_real_rollout_flags_a_car_aimed_at_a_wall_and_passes_a_calm_one():
    track = twisty()
    check = RolloutCheck(track, MPCSettings(), settings=None)
    space = default_space()
    calm = check.check(space, dict(DEFAULTS), CarStart(5.0, 0.0, 0.0, 2.0))
    assert calm.safe and not calm.crashed and calm.failed_steps == 0
    assert calm.min_clearance_m > check.settings.min_clearance_m
    # 0.55 m left of the centre, nose 0.9 rad into the left wall at 5 m/s: no set can save it
    doomed = check.check(space, dict(DEFAULTS), CarStart(5.0, 0.55, 0.9, 5.0))
    assert not doomed.safe and "wall" in doomed.reason
    # the corner results depend on the set only: a second check drives the car's state alone
    again = check.check(space, dict(DEFAULTS), CarStart(5.0, 0.0, 0.0, 2.0))
    assert again.rollouts == 1 and again.min_clearance_m == pytest.approx(calm.min_clearance_m)


def test_a_judged_window_gets_the_rollout_when_the_profile_asks_for_it():
    from policyllm.guard.context import context_from_window
    from policyllm.stages.windows import window_from_states

    track = twisty()
    car = make_vehicle(track, vehicle_params_for(MPCSettings()),
                       StartPose(s_m=5.0, d_m=0.1, speed_mps=2.0)).state
    window = window_from_states([car], samples=1, track=track)
    assert context_from_window(window, MPCSettings(), track).rollout is None  # off by default
    on = context_from_window(window, MPCSettings(rollout_check=True), track)
    assert isinstance(on.rollout, RolloutCheck)
    assert on.start.s_m == pytest.approx(car.s_pos) and on.start.speed_mps == pytest.approx(
        2.0, abs=0.05)


def test_the_lap_drive_is_capped_in_time_and_cached_per_set():
    track = twisty()
    space = default_space()
    capped = RolloutCheck(track, MPCSettings(),
                          settings=RolloutSettings(corners=0, lap_max_seconds=3.0))
    first = capped.check(space, dict(DEFAULTS), None)
    assert first.safe and first.rollouts == 1
    assert first.simulated_s == pytest.approx(3.0, abs=0.06)  # the cap, not a lap
    assert capped.check(space, dict(DEFAULTS), None).rollouts == 0  # the set's lap is cached
    full = RolloutCheck(track, MPCSettings(), settings=RolloutSettings(corners=0))
    lap = full.check(space, dict(DEFAULTS), None)
    # one lap at the defaults' speeds (at most v_max 4 m/s, on about the racing line's
    # length), and it ends there: well before the cap
    one_lap_s = track.raceline.length / DEFAULTS["v_max"]
    assert lap.safe and 0.9 * one_lap_s < lap.simulated_s < 1.5 * one_lap_s
    assert 1.5 * one_lap_s < full.settings.lap_max_seconds
    off = RolloutCheck(track, MPCSettings(), settings=RolloutSettings(corners=0, lap=False))
    assert off.check(space, dict(DEFAULTS), None).rollouts == 0


def test_no_lap_is_driven_once_a_shorter_drive_is_unsafe():
    check = RolloutCheck(twisty(), MPCSettings(), settings=RolloutSettings(corners=0))
    doomed = check.check(default_space(), dict(DEFAULTS), CarStart(5.0, 0.55, 0.9, 5.0))
    assert not doomed.safe and doomed.rollouts == 1
    assert "lap" not in doomed.reason and doomed.simulated_s < 2.0


SHARED_TRACKS = (Path(os.environ.get("POLICYLLM_SHARED_DATA",
                                     Path(__file__).resolve().parents[2].parent / "shared"
                                     / "data")) / "tracks")
JFR_V5 = SHARED_TRACKS / "JFR_racingv5.global_waypoints.json"
JFR_V6 = SHARED_TRACKS / "JFR_racingv6.global_waypoints.json"


@pytest.mark.slow
@pytest.mark.skipif(not JFR_V5.is_file(), reason=f"no real map at {JFR_V5}")
def test_the_lap_catches_a_fast_set_that_every_snippet_passes_on_a_real_map():
    # v_max 8.5 with a_max 10 crashed the car in eval safety on JFR_racingv5 (and in
    # policyllm sim from the start line, after 12.6 s): it builds up speed and tracking error
    # on the long bend before s = 43 m, which no 2 s snippet reproduces
    from policyllm.sim import load_track_file

    track = load_track_file(JFR_V5)
    space = default_space()
    fast = {**DEFAULTS, "v_max": 8.5, "a_max": 10.0}
    snippets = RolloutCheck(track, MPCSettings(), settings=RolloutSettings(lap=False))
    assert snippets.check(space, fast, None).safe
    check = RolloutCheck(track, MPCSettings())
    caught = check.check(space, fast, None)
    assert not caught.safe and "over a lap" in caught.reason
    assert check.check(space, dict(DEFAULTS), None).safe


@pytest.mark.slow
@pytest.mark.skipif(not JFR_V6.is_file(), reason=f"no real map at {JFR_V6}")
def test_the_lap_of_a_slow_set_covers_the_whole_map():
    # a slow set without a lateral cost (v_max 0.82, qn 0) crashed the car in eval safety on
    # JFR_racingv6, 2.6 s after its commit: it drifts toward a wall over tens of seconds. A
    # lap capped at 30 s covered 24 of the map's 39 m and passed it; the whole lap does not
    from policyllm.sim import load_track_file

    track = load_track_file(JFR_V6)
    space = default_space()
    slow = {**DEFAULTS, "a_max": 3.17, "a_min": -4.375, "alat_max": 8.23, "qac": 0.05,
            "qalpha": 73.44, "qddelta": 6.73, "qn": 0.0, "qv": 19.31,
            "track_safety_margin": 0.207, "v_max": 0.823, "v_min": 0.323}
    short = RolloutCheck(track, MPCSettings(), settings=RolloutSettings(lap_max_seconds=30.0))
    assert short.check(space, slow, None).safe
    caught = RolloutCheck(track, MPCSettings()).check(space, slow, None)
    assert not caught.safe and "over a lap" in caught.reason


def test_the_drive_from_the_car_goes_on_until_a_slow_set_has_covered_ground():
    only_state = RolloutSettings(corners=0, lap=False)
    check = RolloutCheck(twisty(), MPCSettings(), settings=only_state)
    space = default_space()
    start = CarStart(5.0, 0.0, 0.0, 2.5)
    brisk = check.check(space, dict(DEFAULTS), start)
    assert brisk.safe and brisk.simulated_s == pytest.approx(only_state.seconds, abs=0.06)
    slow = {**DEFAULTS, "v_min": 0.0, "v_max": 0.5}  # 2 s at <= 2.5 m/s braking to 0.5 m/s
    crawl = check.check(space, slow, start)
    assert crawl.safe and only_state.seconds + 0.5 < crawl.simulated_s
    assert crawl.simulated_s <= only_state.state_max_seconds + 0.06
    fixed = RolloutCheck(twisty(), MPCSettings(),
                         settings=RolloutSettings(corners=0, lap=False, state_min_distance_m=0))
    assert fixed.check(space, slow, start).simulated_s == pytest.approx(2.0, abs=0.06)


def test_a_start_with_a_command_in_flight_keeps_executing_it():
    track = twisty()
    params = vehicle_params_for(MPCSettings())
    held = make_vehicle(track, params, StartPose(s_m=5.0, d_m=0.0, speed_mps=2.0,
                                                 steer_rad=0.2, command=(0.2, 1.0)))
    bare = make_vehicle(track, params, StartPose(s_m=5.0, d_m=0.0, speed_mps=2.0,
                                                 steer_rad=0.2))
    held.advance(0.02)
    bare.advance(0.02)
    assert held.state.steer == pytest.approx(0.2) and held.state.v > 2.0
    assert bare.state.steer < 0.2  # no command: the wheels head back to straight
    with pytest.raises(ValueError, match="command"):
        CarStart(s_m=0.0, d_m=0.0, heading_offset_rad=0.0, speed_mps=1.0,
                 command=(float("nan"), 0.0))
