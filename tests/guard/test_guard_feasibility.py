"""The feasibility LP, its agreement with the closed form, repairs, and the state reader."""

from __future__ import annotations

import json

import numpy as np
import pytest
from guard_strategies import (
    default_space,
    feasible_by_formula,
    guard_for,
    some_feasible_set_exists,
    violations,
)
from hypothesis import given, settings
from hypothesis import strategies as st

from policyllm.guard import FeasibilityContext, check_feasibility
from policyllm.guard.context import context_from_json
from policyllm.spec import MPCSettings

DEFAULTS = default_space().defaults()  # v in [0, 4], a in [-4, 3], margin 0.15


def ctx(**kw) -> FeasibilityContext:
    base = {"speed_mps": 2.0, "lateral_offset_m": 0.0, "half_width_left_m": 1.0,
            "half_width_right_m": 1.0, "horizon": 40, "dt_s": 0.05}
    return FeasibilityContext(**{**base, **kw})


def test_a_normal_state_is_feasible():
    result = check_feasibility(DEFAULTS, ctx())
    assert result.feasible and result.speed_ok and result.corridor_ok and not result.reasons


def test_too_fast_to_brake_into_the_speed_bounds_is_infeasible():
    # 2 s at a_min -4 m/s^2 brings 12 m/s down to 4 m/s only: v_max 3 is out of reach
    result = check_feasibility({**DEFAULTS, "v_max": 3.0}, ctx(speed_mps=12.0))
    assert not result.feasible and result.speed_ok is False
    assert "braking" in result.reasons[0]
    assert result.reachable_speed_mps == pytest.approx((4.0, 18.0))


def test_a_margin_the_car_cannot_reach_is_infeasible():
    # the car is 0.8 m left of the centerline on a 1 m half-width track; within 2 s at
    # 0.1 m/s laterally it reaches 0.6 m at best; a margin of 0.5 m needs <= 0.5 m
    context = ctx(lateral_offset_m=0.8, max_lateral_speed_mps=0.1)
    assert check_feasibility({**DEFAULTS, "track_safety_margin": 0.3}, context).feasible
    result = check_feasibility({**DEFAULTS, "track_safety_margin": 0.5}, context)
    assert not result.feasible and result.corridor_ok is False
    assert "left of the centerline" in result.reasons[0]


def test_a_margin_wider_than_half_the_track_leaves_no_corridor():
    result = check_feasibility({**DEFAULTS, "track_safety_margin": 0.9},
                               ctx(half_width_left_m=0.5, half_width_right_m=0.5))
    assert not result.feasible and "no corridor" in result.reasons[0]


@pytest.mark.parametrize("seed", range(3))
def test_the_lp_agrees_with_the_closed_form(seed):
    rng = np.random.default_rng(seed)
    space = default_space()
    agree = 0
    for _ in range(200):
        values = space.to_dict(rng.uniform(space.lower(), space.upper()))
        context = ctx(speed_mps=float(rng.uniform(-4, 10)),
                      lateral_offset_m=float(rng.uniform(-1.5, 1.5)),
                      half_width_left_m=float(rng.uniform(0.2, 1.5)),
                      half_width_right_m=float(rng.uniform(0.2, 1.5)),
                      horizon=int(rng.integers(1, 60)), dt_s=float(rng.uniform(0.01, 0.1)),
                      max_lateral_speed_mps=float(rng.uniform(0, 1)))
        lp = check_feasibility(values, context).feasible
        assert lp == feasible_by_formula(values, context), (values, context)
        agree += 1
    assert agree == 200


