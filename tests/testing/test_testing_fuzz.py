"""policyllm check --fuzz and the pytest fixture: example profiles pass, the unsafe one fails
with a counterexample printed as YAML."""

from __future__ import annotations

import os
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


# every example profile that must pass (the unsafe ones live in unsafe/, the broken ones in
# invalid/), and the built-in default (None)
PASSING = [None, *sorted(EXAMPLES.glob("*.yaml"))]
# issue 14 asks `policyllm check --fuzz 2000` of every example profile: that is a command (about
# 45-60 s a profile on one core), reported in the closing note; CI runs 400 cases a profile
# (the guard's own 10^5-proposal soak is in tests/guard), local runs a sample
FUZZ_CASES = 400 if os.environ.get("HYPOTHESIS_PROFILE") == "ci" else 60


def test_the_passing_examples_exclude_the_unsafe_ones() -> None:
    assert UNSAFE.is_file()
    names = {p.stem for p in PASSING if p is not None}
    assert names >= {"normal", "cautious", "reversing"}
    assert not any(name.startswith("unsafe") or name == UNSAFE.stem for name in names)


@pytest.mark.parametrize("path", PASSING, ids=lambda p: p.stem if p else "default")
def test_fuzz_passes_on_every_example_profile(path: Path | None) -> None:
    report = fuzz_profile(load_profile(path), FUZZ_CASES)
    assert report.passed, report.to_yaml()
    assert report.examples == FUZZ_CASES


def test_fuzz_catches_the_unsafe_example_and_prints_yaml() -> None:
    result = CliRunner().invoke(app, ["check", str(UNSAFE), "--fuzz", "300"])
    assert result.exit_code == 1, result.output
    assert "counterexample" in result.stderr
    document = yaml.safe_load(result.stdout)  # stdout is the YAML document alone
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
    blocks = [b.split("```")[0] for b in text.split("```python")[1:]]
    found = [b for b in blocks if "policyllm_fuzz" in b]
    assert len(found) == 1, "README.md must hold one python block with the user's test"
    block = found[0]
    # issue 14 asks for a test of about ten lines that a user can copy (imports included)
    assert len([line for line in block.splitlines() if line.strip()]) <= 12, block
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


def _state_at(track: str, d_m: float, speed_mps: float):
    from policyllm.sim import get_track
    from policyllm.sim.loop import make_vehicle, vehicle_params_for
    from policyllm.sim.vehicle import StartPose
    from policyllm.spec import default_profile

    mpc = default_profile().mpc
    pose = StartPose(s_m=0.0, d_m=d_m, speed_mps=speed_mps)
    return make_vehicle(get_track(track), vehicle_params_for(mpc, None), pose).state


def test_state_meets_set_needs_the_speed_window_and_the_margin_band() -> None:
    from policyllm.spec import default_profile
    from policyllm.testing import state_meets_set

    profile = default_profile()
    defaults = profile.parameters.defaults()  # v in [0, 4] m/s, margin 0.15 m, car 0.30 m wide
    assert state_meets_set(profile, _state_at("hairpin", 0.0, 2.0), defaults)
    assert not state_meets_set(profile, _state_at("hairpin", 0.0, -1.0), defaults)  # reversing
    near_wall = _state_at("hairpin", -0.58, 0.0)  # 0.17 m from the right wall (< 0.15 + 0.15)
    assert near_wall.d_right < 0.3
    assert not state_meets_set(profile, near_wall, defaults)
    assert state_meets_set(profile, near_wall, {**defaults, "track_safety_margin": 0.0})
