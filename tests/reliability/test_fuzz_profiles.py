"""Fuzzing the profile loader: every malformed profile raises SpecError naming the file.

Inputs: random YAML structures, non-mapping tops, random text and bytes, and near-valid
mutations of the built-in default profile (wrong types, huge numbers, NaN, unicode, deleted
or unknown keys). A profile that loads must be a valid one.
"""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Any

import pytest
import yaml
from hypothesis import given
from hypothesis import strategies as st
from rel_strategies import (
    FUZZ,
    SCALARS,
    WEIRD_TEXT,
    default_profile_data,
    dump_yaml,
    mutated,
    random_values,
)

from policyllm.spec import Profile, SpecError, load_parameter_space, load_profile
from policyllm.spec.parameters import semantic_problems

BASE = default_profile_data()


def _check_load(text: str | bytes, name: str = "profile.yaml") -> Profile | None:
    """Load ``text`` as a profile file: a valid Profile, or a SpecError that names the file."""
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / name
        if isinstance(text, bytes):
            path.write_bytes(text)
        else:
            path.write_text(text, encoding="utf-8")
        try:
            profile = load_profile(path)
        except SpecError as exc:
            assert exc.problems, "a SpecError must list at least one problem"
            assert str(path) in str(exc), f"the error does not name the file: {exc}"
            for problem in exc.problems:
                assert isinstance(problem.message, str) and problem.message.strip()
            return None
    assert isinstance(profile, Profile)
    assert semantic_problems(profile.parameters) == []
    return profile


def test_the_default_profile_data_loads_when_inlined() -> None:
    assert _check_load(dump_yaml(BASE)) is not None


@FUZZ
@given(random_values())
def test_random_structures_give_spec_errors(data: Any) -> None:
    _check_load(dump_yaml(data))


@FUZZ
@given(SCALARS)
def test_non_mapping_tops_give_spec_errors(value: Any) -> None:
    assert _check_load(dump_yaml(value)) is None


@FUZZ
@given(st.one_of(st.text(max_size=200), st.binary(max_size=200)))
def test_random_text_and_bytes_give_spec_errors(text: str | bytes) -> None:
    _check_load(text)


@FUZZ
@given(mutated(BASE))
def test_mutations_of_the_default_profile_give_spec_errors(data: Any) -> None:
    _check_load(dump_yaml(data))


@FUZZ
@given(st.sampled_from(sorted(BASE["parameters"]["parameters"])),
       st.sampled_from(["min", "max", "default", "max_step", "levels", "unit"]),
       st.one_of(SCALARS, random_values(4)))
def test_one_bad_parameter_field(name: str, key: str, value: Any) -> None:
    data = yaml.safe_load(dump_yaml(BASE))
    data["parameters"]["parameters"][name][key] = value
    _check_load(dump_yaml(data))


@FUZZ
@given(st.lists(st.one_of(WEIRD_TEXT, SCALARS), min_size=1, max_size=3))
def test_bad_relations(relations: list[Any]) -> None:
    data = yaml.safe_load(dump_yaml(BASE))
    data["parameters"]["relations"] = relations
    _check_load(dump_yaml(data))


@FUZZ
@given(st.sampled_from(["parameters", "behaviours", "memories", "backend", "decision"]),
       WEIRD_TEXT)
def test_bad_file_references(section: str, ref: str) -> None:
    data = yaml.safe_load(dump_yaml(BASE))
    if section == "memories":
        data["memories"] = {"hints": [ref], "mpc": [ref]}
    elif section == "backend":
        data["backend"] = {"kind": "llamacpp", "model": ref + ".gguf"}
    elif section == "decision":
        data["decision"] = {"cache_dir": ref}
    else:
        data[section] = ref
    _check_load(dump_yaml(data))


@FUZZ
@given(st.one_of(random_values(), mutated(BASE["parameters"])))
def test_parameter_space_files(data: Any) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "space.yaml"
        path.write_text(dump_yaml(data), encoding="utf-8")
        try:
            space = load_parameter_space(path)
        except SpecError as exc:
            assert exc.problems and str(path) in str(exc)
            return
    assert semantic_problems(space) == []


def _laughs(levels: int) -> str:
    text = "a0: &a0 [x, x, x, x, x, x, x, x, x]\n"
    for i in range(1, levels):
        text += f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * 9) + "]\n"
    return text


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("name: &a [*a]\nparameters: builtin:parameters\n", "alias refers to a value that contains"),
        ("a: &a\n  b: *a\n", "alias refers to a value that contains"),
        (_laughs(9), "expands to more than"),
        ("a: " + "[" * 5000 + "]" * 5000 + "\n", "nested too deeply"),
        ("a: [1, 2\n", "not valid YAML"),
        ("--- 1\n--- 2\n", "not valid YAML"),
        ("? [1, 2]\n: x\n", "not valid YAML"),
        ("a: !!python/object:os.system {}\n", "not valid YAML"),
    ],
)
def test_hostile_yaml_graphs_give_spec_errors(text: str, message: str) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "p.yaml"
        path.write_text(text, encoding="utf-8")
        with pytest.raises(SpecError) as info:
            load_profile(path)
    assert any(message in p.message for p in info.value.problems), info.value.problems


@pytest.mark.parametrize("ref", ["\x00", "~nobody_here_at_all/x.yaml", "a" * 5000, "x/" * 3000])
def test_unusable_file_names_are_reported_as_not_found(ref: str) -> None:
    data = yaml.safe_load(dump_yaml(BASE))
    data["parameters"] = ref
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "p.yaml"
        path.write_text(dump_yaml(data), encoding="utf-8")
        with pytest.raises(SpecError) as info:
            load_profile(path)
    assert any(p.location == "parameters" and "not found" in p.message
               for p in info.value.problems), info.value.problems


@pytest.mark.parametrize("ref", ["\x00.yaml", "b" * 5000 + ".yaml", "~nobody_here_at_all/p.yaml"])
def test_unusable_profile_paths_give_spec_errors(ref: str) -> None:
    with pytest.raises(SpecError):
        load_profile(ref)
