"""``policyllm drive``: the README's first command, end to end with the built-in model."""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

from policyllm.cli import app
from policyllm.stages.audit import read_audit_log

runner = CliRunner()


def test_a_malformed_instruction_is_a_clear_error():
    result = runner.invoke(app, ["drive", "--instruction", "t=abc:go"])
    assert result.exit_code == 2
    assert "--instruction" in result.output and "not a time" in result.output


def test_an_unknown_fault_is_a_clear_error():
    result = runner.invoke(app, ["drive", "--fault", "gremlins"])
    assert result.exit_code == 2 and "unknown kind" in result.output


@pytest.mark.slow
def test_drive_writes_summary_log_plot_and_json(tmp_path):
    log_path, plot, out = tmp_path / "drive.jsonl", tmp_path / "drive.png", tmp_path / "d.json"
    result = runner.invoke(app, [
        "drive", "--seconds", "4.5", "--instruction", "t=0:Reverse the car at -1 m/s",
        "--log", str(log_path), "--plot", str(plot), "--json", str(out),
    ])
    assert result.exit_code == 0, result.output
    assert "drive summary" in result.output and "commits" in result.output
    records = read_audit_log(log_path)
    assert records[0]["record"] == "header" and records[-1]["record"] == "summary"
    cycles = [r for r in records if r["record"] == "cycle"]
    assert cycles, "at least one decision cycle in 4.5 s"
    assert all("window" in c and "latency" in c for c in cycles)
    with open(plot, "rb") as handle:
        assert handle.read(8) == b"\x89PNG\r\n\x1a\n"
    summary = json.loads(out.read_text())
    for key in ("laps", "crashes", "metrics", "decisions", "commits"):
        assert key in summary
    assert summary["decisions"] == len([c for c in cycles if c["decision"] is not None])
    assert summary["crashes"] == 0
    assert "model calls" in result.output and "completion tokens" in result.output
    assert summary["model_calls"] >= 0 and set(summary["model_tokens"]) == {"prompt",
                                                                           "completion"}
    assert isinstance(summary["intent"], list)


@pytest.mark.slow
def test_tune_instruction_shows_why_the_guard_changed_the_proposal(tmp_path):
    """``policyllm tune --instruction``: the tuner proposes, the guard trims a margin that
    does not fit the car's lane, and the CLI and the JSON say why."""
    outputs = tmp_path / "outputs.json"
    outputs.write_text(json.dumps(['{"advice":"drive on the centerline"}']))
    state = tmp_path / "state.json"
    state.write_text(json.dumps({"speed_mps": 2.0, "lateral_offset_m": 0.0,
                                 "half_width_left_m": 0.5, "half_width_right_m": 0.5}))
    out = tmp_path / "tune.json"
    result = runner.invoke(app, [
        "tune", "--instruction", "Drive on the centerline of the track", "--state", str(state),
        "--backend", "scripted", "--model", str(outputs), "--json", str(out),
    ])
    assert result.exit_code == 0, result.output
    assert "centerline" in result.output and "guard" in result.output
    document = json.loads(out.read_text())
    assert document["proposal"]["track_safety_margin"] == 1.0  # the memory asks for the max
    assert document["committed"]["track_safety_margin"] <= 0.5
    assert document["verdict"]["status"] in ("modified", "repaired")
    assert document["tuner"]["guard_explanation"]
    assert any("track_safety_margin" in line for line in document["tuner"]["guard_explanation"])
