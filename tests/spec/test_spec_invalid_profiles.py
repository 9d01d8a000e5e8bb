"""Every file in examples/profiles/invalid/ is rejected with the right message."""

from __future__ import annotations

from pathlib import Path

import pytest

from policyllm.resources import resolve_builtin, resource_dir
from policyllm.spec import SpecError, load_parameter_space, load_profile

INVALID = resource_dir("examples") / "profiles" / "invalid"

EXPECTED: dict[str, tuple[str, str]] = {
    # file: (location fragment, message fragment)
    "unknown_field.yaml": ("mpc.horizn", "unknown field"),
    "default_outside_range.yaml": ("parameters.parameters.qv.default", "outside the range [0, 2]"),
    "min_not_below_max.yaml": ("parameters.parameters.a_max.min", "must be below max"),
    "relation_violated_by_defaults.yaml": ("parameters.relations.0", "the defaults violate"),
    "relations_unsatisfiable.yaml": ("parameters.relations", "no parameter set satisfies"),
    "missing_file.yaml": ("parameters", "referenced file not found"),
    "wrong_type.yaml": ("parameters.parameters.qn.min", "valid number"),
    "relation_unknown_parameter.yaml": ("parameters.relations.0", "unknown parameter(s): v_min"),
    "not_yaml.yaml": ("", "not valid YAML"),
    "parameter_feeds_no_slot.yaml": ("parameters.parameters.top_speed", "feeds no MPC slot"),
}


def test_every_invalid_file_has_an_expectation() -> None:
    assert sorted(p.name for p in INVALID.glob("*.yaml")) == sorted(EXPECTED)


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_invalid_profile_is_rejected_with_its_reason(name: str) -> None:
    location, message = EXPECTED[name]
    with pytest.raises(SpecError) as info:
        load_profile(INVALID / name)
    problems = info.value.problems
    assert any(p.location == location and message in p.message for p in problems), problems


def test_wrong_type_lists_every_problem() -> None:
    with pytest.raises(SpecError) as info:
        load_profile(INVALID / "wrong_type.yaml")
    locations = {p.location for p in info.value.problems}
    assert {"parameters.parameters.qn.min", "mpc.horizon"} <= locations


def test_problems_carry_line_numbers() -> None:
    with pytest.raises(SpecError) as info:
        load_profile(INVALID / "default_outside_range.yaml")
    (problem,) = [p for p in info.value.problems if p.location.endswith("qv.default")]
    assert problem.line == 5
    assert "line 5" in str(problem)


def test_relative_parameter_file_resolves_against_the_profile(tmp_path: Path) -> None:
    (tmp_path / "sub").mkdir()
    builtin = resolve_builtin("builtin:parameters")
    (tmp_path / "sub" / "space.yaml").write_text(builtin.read_text())
    (tmp_path / "p.yaml").write_text("name: rel\nparameters: sub/space.yaml\n")
    profile = load_profile(tmp_path / "p.yaml")
    assert profile.parameters == load_parameter_space("builtin:parameters")


def test_a_slot_no_parameter_feeds_is_reported_too() -> None:
    with pytest.raises(SpecError) as info:
        load_profile(INVALID / "parameter_feeds_no_slot.yaml")
    messages = [p.message for p in info.value.problems]
    assert any("slot 'speed_upper'" in m and "fed by no parameter" in m for m in messages)
