"""The grammar tree: bounded number and string rules accept exactly what they promise."""

from __future__ import annotations

import json
import re

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from policyllm.llm.gbnf import (
    Alt,
    Cls,
    Grammar,
    Lit,
    Rep,
    Seq,
    bounded_string,
    decimal_range,
    gbnf_literal,
    int_range,
)


def matcher(node) -> re.Pattern:
    grammar = Grammar()
    grammar.rules["root"] = node
    return re.compile(grammar.to_regex())


def formats(value: float) -> set[str]:
    """Ways a model could write ``value`` (at most two decimals)."""
    out = {f"{value:.2f}", f"{value:.1f}", f"{value:g}"}
    if value == int(value):
        out.add(str(int(value)))
    return {s for s in out if s not in ("-0", "-0.0", "-0.00")}


RANGES = [(0, 20), (0, 200), (-10, 0), (0.5, 12), (-3, 8), (-2.5, 8.5), (0, 1), (0, 10),
          (0.05, 0.15), (-1.37, 2.41), (3, 3), (-7.25, -1.5), (99.99, 101)]


@pytest.mark.parametrize(("low", "high"), RANGES)
def test_decimal_range_accepts_exactly_the_range(low, high):
    pattern = matcher(decimal_range(low, high))
    for k in range(round(low * 100) - 250, round(high * 100) + 251):
        value = k / 100
        for text in formats(value):
            assert bool(pattern.fullmatch(text)) == (low <= float(text) <= high), text


@settings(max_examples=300, deadline=None)
@given(
    low=st.floats(-1000, 1000, allow_nan=False).map(lambda v: round(v, 2)),
    width=st.floats(0, 500, allow_nan=False).map(lambda v: round(v, 2)),
    probe=st.floats(-2000, 2000, allow_nan=False).map(lambda v: round(v, 2)),
)
def test_decimal_range_property(low, width, probe):
    high = round(low + width, 2)
    pattern = matcher(decimal_range(low, high))
    for text in formats(probe):
        accepted = bool(pattern.fullmatch(text))
        assert accepted == (low <= float(text) <= high), (low, high, text)
        if accepted:
            json.loads(text)  # every accepted number is valid JSON


def test_decimal_range_rejects_non_json_numbers():
    pattern = matcher(decimal_range(0, 20))
    for text in ("01", "1.", ".5", "1.234", "+1", "1e1", "", "-", "2 ", "NaN"):
        assert not pattern.fullmatch(text), text


def test_int_range_has_no_leading_zeros():
    pattern = matcher(int_range(0, 137))
    accepted = {n for n in range(0, 1000) if pattern.fullmatch(str(n))}
    assert accepted == set(range(0, 138))
    assert not pattern.fullmatch("007")


def test_bad_ranges_raise():
    with pytest.raises(ValueError):
        decimal_range(2, 1)
    with pytest.raises(ValueError):
        decimal_range(0.001, 0.004)  # nothing with two decimals inside
    with pytest.raises(ValueError):
        int_range(5, 4)


def test_bounded_string_length_and_characters():
    pattern = matcher(bounded_string(2, 5))
    assert pattern.fullmatch('"ab"')
    assert pattern.fullmatch('"a b~c"')
    assert not pattern.fullmatch('"a"')
    assert not pattern.fullmatch('"abcdef"')
    assert not pattern.fullmatch('"a"b"')
    assert not pattern.fullmatch('"a\\b"')
    assert not pattern.fullmatch('"é!"')


def test_gbnf_rendering_escapes_and_operators():
    assert gbnf_literal('a"b\\c\n') == '"a\\"b\\\\c\\n"'
    grammar = Grammar()
    grammar.rules["root"] = Seq((Lit("{"), Rep(Cls((("a", "z"),)), 1, 3),
                                 Alt((Lit("x"), Lit("y"))), Rep(Lit("!"), 0, 1), Lit("}")))
    text = grammar.to_gbnf()
    assert text == 'root ::= "{" [a-z]{1,3} ("x" | "y") "!"? "}"\n'


def test_class_escapes_special_characters():
    grammar = Grammar()
    grammar.rules["root"] = Cls((("[", "["), ("]", "]"), ("-", "-"), ("\\", "\\")))
    assert grammar.to_gbnf() == "root ::= [\\[\\]\\-\\\\]\n"
