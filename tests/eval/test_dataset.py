"""Dataset generation in the simulator: situations, window shapes, format, seeds."""

from __future__ import annotations

import json

import pytest

from policyllm.eval.checks import check_by_key
from policyllm.eval.dataset import SITUATIONS, generate_windows, read_dataset, write_dataset
from policyllm.state import StateFormatError


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    out = tmp_path_factory.mktemp("ds")
    summary = write_dataset(out, n=len(SITUATIONS) + 1, seed=7)
    return out, summary


def test_every_situation_gets_windows_in_llmxrobot_files(small) -> None:
    out, summary = small
    assert summary.windows == len(SITUATIONS) + 1
    assert set(summary.files) == {f"{name}.json" for name in SITUATIONS}
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["seed"] == 7 and manifest["windows"] == summary.windows
    assert set(manifest["positive_rate"]) >= {"Don't move", "Drive on the racing line"}
    files = read_dataset(out)
    assert sorted(f.path.name for f in files) == sorted(summary.files)
    raw = json.loads((out / "stopped.json").read_text())
    assert set(raw[0]) >= {"time", "data_samples", "s_pos", "d_pos", "s_speed", "d_speed",
                           "d_left", "d_right", "reversing", "crashed", "facing_wall", "d_race"}


def test_windows_span_1_to_5_s_in_4_to_13_samples(small) -> None:
    out, _ = small
    for file in read_dataset(out):
        for w in file.windows:
            assert 1.0 <= w.time_s <= 5.0
            assert 4 <= w.n <= 13
            assert w.is_finite() and w.has_d_race
            assert w.extras["situation"] == file.path.stem


def test_the_situations_look_like_their_names(small) -> None:
    out, _ = small
    by_name = {f.path.stem: f.windows for f in read_dataset(out)}
    assert all(check_by_key("stop")(w) for w in by_name["stopped"])
    assert all(check_by_key("reverse")(w) for w in by_name["reversing"])
    assert all(w.crashed for w in by_name["crashed"])
    assert all(check_by_key("forward")(w) for w in by_name["forward"])
    assert all(w.scalar("d_pos_sign_changes") >= 1 or w.time_s < 2
               for w in by_name["oscillating"])
    assert all(w.stat("d_left", "mean") < w.stat("d_right", "mean") for w in by_name["left_wall"])
    assert all(w.stat("d_right", "mean") < w.stat("d_left", "mean")
               for w in by_name["right_wall"])


def test_generation_is_reproducible_by_seed() -> None:
    a = [w.to_dict() for w in generate_windows(4, seed=11, tracks=("oval",))]
    b = [w.to_dict() for w in generate_windows(4, seed=11, tracks=("oval",))]
    c = [w.to_dict() for w in generate_windows(4, seed=12, tracks=("oval",))]
    assert a == b and a != c


def test_bad_arguments_and_bad_files_are_reported(tmp_path) -> None:
    with pytest.raises(ValueError, match="unknown track"):
        generate_windows(2, tracks=("nowhere",))
    with pytest.raises(StateFormatError, match="no \\*.json"):
        read_dataset(tmp_path)
    (tmp_path / "broken.json").write_text("[1, 2")
    with pytest.raises(StateFormatError, match="broken.json"):
        read_dataset(tmp_path)
