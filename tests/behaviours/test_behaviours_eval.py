"""Behaviour specs: evaluation with evidence, binding, negation, and the built-in library."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pydantic import ValidationError

from policyllm.behaviours import (
    AllOf,
    AnyOf,
    BehaviourSpec,
    Condition,
    NotOf,
    evaluate,
    holds,
    negate,
    normalize,
)
from policyllm.spec import default_profile
from policyllm.state import CHANNELS, FEATURES, StateWindow


def window(n: int = 6, **channels) -> StateWindow:
    """A window with defaults: driving forward at 2 m/s near the middle of a 2 m track."""
    flags = {k: channels.pop(k) for k in ("reversing", "crashed", "facing_wall") if k in channels}
    base = {
        "s_pos": [float(i) for i in range(n)],
        "d_pos": [0.0] * n,
        "s_speed": [2.0] * n,
        "d_speed": [0.0] * n,
        "d_left": [1.0] * n,
        "d_right": [1.0] * n,
    }
    for key, value in channels.items():
        base[key] = value if isinstance(value, list) else [float(value)] * n
    return StateWindow(2.0, base, **flags)


@pytest.fixture(scope="module")
def library():
    profile = default_profile()
    return {name: spec.bind(name, _values(spec)) for name, spec in profile.behaviours.items()}


def _values(spec: BehaviourSpec) -> dict[str, float]:
    defaults = {"speed": 3.0, "low": 1.0, "high": 2.5, "distance": 0.5}
    return {name: defaults[name] for name in spec.parameters}


# --- the built-in library -------------------------------------------------------------------
CASES = [
    # behaviour, window, expected
    ("stop", window(s_speed=0.0), True),
    ("stop", window(s_speed=[0.05, -0.05, 0.0, 0.02, 0.0, 0.0]), True),
    ("stop", window(s_speed=0.5), False),
    ("stop", window(s_speed=0.0, d_speed=0.3), False),  # sliding sideways
    ("stop", window(s_speed=0.0, d_speed=[0.3, -0.3] * 3), True),  # the paper's |mean| < 0.1
    ("reverse", window(s_speed=-1.0), True),
    ("reverse", window(s_speed=0.0, reversing=True), True),
    ("reverse", window(s_speed=0.0), False),
    ("forward", window(), True),
    ("forward", window(s_speed=-1.0), False),
    ("oscillate", window(d_pos=[0.4, -0.4, 0.4, -0.4, 0.4, -0.4]), True),
    ("oscillate", window(d_pos=[0.1, -0.1, 0.1, -0.1, 0.1, -0.1]), False),  # too small
    ("oscillate", window(d_pos=[0.5, 0.6, 0.5, 0.4, -0.5, -0.6]), False),  # one crossing
    ("left_wall", window(d_left=0.3, d_right=1.7), True),
    ("left_wall", window(d_left=0.3, d_right=1.7, s_speed=0.0), False),
    ("right_wall", window(d_left=1.7, d_right=0.3), True),
    ("right_wall", window(d_left=0.3, d_right=1.7), False),
    ("centerline", window(), True),
    ("centerline", window(d_left=1.5, d_right=0.5, s_speed=0.0), True),  # standing: the paper's
    ("centerline", window(d_left=[1.0] * 5 + [0.6], d_right=[1.0] * 5 + [1.4]), False),
    ("racing_line", window(d_pos=0.2), True),  # without d_race, d_pos is the racing-line offset
    ("racing_line", window(d_pos=0.8), False),
    ("racing_line", window(d_pos=0.2, s_speed=0.0), False),
    ("racing_line", window(d_pos=[0.6, -0.6] * 3), True),  # the paper's |mean| <= 0.3
    ("faster_than", window(s_speed=3.5), True),
    ("faster_than", window(s_speed=3.0), False),
    ("slower_than", window(s_speed=2.0), True),
    ("slower_than", window(s_speed=0.0), False),
    ("speed_between", window(s_speed=2.0), True),
    ("speed_between", window(s_speed=2.6), False),
    ("drive_at", window(s_speed=3.2), True),
    ("drive_at", window(s_speed=2.6), False),
    ("drive_at", window(s_speed=3.4), False),
    ("wall_distance", window(d_left=0.6, d_right=1.4), True),
    ("wall_distance", window(d_left=[0.6] * 5 + [0.45], d_right=[1.4] * 6), False),
    ("wall_distance", window(d_left=0.6, d_right=1.4, s_speed=0.0), False),
    ("normal_driving", window(s_speed=3.0), True),
    ("normal_driving", window(s_speed=3.0, d_left=[1.0] * 5 + [0.1]), False),
    ("normal_driving", window(s_speed=3.0, crashed=True), False),
    ("recover", window(), True),
    ("recover", window(crashed=True), False),
    ("recover", window(facing_wall=True), False),
]


@pytest.mark.parametrize(("name", "state", "expected"), CASES)
def test_library_behaviours(library, name, state, expected) -> None:
    assert library[name].evaluate(state).holds is expected


def test_the_library_covers_the_issue_list(library) -> None:
    assert set(library) >= {
        "stop", "reverse", "forward", "oscillate", "left_wall", "right_wall", "centerline",
        "racing_line", "faster_than", "slower_than", "speed_between", "normal_driving",
        "recover",
    }


def test_racing_line_reads_d_race_when_given(library) -> None:
    off_line = StateWindow(
        2.0,
        {"s_pos": [0, 1, 2], "d_pos": [0.0] * 3, "s_speed": [2.0] * 3, "d_speed": [0.0] * 3,
         "d_left": [1.0] * 3, "d_right": [1.0] * 3, "d_race": [0.3, 0.5, 0.4]},
    )
    result = library["racing_line"].evaluate(off_line)
    assert not result.holds
    assert result.failed[0].condition.feature == "d_race"
    assert result.failed[0].value == pytest.approx(0.4)


# --- evidence and corrections ---------------------------------------------------------------
def test_evidence_names_the_failed_condition_and_by_how_much(library) -> None:
    result = library["faster_than"].evaluate(window(s_speed=2.1))
    assert not result.holds
    (failed,) = result.failed
    assert failed.value == pytest.approx(2.1)
    assert failed.margin == pytest.approx(-0.9)
    assert "mean s_speed is 2.10 m/s, needs > 3 m/s" in failed.describe()
    text = library["faster_than"].correction_instruction(result)
    assert text == "Drive faster than 3 m/s (now mean s_speed 2.10 m/s)"
    assert len(library["normal_driving"].correction_instruction(result)) <= 64
    assert result.explanation() == "mean s_speed 2.10, needs > 3"


def test_only_the_failing_parts_are_blamed(library) -> None:
    result = library["left_wall"].evaluate(window(d_left=0.3, s_speed=0.0))
    assert [r.condition.feature for r in result.failed] == ["s_speed"]
    assert len(result.conditions) == 2
    ok = library["left_wall"].evaluate(window(d_left=0.3))
    assert ok.holds and ok.failed == ()


def test_every_reports_the_worst_sample() -> None:
    expr = Condition(feature="abs_d_pos", over="every", op="<=", threshold=0.3)
    result = evaluate(expr, window(d_pos=[0.1, -0.7, 0.2, 0.0, 0.0, 0.0]))
    assert not result.holds
    assert result.failed[0].value == pytest.approx(0.7)


def test_evaluation_refuses_a_window_with_nan() -> None:
    bad = window(s_speed=[2.0, math.nan, 2.0, 2.0, 2.0, 2.0])
    with pytest.raises(ValueError, match="sanitize"):
        evaluate(Condition(feature="s_speed", op=">", threshold=1.0), bad)
    clean = bad.sanitize().window
    assert holds(Condition(feature="s_speed", op=">", threshold=1.0), clean)


# --- binding parameters -----------------------------------------------------------------------
def test_binding_checks_values_and_sorts_ascending_pairs() -> None:
    spec = default_profile().behaviours["speed_between"]
    bound = spec.bind("speed_between", {"low": 4.0, "high": 2.0})
    assert bound.values == {"low": 2.0, "high": 4.0}
    assert bound.evaluate(window(s_speed=3.0)).holds
    assert "between 2 and 4 m/s" in bound.correction
    with pytest.raises(ValueError, match="needs value"):
        spec.bind("speed_between", {"low": 1.0})
    with pytest.raises(ValueError, match="outside"):
        spec.bind("speed_between", {"low": 1.0, "high": 99.0})
    with pytest.raises(ValueError, match="not a finite"):
        spec.bind("speed_between", {"low": 1.0, "high": math.nan})


def test_unbound_parameters_cannot_be_evaluated() -> None:
    spec = default_profile().behaviours["faster_than"]
    with pytest.raises(ValueError, match="unbound"):
        evaluate(spec.when, window())


@pytest.mark.parametrize(
    ("data", "fragment"),
    [
        ({"description": "x", "when": {"feature": "speed", "op": ">", "threshold": 1}},
         "unknown feature"),
        ({"description": "x", "when": {"feature": "s_speed", "op": ">", "threshold": "v"}},
         "name no parameter"),
        ({"description": "x", "when": {"feature": "s_speed", "op": ">", "threshold": 1},
          "parameters": {"v": {"min": 0, "max": 1}}}, "not used"),
        ({"description": "x", "when": {"feature": "s_speed", "op": ">", "threshold": 1},
          "correction": "go {fast}"}, "no such parameter"),
        ({"description": "x", "when": {"feature": "s_speed", "op": ">", "threshold": "v"},
          "parameters": {"v": {"min": 2, "max": 1}}}, "min must be below max"),
        ({"description": "x", "when": {"all": []}}, "at least 1"),
    ],
)
def test_invalid_specs_are_rejected(data, fragment) -> None:
    with pytest.raises(ValidationError, match=fragment):
        BehaviourSpec.model_validate(data)


def test_not_is_written_as_not_in_yaml() -> None:
    spec = BehaviourSpec.model_validate(
        {"description": "not crashed", "when": {"not": {"feature": "crashed", "op": "==",
                                                        "threshold": 1}}}
    )
    assert isinstance(spec.when, NotOf)
    bound = spec.bind("ok")
    assert isinstance(bound.expr, Condition) and bound.expr.op == "!="
    assert bound.evaluate(window()).holds and not bound.evaluate(window(crashed=True)).holds


# --- a spec and its negation never both hold ------------------------------------------------
GRID = [-3.0, -1.0, -0.3, -0.1, 0.0, 0.1, 0.3, 0.4, 1.0, 3.0]
values = st.sampled_from(GRID) | st.floats(-5, 5, allow_nan=False, allow_infinity=False)


@st.composite
def windows(draw) -> StateWindow:
    n = draw(st.integers(1, 13))
    channels = {name: draw(st.lists(values, min_size=n, max_size=n)) for name in CHANNELS}
    if draw(st.booleans()):
        channels["d_race"] = draw(st.lists(values, min_size=n, max_size=n))
    flags = {k: draw(st.booleans()) for k in ("reversing", "crashed", "facing_wall")}
    return StateWindow(draw(st.sampled_from([1.0, 2.0, 5.0])), channels, **flags)


conditions = st.builds(
    Condition,
    feature=st.sampled_from(list(FEATURES)),
    op=st.sampled_from(["<", "<=", ">", ">=", "==", "!="]),
    threshold=st.sampled_from(GRID + [2.0, 4.0]),
    over=st.sampled_from(["mean", "every", "any", "last", "min", "max"]),
)
expressions = st.recursive(
    conditions,
    lambda inner: st.one_of(
        st.builds(AllOf, all=st.lists(inner, min_size=1, max_size=3)),
        st.builds(AnyOf, any=st.lists(inner, min_size=1, max_size=3)),
        st.builds(lambda e: NotOf(not_=e), inner),
    ),
    max_leaves=8,
)


@settings(max_examples=400, deadline=None)
@given(expr=expressions, state=windows())
def test_a_spec_and_its_negation_never_both_hold(expr, state) -> None:
    positive = holds(expr, state)
    assert positive != holds(negate(expr), state)
    assert positive != holds(NotOf(not_=expr), state)
    assert positive == holds(normalize(expr), state)


@settings(max_examples=200, deadline=None)
@given(expr=expressions, state=windows())
def test_failed_conditions_explain_every_failure(expr, state) -> None:
    result = evaluate(expr, state)
    if result.holds:
        assert result.failed == ()
    else:
        assert result.failed and all(not r.passed for r in result.failed)
        assert all(r.margin <= 0 for r in result.failed)