def test_repair_lowers_the_margin_to_one_the_car_can_reach():
    # 0.2 m from the left wall, heading along the line: the interval pre-filter (reach by
    # the horizon's end at 0.1 m/s sideways) allows a margin of 0.4 m; the MPC's corridor
    # closes in from the car's clearance (mpc.tube), so the horizon problem allows it too
    context = ctx(lateral_offset_m=0.8, max_lateral_speed_mps=0.1)
    verdict = guard_for("default").review({"track_safety_margin": 0.6}, DEFAULTS, context)
    assert verdict.status == "repaired" and verdict.accepted
    margin = verdict.committed["track_safety_margin"]
    assert 0.39 <= margin <= 0.401
    assert verdict.feasibility is not None and verdict.feasibility.feasible
    assert verdict.feasibility.horizon is not None and verdict.feasibility.horizon.feasible
    assert "feasibility repair" in verdict.changes["track_safety_margin"].reason
    assert any("left of the centerline" in note for note in verdict.notes)


def test_repair_widens_the_speed_bounds_toward_the_reachable_speed():
    context = ctx(speed_mps=8.0)  # at a_min -4 the car gets down to 0 m/s within 2 s
    verdict = guard_for("default").review({"a_min": -1.0, "v_max": 2.0}, DEFAULTS, context)
    assert verdict.status == "repaired"
    c = verdict.committed
    assert 8.0 + 2.0 * c["a_min"] <= c["v_max"] + 1e-9
    assert feasible_by_formula(c, context) and violations(default_space(), c) == []


def test_a_feasible_proposal_is_not_repaired():
    verdict = guard_for("default").review({"qv": 5.0}, DEFAULTS, ctx())
    assert verdict.status == "accepted" and verdict.feasibility.feasible


def test_an_unrepairable_state_is_rejected_and_keeps_the_current_set():
    # 3 m outside the left wall, no lateral motion: no margin >= 0 brings the car back
    context = ctx(lateral_offset_m=4.0, max_lateral_speed_mps=0.0)
    assert not some_feasible_set_exists(default_space(), context)
    verdict = guard_for("default").review({"qv": 5.0}, DEFAULTS, context)
    assert verdict.status == "rejected"
    assert verdict.committed == DEFAULTS
    assert "no parameter set" in verdict.reason


def test_repair_may_lift_max_step_when_that_is_the_only_way():
    from policyllm.guard import Guard
    from policyllm.spec import ParameterSpace

    data = default_space().model_dump()
    data["parameters"]["track_safety_margin"]["max_step"] = 0.05
    guard = Guard(ParameterSpace.model_validate(data))
    current = {**DEFAULTS, "track_safety_margin": 0.5}
    context = ctx(lateral_offset_m=0.8, max_lateral_speed_mps=0.0)  # needs margin <= 0.2
    verdict = guard.review({"qv": 3.0}, current, context)
    assert verdict.status == "repaired"
    assert verdict.projection == "repair-without-max-step"
    assert verdict.committed["track_safety_margin"] <= 0.2 + 1e-12
    assert any("max_step was lifted" in note for note in verdict.notes)


@pytest.mark.parametrize(
    "field, value",
    [("speed_mps", float("nan")), ("half_width_left_m", 0.0), ("horizon", 0),
     ("dt_s", -0.1), ("max_lateral_speed_mps", -1.0), ("speed_mps", True)],
)
def test_a_bad_context_is_refused(field, value):
    with pytest.raises(ValueError):
        ctx(**{field: value})


def test_context_from_a_state_window_uses_the_last_sample():
    window = {
        "time": 1.0, "data_samples": 2,
        "s_pos": [0.0, 1.0], "d_pos": [0.1, 0.2], "s_speed": [1.0, 1.5],
        "d_speed": [0.0, 0.0], "d_left": [0.9, 0.6], "d_right": [1.1, 1.4],
        "reversing": False, "crashed": False, "facing_wall": False,
    }
    context = context_from_json([window], MPCSettings())
    assert context.speed_mps == 1.5 and context.lateral_offset_m == 0.2
    # the half-widths d_left + d_pos = 0.8 m and d_right - d_pos = 1.2 m, less half the car
    # (0.15 m) and the corridor buffer (0.05 m)
    assert context.half_width_left_m == pytest.approx(0.6)
    assert context.half_width_right_m == pytest.approx(1.0)
    assert context.horizon == 40 and context.dt_s == 0.05
    assert context.speed_limit_mps is None  # no track given: no track limits


