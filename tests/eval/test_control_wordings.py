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
