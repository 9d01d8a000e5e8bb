"""The guard's optional track limits: a speed limit for v_min / v_max and a minimum braking."""

from __future__ import annotations

import pytest

from policyllm.guard import FeasibilityContext, Guard, check_feasibility
from policyllm.spec import default_profile

SPACE = default_profile().parameters
BASE = dict(speed_mps=2.0, lateral_offset_m=0.0, half_width_left_m=0.9,
            half_width_right_m=0.9)
LIMITED = FeasibilityContext(**BASE, speed_limit_mps=2.5, min_brake_mps2=1.0)


def test_without_limits_nothing_changes() -> None:
    values = {**SPACE.defaults(), "v_min": 6.0, "v_max": 7.0, "a_min": 0.0, "a_max": 10.0}
    assert check_feasibility(values, FeasibilityContext(**BASE)).feasible


@pytest.mark.parametrize(("update", "words"), [
    ({"v_min": 6.0, "v_max": 7.0}, "speed limit"),
    ({"v_min": -3.0, "v_max": -2.9}, "reverses faster"),
    ({"a_min": 0.0}, "braking"),
])
def test_a_breached_limit_is_infeasible_with_a_reason(update: dict, words: str) -> None:
    result = check_feasibility({**SPACE.defaults(), "a_max": 10.0, **update}, LIMITED)
    assert not result.feasible and result.speed_ok is False
    assert any(words in r for r in result.reasons), result.reasons


def test_the_guard_repairs_onto_the_limits() -> None:
    guard = Guard(SPACE)
    verdict = guard.review({"v_min": 8.0, "v_max": 8.5, "a_min": 0.0, "a_max": 10.0},
                           SPACE.defaults(), LIMITED)
    assert verdict.accepted and verdict.status == "repaired"
    committed = verdict.committed
    assert committed["v_min"] <= 2.5 + 1e-9 and committed["a_min"] <= -1.0 + 1e-9
    assert SPACE.contains(committed)
    assert check_feasibility(committed, LIMITED).feasible


@pytest.mark.parametrize("bad", [-1.0, float("nan"), float("inf"), True, "2"])
def test_limits_must_be_finite_non_negative_numbers(bad) -> None:
    with pytest.raises(ValueError):
        FeasibilityContext(**BASE, speed_limit_mps=bad)
    with pytest.raises(ValueError):
        FeasibilityContext(**BASE, min_brake_mps2=bad)


def test_the_corner_speed_couples_v_min_to_alat_max() -> None:
    context = FeasibilityContext(**BASE, max_curvature_radpm=0.5)
    slow_corner = {**SPACE.defaults(), "alat_max": 0.5, "v_min": 2.0, "v_max": 3.0}
    result = check_feasibility(slow_corner, context)
    assert not result.feasible and any("corner speed" in r for r in result.reasons)
    assert check_feasibility({**slow_corner, "alat_max": 8.0}, context).feasible
    verdict = Guard(SPACE).review({"alat_max": 0.5, "v_min": 3.0, "v_max": 3.5},
                                  SPACE.defaults(), context)
    assert verdict.accepted and check_feasibility(verdict.committed, context).feasible


def test_the_minimum_margin_keeps_the_plan_off_the_wall() -> None:
    context = FeasibilityContext(**BASE, min_margin_m=0.05)
    hugging = {**SPACE.defaults(), "qn": 0.0, "qalpha": 0.0, "track_safety_margin": 0.0}
    result = check_feasibility(hugging, context)
    assert not result.feasible and any("along the wall" in r for r in result.reasons)
    verdict = Guard(SPACE).review(hugging, SPACE.defaults(), context)
    assert verdict.accepted and verdict.committed["track_safety_margin"] >= 0.05 - 1e-9
