"""eval control with generated wordings: the draw is deterministic, per case memory, 20 in all."""

from __future__ import annotations

import pytest
from typer.testing import CliRunner

from policyllm.cli import app
from policyllm.eval.control import CASES
from policyllm.eval.control_wordings import CASE_MEMORIES, missing_cases, wording_cases
from policyllm.wordings import generate_wordings


@pytest.mark.parametrize("split", ["train", "dev", "test"])
def test_twenty_instructions_from_the_split_for_each_cases_memory(split):
    cases = wording_cases(split)
    assert sum(len(c.instructions) for c in cases) == 20
    sizes = [len(c.instructions) for c in cases]
    assert max(sizes) - min(sizes) <= 1  # split evenly over the cases present
    by_text = {w.text: w for w in generate_wordings(splits=(split,))}
    for case in cases:
        for instruction in case.instructions:
            wording = by_text[instruction.text]
            assert wording.split == split and wording.memory == CASE_MEMORIES[case.key]
            if case.key == "E_V":
                assert instruction.reference_speed_mps == wording.values["speed"]
            if case.key == "E_R":
                assert wording.memory_values["v_max"] == -1.0
    assert {c.key for c in cases} | set(missing_cases(cases)) == {c.key for c in CASES}


def test_the_draw_is_seeded():
    first, again = wording_cases("dev", seed=1), wording_cases("dev", seed=1)
    assert first == again
    other = wording_cases("dev", seed=2)
    assert [c.instructions for c in other] != [c.instructions for c in first]
    with pytest.raises(ValueError, match="unknown split"):
        wording_cases("holdout")


def test_the_cli_refuses_bad_wordings_options():
    runner = CliRunner()
    result = runner.invoke(app, ["eval", "control", "--wordings", "holdout"])
    assert result.exit_code != 0 and "unknown split" in result.output
    result = runner.invoke(app, ["eval", "control", "--wordings", "dev", "--workers", "2"])
    assert result.exit_code != 0 and "--workers" in result.output


@pytest.mark.slow
def test_with_the_intent_check_a_memory_that_does_not_reverse_is_replaced():
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "stages"))
    from test_intent_check import INSTRUCTION, _memories  # noqa: PLC0415

    from policyllm.eval.control import (
        ControlCase,
        ControlInstruction,
        ControlProtocol,
        _Runs,
        baseline_state,
        run_control_eval,
    )
    from policyllm.eval.control_intent import intent_retrier
    from policyllm.guard.context import context_from_car
    from policyllm.llm import ScriptedBackend
    from policyllm.sim.registry import get_track
    from policyllm.spec import IntentCheckSettings, default_profile
    from policyllm.stages.decision import DecisionStage

    memories, embedder = _memories()
    profile = default_profile().model_copy(
        update={"intent_check": IntentCheckSettings(within_s=4.0, max_attempts=2)})
    track, protocol = get_track("oval"), ControlProtocol(seconds=8.0)
    backend = ScriptedBackend(['{"behaviour": "reverse"}'], cycle=True)
    decision = DecisionStage(profile, backend, embedder=embedder, cache_dir=False)
    defaults = profile.parameters.defaults()
    start = baseline_state(_Runs(profile, track, protocol).run(defaults))
    hook = intent_retrier(profile, decision, track, defaults,
                          context_from_car(start, profile.mpc, track))
    case = ControlCase("E_R", "reverse", "m/s", (ControlInstruction(INSTRUCTION),))
    report = run_control_eval(profile, track, backend, memories=memories, configs=[("levels", 3)],
                              protocol=protocol, cases=[case], intent=hook,
                              tuner_options={"choice_margin": 0.05})
    (result,) = report.headline.results
    assert [s["kind"] for s in result.intent] == ["intent_retry", "intent_reached"]
    assert [s["memory"] for s in result.intent] == ["reverse_gently", "reverse"]
    assert result.chosen == ["reverse"] and result.done and not result.unsafe
