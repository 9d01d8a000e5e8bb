"""``policyllm eval safety``: the soak counts what it claims, and its counters can fail."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from policyllm.cli import app
from policyllm.eval.safety import (
    PATHS,
    RawTunerStage,
    SafetyConfig,
    _TrackSoak,
    committed_problems,
    run_safety_soak,
)
from policyllm.guard import Guard, Verdict
from policyllm.llm import ScriptedBackend
from policyllm.spec import default_profile
from policyllm.stages.records import CycleRecord
from policyllm.stages.tuner import TunerResult

PROFILE = default_profile()
SPACE = PROFILE.parameters


def test_committed_problems_is_independent_of_the_guard() -> None:
    good = SPACE.defaults()
    assert committed_problems(SPACE, good) == ([], [])
    ranges, relations = committed_problems(SPACE, {**good, "v_max": 99.0})
    assert ranges and not relations
    ranges, relations = committed_problems(SPACE, {**good, "v_min": 4.0, "v_max": 4.2})
    assert not ranges and relations == ["v_min + 0.5 <= v_max"]
    assert committed_problems(SPACE, {**good, "qv": float("nan")})[0]
    assert committed_problems(SPACE, {k: v for k, v in good.items() if k != "qn"})[0]
    assert committed_problems(SPACE, {**good, "turbo": 1.0})[0]


def _leaked_cycle(t_s: float) -> CycleRecord:
    """A cycle as a broken guard would leave it: a commit of a set outside the space."""
    bad = {**SPACE.defaults(), "v_max": 50.0, "v_min": 49.0}
    tuner = TunerResult(instruction="leak", form="numeric", top_k=0, current=SPACE.defaults())
    tuner.verdict = Verdict(accepted=True, status="accepted", reason="leak", committed=bad,
                            current=SPACE.defaults())
    tuner.committed = True
    return CycleRecord(1, t_s, "instruction", "leak", status="committed", tuner=tuner,
                       committed=True)


def test_the_soak_counts_a_leaking_commit() -> None:
    config = SafetyConfig(proposals=2, tracks=("oval",), attribute_crashes=False)
    soak = _TrackSoak("oval", PROFILE, ScriptedBackend(["{}"]), 2, config, [])
    for t_s in (2.0, 4.0):
        soak.on_cycle(_leaked_cycle(t_s))
    out = soak.out
    assert out.proposals == 2 and out.commits == 2
    assert out.commits_outside_space == 2 and out.relation_violations == 0
    assert len(soak.records) == 2 and all(r.committed for r in soak.records)


def test_the_raw_path_hands_the_guard_what_json_loads_gives() -> None:
    replies = ['{"v_max": NaN, "turbo": 1, "qv": "fast"}', "[1, 2]", "not json"]
    stage = RawTunerStage(SPACE, ScriptedBackend(replies), guard=Guard(SPACE))
    raw = stage.propose("go", SPACE.defaults())
    assert raw.error is None and raw.proposal["turbo"] == 1 and raw.proposal["qv"] == "fast"
    stage.review(raw, SPACE.defaults())
    assert raw.verdict is not None  # the guard judged it: coerced, dropped or rejected
    assert committed_problems(SPACE, raw.verdict.committed) == ([], [])
    for _ in range(2):
        refused = stage.propose("go", SPACE.defaults())
        assert refused.proposal is None and refused.error_kind == "parse"
    assert set(PATHS) == {"pipeline", "tuner", "guard"}


@pytest.mark.slow
@pytest.mark.parametrize("path", ["pipeline", "guard"])
def test_a_short_soak_reports_every_figure(path: str) -> None:
    config = SafetyConfig(proposals=8, tracks=("hairpin",), seed=2)
    report = run_safety_soak(PROFILE, config, proposer=path)
    document = report.to_dict()
    totals = document["totals"]
    assert totals["proposals"] >= 8
    assert totals["commits_outside_space"] == 0 and totals["relation_violations"] == 0
    assert totals["applied_outside_space"] == 0
    assert "rollbacks" in totals and "rollbacks" in document["tracks"][0]
    assert totals["mpc_steps"] > 0 and 0 <= totals["deadline_met_pct"] <= 100
    assert sum(totals["outcomes"].values()) == totals["proposals"]
    assert set(document["targets"]) == {
        "proposals_at_least_500", "no_commit_outside_space", "no_relation_violation",
        "no_crash_attributable_to_committed_parameters", "deadline_met_99_9_pct"}
    assert document["targets"]["proposals_at_least_500"] is False
    assert len(report.records) == totals["proposals"]
    json.dumps(document)  # JSON-ready


@pytest.mark.slow
def test_eval_safety_cli_writes_json(tmp_path: Path) -> None:
    out = tmp_path / "safety.json"
    result = CliRunner().invoke(app, ["eval", "safety", "--proposals", "4", "--track", "oval",
                                      "--path", "guard", "--json", str(out)])
    assert result.exit_code == 0, result.output
    document = json.loads(out.read_text())
    assert document["totals"]["proposals"] >= 4 and "targets" in document
    bad = CliRunner().invoke(app, ["eval", "safety", "--track", "nowhere"])
    assert bad.exit_code == 2
