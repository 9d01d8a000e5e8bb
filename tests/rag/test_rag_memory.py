"""Memory files: loading, located errors, declarative moves checked against the space."""

from __future__ import annotations

import pytest

from policyllm.rag import (
    builtin_memory_files,
    load_memories,
    load_memory_file,
    move_problems,
    resolve_move,
)
from policyllm.spec import MemorySettings, SpecError, default_profile

SPACE = default_profile().parameters


def test_builtin_memories_load_and_fit_the_default_space():
    memories = load_memories(MemorySettings(), SPACE)
    kinds = {m.kind for m in memories}
    assert kinds == {"hints", "mpc"}
    assert len([m for m in memories if m.kind == "mpc"]) >= 10
    assert len([m for m in memories if m.kind == "hints"]) >= 10
    assert move_problems(memories, SPACE) == []
    margin = next(m for m in memories if m.id == "racing_line" and m.kind == "mpc")
    assert margin.moves == {"qn": "high", "qalpha": "high"}
    assert "qn: high" in margin.render()
    walls = next(m for m in memories if m.id == "wall_safety_margin")
    assert walls.moves == {"track_safety_margin": "from_instruction"}
    assert walls.defaults == {"track_safety_margin": 0.5}  # [m] with no number given
    assert len(builtin_memory_files()) >= 2


def test_user_files_are_added_and_builtin_can_be_switched_off(tmp_path):
    extra = tmp_path / "mine.yaml"
    extra.write_text("kind: mpc\nmemories:\n  - id: slow_pit\n    behaviour: [pit lane]\n"
                     "    text: in the pit lane keep v_max low\n    moves: {v_max: 1.0}\n")
    both = load_memories(MemorySettings(mpc=[extra]), SPACE)
    assert any(m.id == "slow_pit" for m in both)
    only = load_memories(MemorySettings(include_builtin=False, mpc=[extra]), SPACE)
    assert [m.id for m in only] == ["slow_pit"]
    assert only[0].behaviours == ("pit lane",)


def test_errors_are_located(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("kind: mpc\nmemories:\n  - id: a\n    text: x\n  - id: a\n    text: y\n"
                   "  - id: b\n    txt: z\n")
    with pytest.raises(SpecError) as info:
        load_memory_file(bad)
    text = str(info.value)
    assert "memories.2.txt" in text or "memories.2.text" in text
    bad.write_text("kind: mpc\nmemories:\n  - id: a\n    text: x\n  - id: a\n    text: y\n")
    with pytest.raises(SpecError, match="used twice") as info:
        load_memory_file(bad)
    assert info.value.problems[0].line == 5


def test_moves_are_checked_against_the_space(tmp_path):
    path = tmp_path / "moves.yaml"
    path.write_text("kind: mpc\nmemories:\n  - id: a\n    text: x\n"
                    "    moves: {speed: high, v_max: high, qv: 99, qn: extreme}\n")
    problems = move_problems(load_memory_file(path), SPACE)
    messages = " ".join(p.message for p in problems)
    assert len(problems) == 4
    assert "'speed' is not a parameter" in messages and "outside" in messages


def test_hints_cannot_move_parameters(tmp_path):
    path = tmp_path / "hints.yaml"
    path.write_text("kind: hints\nmemories:\n  - id: a\n    text: x\n    moves: {qv: high}\n")
    with pytest.raises(SpecError, match="only mpc"):
        load_memory_file(path)


def test_kind_must_match_where_the_profile_lists_it(tmp_path):
    path = tmp_path / "hints.yaml"
    path.write_text("kind: hints\nmemories:\n  - id: mine\n    text: x\n")
    with pytest.raises(SpecError, match="declares kind"):
        load_memories(MemorySettings(include_builtin=False, mpc=[path]))


def test_resolve_move():
    assert resolve_move("track_safety_margin", "high", SPACE) == 0.5
    assert resolve_move("v_min", "min", SPACE) == -3.0
    assert resolve_move("v_max", "default", SPACE) == 4.0
    assert resolve_move("v_max", "from_instruction", SPACE) is None
    assert resolve_move("v_max", "from_instruction", SPACE, 1.25) == 1.25
    assert resolve_move("v_min", -0.25, SPACE) == -0.25
    with pytest.raises(ValueError):
        resolve_move("v_max", "high", SPACE)
