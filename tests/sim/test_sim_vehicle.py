"""The kinematic bicycle: kinematics, actuator limits, delay, noise and track-relative state."""

from __future__ import annotations

import math

import pytest

from policyllm.sim import ROBOT_STATE_FIELDS, Command, StartPose, Vehicle, VehicleParams, get_track


@pytest.fixture(scope="module")
def oval():
    return get_track("oval")


def test_straight_line_acceleration(oval) -> None:
    # the bottom straight of the oval runs along +x from s=0 (on the centerline)
    car = Vehicle(oval, VehicleParams(delay_s=0.0), StartPose(s_m=2.0, d_m=0.0))
    x0 = car.state.x
    car.command(Command(0.0, 2.0))
    states = car.advance(1.0)
    assert states[-1].v == pytest.approx(2.0, abs=1e-9)
    assert states[-1].x - x0 == pytest.approx(1.0, abs=1e-6)  # 1/2 a t^2
    assert states[-1].a_long == pytest.approx(2.0)
    assert states[-1].s_speed == pytest.approx(2.0, abs=1e-3)
    assert abs(states[-1].d_pos) < 1e-6


def test_steering_rate_limit_and_turn_radius(oval) -> None:
    params = VehicleParams(delay_s=0.0)
    car = Vehicle(oval, params, StartPose(s_m=2.0, d_m=0.0, speed_mps=1.0))
    car.command(Command(0.3, 0.0))
    first = car.step()
    assert first.steer == pytest.approx(params.max_steer_rate_radps * params.sim_dt_s)
    states = car.advance(0.5)
    assert states[-1].steer == pytest.approx(0.3)
    assert states[-1].a_lat == pytest.approx(1.0 * math.tan(0.3) / params.wheelbase_m)
    car.command(Command(2.0, 0.0))  # beyond the steering limit
    assert car.advance(1.0)[-1].steer == pytest.approx(params.max_steer_rad)


def test_actuation_delay(oval) -> None:
    car = Vehicle(oval, VehicleParams(delay_s=0.03), StartPose(s_m=2.0, d_m=0.0))
    car.command(Command(0.0, 1.0))
    speeds = [s.v for s in car.advance(0.06)]
    assert speeds[0] == 0.0 and speeds[1] == 0.0 and speeds[2] == 0.0
    assert speeds[3] > 0.0


def test_crash_when_touching_a_wall(oval) -> None:
    car = Vehicle(oval, VehicleParams(delay_s=0.0), StartPose(s_m=2.0, d_m=0.0,
                                                              heading_offset_rad=0.6,
                                                              speed_mps=2.0))
    for _ in range(300):
        state = car.step()
        if state.crashed:
            break
    assert state.crashed
    assert state.d_left <= car.params.width_m / 2 + 1e-9
    assert state.v == 0.0
    after = car.advance(0.5)[-1]
    assert after.crashed and after.x == pytest.approx(state.x)


def test_facing_wall_and_reversing_flags(oval) -> None:
    toward = Vehicle(oval, start=StartPose(s_m=2.0, d_m=0.5, heading_offset_rad=1.2))
    assert toward.state.facing_wall
    along = Vehicle(oval, start=StartPose(s_m=2.0, d_m=0.0))
    assert not along.state.facing_wall
    car = Vehicle(oval, VehicleParams(delay_s=0.0), StartPose(s_m=5.0, d_m=0.0))
    car.command(Command(0.0, -1.0))
    state = car.advance(0.5)[-1]
    assert state.v < 0 and state.reversing and state.s_speed < 0


def test_noise_is_seeded(oval) -> None:
    def run(seed: int) -> list[float]:
        params = VehicleParams(accel_noise_std=0.3, steer_noise_std=0.01, seed=seed)
        car = Vehicle(oval, params, StartPose(s_m=2.0, d_m=0.0, speed_mps=1.0))
        car.command(Command(0.0, 0.5))
        return [s.v for s in car.advance(0.5)]

    assert run(3) == run(3)
    assert run(3) != run(4)


def test_robot_state_fields(oval) -> None:
    state = Vehicle(oval).state
    record = state.robot_state()
    assert tuple(record) == ROBOT_STATE_FIELDS
    assert record["crashed"] is False
    assert record["d_left"] > 0 and record["d_right"] > 0


def test_integration_rate_must_be_at_least_100_hz() -> None:
    with pytest.raises(ValueError, match="100 Hz"):
        VehicleParams(sim_dt_s=0.02)
