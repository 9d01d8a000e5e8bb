"""``eval control --workers 2`` gives the serial command's report (scripted backend, 1 s runs,
an iteration-limited MPC solver so that no run depends on the machine's load)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from policyllm.cli import app

REPLY = Path(__file__).resolve().parents[2] / "examples" / "sweeps" / "scripted_reply.json"


@pytest.mark.slow
def test_eval_control_with_two_workers_equals_the_serial_run(tmp_path):
    profile = tmp_path / "fatrop.yaml"
    profile.write_text("name: fatrop\nparameters: builtin:parameters\n"
                       "behaviours: builtin:behaviours\nmpc: {solver: fatrop}\n"
                       "tuner: {form: numeric, top_k: 0}\n", encoding="utf-8")
    common = ["eval", "control", "--profile", str(profile), "--backend", "scripted",
              "--model", str(REPLY), "--seconds", "1", "--top-k", "0", "--quiet",
              # the episode workers tune once, without the post-commit intent check, so
              # the serial run they must equal is the one without it
              "--no-intent-check"]
    documents = []
    for extra in ([], ["--workers", "2"]):
        out = tmp_path / f"control{len(extra)}.json"
        result = CliRunner().invoke(app, [*common, *extra, "--json", str(out)])
        assert result.exit_code == 0, result.output
        documents.append(json.loads(out.read_text()))
    serial, parallel = documents
    for key in ("baseline", "tuned", "improvement_pct", "average_improvement_pct",
                "unsafe_commits", "crashes", "reference_standstill", "ablation"):
        assert parallel[key] == serial[key], key
    strip = ("llm_ms",)
    rows = [[{k: v for k, v in r.items() if k not in strip} for r in doc["configs"][0][
        "instructions"]] for doc in documents]
    assert len(rows[0]) == 20 and rows[0] == rows[1]
