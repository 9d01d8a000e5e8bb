"""Control adaptability: the cases, the scoring, the report (scripted backend, short runs)."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "stages"))
from decision_fakes import WordEmbedder  # noqa: E402
from pipeline_fakes import pick  # noqa: E402

from policyllm.eval.control import (  # noqa: E402
    CASES,
    ControlCase,
    ControlInstruction,
    ControlProtocol,
    improvement,
    markdown_table,
    run_control_eval,
)
from policyllm.llm import ScriptedBackend  # noqa: E402
from policyllm.rag import MemoryStore  # noqa: E402
from policyllm.sim.registry import get_track  # noqa: E402
from policyllm.spec import default_profile  # noqa: E402
from policyllm.stages.decision import numbers_in  # noqa: E402

PROFILE = default_profile()


def test_four_cases_of_five_instructions_with_the_speeds_they_name():
    assert [c.key for c in CASES] == ["E_C", "E_V", "E_R", "E_S"]
    assert all(len(c.instructions) == 5 for c in CASES)
    texts = [i.text for c in CASES for i in c.instructions]
    assert len(set(texts)) == 20
    for instruction in next(c for c in CASES if c.key == "E_V").instructions:
        assert instruction.reference_speed_mps in numbers_in(instruction.text)
    for instruction in next(c for c in CASES if c.key == "E_R").instructions:
        assert -1.0 in numbers_in(instruction.text)


def test_improvement():
    assert improvement(2.0, 0.5) == pytest.approx(75.0)
    assert improvement(1.0, 1.5) == pytest.approx(-50.0)
    assert math.isnan(improvement(0.0, 1.0))
    assert math.isnan(improvement(1.0, math.nan))


@pytest.mark.slow
def test_run_control_eval_scores_tuned_runs_against_the_cached_baseline():
    cases = (
        ControlCase("E_R", "reverse", "m/s", (
            ControlInstruction("Reverse the car at -1 m/s."),
            ControlInstruction("Drive backwards at -1 m/s."),
        )),
        ControlCase("E_V", "speed", "m/s", (ControlInstruction("Drive at 1.5 m/s.", 1.5),)),
    )
    memories = MemoryStore.from_settings(PROFILE.memories, PROFILE.parameters, WordEmbedder())

    def reply(prompt, constraint):
        ids = constraint.schema["properties"].get("memories", {}).get("items", {}).get("enum")
        request = prompt[-1].content.rsplit("Request:", 1)[-1]
        wanted = "reverse" if ids and "reverse" in ids and "-1" in request else \
            "reference_speed"
        return pick(memory=wanted, proposal={"v_max": 1.5, "qv": 10.0})(prompt, constraint)

    backend = ScriptedBackend([reply], cycle=True)
    report = run_control_eval(PROFILE, get_track("oval"), backend, memories=memories,
                              configs=[("levels", 3), ("levels", 0)], cases=cases,
                              protocol=ControlProtocol(seconds=6.0))
    head = report.headline
    assert (head.form, head.top_k) == ("levels", 3)
    # one baseline run serves every case, one run holds the car still (the reference row),
    # and the two reverse instructions share one tuned run
    assert report.runs == 4
    assert report.standstill["E_R"]["tuned"] == pytest.approx(1.0, abs=0.05)
    reverse = head.of("E_R")
    assert all(r.chosen == ["reverse"] for r in reverse)
    assert all(r.improvement_pct > 50 for r in reverse)
    assert all(r.done for r in reverse)  # the car really reverses at about -1 m/s
    assert head.improvement_pct()["E_R"] == pytest.approx(
        sum(r.improvement_pct for r in reverse) / 2)
    assert head.unsafe_commits == 0 and head.crashes == 0
    data = report.to_dict()
    for key in ("baseline", "tuned", "improvement_pct", "average_improvement_pct",
                "unsafe_commits", "crashes"):
        assert key in data
    assert set(data["ablation"]) == {"levels, k=3", "levels, k=0"}
    json.dumps(data)
    table = markdown_table(report)
    assert "| levels, k=3 |" in table and "| levels, k=0 |" in table and "E_R" in table
    assert "car held still" in table
