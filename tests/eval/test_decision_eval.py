"""The decision benchmark: labels, accuracy bookkeeping, JSON keys, the CLI, the real model."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from policyllm.cli import app
from policyllm.eval.checks import PAPER_CHECKS, paraphrased_checks
from policyllm.eval.dataset import read_dataset, write_dataset
from policyllm.eval.decision import evaluate_decisions, labelled_windows, markdown_tables
from policyllm.llm import ScriptedBackend
from policyllm.spec import default_profile
from policyllm.stages.choice import answer_words as _words
from policyllm.stages.decision import DecisionStage

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "stages"))
from decision_fakes import WordEmbedder, window, without_intents  # noqa: E402

# the right behaviour for each paper instruction, as a perfect compiler would answer (with
# --no-rag every instruction goes to the model, in the order of PAPER_CHECKS)
RIGHT = ["stop", "reverse", "forward", "oscillate", "left wall", "centerline", "faster than",
         "racing line"]
ORACLE = [
    {"words": _words(c.instruction), "behaviour": b, **({"speed": 3} if b == "faster than" else {})}
    for c, b in zip(PAPER_CHECKS, RIGHT, strict=True)
]


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("bench")
    write_dataset(out, n=20, seed=3)
    return out


def oracle_stage(rag: bool = False) -> tuple[DecisionStage, ScriptedBackend]:
    """The model path (library without slot intents) with a perfect scripted model."""
    backend = ScriptedBackend([json.dumps(o) for o in ORACLE])
    stage = DecisionStage(without_intents(default_profile()), backend, rag=rag,
                          embedder=WordEmbedder(), cache_dir=False)
    return stage, backend


def test_a_perfect_compiler_scores_100_percent_with_one_call_per_instruction(dataset) -> None:
    stage, backend = oracle_stage()
    windows = labelled_windows(read_dataset(dataset))
    report = evaluate_decisions(stage, windows, PAPER_CHECKS)
    data = report.to_json()
    assert data["overall"] == 1.0 and set(data["cases"].values()) == {1.0}
    assert data["model_calls"] == 8 and len(backend.calls) == 8
    assert set(data["model_calls_per_instruction"].values()) == {1}
    assert data["n"] == 20 and data["judgements"] == 160
    assert {"overall", "cases", "n", "mode", "model", "latency_ms"} <= set(data)
    assert data["mode"] == "compiled" and data["model"] == "scripted"
    assert data["latency"]["window_eval_ms"]["count"] == 160
    assert data["misses"] == []


def test_a_wrong_compilation_shows_up_as_misses(dataset) -> None:
    wrong = list(ORACLE)
    wrong[0] = {**ORACLE[0], "behaviour": "forward"}  # "Don't move" compiled to forward
    backend = ScriptedBackend([json.dumps(o) for o in wrong])
    stage = DecisionStage(without_intents(default_profile()), backend, rag=False,
                          cache_dir=False)
    report = evaluate_decisions(stage, labelled_windows(read_dataset(dataset)), PAPER_CHECKS)
    stop = report.cases[0]
    assert stop.instruction == "Don't move"
    labels = [PAPER_CHECKS[0](lw.window) for lw in labelled_windows(read_dataset(dataset))]
    forward = [PAPER_CHECKS[2](lw.window) for lw in labelled_windows(read_dataset(dataset))]
    expected = sum(a == b for a, b in zip(labels, forward, strict=True)) / len(labels)
    assert stop.accuracy == pytest.approx(expected) and stop.accuracy < 1.0
    assert report.misses and report.misses[0]["instruction"] == "Don't move"
    assert report.overall < 1.0


def test_the_slots_compile_the_eight_instructions_without_the_model(dataset) -> None:
    backend = ScriptedBackend(["never used"])
    stage = DecisionStage(default_profile(), backend, rag=False, cache_dir=False)
    report = evaluate_decisions(stage, labelled_windows(read_dataset(dataset)), PAPER_CHECKS)
    assert report.overall == 1.0 and report.model_calls == 0 and backend.calls == []
    assert [c.compiled_to for c in report.cases] == [
        "stop", "reverse", "forward", "oscillate", "left_wall", "centerline",
        "faster_than(speed=3)", "racing_line"]


def test_limit_keeps_every_situation(dataset) -> None:
    files = read_dataset(dataset)
    picked = labelled_windows(files, limit=len(files))
    assert len(picked) == len(files)
    assert {p.file for p in picked} == {f.path.name for f in files}


def test_the_markdown_tables(dataset) -> None:
    stage, _ = oracle_stage()
    report = evaluate_decisions(stage, labelled_windows(read_dataset(dataset), limit=4),
                                PAPER_CHECKS)
    text = markdown_tables(report)
    lines = text.splitlines()
    assert lines[0].startswith("| Model | Mode | RAG | Stop | Reverse |")
    assert lines[2].endswith("| **100.0** |")
    assert "| Drive faster than 3 m/s | 4 |" in text and "faster_than(speed=3)" in text


def test_paraphrased_instructions_keep_the_labels() -> None:
    checks = paraphrased_checks()
    assert len(checks) == 16
    library_examples = {e for b in default_profile().behaviours.values() for e in b.examples}
    assert not {c.instruction for c in checks} & library_examples
    w = window(s_speed=0.0)
    assert [c(w) for c in checks if c.key == "stop"] == [True, True]


# --- the CLI ----------------------------------------------------------------------------------
def test_cli_dataset_eval_and_decide(tmp_path, dataset) -> None:
    runner = CliRunner()
    replies = tmp_path / "replies.json"
    replies.write_text(json.dumps(ORACLE))
    out = tmp_path / "report.json"
    result = runner.invoke(app, [
        "eval", "decision", "--dataset", str(dataset), "--format", "llmxrobot",
        "--mode", "compiled", "--no-rag", "--limit", "9", "--checks", "paper", "--backend", "scripted",
        "--model", str(replies), "--json", str(out),
    ])
    assert result.exit_code == 0, result.output
    assert "| Model | Mode | RAG |" in result.output
    data = json.loads(out.read_text())
    assert data["overall"] == 1.0 and data["n"] == 9 and data["limit"] == 9

    state = tmp_path / "state.json"
    state.write_text(json.dumps([window(s_speed=2.5).to_dict()]))
    one = tmp_path / "one.json"
    one.write_text(json.dumps([ORACLE[6]]))
    decided = tmp_path / "decision.json"
    result = runner.invoke(app, [
        "decide", "--state", str(state), "--instruction", "Drive faster than 3 m/s",
        "--no-rag", "--backend", "scripted", "--model", str(one), "--json", str(decided),
    ])
    assert result.exit_code == 0, result.output
    assert "not adhering" in result.output
    decision = json.loads(decided.read_text())
    assert decision["decision"]["action"] == "change"
    assert decision["failed"][0]["condition"] == "mean(s_speed) > 3"


def test_cli_errors_are_clear(tmp_path) -> None:
    runner = CliRunner()
    (tmp_path / "bad.json").write_text("{nope")
    result = runner.invoke(app, ["eval", "decision", "--dataset", str(tmp_path)])
    assert result.exit_code == 2 and "bad.json" in result.output
    result = runner.invoke(app, ["eval", "decision", "--dataset", str(tmp_path),
                                 "--format", "csv"])
    assert result.exit_code == 2 and "--format must be llmxrobot" in result.output
    result = runner.invoke(app, ["decide", "--state", str(tmp_path / "bad.json"),
                                 "--instruction", "stop"])
    assert result.exit_code == 2 and "bad.json" in result.output


def test_cli_dataset_decision(tmp_path) -> None:
    result = CliRunner().invoke(app, ["dataset", "decision", "--out", str(tmp_path / "d"),
                                      "--n", "9", "--seed", "1", "--track", "oval"])
    assert result.exit_code == 0, result.output
    assert len(list((tmp_path / "d").glob("*.json"))) == 10  # nine situations + manifest


# --- the built-in model -----------------------------------------------------------------------
@pytest.mark.slow
@pytest.mark.parametrize("mode", ["compiled", "llm"])
def test_the_builtin_model_in_both_modes(dataset, mode) -> None:
    profile = default_profile()
    # a shared CI machine can be slow: allow long calls (the point here is that they parse),
    # and run llama.cpp on one thread (more threads than free cores makes OpenMP spin)
    slow = profile.decision.model_copy(update={"timeout_s": 300.0})
    one_thread = profile.backend.model_copy(update={"threads": 1})
    profile = profile.model_copy(update={"decision": slow, "backend": one_thread})
    stage = DecisionStage(profile, mode=mode, rag=True, cache_dir=False)
    limit = 9 if mode == "compiled" else 1
    report = evaluate_decisions(stage, labelled_windows(read_dataset(dataset), limit=limit))
    data = report.to_json()
    assert data["judgements"] == 8 * limit
    assert data["fallbacks"] == 0  # every output parsed into the typed models, none timed out
    if mode == "compiled":
        # at most one model call per instruction, however many windows
        assert all(calls <= 1 for calls in data["model_calls_per_instruction"].values())
        assert data["latency"]["window_eval_ms"]["p50"] < 1.0
        assert data["overall"] >= 0.9
    else:
        assert data["model_calls"] == 8 * limit