def test_context_from_an_explicit_object():
    data = {"speed_mps": 3.0, "lateral_offset_m": -0.1, "half_width_left_m": 0.7,
            "half_width_right_m": 0.8, "horizon": 20}
    context = context_from_json(json.loads(json.dumps(data)), MPCSettings())
    assert context.horizon == 20 and context.speed_mps == 3.0 and context.dt_s == 0.05
    with pytest.raises(ValueError, match="lacks"):
        context_from_json({"speed_mps": 1.0}, MPCSettings())
    with pytest.raises(ValueError, match="unknown"):
        context_from_json({**data, "speeed": 1}, MPCSettings())


def test_repair_of_a_margin_on_the_edge_rechecks_feasible() -> None:
    """Regression (found by the 10,000-example run): a car that can barely move sideways
    (1e-9 m/s) on a 0.5 m half-width must get a margin just inside 0.5 m, not a rejection."""
    from policyllm import Guard, default_profile

    space = default_profile().parameters
    current = {**space.defaults(), "qv": 0.0, "qn": 0.0, "qalpha": 0.0, "qac": 0.0,
               "qddelta": 0.0, "alat_max": 0.5, "a_min": -10.0, "a_max": 0.0, "v_min": -3.0,
               "v_max": -2.5, "track_safety_margin": 0.0}
    context = FeasibilityContext(speed_mps=0.0, lateral_offset_m=0.0, half_width_left_m=1.0,
                                 half_width_right_m=0.5, horizon=22, dt_s=0.0625,
                                 max_lateral_speed_mps=4.124982433473185e-09)
    verdict = Guard(space).review({"qv": 0.0, "track_safety_margin": 1.0}, current, context)
    assert verdict.accepted and verdict.status == "repaired", verdict.reason
    assert 0.49 < verdict.committed["track_safety_margin"] < 0.5


@settings(max_examples=300, deadline=None)
@given(st.integers(2, 60), st.floats(-8, 8), st.floats(0, 8), st.floats(-3, 9), st.floats(-3, 9),
       st.floats(-3, 9), st.floats(0, 3), st.floats(-1.2, 1.2), st.floats(-1.2, 1.2),
       st.floats(-1.2, 1.2), st.sampled_from([None, -1e-7, -1e-9, 0.0, 1e-9, 1e-7]))
def test_the_pre_filters_closed_form_answers_as_its_lp_does(
        horizon, a_lo, a_width, v0, v_a, v_b, r, n0, c_a, c_b, edge):
    """Wherever the closed form decides, HiGHS on the same LP gives the same answer (``edge``
    puts the speed window on the reach's boundary, where the closed form must defer)."""
    from policyllm.guard.feasibility import _closed_form
    from policyllm.guard.interval_lp import horizon_lp

    dt = 0.05
    a_hi = a_lo + a_width
    v_lo, v_hi = min(v_a, v_b), max(v_a, v_b)
    if edge is not None:
        v_hi = v0 + horizon * a_lo * dt + edge
    c_lo, c_hi = min(c_a, c_b), max(c_a, c_b)
    b = np.array([v_hi - v0, v0 - v_lo, c_hi - n0, n0 - c_lo])
    decided = _closed_form((horizon * a_lo * dt, horizon * a_hi * dt), (-b[1], b[0]),
                           (-horizon * r * dt, horizon * r * dt), (-b[3], b[2]))
    lp_feasible, _ = horizon_lp(horizon).solve(
        np.r_[np.full(horizon, a_lo * dt), np.full(horizon, -r * dt)],
        np.r_[np.full(horizon, a_hi * dt), np.full(horizon, r * dt)], b)
    if decided is not None:
        assert decided[0] == lp_feasible
