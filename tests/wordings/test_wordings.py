"""The wording generator: families, sizes, the split by family, the test lock, the CLI."""

from __future__ import annotations

import json
from collections import Counter

from typer.testing import CliRunner

from policyllm.cli import app
from policyllm.spec import default_profile
from policyllm.wordings import FAMILIES, family_splits, generate_wordings, lock_hash

# The locked test families: changing their templates or targets changes this hash. Do not
# update it to make a tuning change pass; add or edit train/dev families instead.
# Re-locked on 2026-12-19: two wordings of the former test families were probed during a design
# step, so those families became dev. New families were written and measured once (compile
# 78.8 %); as their misses were then worked on, they became dev too (FIRST_LOOK_FAMILIES), and
# sealed families written before that work took the test split (LOCKED_TEST_FAMILIES).
LOCKED = "eb7186311ae29ddaa2f9282c6452a10466178497f28554f420e8da4600c06fe7"


def test_the_test_families_are_locked() -> None:
    assert lock_hash() == LOCKED


def test_enough_families_and_wordings_split_by_family() -> None:
    wordings = generate_wordings()
    assert len(FAMILIES) >= 50 and len(wordings) >= 2000
    splits = family_splits()
    assert set(Counter(splits.values())) == {"train", "dev", "test"}
    for w in wordings:
        assert w.split == splits[w.family]
    by_split = {s: {w.family for w in wordings if w.split == s} for s in ("train", "dev", "test")}
    assert not by_split["test"] & (by_split["train"] | by_split["dev"])
    texts = [w.text.lower() for w in wordings if w.split == "test"]
    others = {w.text.lower() for w in wordings if w.split != "test"}
    assert len(set(texts) & others) < 0.05 * len(texts)  # short phrases may coincide


def test_the_locked_families_are_the_test_split() -> None:
    from policyllm.wordings.families import LOCKED_TEST_FAMILIES

    splits = family_splits()
    assert {f.id for f in FAMILIES if splits[f.id] == "test"} == {
        f.id for f in LOCKED_TEST_FAMILIES}


def test_family_ids_are_unique_and_a_repeat_is_refused() -> None:
    import pytest

    from policyllm.wordings.families import FRESH_FAMILIES, SECOND_FRESH_FAMILIES

    ids = [f.id for f in FAMILIES]
    assert len(ids) == len(set(ids))
    with pytest.raises(ValueError, match="repeat"):
        family_splits((*FRESH_FAMILIES, FRESH_FAMILIES[0]))
    splits = family_splits()
    assert {splits[f.id] for f in SECOND_FRESH_FAMILIES} == {"dev"}
    assert len(generate_wordings(splits=("dev",))) >= 2312 + 300


def test_third_fresh_families_are_dev_and_cover_every_target_and_memory() -> None:
    from policyllm.wordings.families import THIRD_FRESH_FAMILIES

    splits = family_splits()
    assert {splits[f.id] for f in THIRD_FRESH_FAMILIES} == {"dev"}
    assert len(THIRD_FRESH_FAMILIES) >= 15
    ids = {f.id for f in THIRD_FRESH_FAMILIES}
    batch = [w for w in generate_wordings(splits=("dev",)) if w.family in ids]
    assert len(batch) >= 500
    others = [f for f in FAMILIES if f.id not in ids and splits[f.id] != "test"]
    assert {f.behaviour for f in THIRD_FRESH_FAMILIES} == {f.behaviour for f in others}
    assert {f.memory for f in THIRD_FRESH_FAMILIES} == {f.memory for f in others}


def test_fourth_fresh_families_are_dev_and_cover_every_target_and_memory() -> None:
    from policyllm.wordings.families import FOURTH_FRESH_FAMILIES

    splits = family_splits()
    assert {splits[f.id] for f in FOURTH_FRESH_FAMILIES} == {"dev"}
    assert 20 <= len(FOURTH_FRESH_FAMILIES) <= 25
    ids = {f.id for f in FOURTH_FRESH_FAMILIES}
    batch = [w for w in generate_wordings(splits=("dev",)) if w.family in ids]
    assert 600 <= len(batch) <= 800
    others = [f for f in FAMILIES if f.id not in ids and splits[f.id] != "test"]
    assert {f.behaviour for f in FOURTH_FRESH_FAMILIES} == {f.behaviour for f in others}
    assert {f.memory for f in FOURTH_FRESH_FAMILIES} == {f.memory for f in others}


def test_every_target_has_a_test_and_a_dev_family() -> None:
    splits = family_splits()
    targets = {f.behaviour or "unmatched" for f in FAMILIES}
    for target in targets:
        members = [splits[f.id] for f in FAMILIES if (f.behaviour or "unmatched") == target]
        assert "test" in members and "dev" in members, target


def test_targets_name_library_behaviours_with_their_values() -> None:
    library = default_profile().behaviours
    for w in generate_wordings(splits=("train",)):
        if w.behaviour is None:
            assert not w.values
            continue
        spec = library[w.behaviour]
        assert set(w.values) == set(spec.parameters), w
        spec.bind(w.behaviour, w.values)  # in range


def test_reverse_without_a_number_defaults_to_minus_one() -> None:
    plain = [w for w in generate_wordings(splits=("train", "dev"))
             if w.memory == "reverse" and "speeds_mps" not in w.slots]
    assert plain and all(w.memory_values == {"v_max": -1.0} for w in plain)


def test_generation_is_deterministic_and_the_cli_writes_it(tmp_path) -> None:
    assert generate_wordings(seed=3)[:20] == generate_wordings(seed=3)[:20]
    result = CliRunner().invoke(app, ["dataset", "wordings", "--out", str(tmp_path)])
    assert result.exit_code == 0, result.output
    manifest = json.loads((tmp_path / "manifest.json").read_text())
    assert manifest["test_lock"] == LOCKED and manifest["wordings"] >= 2000
    first = json.loads((tmp_path / "dev.jsonl").read_text().splitlines()[0])
    assert {"text", "family", "split", "behaviour", "values", "memory", "slots"} <= set(first)
