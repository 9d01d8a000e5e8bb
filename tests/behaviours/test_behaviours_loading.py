"""Behaviours in profiles: the built-in library by reference, inline mappings, lists, errors."""

from __future__ import annotations

import pytest

from policyllm.resources import builtin_profile_dir
from policyllm.spec import SpecError, default_profile, load_profile
from policyllm.spec.yamlio import read_yaml


def write(path, text: str):
    path.write_text(text, encoding="utf-8")
    return path


def test_the_default_profile_loads_the_builtin_library() -> None:
    profile = default_profile()
    data, _ = read_yaml(builtin_profile_dir() / "behaviours.yaml")
    assert set(profile.behaviours) == set(data["behaviours"])
    assert profile.behaviours["faster_than"].parameters["speed"].unit == "m/s"


def test_thresholds_are_written_once_and_used_by_alias() -> None:
    text = (builtin_profile_dir() / "behaviours.yaml").read_text()
    body = text.split("behaviours:", 1)[1]
    # inside the behaviours, the shared numbers appear only as aliases (*name)
    assert "*close_to_wall" in body and "0.4}" not in body
    profile = default_profile()
    thresholds = {c.threshold for name in ("left_wall", "right_wall")
                  for c in profile.behaviours[name].when.all}
    assert 0.4 in thresholds


def test_a_profile_can_reference_a_file_and_add_inline_behaviours(tmp_path) -> None:
    write(tmp_path / "mine.yaml", """
behaviours:
  crawl:
    description: Crawl forward very slowly.
    when: {feature: s_speed, over: mean, op: "<", threshold: 0.5}
""")
    profile_path = write(tmp_path / "profile.yaml", """
name: mixed
parameters: builtin:parameters
behaviours:
  - builtin:behaviours
  - mine.yaml
  - stop:
      description: A stricter stop.
      when: {feature: abs_s_speed, over: every, op: "<", threshold: 0.01}
""")
    profile = load_profile(profile_path)
    assert "crawl" in profile.behaviours and "racing_line" in profile.behaviours
    assert profile.behaviours["stop"].description == "A stricter stop."


def test_errors_in_a_behaviour_file_name_the_file_and_line(tmp_path) -> None:
    write(tmp_path / "bad.yaml", """behaviours:
  fast:
    description: go
    when: {feature: s_speeed, op: ">", threshold: 5}
""")
    profile_path = write(tmp_path / "p.yaml",
                         "name: t\nparameters: builtin:parameters\nbehaviours: bad.yaml\n")
    with pytest.raises(SpecError) as err:
        load_profile(profile_path)
    (problem,) = err.value.problems
    assert problem.file.endswith("bad.yaml")
    assert problem.location == "behaviours.fast.when.feature"
    assert problem.line == 4
    assert "unknown feature 's_speeed'" in problem.message


@pytest.mark.parametrize(
    ("content", "fragment"),
    [
        (None, "referenced file not found"),
        ("fast: {description: x}\n", "a behaviour file is a mapping with a 'behaviours:'"),
        ("behaviours: {}\nextra: 1\n", "unknown field"),
        ("behaviours: {}\nthresholds: {a: fast}\n", "thresholds must map names to numbers"),
    ],
)
def test_malformed_behaviour_files_are_rejected(tmp_path, content, fragment) -> None:
    if content is not None:
        write(tmp_path / "b.yaml", content)
    profile_path = write(tmp_path / "p.yaml",
                         "name: t\nparameters: builtin:parameters\nbehaviours: b.yaml\n")
    with pytest.raises(SpecError) as err:
        load_profile(profile_path)
    assert any(fragment in p.message for p in err.value.problems), err.value.problems
