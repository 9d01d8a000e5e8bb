"""policyllm.testing strategies: they produce what they promise, over several spaces."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, seed, settings
from hypothesis import strategies as st

from policyllm.guard import Guard
from policyllm.resources import resource_dir
from policyllm.sim import get_track
from policyllm.spec import ParameterSpace, default_profile, load_profile
from policyllm.state import StateWindow
from policyllm.testing import (
    car_states,
    hostile_proposals,
    inside_space,
    parameter_sets,
    proposals,
    state_windows,
)

# a space with nothing in common with the MPC's: the strategies must not assume its names
ODD_SPACE = ParameterSpace.model_validate({
    "parameters": {
        "gain": {"unit": "-", "min": 1.0, "max": 3.0, "default": 2.0,
                 "levels": {"soft": 1.0, "firm": 3.0}},
        "offset": {"unit": "m", "min": -1.0, "max": 1.0, "default": 0.0},
        "ratio": {"unit": "-", "min": 0.0, "max": 1.0, "default": 0.5},
    },
    "relations": ["gain + 2 * ratio <= 3.5", "offset - ratio >= -1"],
})
CAUTIOUS = load_profile(resource_dir("examples") / "profiles" / "cautious.yaml").parameters
SPACES = {"default": default_profile().parameters, "cautious": CAUTIOUS, "odd": ODD_SPACE}
space_names = st.sampled_from(sorted(SPACES))


@settings(max_examples=100)
@given(data=st.data(), which=space_names)
def test_parameter_sets_are_inside_the_space(data, which) -> None:
    space = SPACES[which]
    point = data.draw(parameter_sets(space))
    assert inside_space(space, point) == []


@settings(max_examples=40)
@given(data=st.data(), which=space_names)
def test_well_formed_proposals_pass_coercion_whole(data, which) -> None:
    space = SPACES[which]
    proposal = data.draw(proposals(space))
    assert set(proposal) <= set(space.names)
    verdict = Guard(space).review(proposal, space.defaults())
    assert verdict.dropped == {}, verdict.dropped


def test_hostile_proposals_cover_the_hostile_kinds() -> None:
    seen = set()

    @seed(14)
    @settings(max_examples=800, database=None)
    @given(hostile_proposals(SPACES["default"]))
    def collect(proposal) -> None:
        if not isinstance(proposal, dict):
            seen.add("non-mapping")
            return
        for key, value in proposal.items():
            if key not in SPACES["default"].names:
                seen.add("unknown key")
            if isinstance(value, float) and math.isnan(value):
                seen.add("nan")
            if isinstance(value, float) and math.isinf(value):
                seen.add("inf")
            if isinstance(value, str):
                seen.add("string")
            if isinstance(value, list | dict | tuple | frozenset):
                seen.add("nested")
            if isinstance(value, float) and math.isfinite(value) and key in SPACES["default"].names:
                spec = SPACES["default"].parameters[key]
                if not spec.min <= value <= spec.max:
                    seen.add("out of range")

    collect()
    assert seen >= {"non-mapping", "unknown key", "nan", "inf", "string", "nested",
                    "out of range"}


def test_inside_space_finds_each_kind_of_break() -> None:
    good = ODD_SPACE.defaults()
    assert inside_space(ODD_SPACE, good) == []
    assert inside_space(ODD_SPACE, {**good, "gain": math.nan})
    assert inside_space(ODD_SPACE, {**good, "gain": 9.0})
    assert inside_space(ODD_SPACE, {**good, "gain": 3.0, "ratio": 1.0})  # relation
    assert inside_space(ODD_SPACE, {k: v for k, v in good.items() if k != "ratio"})


@pytest.mark.parametrize("which", ["default", "cautious", "odd"])
def test_car_states_are_on_the_track_within_the_speed_window(which) -> None:
    space = SPACES[which]
    track = get_track("twisty")
    states = []

    @settings(max_examples=60, database=None)
    @given(car_states(track, space))
    def collect(state) -> None:
        states.append(state)
        assert not state.crashed
        assert state.d_left > 0.15 and state.d_right > 0.15
        if "v_min" in space.parameters:
            assert space.parameters["v_min"].min - 1e-9 <= state.v
            assert state.v <= space.parameters["v_max"].max + 1e-9

    collect()
    assert len({round(s.s_pos, 3) for s in states}) > 10


def test_state_windows_are_llmxrobot_windows() -> None:
    @settings(max_examples=15, database=None)
    @given(state_windows("oval", ODD_SPACE, seconds=1.0, samples=6))
    def check(window) -> None:
        assert isinstance(window, StateWindow)
        assert window.n == 6
        again = StateWindow.from_dict(window.to_dict())
        assert again.n == window.n

    check()
