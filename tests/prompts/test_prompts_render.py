"""Prompt rendering: decision and tuner templates, units, parameter table, current values."""

from __future__ import annotations

import pytest

from policyllm.prompts import (
    Example,
    render_channels,
    render_current,
    render_decision_prompt,
    render_parameter_table,
    render_tuner_prompt,
)
from policyllm.rag import Memory, Retrieved
from policyllm.spec import default_profile

SPACE = default_profile().parameters
WINDOW = {"s_speed": [1.2, 1.25, 1.3], "d_pos": [0.5, -0.004, 0.1], "d_left": [0.3, 0.3, 0.25]}


def test_decision_prompt_has_hints_instruction_then_the_compact_window():
    system, user = render_decision_prompt(
        "Stay on the centerline", WINDOW, {"reversing": False, "crashed": True},
        ["On the centerline the wall distances are about equal."])
    assert system.role == "system" and user.role == "user"
    assert "JSON" in system.content and "adhering" in system.content
    assert "d_left, d_right" in system.content  # the legend of the window lines
    lines = user.content.splitlines()
    assert lines[:3] == ["Hints:", "- On the centerline the wall distances are about equal.",
                         "Instruction: Stay on the centerline"]
    assert lines[3].endswith("State:")
    assert lines[4:] == ["s_speed 1.25",
                         "d_pos 0.2, min 0, max 0.5, sign changes 2",  # -0.004 shows as 0
                         "d_left 0.28", "Flags: crashed"]


def test_decision_prompt_prefix_depends_on_the_instruction_only():
    """Everything before the window is the same for two windows (llama.cpp reuses it)."""
    a = render_decision_prompt("Drive", {"s_speed": [1.0]}, hints=["h"])
    b = render_decision_prompt("Drive", {"s_speed": [2.0, 3.0]}, {"crashed": False}, ["h"])
    assert a[0] == b[0]
    head = a[1].content.split("State:")[0]
    assert b[1].content.startswith(head + "State:")
    assert "Hints" not in render_decision_prompt("Drive", {"s_speed": [1.0]})[1].content


def test_channels_keep_order_units_and_subsample():
    lines = render_channels({"d_right": [1, 2, 3, 4, 5], "custom": [0.123]}, units={"custom": "V"},
                            decimals=1, max_samples=3)
    assert lines == ["d_right [m]: 1.0 3.0 5.0", "custom [V]: 0.1"]


def test_parameter_table_is_rendered_from_the_space():
    rows = render_parameter_table(SPACE)
    assert len(rows) == len(SPACE.parameters)
    for row, (name, spec) in zip(rows, SPACE.parameters.items(), strict=True):
        assert row.startswith(f"{name} [{spec.unit}] {spec.min:g}..{spec.max:g}, "
                              f"default {spec.default:g}")
        assert ("low/normal/high" in row) == bool(spec.levels)
        assert spec.description in row
    numeric = render_parameter_table(SPACE, form="numeric", descriptions=False)
    assert not any("low/normal/high" in r for r in numeric)


def test_current_values_list_only_changes():
    assert render_current(SPACE, None) == "all defaults"
    assert render_current(SPACE, SPACE.defaults()) == "all defaults"
    current = SPACE.defaults() | {"v_max": 2.0, "qv": 8.5}
    assert render_current(SPACE, current) == "qv 8.5, v_max 2, others default"


def test_tuner_prompt_contents_and_order():
    memory = Memory("mpc", "wall_safety_margin", "Raise the margin.", ("stay away",),
                    {"track_safety_margin": "high"})
    system, user = render_tuner_prompt(
        "Stay away from the walls", SPACE, SPACE.defaults() | {"v_max": 3.0},
        [Retrieved(memory, 0.9), "a plain advice line"], form="levels",
        window={"d_left": [0.2, 0.2]}, examples=[Example("Go slower", '{"v_max":1.5}')])
    assert "level name" in system.content
    text = user.content
    assert text.index("Parameters") < text.index("Now: v_max 3") < text.index("Advice:") \
        < text.index("State") < text.index("Examples:") < text.index("Request: Stay away")
    assert "- Raise the margin. (track_safety_margin: high)" in text
    assert "- a plain advice line" in text
    assert 'Go slower -> {"v_max":1.5}' in text
    _, numeric = render_tuner_prompt("Go", SPACE, form="numeric")
    assert "Advice" not in numeric.content and "low/normal/high" not in numeric.content


def test_tuner_prompt_rejects_unknown_form_and_bad_hints():
    with pytest.raises(ValueError):
        render_tuner_prompt("Go", SPACE, form="free")
    with pytest.raises(TypeError):
        render_decision_prompt("Go", {"s_speed": [1.0]}, hints=[object()])


def test_templates_ship_inside_the_package():
    from importlib import resources

    folder = resources.files("policyllm.prompts") / "templates"
    assert {p.name for p in folder.iterdir()} >= {"decision.j2", "tuner.j2"}
