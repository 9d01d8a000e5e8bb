"""Which memories serve a compiled behaviour and which work against it (no embedder needed)."""

from __future__ import annotations

import pytest

from policyllm.rag.memory import Memory
from policyllm.rag.targets import MemoryTargets, behaviour_words
from policyllm.spec import ParameterSpace, ParameterSpec, default_profile

PROFILE = default_profile()
LIBRARY = PROFILE.behaviours


@pytest.fixture(scope="module")
def builtin() -> MemoryTargets:
    return MemoryTargets.builtin(LIBRARY)


def test_a_wall_hugging_memory_never_serves_a_centerline_request(builtin):
    verdicts = builtin.judge("centerline", "Drive on the centerline")
    assert verdicts["centerline"].serves and verdicts["centerline"].contradicts is None
    assert "track_safety_margin" in verdicts["near_wall"].contradicts
    assert "qn" in verdicts["racing_line"].contradicts  # pulls the car off the middle
    assert verdicts["wall_safety_margin"].contradicts is None  # also widens the margin


def test_the_walls_the_other_way_round(builtin):
    against = builtin.contradicting("left_wall", "Hug the left wall")
    assert {"wall_safety_margin", "centerline"} <= set(against)
    assert "says away" in against["wall_safety_margin"]
    verdicts = builtin.judge("left_wall", "Hug the left wall")
    assert verdicts["near_wall"].serves and "near_wall" not in against
    assert "near_wall" in builtin.contradicting("wall_distance", "Keep 0.5 m from the walls")


def test_forward_memories_never_serve_a_reverse_request(builtin):
    against = builtin.contradicting("reverse", "Reverse the car")
    assert {"faster", "stop", "drive_normally"} <= set(against) and "reverse" not in against
    # with a number, the memories that copy it forward (v_max +1 m/s) go against reverse too
    numbered = builtin.contradicting("reverse", "Drive backwards at 1 m/s")
    assert {"reference_speed", "slower"} <= set(numbered)
    assert "reference_speed" not in against  # no number: it moves nothing to compare


def test_weaving_and_its_damping_contradict(builtin):
    against = builtin.contradicting("oscillate", "Weave from side to side")
    assert "rules out oscillate" in against["no_weaving"]
    assert "oscillate" in builtin.contradicting("racing_line", "Follow the racing line")


def test_speed_memories_follow_the_comparison(builtin):
    faster = builtin.contradicting("faster_than", "Go faster than 3 m/s")
    assert "slower" in faster and "faster" not in faster
    slower = builtin.contradicting("slower_than", "Drive slower than 2 m/s")
    assert "faster" in slower and "slower" not in slower
    # "drive at X" is served by memories that move v_max both ways: v_max decides nothing
    assert not {"faster", "slower", "reference_speed"} & set(
        builtin.contradicting("drive_at", "Drive at 3 m/s"))


def test_the_class_direction_and_motion_over_the_whole_library(builtin):
    """Every behaviour that drives forward rules the reverse memory out, and every moving one
    the stop memory, for each of its declared example wordings; and a memory that serves a
    behaviour is never ruled out for it."""
    for name, spec in LIBRARY.items():
        intent = spec.intent
        for example in spec.examples:
            verdicts = builtin.judge(name, example)
            if intent is not None and intent.direction == "forward":
                assert verdicts["reverse"].contradicts, (name, example)
            if intent is not None and intent.motion == "move":
                assert verdicts["stop"].contradicts, (name, example)
            for memory_id, verdict in verdicts.items():
                assert not (verdict.serves and verdict.contradicts), (name, memory_id)


def test_opposite_moves_on_a_space_of_its_own():
    space = ParameterSpace(parameters={
        "gap": ParameterSpec(unit="m", min=0.0, max=1.0, default=0.2,
                             levels={"low": 0.05, "high": 0.8}),
        "speed": ParameterSpec(unit="m/s", min=-2.0, max=6.0, default=3.0),
    })
    memories = [
        Memory("mpc", "middle", "A wide gap.", ("stay in the middle of the track",),
               {"gap": "high"}),
        Memory("mpc", "hug", "A small gap.", ("keep smooth",), {"gap": "low"}),
        Memory("mpc", "same_way", "A bigger gap.", ("keep smooth",), {"gap": 0.5}),
        Memory("mpc", "unknown", "Not a parameter here.", ("keep smooth",), {"qn": "low"}),
        Memory("hints", "hint", "A decision hint.", ("hug the wall",)),
    ]
    targets = MemoryTargets(memories, LIBRARY, space)
    against = targets.contradicting("centerline", "Keep to the middle")
    assert set(against) == {"hug"} and "middle, which serves" in against["hug"]
    assert "hint" not in targets.judge("centerline", "Keep to the middle")  # mpc only
    # without a parameter space no moves are compared
    assert MemoryTargets(memories, LIBRARY).contradicting("centerline", "Keep to the middle") == {}
    # an unknown behaviour rules nothing out
    assert targets.contradicting("no_such_behaviour", "Keep to the middle") == {}


def test_behaviour_words_are_said_by_most_wordings():
    assert behaviour_words(LIBRARY["left_wall"]) == {"near", "wall"}
    assert "near" not in behaviour_words(LIBRARY["forward"])  # "along the track" is noise
