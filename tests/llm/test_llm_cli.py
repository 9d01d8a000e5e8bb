"""CLI: bench llm (scripted backend), bench rag and memories search/list."""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

from policyllm.cli import app

runner = CliRunner()
DECISION = '{"adhering":true,"action":"continue","instruction":""}'


def test_bench_llm_writes_the_contract_keys(tmp_path):
    script = tmp_path / "outputs.json"
    script.write_text(json.dumps([DECISION]))
    out = tmp_path / "bench.json"
    result = runner.invoke(app, ["bench", "llm", "--backend", "scripted", "--model", str(script),
                                 "--calls", "3", "--tuner-calls", "2", "--no-rag",
                                 "--json", str(out)])
    assert result.exit_code == 0, result.output
    data = json.loads(out.read_text())
    assert {"constrained", "unconstrained"} <= set(data["tokens_per_s"])
    assert data["latency_s"]["n"] == 3 and "mean" in data["latency_s"] and "std" in data["latency_s"]
    assert data["parse_rate"]["decision"] == 1.0
    assert data["parse_rate"]["tuner"] == 0.0  # the script only knows decisions
    assert data["output_tokens"]["decision"]["mean"] == len(DECISION.split())  # words
    assert data["peak_rss_mb"] > 0
    assert "retrieval" not in data
    checks = data["engines"]["scripted"]["self_check"]
    assert checks["decision"] == "passed" and checks["tuner"].startswith("failed")
    assert data["fastest_correct_engine"] is None  # the tuner answers do not parse


def test_memories_list_and_bad_kind(tmp_path):
    out = tmp_path / "list.json"
    result = runner.invoke(app, ["memories", "list", "--kind", "mpc", "--json", str(out)])
    assert result.exit_code == 0, result.output
    listed = json.loads(out.read_text())
    assert listed and all(m["kind"] == "mpc" for m in listed)
    assert any(m["id"] == "wall_safety_margin" for m in listed)
    bad = runner.invoke(app, ["memories", "search", "x", "--kind", "rules"])
    assert bad.exit_code == 2


@pytest.mark.slow  # loads the sentence-transformers embedder (torch)
def test_memories_search_finds_the_safety_margin_first(tmp_path, monkeypatch):
    monkeypatch.setenv("POLICYLLM_CACHE_DIR", str(tmp_path / "cache"))
    out = tmp_path / "search.json"
    result = runner.invoke(app, ["memories", "search", "stay away from the walls", "--kind", "mpc",
                                 "-k", "3", "--json", str(out)])
    assert result.exit_code == 0, result.output
    data = json.loads(out.read_text())
    assert data["results"][0]["id"] == "wall_safety_margin"
    assert data["results"][0]["moves"] == {"track_safety_margin": "from_instruction"}
    scores = [r["score"] for r in data["results"]]
    assert scores == sorted(scores, reverse=True) and len(scores) == 3
    # disk cache filled: the process-wide embedder keeps the cache folder of its first use
    from policyllm.rag.embedder import default_embedder

    cache = default_embedder().cache
    assert cache is not None and cache.get("stay away from the walls") is not None


@pytest.mark.slow
def test_bench_rag_reports_latency(tmp_path):
    out = tmp_path / "rag.json"
    result = runner.invoke(app, ["bench", "rag", "--queries", "10", "--json", str(out)])
    assert result.exit_code == 0, result.output
    data = json.loads(out.read_text())
    assert data["n"] == 10 and data["p50_ms"] > 0 and data["first_load_s"] > 0
