"""The tuner's memories ranked by parsed slots (issue 12): a contradicted memory is never
offered, and the memory that covers the instruction's concepts wins over a closer embedding."""

from __future__ import annotations

from policyllm.stages.instruction import parse_slots
from policyllm.stages.memory_intent import memory_contradiction, memory_intent, rank_memories
from policyllm.stages.tuner_result import RetrievedMemory


def memory(id_: str, phrases: list[str], moves: dict | None = None,
           score: float = 0.5) -> RetrievedMemory:
    return RetrievedMemory(id=id_, score=score, text=id_, behaviour="; ".join(phrases),
                           moves=moves or {"qv": "high"})


STOP = memory("stop", ["stop the car", "stand still"], score=0.9)
REVERSE = memory("reverse", ["drive backwards", "reverse the car"],
                 {"v_max": "from_instruction"}, score=0.3)
AWAY = memory("away", ["stay away from the walls"], score=0.8)
CENTRE = memory("centre", ["drive on the centerline", "stay in the middle of the track"],
                score=0.4)
NEAR = memory("near", ["drive near the left or right wall"], score=0.6)
HOLD = memory("hold", ["hold a given speed"], {"v_max": "from_instruction"}, score=0.2)
FAST = memory("fast", ["drive faster", "go fast"], {"v_min": "from_instruction"}, score=0.7)
SLOW = memory("slow", ["reduce the speed"], {"v_max": "from_instruction"}, score=0.6)


def test_a_memory_whose_motion_or_direction_the_instruction_contradicts_is_left_out():
    ranked, excluded = rank_memories("Now retreat", [STOP, REVERSE])
    assert [m.id for m in ranked] == ["reverse"]
    assert "stop" in excluded and "motion" in excluded["stop"]


def test_left_or_right_in_a_memory_fits_either_side():
    assert memory_intent(NEAR).sides == {"both"}
    assert memory_contradiction(parse_slots("hug the left wall"), memory_intent(NEAR)) is None


def test_the_rarer_concept_decides_between_memories_that_each_cover_part():
    ranked, _ = rank_memories("Stay equally far from both walls", [AWAY, NEAR, CENTRE])
    assert [m.id for m in ranked] == ["centre"]


def test_a_number_prefers_the_memory_that_takes_it_with_the_fewest_other_claims():
    ranked, _ = rank_memories("Ok, travel at 3 mps", [FAST, STOP, REVERSE, HOLD])
    assert [m.id for m in ranked] == ["hold"]
    ranked, _ = rank_memories("go faster than 3 m/s", [HOLD, SLOW, FAST])
    assert [m.id for m in ranked] == ["fast"]


def test_without_any_concept_the_similarity_order_stays():
    ranked, excluded = rank_memories("please", [AWAY, CENTRE])
    assert ranked == [AWAY, CENTRE] and excluded == {}
