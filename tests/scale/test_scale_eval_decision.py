"""``eval decision`` on workers: each instruction is one episode, and the report is the serial
evaluation's for one process, two processes and local Ray (a scripted backend with one reply,
so that the answers cannot depend on the order of the calls)."""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

from policyllm.cli import app
from policyllm.eval.dataset import read_dataset, write_dataset
from policyllm.eval.decision import evaluate_decisions, labelled_windows
from policyllm.scale.decision import (
    DECISION_TIMING_KEYS,
    DecisionSetup,
    decision_checks,
    parallel_decision_report,
)
from policyllm.spec import default_profile
from policyllm.stages.decision import DecisionStage

REPLY = {"adhering": True, "action": "continue"}


def _comparable(document: dict) -> dict:
    document = {k: v for k, v in document.items() if k not in DECISION_TIMING_KEYS}
    document["details"] = [{k: v for k, v in d.items() if k not in DECISION_TIMING_KEYS}
                           for d in document["details"]]
    return document


@pytest.fixture(scope="module")
def setup(tmp_path_factory) -> DecisionSetup:
    folder = tmp_path_factory.mktemp("decisions")
    write_dataset(folder / "data", n=6, seed=3)
    replies = folder / "reply.json"
    replies.write_text(json.dumps([json.dumps(REPLY)]), encoding="utf-8")
    base = default_profile()
    profile = base.model_copy(update={"backend": base.backend.model_copy(
        update={"kind": "scripted", "model": str(replies)})})
    return DecisionSetup(profile, folder / "data", limit=6, mode="llm", rag=False,
                         checks="project")


def test_checks_are_chosen_as_the_command_chooses_them():
    assert len(decision_checks()) == 8
    assert len(decision_checks("paraphrased", "project")) == 16
    with pytest.raises(ValueError, match="paper or paraphrased"):
        decision_checks("loud")
    with pytest.raises(ValueError, match="train, dev or test"):
        decision_checks(wordings="holdout")


@pytest.mark.slow
def test_decision_report_is_the_same_for_any_worker_count(setup, ray_cluster):
    stage = DecisionStage(setup.profile, mode="llm", rag=False, cache_dir=False)
    windows = labelled_windows(read_dataset(setup.dataset), setup.limit)
    serial = evaluate_decisions(stage, windows, decision_checks(checks="project"))
    serial.limit = setup.limit
    expected = _comparable(serial.to_json())
    assert expected["judgements"] == 48 and expected["model_calls"] == 48
    assert 0 < expected["overall"] < 1 and expected["misses"]  # "always adhering" misses
    for label, options in (("one process", {"workers": 1}), ("two processes", {"workers": 2}),
                           ("local ray", {"workers": 2, "ray": "local"})):
        report = parallel_decision_report(setup, **options)
        assert _comparable(report.to_json()) == expected, label
    reordered = {**expected, "details": expected["details"][::-1]}
    assert reordered != expected  # the comparison sees the order


@pytest.mark.slow
def test_eval_decision_cli_with_two_workers(setup, tmp_path):
    replies = setup.profile.backend.model
    common = ["eval", "decision", "--dataset", str(setup.dataset), "--limit", "6", "--mode",
              "llm", "--no-rag", "--checks", "project", "--backend", "scripted", "--model",
              replies]
    documents = []
    for extra in ([], ["--workers", "2"]):
        out = tmp_path / f"decision{len(extra)}.json"
        result = CliRunner().invoke(app, [*common, *extra, "--json", str(out)])
        assert result.exit_code == 0, result.output
        documents.append(_comparable(json.loads(out.read_text())))
    assert documents[0] == documents[1]
