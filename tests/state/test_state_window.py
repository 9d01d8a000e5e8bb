"""StateWindow: the LLMxRobot format both ways, validation, sanitizing and features."""

from __future__ import annotations

import json
import logging
import math

import pytest

from policyllm.state import (
    FEATURES,
    StateFormatError,
    StateWindow,
    read_windows,
    sign_changes,
    write_windows,
)


def record(**overrides):
    """A valid LLMxRobot robot-state object of 5 samples."""
    base = {
        "time": 2,
        "data_samples": 5,
        "s_pos": [10.0, 11.0, 12.0, 13.0, 14.0],
        "d_pos": [0.1, -0.2, 0.3, -0.4, 0.5],
        "s_speed": [2.0, 2.5, 3.0, 3.5, 4.0],
        "d_speed": [0.0, -0.1, 0.2, -0.1, 0.0],
        "d_left": [0.5, 0.6, 0.7, 0.8, 0.9],
        "d_right": [1.5, 1.4, 1.3, 1.2, 1.1],
        "reversing": False,
        "crashed": False,
        "facing_wall": False,
    }
    base.update(overrides)
    return base


def test_reads_the_llmxrobot_fields_and_writes_them_back(tmp_path) -> None:
    data = [record(), record(time=5, reversing=True, extra_note="kept")]
    path = tmp_path / "states.json"
    path.write_text(json.dumps(data))
    windows = read_windows(path)
    assert len(windows) == 2
    first = windows[0]
    assert first.n == 5 and first.time_s == 2.0
    assert first.s_speed == (2.0, 2.5, 3.0, 3.5, 4.0)
    assert windows[1].reversing is True
    out = write_windows(tmp_path / "out.json", windows)
    again = json.loads(out.read_text())
    assert again[0] == data[0]
    assert again[1]["extra_note"] == "kept"
    assert "d_race" not in again[0]  # not invented when the input lacked it


def test_d_race_is_optional_and_defaults_to_d_pos() -> None:
    plain = StateWindow.from_dict(record())
    assert plain.d_race == plain.d_pos and not plain.has_d_race
    with_race = StateWindow.from_dict(record(d_race=[0.0, 0.0, 0.1, 0.0, 0.0]))
    assert with_race.has_d_race
    assert with_race.stat("abs_d_race", "max") == pytest.approx(0.1)
    assert with_race.to_dict()["d_race"] == [0.0, 0.0, 0.1, 0.0, 0.0]


def test_a_single_object_file_is_one_window(tmp_path) -> None:
    path = tmp_path / "one.json"
    path.write_text(json.dumps(record()))
    assert len(read_windows(path)) == 1


@pytest.mark.parametrize(
    ("change", "fragment"),
    [
        ({"d_left": None}, "missing field(s): d_left"),
        ({"s_speed": "fast"}, "s_speed: expected a list"),
        ({"s_speed": [1, 2, "x", 4, 5]}, "s_speed[2]: expected a number"),
        ({"crashed": "yes"}, "crashed: expected true/false"),
        ({"d_pos": [0.0, 0.1]}, "channels differ in length"),
        ({"s_pos": [], "d_pos": [], "s_speed": [], "d_speed": [], "d_left": [], "d_right": []},
         "no samples"),
    ],
)
def test_malformed_windows_name_the_problem(change, fragment) -> None:
    data = record()
    for key, value in change.items():
        if value is None:
            del data[key]
        else:
            data[key] = value
    with pytest.raises(StateFormatError, match="window") as err:
        StateWindow.from_dict(data, "window")
    assert fragment in str(err.value)


def test_a_malformed_file_is_named(tmp_path) -> None:
    bad = tmp_path / "broken.json"
    bad.write_text("[{\"time\": 2,")
    with pytest.raises(StateFormatError, match="broken.json.*not valid JSON"):
        read_windows(bad)
    wrong = tmp_path / "wrong.json"
    wrong.write_text(json.dumps([record(), {"time": 1}]))
    with pytest.raises(StateFormatError, match=r"wrong.json\[1\]: missing field"):
        read_windows(wrong)


