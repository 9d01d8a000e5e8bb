"""Fuzzing the LLMxRobot state-window reader: malformed files raise StateFormatError naming the
file; a window that reads can always be sanitized, and a usable one yields finite features."""

from __future__ import annotations

import copy
import json
import math
import tempfile
from pathlib import Path
from typing import Any

import pytest
from hypothesis import given
from hypothesis import strategies as st
from rel_strategies import FUZZ, SCALARS, mutated, random_values

from policyllm.state import StateFormatError, StateWindow, read_windows

VALID_WINDOW: dict[str, Any] = {
    "time": 2.0,
    "data_samples": 4,
    "s_pos": [1.0, 1.5, 2.0, 2.5],
    "d_pos": [0.1, 0.05, -0.02, -0.1],
    "s_speed": [2.0, 2.1, 2.2, 2.2],
    "d_speed": [0.0, -0.1, -0.1, 0.0],
    "d_left": [0.9, 0.95, 1.0, 1.1],
    "d_right": [1.1, 1.05, 1.0, 0.9],
    "reversing": False,
    "crashed": False,
    "facing_wall": False,
}


def _json_text(data: Any) -> str:
    try:
        return json.dumps(data, allow_nan=True)
    except (TypeError, ValueError, RecursionError):
        return str(data)


def _check_read(text: str | bytes) -> list[StateWindow] | None:
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "state.json"
        if isinstance(text, bytes):
            path.write_bytes(text)
        else:
            path.write_text(text, encoding="utf-8")
        try:
            windows = read_windows(path)
        except StateFormatError as exc:
            assert str(path) in str(exc), f"the error does not name the file: {exc}"
            return None
    for window in windows:
        result = window.sanitize()
        if result.usable:
            assert result.window is not None and result.window.is_finite()
            for name, (value, _unit) in result.window.features().items():
                assert math.isfinite(value), f"feature {name} is {value}"
        else:
            assert result.problems
    return windows


def test_the_valid_window_reads() -> None:
    windows = _check_read(json.dumps([VALID_WINDOW]))
    assert windows is not None and windows[0].n == 4


@FUZZ
@given(random_values())
def test_random_json_gives_state_errors(data: Any) -> None:
    _check_read(_json_text(data))


@FUZZ
@given(st.one_of(st.text(max_size=200), st.binary(max_size=200)))
def test_random_text_and_bytes_give_state_errors(text: str | bytes) -> None:
    _check_read(text)


@FUZZ
@given(st.lists(mutated(VALID_WINDOW), min_size=1, max_size=3))
def test_mutated_windows_give_state_errors(windows: list[Any]) -> None:
    _check_read(_json_text(windows))


@FUZZ
@given(st.sampled_from(["s_pos", "d_pos", "s_speed", "d_speed", "d_left", "d_right", "d_race",
                        "time"]),
       st.lists(st.one_of(SCALARS, st.none()), max_size=6))
def test_bad_samples_in_a_channel(channel: str, samples: list[Any]) -> None:
    window = copy.deepcopy(VALID_WINDOW)
    window[channel] = samples
    _check_read(_json_text([window]))


@pytest.mark.parametrize(
    "text",
    [
        "[" * 100_000 + "]" * 100_000,
        json.dumps([{**VALID_WINDOW, "time": 10**400}]),
        json.dumps([{**VALID_WINDOW, "s_pos": [10**400, 1, 2, 3]}]),
        json.dumps([{**VALID_WINDOW, "time": []}]),
        json.dumps([{**VALID_WINDOW, "reversing": [True, 1]}]),
        json.dumps([{**VALID_WINDOW, "s_pos": [1.0]}]),
        "\ufeff" + json.dumps([VALID_WINDOW]),
        "",
        "NaN",
        "[]",
    ],
)
def test_edge_files_give_state_errors(text: str) -> None:
    _check_read(text)


def test_a_missing_file_gives_a_state_error() -> None:
    with pytest.raises(StateFormatError, match="nowhere.json"):
        read_windows("/nonexistent/dir/nowhere.json")
