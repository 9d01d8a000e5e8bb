"""``policyllm tune`` and ``policyllm bench guard`` through typer's CliRunner."""

from __future__ import annotations

import json

from typer.testing import CliRunner

from policyllm.cli import app

runner = CliRunner()


def test_tune_with_an_inline_proposal_writes_the_contract_keys(tmp_path):
    out = tmp_path / "tune.json"
    result = runner.invoke(app, ["tune", "--proposal", '{"qv": "3.5", "v_max": 12, "zzz": 1}',
                                 "--json", str(out)])
    assert result.exit_code == 0, result.output
    assert "modified" in result.output and "zzz" in result.output
    data = json.loads(out.read_text())
    assert {"proposal", "verdict", "committed"} <= set(data)
    assert data["committed"]["qv"] == 3.5 and data["committed"]["v_max"] == 8.5
    assert data["verdict"]["dropped"] == {"zzz": "unknown parameter"}
    assert data["proposal"]["zzz"] == 1


def test_tune_reads_proposal_and_current_files(tmp_path):
    proposal = tmp_path / "p.json"
    proposal.write_text(json.dumps({"qn": 20.0}))
    current = tmp_path / "current.yaml"
    current.write_text("qv: 7.0\nqn: 12.0\n")
    out = tmp_path / "o.json"
    result = runner.invoke(app, ["tune", "--proposal", str(proposal), "--current", str(current),
                                 "--json", str(out)])
    assert result.exit_code == 0, result.output
    data = json.loads(out.read_text())
    assert data["committed"]["qv"] == 7.0 and data["committed"]["qn"] == 20.0
    assert any("lacks" in note for note in data["verdict"]["notes"])


def test_tune_with_a_state_checks_feasibility(tmp_path):
    state = tmp_path / "state.json"
    state.write_text(json.dumps({"speed_mps": 1.0, "lateral_offset_m": 0.8,
                                 "half_width_left_m": 1.0, "half_width_right_m": 1.0,
                                 "max_lateral_speed_mps": 0.1}))
    out = tmp_path / "o.json"
    result = runner.invoke(app, ["tune", "--proposal", '{"track_safety_margin": 0.6}',
                                 "--state", str(state), "--json", str(out)])
    assert result.exit_code == 0, result.output
    data = json.loads(out.read_text())
    assert data["verdict"]["status"] == "repaired"
    assert data["verdict"]["feasibility"]["feasible"] is True
    assert data["committed"]["track_safety_margin"] <= 0.4


def test_a_rejected_proposal_exits_1(tmp_path):
    result = runner.invoke(app, ["tune", "--proposal", "[1, 2]"])
    assert result.exit_code == 1
    assert "rejected" in result.output


def test_instruction_without_proposal_goes_to_the_tuner_stage(monkeypatch):
    import policyllm.cli.tune as cli_tune

    calls = []
    monkeypatch.setattr(cli_tune, "tune_instruction", lambda *args: calls.append(args))
    result = runner.invoke(app, ["tune", "--instruction", "drive faster"])
    assert result.exit_code == 0, result.output
    assert calls and calls[0][0] == "drive faster"


def test_bad_inputs_exit_2(tmp_path):
    assert runner.invoke(app, ["tune"]).exit_code == 2
    assert runner.invoke(app, ["tune", "--proposal", "{not json"]).exit_code == 2
    assert runner.invoke(app, ["tune", "--proposal", str(tmp_path / "missing.json")]).exit_code == 2
    bad_state = tmp_path / "s.json"
    bad_state.write_text('{"speed_mps": 1}')
    result = runner.invoke(app, ["tune", "--proposal", '{"qv": 1}', "--state", str(bad_state)])
    assert result.exit_code == 2 and "lacks" in result.output


def test_tune_accepts_the_global_options():
    result = runner.invoke(app, ["tune", "--proposal", '{"qv": 1}', "--track", "oval",
                                 "--backend", "scripted", "--model", "builtin"])
    assert result.exit_code == 0, result.output


def test_bench_guard_writes_latency_figures(tmp_path):
    out = tmp_path / "bench.json"
    result = runner.invoke(app, ["bench", "guard", "--n", "60", "--no-compare", "--no-context",
                                 "--json", str(out)])
    assert result.exit_code == 0, result.output
    data = json.loads(out.read_text())
    for key in ("p50_ms", "p99_ms", "mean_ms", "max_ms", "compile_ms", "solver", "n",
                "time_split", "qp_path"):
        assert key in data, key
    assert data["n"] == 60 and data["invalid_commits"] == 0
    assert 0 < data["p50_ms"] <= data["p99_ms"] <= data["max_ms"]
    shares = data["time_split"]
    assert abs(shares["solve_call_share"] + shares["own_code_share"] - 1.0) < 1e-9
    assert data["qp_backend"] == "direct"