def test_data_samples_mismatch_is_logged_and_the_lists_win(caplog) -> None:
    with caplog.at_level(logging.WARNING):
        window = StateWindow.from_dict(record(data_samples=7))
    assert window.n == 5
    assert "data_samples says 7" in caplog.text


def test_sanitize_drops_nan_inf_and_missing_samples(caplog) -> None:
    data = record(s_speed=[2.0, None, 3.0, 3.5, 4.0], d_left=[0.5, 0.6, 0.7, 0.8, math.inf])
    window = StateWindow.from_dict(data)
    assert not window.is_finite()
    with caplog.at_level(logging.WARNING):
        result = window.sanitize()
    assert result.usable
    assert result.dropped == (1, 4)
    assert result.window.n == 3 and result.window.is_finite()
    assert result.window.s_speed == (2.0, 3.0, 3.5)
    assert "sample 1" in caplog.text and "s_speed" in caplog.text


def test_sanitize_declares_a_window_unusable_when_too_little_is_left() -> None:
    nan = math.nan
    window = StateWindow.from_dict(record(d_pos=[nan, nan, nan, nan, 0.1]))
    result = window.sanitize(min_samples=2)
    assert not result.usable
    assert any("only 1 usable sample" in p for p in result.problems)
    bad_time = StateWindow.from_dict(record(time=-1))
    assert not bad_time.sanitize().usable


def test_a_clean_window_sanitizes_to_itself() -> None:
    window = StateWindow.from_dict(record())
    result = window.sanitize()
    assert result.window is window and result.dropped == () and result.problems == ()


def test_statistics_of_channels_and_absolute_values() -> None:
    w = StateWindow.from_dict(record())
    assert w.stat("s_speed", "mean") == pytest.approx(3.0)
    assert w.stat("s_speed", "min") == 2.0
    assert w.stat("s_speed", "max") == 4.0
    assert w.stat("s_speed", "last") == 4.0
    assert w.stat("d_pos", "mean") == pytest.approx(0.06)
    assert w.stat("abs_d_pos", "mean") == pytest.approx(0.3)
    assert w.stat("abs_d_pos", "max") == pytest.approx(0.5)  # the largest |d_pos|
    assert w.stat("wall_diff", "min") == pytest.approx(-1.0)
    assert w.stat("abs_wall_diff", "last") == pytest.approx(0.2)
    assert w.scalar("d_pos_sign_changes") == 4
    assert w.scalar("samples") == 5 and w.scalar("duration_s") == 2
    assert w.scalar("crashed") == 0.0
    with pytest.raises(KeyError):
        w.stat("speed", "mean")


def test_the_feature_table_has_every_feature_with_units() -> None:
    table = StateWindow.from_dict(record(crashed=True)).features()
    assert table["s_speed.mean"] == (pytest.approx(3.0), "m/s")
    assert table["abs_d_pos.max"][1] == "m"
    assert table["crashed"] == (1.0, "flag")
    assert table["d_pos_sign_changes"] == (4.0, "count")
    channels = [n for n, info in FEATURES.items() if info.kind == "channel"]
    for name in channels:
        for reduction in ("mean", "min", "max", "last"):
            assert f"{name}.{reduction}" in table


@pytest.mark.parametrize(
    ("values", "expected"),
    [([0.1, -0.1, 0.1], 2), ([0.1, 0.0, -0.1], 1), ([0.0, 0.0], 0), ([-1, -2, -3], 0),
     ([0.5, 0.0, 0.5], 0)],
)
def test_sign_changes_skip_zeros(values, expected) -> None:
    assert sign_changes(values) == expected


def test_per_sample_flags_and_timestamps_are_accepted() -> None:
    w = StateWindow.from_dict(record(time=[0.0, 0.5, 1.0, 1.5, 2.5], crashed=[False, True]))
    assert w.time_s == 2.5 and w.crashed is True
