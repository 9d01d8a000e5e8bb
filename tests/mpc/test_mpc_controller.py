"""KinematicMPC: parameters without rebuild, every back end, failure fallback."""

from __future__ import annotations

import logging

import numpy as np
import pytest

from policyllm.mpc import SOLVERS, KinematicMPC
from policyllm.sim import StartPose, Vehicle, get_track, vehicle_params_for
from policyllm.sim.vehicle import Command
from policyllm.spec import default_profile


@pytest.fixture(scope="module")
def profile():
    return default_profile()


@pytest.fixture(scope="module")
def track():
    return get_track("twisty")


def _rolling_car(track, speed: float = 2.0) -> Vehicle:
    return Vehicle(track, start=StartPose(s_m=3.0, speed_mps=speed))


def test_default_parameters_come_from_the_space(profile, track) -> None:
    mpc = KinematicMPC(track, profile.mpc, profile.parameters)
    assert mpc.parameters == profile.parameters.defaults()
    assert mpc.solver_name == profile.mpc.solver


@pytest.mark.parametrize("solver", SOLVERS)
def test_every_solver_plans_a_feasible_step(profile, track, solver: str) -> None:
    mpc = KinematicMPC(track, profile.mpc, profile.parameters, solver=solver)
    car = _rolling_car(track)
    for _ in range(3):
        control, info = mpc.step(car.state)
        car.command(Command(control.steer_rad, control.accel_mps2))
        car.advance(0.05)
    assert info.success, info.status
    assert info.plan.shape == (profile.mpc.horizon + 1, 5)
    assert abs(control.steer_rad) <= profile.mpc.max_steer_rad + 1e-6
    defaults = profile.parameters.defaults()
    assert defaults["a_min"] - 1e-6 <= control.accel_mps2 <= defaults["a_max"] + 1e-6
    assert info.solve_ms > 0 and info.cpu_ms > 0


def test_new_parameters_apply_at_the_next_step_without_rebuild(profile, track) -> None:
    mpc = KinematicMPC(track, profile.mpc, profile.parameters)
    solver_before = mpc._solver
    car = _rolling_car(track, speed=2.0)
    _, before = mpc.step(car.state)
    mpc.set_parameters({"v_min": -1.5, "v_max": -1.0})
    control, after = mpc.step(car.state)
    assert mpc._solver is solver_before
    assert before.plan[-1, 4] > 0.5
    assert after.plan[-1, 4] < 0  # the plan now ends driving backwards
    assert np.all(after.v_ref == pytest.approx(-1.0))
    assert control.accel_mps2 < 0


@pytest.mark.parametrize(("solver", "warm"), [("rti", True), ("ipopt", False)])
def test_the_step_after_a_change_is_warm_for_rti_only(profile, track, solver: str,
                                                      warm: bool) -> None:
    mpc = KinematicMPC(track, profile.mpc, profile.parameters, solver=solver)
    calls: list[dict] = []
    inner = mpc._solver
    if hasattr(inner, "cold_budget_s"):  # rti: a loaded machine must not fail its cold start
        inner.cold_budget_s = inner.cold_time_s = 0.5  # [s]

    class Spy:
        def __call__(self, **args):
            calls.append(args)
            return inner(**args)

        def stats(self):
            return inner.stats()

    mpc._solver = Spy()
    car = _rolling_car(track, speed=2.0)
    for _ in range(2):
        _, info = mpc.step(car.state)
        assert info.success, info.status
    assert "lam_g0" in calls[-1]  # an unchanged set is warm-started on every solver
    mpc.set_parameters({"v_max": 3.0, "qn": 0.5 * profile.parameters.defaults()["qn"]})
    control, info = mpc.step(car.state)
    assert ("lam_g0" in calls[-1]) is warm
    assert info.success and np.all(info.v_ref <= 3.0 + 1e-9)


def test_set_parameters_rejects_unknown_and_non_finite(profile, track) -> None:
    mpc = KinematicMPC(track, profile.mpc, profile.parameters)
    with pytest.raises(ValueError, match="unknown MPC parameter"):
        mpc.set_parameters({"qv_typo": 1.0})
    with pytest.raises(ValueError, match="not a finite number"):
        mpc.set_parameters({"qv": float("nan")})
    assert mpc.parameters["qv"] == profile.parameters.defaults()["qv"]


def test_unknown_solver(profile, track) -> None:
    with pytest.raises(ValueError, match="unknown MPC solver"):
        KinematicMPC(track, profile.mpc, profile.parameters, solver="acados")


def test_reference_speed_follows_profile_and_window(profile, track) -> None:
    mpc = KinematicMPC(track, profile.mpc, profile.parameters)
    s = track.raceline.s
    v = mpc.reference_speed(s)
    assert v.max() <= profile.parameters.defaults()["v_max"] + 1e-9
    mpc.set_parameters({"v_min": 1.0, "v_max": 1.5})
    assert np.all((mpc.reference_speed(s) >= 1.0) & (mpc.reference_speed(s) <= 1.5))
    mpc.set_parameters({"v_min": 0.0, "v_max": 8.0, "alat_max": 1.0})
    slow = mpc.reference_speed(s)
    assert np.all(slow**2 * np.abs(track.raceline.kappa) <= 1.0 + 1e-6)


def test_failed_solves_use_shifted_plan_then_brake(profile, track, caplog) -> None:
    mpc = KinematicMPC(track, profile.mpc, profile.parameters)
    car = Vehicle(track, vehicle_params_for(profile.mpc), StartPose(s_m=3.0, speed_mps=3.0))
    control, info = mpc.step(car.state)
    assert info.success
    planned = info.plan.copy()
    car.command(Command(control.steer_rad, control.accel_mps2))
    car.advance(0.05)
    statuses = []
    with caplog.at_level(logging.WARNING, logger="policyllm.mpc.controller"):
        for k in range(profile.mpc.max_failures_before_brake + 2):
            control, info = mpc.step(car.state, force_failure=True)
            statuses.append(info.status)
            if k == 0:  # the first fallback replays the previous plan one step later
                assert control.steer_rad == pytest.approx(planned[2, 3])
            car.command(Command(control.steer_rad, control.accel_mps2))
            car.advance(0.05)
    limit = profile.mpc.max_failures_before_brake
    assert statuses[: limit - 1] == ["fallback_shifted"] * (limit - 1)
    assert statuses[limit - 1:] == ["fallback_brake"] * 3
    assert control.accel_mps2 < 0
    assert any("braking to a stop" in r.message for r in caplog.records)
    assert any("previous plan" in r.message for r in caplog.records)
    _, info = mpc.step(car.state)  # recovers as soon as a solve succeeds
    assert info.success and info.failures == 0


def test_brake_fallback_stops_the_car(profile, track) -> None:
    mpc = KinematicMPC(track, profile.mpc, profile.parameters)
    car = Vehicle(track, vehicle_params_for(profile.mpc), StartPose(s_m=3.0, speed_mps=3.0))
    for _ in range(60):
        control, _ = mpc.step(car.state, force_failure=True)
        car.command(Command(control.steer_rad, control.accel_mps2))
        car.advance(0.05)
    assert abs(car.state.v) < 0.05
    assert not car.state.crashed
