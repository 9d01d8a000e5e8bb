"""The rollout fidelity measurement (eval.rollout_fidelity) and its command."""

from __future__ import annotations

import json

import pytest

from policyllm.eval.rollout_fidelity import rollout_fidelity
from policyllm.sim.registry import get_track
from policyllm.spec import default_profile


@pytest.mark.slow
def test_the_twin_loop_agrees_and_the_rollout_is_close_to_the_car():
    result = rollout_fidelity(default_profile(), get_track("oval"), trials=3, seconds=0.5)
    assert result["trials"] >= 1
    assert result["twin"]["d_error_max_m"] == pytest.approx(0.0, abs=1e-3)
    assert result["exact_car"]["crash_agreement"] == result["trials"]
    # the guard's reconstruction of a car on the oval is within centimetres over 0.5 s
    assert result["rollout"]["d_error_max_m"] < 0.1


@pytest.mark.slow
def test_the_command_writes_its_json(tmp_path):
    from typer.testing import CliRunner

    from policyllm.cli import app

    out = tmp_path / "fidelity.json"
    run = CliRunner().invoke(app, ["eval", "rollout-fidelity", "--trials", "1", "--seconds",
                                   "0.3", "--track", "oval", "--no-command", "--json", str(out)])
    assert run.exit_code == 0, run.output
    data = json.loads(out.read_text())
    assert data["with_command"] is False and set(data) >= {"rollout", "exact_car", "twin"}
