"""Every shipped example profile is valid, and the CLI check agrees with the loader."""

from __future__ import annotations

import pytest
from typer.testing import CliRunner

from policyllm.cli import app
from policyllm.resources import resource_dir
from policyllm.spec import load_profile

PROFILES = sorted((resource_dir("examples") / "profiles").glob("*.yaml"))
INVALID = sorted((resource_dir("examples") / "profiles" / "invalid").glob("*.yaml"))


def test_there_are_example_profiles() -> None:
    assert {p.stem for p in PROFILES} >= {"normal", "cautious", "reversing"}


@pytest.mark.parametrize("path", PROFILES, ids=lambda p: p.stem)
def test_example_profile_is_valid(path) -> None:
    profile = load_profile(path)
    assert profile.parameters.contains(profile.parameters.defaults())


def test_check_accepts_the_default_profile() -> None:
    result = CliRunner().invoke(app, ["check"])
    assert result.exit_code == 0, result.output
    assert "valid profile 'default'" in result.output


@pytest.mark.parametrize("path", INVALID, ids=lambda p: p.stem)
def test_check_rejects_invalid_profiles_with_exit_2(path) -> None:
    result = CliRunner().invoke(app, ["check", str(path)])
    assert result.exit_code == 2
    assert "problem(s)" in result.output
