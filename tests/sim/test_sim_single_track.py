"""The dynamic single-track car: standstill, reverse, cornering physics, friction, selection."""

from __future__ import annotations

import math

import numpy as np
import pytest

from policyllm.sim import Command, StartPose, Vehicle, VehicleParams, get_track
from policyllm.sim.loop import make_vehicle, vehicle_params_for
from policyllm.sim.single_track import GRAVITY_MPS2, SingleTrackParams, SingleTrackVehicle
from policyllm.spec import MPCSettings, SimSettings, default_profile


@pytest.fixture(scope="module")
def oval():
    return get_track("oval")


def _car(track, speed: float = 0.0, **changes) -> SingleTrackVehicle:
    params = SingleTrackParams(delay_s=0.0, **changes)
    return SingleTrackVehicle(track, params, StartPose(s_m=2.0, d_m=0.0, speed_mps=speed))


def test_defaults_are_the_f1tenth_vehicle() -> None:
    p = SingleTrackParams()
    assert (p.mass_kg, p.lf_m, p.lr_m, p.inertia_z_kgm2) == (3.74, 0.15875, 0.17145, 0.04712)
    assert (p.cornering_stiffness_front, p.cornering_stiffness_rear) == (4.718, 5.4562)
    assert (p.friction_mu, p.cg_height_m) == (1.0489, 0.074)
    assert p.max_steer_rad == 0.4189 and p.max_steer_rate_radps == 3.2
    assert p.wheelbase_m == pytest.approx(0.3302)


def test_starts_from_standstill_straight(oval) -> None:
    car = _car(oval)
    car.command(Command(0.0, 2.0))
    states = car.advance(1.0)
    assert states[-1].v == pytest.approx(2.0, abs=1e-6)
    assert abs(states[-1].d_pos) < 1e-6 and abs(car.yaw_rate) < 1e-9


def test_standstill_with_full_steering_stays_at_rest(oval) -> None:
    car = _car(oval)
    car.command(Command(0.4, 0.0))
    states = car.advance(2.0)
    assert all(math.isfinite(s.x) for s in states)
    assert states[-1].x == pytest.approx(states[0].x, abs=1e-12)
    assert states[-1].v == 0.0


def test_reverse_from_standstill_is_stable(oval) -> None:
    car = SingleTrackVehicle(oval, SingleTrackParams(delay_s=0.0),
                             StartPose(s_m=8.0, d_m=0.0))
    car.command(Command(0.0, -1.0))
    car.advance(1.0)
    car.command(Command(0.1, 0.0))  # reversing at -1 m/s with a little steering
    states = car.advance(1.0)
    assert states[-1].v == pytest.approx(-1.0, abs=0.05)
    assert states[-1].reversing and states[-1].s_speed < 0
    # it turns like the kinematic bicycle (blend) and nothing blows up
    kinematic_rate = -1.0 * math.tan(0.1) / car.params.axle_distance_m
    assert car.yaw_rate == pytest.approx(kinematic_rate, rel=0.1)
    assert abs(car.side_speed) < 0.1


def test_low_speed_turns_like_the_kinematic_bicycle(oval) -> None:
    car = _car(oval, speed=0.3)
    car.command(Command(0.2, 0.0))
    car.advance(0.3)
    assert car.yaw_rate == pytest.approx(0.3 * math.tan(0.2) / 0.3302, rel=1e-6)


def test_understeer_at_speed(oval) -> None:
    """At 3 m/s the F1TENTH car understeers: its yaw rate stays below the kinematic one."""
    car = _car(oval, speed=3.0)
    car.command(Command(0.05, 0.0))
    car.advance(0.5)
    kinematic = 3.0 * math.tan(0.05) / 0.3302
    assert 0.5 * kinematic < car.yaw_rate < kinematic
    assert car.side_speed != 0.0


@pytest.mark.parametrize("tyres", ["linear", "pacejka"])
def test_friction_limits_lateral_acceleration(oval, tyres: str) -> None:
    """Full steering at 5 m/s would need 30 m/s^2 kinematically; the tyres give ~mu*g."""
    car = _car(oval, speed=5.0, tyre_model=tyres)
    car.command(Command(0.4, 0.0))
    a_lat = [abs(s.a_lat) for s in car.advance(0.3)]
    mu_g = car.params.friction_mu * GRAVITY_MPS2
    assert max(a_lat) < 1.15 * mu_g
    assert max(a_lat) > 0.5 * mu_g


def test_lower_friction_means_less_grip(oval) -> None:
    def yaw_rate(mu: float) -> float:
        car = _car(oval, speed=4.0, friction_mu=mu)
        car.command(Command(0.3, 0.0))
        car.advance(0.3)
        return abs(car.yaw_rate)

    assert yaw_rate(0.3) < 0.6 * yaw_rate(1.0489)


def test_crash_stops_the_dynamic_car(oval) -> None:
    car = SingleTrackVehicle(oval, SingleTrackParams(delay_s=0.0),
                             StartPose(s_m=2.0, d_m=0.0, heading_offset_rad=0.6, speed_mps=2.0))
    state = car.state
    for _ in range(300):
        state = car.step()
        if state.crashed:
            break
    assert state.crashed and state.v == 0.0 and car.yaw_rate == 0.0


def test_actuator_delay_applies(oval) -> None:
    car = SingleTrackVehicle(oval, SingleTrackParams(delay_s=0.03), StartPose(s_m=2.0, d_m=0.0))
    car.command(Command(0.0, 1.0))
    speeds = [s.v for s in car.advance(0.06)]
    assert speeds[:3] == [0.0, 0.0, 0.0] and speeds[3] > 0.0


def test_bad_parameters_are_refused() -> None:
    with pytest.raises(ValueError, match="mass_kg"):
        SingleTrackParams(mass_kg=0.0)
    with pytest.raises(ValueError, match="blend"):
        SingleTrackParams(blend_low_mps=1.0, blend_high_mps=0.5)


def test_profile_selects_the_model(oval) -> None:
    assert default_profile().sim.model == "single_track"
    mpc = MPCSettings()
    dynamic = vehicle_params_for(mpc)
    assert isinstance(dynamic, SingleTrackParams) and dynamic.width_m == mpc.car_width_m
    assert isinstance(make_vehicle(oval, dynamic), SingleTrackVehicle)
    kinematic = vehicle_params_for(mpc, SimSettings(model="kinematic"))
    assert type(kinematic) is VehicleParams and kinematic.wheelbase_m == mpc.wheelbase_m
    assert type(make_vehicle(oval, kinematic)) is Vehicle
    assert vehicle_params_for(mpc, SimSettings(tyres="pacejka", friction_mu=0.5)).friction_mu == 0.5


def test_single_track_tracks_worse_than_the_mpc_model() -> None:
    """The mismatch is real: the same MPC leaves the racing line further on the dynamic car."""
    from policyllm.sim import simulate

    profile = default_profile()
    kin = profile.model_copy(update={"sim": SimSettings(model="kinematic")})
    off_dyn = np.abs(simulate(profile, track="oval", laps=None, seconds=8.0).states["d_race"])
    off_kin = np.abs(simulate(kin, track="oval", laps=None, seconds=8.0).states["d_race"])
    assert off_dyn.mean() > off_kin.mean()
