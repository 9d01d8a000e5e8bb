"""policyllm check --fuzz and the pytest fixture: example profiles pass, the unsafe one fails
with a counterexample printed as YAML."""

from __future__ import annotations

import subprocess
import sys
from importlib.metadata import entry_points
from pathlib import Path

import pytest
import yaml
from typer.testing import CliRunner

from policyllm.cli import app
from policyllm.resources import resource_dir
from policyllm.spec import load_profile
from policyllm.testing import fuzz_profile
from policyllm.testing.plugin import policyllm_fuzz  # noqa: F401 - the fixture, for this module

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = resource_dir("examples") / "profiles"
UNSAFE = EXAMPLES / "unsafe" / "no_brakes.yaml"


@pytest.mark.parametrize("path", sorted(EXAMPLES.glob("*.yaml")), ids=lambda p: p.stem)
def test_fuzz_passes_on_every_example_profile(path: Path) -> None:
    report = fuzz_profile(load_profile(path), 60)
    assert report.passed, report.to_yaml()
    assert report.examples == 60


def test_fuzz_catches_the_unsafe_example_and_prints_yaml() -> None:
    result = CliRunner().invoke(app, ["check", str(UNSAFE), "--fuzz", "300"])
    assert result.exit_code == 1, result.output
    document = yaml.safe_load(result.output[result.output.index("profile: no-brakes"):])
    assert document["passed"] is False
    assert any("a_min" in v for v in document["violations"])
    case = document["counterexample"]
    assert case["current"]["a_min"] > -1.0
    assert {"track", "state", "context", "proposal", "verdict"} <= set(case)


def test_fuzz_cli_passes_and_writes_json(tmp_path: Path) -> None:
    out = tmp_path / "fuzz.json"
    result = CliRunner().invoke(app, ["check", str(EXAMPLES / "cautious.yaml"), "--fuzz", "60",
                                      "--track", "hairpin", "--json", str(out)])
    assert result.exit_code == 0, result.output
    assert "fuzz passed" in result.output
    data = yaml.safe_load(out.read_text())
    assert data["passed"] is True and data["tracks"] == ["hairpin"]


def test_fixture_fails_with_the_counterexample(policyllm_fuzz) -> None:  # noqa: F811
    assert policyllm_fuzz(EXAMPLES / "normal.yaml", n=20).passed
    with pytest.raises(pytest.fail.Exception, match="counterexample"):
        policyllm_fuzz(UNSAFE, n=200)


def test_readme_user_test_runs_under_pytest(tmp_path: Path) -> None:
    text = (ROOT / "README.md").read_text()
    block = text.split("```python")[2].split("```")[0]
    test_file = tmp_path / "test_my_profile.py"
    test_file.write_text(block.replace("my_profile.yaml", str(EXAMPLES / "cautious.yaml")))
    registered = any(ep.name == "policyllm" for ep in entry_points(group="pytest11"))
    plugin = [] if registered else ["-p", "policyllm.testing.plugin"]
    result = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", *plugin, str(test_file)],
        capture_output=True, text=True, timeout=600, check=False, cwd=tmp_path,
    )
    assert result.returncode == 0, result.stdout + result.stderr
    assert "2 passed" in result.stdout
