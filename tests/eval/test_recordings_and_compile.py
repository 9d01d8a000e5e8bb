"""Windows sliced from recorded drives; compile accuracy on wordings; checks for wordings."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from policyllm.cli import app
from policyllm.eval.checks import wording_checks
from policyllm.eval.recordings import slice_recording
from policyllm.eval.wordings import evaluate_compile
from policyllm.spec import default_profile
from policyllm.stages.decision import DecisionStage
from policyllm.state import StateFormatError
from policyllm.wordings import Wording, generate_wordings

RECORDINGS = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "robot_states"


def test_a_recording_is_sliced_into_consecutive_windows(tmp_path) -> None:
    n = 60
    data = {"s_pos": [0.1 * i for i in range(n)], "d_pos": [0.0] * n,
            "s_speed": [-0.5] * n, "d_speed": [0.0] * n, "d_left": [1.0] * n,
            "d_right": [1.0] * n}
    path = tmp_path / "backwards.json"
    path.write_text(json.dumps(data))
    windows = slice_recording(path)
    assert [w.n for w in windows] == [5, 10, 15, 20, 5]
    assert all(w.reversing and w.extras["situation"] == "backwards" for w in windows)
    path.write_text(json.dumps({"s_pos": [1.0]}))
    with pytest.raises(StateFormatError, match="needs an object"):
        slice_recording(path)


@pytest.mark.skipif(not RECORDINGS.is_dir(), reason="../shared/data/robot_states is absent")
def test_the_cli_slices_the_shared_recordings(tmp_path) -> None:
    result = CliRunner().invoke(app, ["dataset", "from-recording", str(RECORDINGS),
                                      "--out", str(tmp_path)])
    assert result.exit_code == 0, result.output
    manifest = json.loads((tmp_path / "manifest.json").read_text())
    assert manifest["windows"] > 100 and "reversing.json" in manifest["files"]
    assert manifest["positive_rate"]["paper"]["reverse"] > 0


def test_compile_accuracy_counts_misses_and_flips() -> None:
    stage = DecisionStage(default_profile(), cache_dir=False, rag=False)
    wordings = [
        Wording(text="Hug the left wall", family="f", split="dev", behaviour="left_wall",
                slots={"side": "left"}),
        Wording(text="Drive faster than 2 m/s", family="g", split="dev",
                behaviour="faster_than", values={"speed": 2.0}),
        Wording(text="Fly to the moon", family="h", split="dev", behaviour=None),
        # a wrong target: the stage compiles right_wall, which is a side flip against "left"
        Wording(text="Hug the right wall", family="i", split="dev", behaviour="left_wall",
                slots={"side": "left"}),
    ]
    report = evaluate_compile(stage, wordings, "dev")
    assert report.n == 4 and report.correct == 3 and report.side_flips == 1
    assert report.unmatched_right == 1 and report.model_calls == 0
    assert report.misses[0]["got"] == "right_wall"


def test_wording_checks_label_with_the_target_and_its_speed() -> None:
    wordings = [w for w in generate_wordings(splits=("train",))
                if w.behaviour in ("faster_than", "right_wall", "stop")]
    checks = wording_checks(wordings, "paper")
    assert {c.key for c in checks if not c.key.startswith("faster")} == {"stop"}
    fast = [c for c in checks if c.key.startswith("faster")]
    assert fast and all(c.key == f"faster_than_{float(c.key.split('_')[-1]):g}" for c in fast)


def test_eval_compile_cli(tmp_path) -> None:
    out = tmp_path / "compile.json"
    result = CliRunner().invoke(app, ["eval", "compile", "--split", "train", "--no-rag",
                                      "--limit", "40", "--json", str(out)])
    assert result.exit_code == 0, result.output
    data = json.loads(out.read_text())
    assert data["n"] == 40 and data["split"] == "train" and "direction_flips" in data
