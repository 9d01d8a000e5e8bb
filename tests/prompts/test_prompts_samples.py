"""Sample prompts for benchmarks: the current sets they show obey the space's relations."""

from __future__ import annotations

from hypothesis import given, settings
from hypothesis import strategies as st

from policyllm.prompts.samples import _restore_relations, tuner_prompts
from policyllm.spec import default_profile

SPACE = default_profile().parameters
NAMES = list(SPACE.parameters)


@settings(max_examples=300)  # a small space: 300 sets cover its corners
@given(st.lists(st.floats(0.0, 1.0), min_size=len(NAMES), max_size=len(NAMES)))
def test_a_set_with_broken_relations_is_made_valid(fractions) -> None:
    values = {name: spec.min + f * (spec.max - spec.min)
              for (name, spec), f in zip(SPACE.parameters.items(), fractions, strict=True)}
    before = dict(values)
    related = {n for rel in SPACE.linear_relations if not rel.holds(before) for n in rel.coeffs}
    _restore_relations(SPACE, values)
    assert all(rel.holds(values) for rel in SPACE.linear_relations)
    untouched = set(NAMES) - related
    assert all(values[n] == before[n] for n in untouched)  # only the broken relations' names


def test_tuner_prompts_are_reproducible() -> None:
    first = tuner_prompts(SPACE, 6, seed=1)
    again = tuner_prompts(SPACE, 6, seed=1)
    assert [p.messages for p in first] == [p.messages for p in again]
    assert len({p.instruction for p in first}) > 1
