"""Relation text that is not linear is refused with a plain sentence."""

from __future__ import annotations

import pytest

from policyllm.spec.relations import RelationSyntaxError, parse_relation


@pytest.mark.parametrize(
    ("text", "fragment"),
    [
        ("v_min * v_max <= 1", "multiplies two parameters"),
        ("v_min <= v_max <= 3", "one comparison"),
        ("v_min +", "not a valid expression"),
        ("3 <= 4", "names no parameter"),
        ("v_min / v_max <= 1", "divides"),
        ("abs(v_min) <= 1", "not a linear expression"),
    ],
)
def test_bad_relations(text: str, fragment: str) -> None:
    with pytest.raises(RelationSyntaxError, match=fragment):
        parse_relation(text)
