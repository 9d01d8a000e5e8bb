"""``policyllm replay``: a recorded drive replayed through a model, compared cycle by cycle."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from rel_pipeline import change_and_propose, is_decision, llm_profile, requests
from typer.testing import CliRunner

from policyllm.cli import app
from policyllm.llm import ScriptedBackend
from policyllm.replay import ReplayError, replay_log
from policyllm.sim.registry import get_track
from policyllm.stages.audit import AuditLog
from policyllm.stages.pipeline import Pipeline

TRACK = get_track("oval")
PROFILE = llm_profile()
DECIDE = json.dumps({"adhering": False, "action": "change", "instruction": "slow down"})
PROPOSE = json.dumps({"v_max": 2.5})


def _record(tmp_path: Path, backend, seconds: float = 9.0) -> Path:
    path = tmp_path / "drive.jsonl"
    audit = AuditLog(path)
    pipe = Pipeline(PROFILE, TRACK, backend, latency="instant", decision_cache_dir=False,
                    audit=audit)
    pipe.run(seconds, requests(seconds), header={"command": "test"})
    audit.close()
    return path


@pytest.fixture(scope="module")
def recorded(tmp_path_factory) -> Path:
    return _record(tmp_path_factory.mktemp("replay"), change_and_propose())


@pytest.mark.slow
def test_replay_with_the_same_model_reproduces_the_recording(recorded: Path) -> None:
    report = replay_log(recorded, change_and_propose(), profile=PROFILE)
    summary = report.summary()
    assert summary["cycles_replayed"] == 4
    assert summary["decisions"] == {"compared": 4, "same": 4, "different": 0,
                                    "agreement_pct": 100.0}
    assert summary["proposals"]["compared"] == 4 and summary["proposals"]["same"] == 4
    assert summary["prompts_rebuilt_identically"]["same"] == 4
    assert summary["reproduced"] and not report.differences()


@pytest.mark.slow
def test_replay_with_another_model_reports_where_it_differs(recorded: Path) -> None:
    calls = {"decisions": 0}

    def other(prompt, constraint) -> str:
        if is_decision(constraint):
            calls["decisions"] += 1
            if calls["decisions"] % 2 == 0:  # every second window: "the car adheres"
                return json.dumps({"adhering": True, "action": "continue", "instruction": ""})
            return DECIDE
        return json.dumps({"v_max": 3.0, "qn": "high"})

    report = replay_log(recorded, ScriptedBackend([other], cycle=True), profile=PROFILE)
    summary = report.summary()
    assert summary["decisions"]["different"] == 2 and summary["decisions"]["same"] == 2
    assert summary["proposals"]["different"] == 4
    assert not summary["reproduced"]
    cycle = report.differences()[0]
    assert cycle.recorded_proposal == {"v_max": 2.5}
    assert cycle.replayed_proposal == {"v_max": 3.0, "qn": 100.0}
    assert cycle.replayed_verdict in {"accepted", "modified"}


@pytest.mark.slow
def test_replay_cli_with_a_scripted_outputs_file(recorded: Path, tmp_path: Path) -> None:
    outputs = tmp_path / "outputs.json"
    outputs.write_text(json.dumps([DECIDE, PROPOSE] * 4), encoding="utf-8")
    out = tmp_path / "replay.json"
    result = CliRunner().invoke(app, ["replay", str(recorded), "--backend", "scripted",
                                      "--model", str(outputs), "--json", str(out)])
    assert result.exit_code == 0, result.output
    assert "reproduced" in result.output
    document = json.loads(out.read_text())
    assert document["summary"]["reproduced"] is True
    assert document["summary"]["decisions"]["compared"] == 4


def test_replay_refuses_a_file_that_is_not_an_audit_log(tmp_path: Path) -> None:
    bad = tmp_path / "bad.jsonl"
    bad.write_text('{"record": "cycle"}\n', encoding="utf-8")
    with pytest.raises(ReplayError, match="header"):
        replay_log(bad, change_and_propose(), profile=PROFILE)
    result = CliRunner().invoke(app, ["replay", str(bad)])
    assert result.exit_code == 2


@pytest.mark.slow
def test_replay_with_the_built_in_model_reproduces_its_decisions(tmp_path: Path) -> None:
    """The built-in GGUF model, temperature 0, seed 0: model decisions every 2 s and numeric
    proposals (every cycle calls the model twice); a fresh backend replays the same answers."""
    from policyllm.llm import make_backend

    base = llm_profile()
    profile = base.model_copy(update={
        "decision": base.decision.model_copy(update={"timeout_s": 300.0}),
        "tuner": base.tuner.model_copy(update={"form": "numeric", "timeout_s": 300.0}),
    })
    path = tmp_path / "builtin.jsonl"
    audit = AuditLog(path)
    pipe = Pipeline(profile, TRACK, make_backend(profile.backend), latency="instant",
                    decision_cache_dir=False, audit=audit)
    result = pipe.run(5.0, ["t=0:Reverse the car at -1 m/s", "t=4:Stay in the middle"])
    audit.close()
    assert all(c.decision is not None for c in result.cycles), [c.error for c in result.cycles]
    assert sum(c.decision.model_calls for c in result.cycles) >= 2  # the model judged
    report = replay_log(path, make_backend(profile.backend), profile=profile)
    summary = report.summary()
    assert summary["decisions"]["compared"] == len(result.cycles) >= 2
    assert summary["decisions"]["agreement_pct"] == 100.0, report.to_dict()["cycles"]
    tuned = [c for c in result.cycles if c.tuner is not None]
    assert summary["proposals"]["compared"] == len(tuned)
    assert summary["proposals"]["different"] == 0
    assert summary["reproduced"]


class _Router:
    """Decisions from one backend, everything else from another (same protocol)."""

    def __init__(self, decide, propose) -> None:
        self.decide, self.propose = decide, propose
        self.kind, self.model_name = propose.kind, propose.model_name
        self.supports_grammar = getattr(propose, "supports_grammar", False)

    def generate(self, prompt, *, constraint=None, **kwargs):
        target = self.decide if is_decision(constraint) else self.propose
        return target.generate(prompt, constraint=constraint, **kwargs)


@pytest.mark.slow
def test_replay_with_the_built_in_model_reproduces_its_proposals(tmp_path: Path) -> None:
    """Scripted "change" decisions so every cycle asks the built-in model for a numeric
    proposal; replaying the recorded requests through a fresh built-in model gives the same."""
    from policyllm.llm import make_backend

    base = llm_profile()
    profile = base.model_copy(update={
        "tuner": base.tuner.model_copy(update={"form": "numeric", "timeout_s": 300.0}),
    })
    path = tmp_path / "builtin_tuner.jsonl"
    audit = AuditLog(path)
    backend = _Router(change_and_propose(), make_backend(profile.backend))
    pipe = Pipeline(profile, TRACK, backend, latency="instant", decision_cache_dir=False,
                    audit=audit)
    result = pipe.run(5.0, ["t=0:Reverse the car at -1 m/s", "t=4:Drive at 1.5 m/s"])
    audit.close()
    tuned = [c for c in result.cycles if c.tuner is not None]
    assert len(tuned) == 2 and all(c.tuner.raw_output for c in tuned)
    report = replay_log(path, _Router(change_and_propose(), make_backend(profile.backend)),
                        profile=profile)
    summary = report.summary()
    assert summary["proposals"] == {"compared": 2, "same": 2, "different": 0,
                                    "agreement_pct": 100.0}, report.to_dict()["cycles"]
    assert summary["prompts_rebuilt_identically"]["same"] == 2
    assert all(c.replayed_raw == c.recorded_raw for c in report.cycles)
