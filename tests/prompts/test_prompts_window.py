"""The compact window lines of the decision prompt: every figure the checks read, few tokens."""

from __future__ import annotations

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from policyllm.prompts.window import compact_number, window_lines
from policyllm.state.features import sign_changes

WINDOW = {
    "s_pos": [10.0, 10.5, 11.0, 11.6],
    "d_pos": [0.31, -0.2, 0.05, -0.42],
    "s_speed": [1.2, 1.25, 1.3, 1.21],
    "d_speed": [0.0, -0.1, 0.1, 0.0],
    "d_left": [0.5, 0.9, 0.7, 1.0],
    "d_right": [1.1, 0.7, 0.9, 0.6],
}


def test_lines_hold_means_extremes_sign_changes_and_flags():
    lines = window_lines(WINDOW, {"reversing": False, "crashed": True, "facing_wall": True})
    assert lines == [
        "s_speed 1.24, d_speed 0, s_pos +1.6",
        "d_pos -0.07, min -0.42, max 0.31, sign changes 3",
        "d_left 0.77, d_right 0.83, max |d_left-d_right| 0.6",
        "Flags: crashed, facing_wall",
    ]


def test_backwards_motion_and_no_flags():
    lines = window_lines({"s_pos": [5.0, 4.0], "s_speed": [-1.0, -1.0]}, {"reversing": True})
    assert lines == ["s_speed -1, s_pos -1", "Flags: reversing"]
    assert window_lines({"s_pos": [5.0, 5.0]}, {}) == ["s_pos 0", "Flags: none"]


def test_other_channels_get_mean_min_max():
    assert window_lines({"yaw_rate": [0.1, 0.3]}) == ["yaw_rate 0.2, min 0.1, max 0.3"]


def test_compact_numbers():
    assert [compact_number(v) for v in (1.2, 3.0, -0.001, 0.125, -1.5, float("nan"))] == \
        ["1.2", "3", "0", "0.12", "-1.5", "nan"]


@given(st.lists(st.floats(-3, 3, allow_nan=False), min_size=2, max_size=13))
def test_shown_figures_are_the_windows_own(d):
    line = window_lines({"d_pos": d})[0]
    mean, low, high, changes = (part.split()[-1] for part in line.split(", "))
    assert abs(float(mean) - float(np.mean(d))) <= 0.005 + 1e-9
    assert abs(float(low) - min(d)) <= 0.005 + 1e-9 and abs(float(high) - max(d)) <= 0.005 + 1e-9
    assert int(changes) == sign_changes(d)
