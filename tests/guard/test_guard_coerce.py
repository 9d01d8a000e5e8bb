"""One test per coerce rule, and how the guard reports them."""

from __future__ import annotations

import math
from decimal import Decimal
from fractions import Fraction

import numpy as np
import pytest
from guard_strategies import default_space, guard_for

from policyllm.guard import coerce_proposal, coerce_value

LEVELS = {"low": 0.5, "normal": 2.0, "high": 10.0}


@pytest.mark.parametrize(
    "value, expected",
    [
        (3, 3.0),
        (2.5, 2.5),
        (-0.0, -0.0),
        (np.float64(1.25), 1.25),
        (np.int64(7), 7.0),
        (np.float32(0.5), 0.5),
        (Decimal("1.5"), 1.5),
        (Fraction(1, 4), 0.25),
        (1e308, 1e308),
    ],
)
def test_numbers_are_accepted(value, expected):
    number, reason, note = coerce_value(value)
    assert (number, reason, note) == (expected, None, None)


@pytest.mark.parametrize("text, expected", [("2.5", 2.5), (" 3 ", 3.0), ("-1e-3", -0.001),
                                            ("1_000", 1000.0)])
def test_numeric_strings_are_accepted_with_a_note(text, expected):
    number, reason, note = coerce_value(text)
    assert number == expected and reason is None
    assert note is not None and "string" in note


@pytest.mark.parametrize("text", ["high", "HIGH", " Low "])
def test_level_names_are_read_as_their_value(text):
    number, reason, note = coerce_value(text, LEVELS)
    assert number == LEVELS[text.strip().lower()] and reason is None
    assert note is not None and "level" in note


@pytest.mark.parametrize(
    "value, words",
    [
        (math.nan, "NaN"),
        (math.inf, "infinite"),
        (-math.inf, "infinite"),
        (np.float64("nan"), "NaN"),
        ("nan", "NaN"),
        ("inf", "infinite"),
        ("1e999", "infinite"),
        (10**400, "too large"),
        (True, "booleans"),
        (False, "booleans"),
        (np.bool_(True), "booleans"),
        (None, "null"),
        ([1.0], "nested"),
        ({"value": 1.0}, "nested"),
        ((1.0,), "nested"),
        ({1.0}, "nested"),
        (np.array([1.0]), "arrays"),
        (np.array(1.0), "arrays"),
        (1 + 2j, "complex"),
        ("fast", "not a number"),
        ("", "not a number"),
        ("2,5", "not a number"),
        (object(), "not a number"),
    ],
)
def test_everything_else_is_dropped_with_a_reason(value, words):
    number, reason, note = coerce_value(value)
    assert number is None and note is None
    assert reason is not None and words in reason


def test_unknown_strings_mention_the_levels():
    _, reason, _ = coerce_value("turbo", LEVELS)
    assert reason is not None and "high" in reason and "low" in reason


def test_keys_unknown_or_not_strings_are_dropped():
    space = default_space()
    out = coerce_proposal({"qv": 1.0, "q_v": 2.0, "speed": 3.0, 7: 1.0, None: 2.0}, space)
    assert out.values == {"qv": 1.0}
    assert "did you mean 'qv'" in out.dropped["q_v"]
    assert out.dropped["speed"] == "unknown parameter"
    assert "strings" in out.dropped["7"] and "strings" in out.dropped["None"]


def test_guard_reports_each_drop_and_keeps_the_rest():
    space = default_space()
    proposal = {"qv": "3.5", "qn": math.nan, "qalpha": True, "qac": [1], "bogus": 1,
                "a_min": "high", "v_max": None}
    verdict = guard_for("default").review(proposal, space.defaults())
    assert verdict.status == "modified"
    assert set(verdict.dropped) == {"qn", "qalpha", "qac", "bogus", "v_max"}
    assert verdict.committed["qv"] == 3.5
    assert verdict.committed["a_min"] == space.parameters["a_min"].levels["high"]
    assert "string" in verdict.changes["qv"].reason
    assert "level 'high'" in verdict.changes["a_min"].reason
    for name in ("qn", "qalpha", "qac", "v_max"):
        assert verdict.committed[name] == space.defaults()[name]


def test_a_proposal_with_only_junk_is_rejected():
    space = default_space()
    verdict = guard_for("default").review({"qv": math.nan, "nope": 1}, space.defaults())
    assert verdict.status == "rejected" and not verdict.accepted
    assert "every key was dropped" in verdict.reason
    assert verdict.committed == space.defaults()


def test_an_empty_proposal_is_rejected():
    verdict = guard_for("default").review({}, default_space().defaults())
    assert verdict.status == "rejected" and "names no parameter" in verdict.reason


@pytest.mark.parametrize("proposal", [None, [1, 2], "qv=3", 3.0, ("qv", 3.0)])
def test_non_mapping_proposals_are_rejected_with_the_type(proposal):
    verdict = guard_for("default").review(proposal, default_space().defaults())
    assert verdict.status == "rejected"
    assert type(proposal).__name__ in verdict.reason


def test_pydantic_models_are_read_through_model_dump():
    from pydantic import BaseModel

    class Partial(BaseModel):
        qv: float | None = None
        qn: float | None = None

    verdict = guard_for("default").review(Partial(qv=4.0), default_space().defaults())
    assert verdict.status == "accepted"
    assert verdict.committed["qv"] == 4.0
    assert verdict.committed["qn"] == default_space().defaults()["qn"]
