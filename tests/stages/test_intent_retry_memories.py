"""A retry of the intent check never picks a memory that works against the compiled behaviour."""

from __future__ import annotations

from decision_fakes import WordEmbedder, window
from pipeline_fakes import pick

from policyllm.llm import Decision, ScriptedBackend
from policyllm.rag import MemoryStore
from policyllm.rag.memory import Memory
from policyllm.rag.targets import MemoryTargets
from policyllm.spec import IntentCheckSettings, default_profile
from policyllm.stages.decision import DecisionOutcome
from policyllm.stages.intent_check import IntentCheck
from policyllm.stages.records import CycleRecord
from policyllm.stages.tuner import TunerResult, TunerStage

PROFILE = default_profile()
CENTERLINE = "Can you track the centter line"  # a dev-split typo that retrieved racing_line
OFF_CENTER = window(d_left=0.4, d_right=1.6)  # driving, 1.2 m nearer the left wall


def commit(instruction: str, behaviour: str, chosen: str) -> CycleRecord:
    """A committed cycle of ``instruction`` compiled to ``behaviour`` (the fake pipeline's)."""
    decision = Decision(adhering=False, action="change", instruction="x", explanation="test")
    outcome = DecisionOutcome(decision=decision, mode="compiled", instruction=instruction,
                              behaviour=behaviour)
    tuner = TunerResult(instruction=instruction, form="levels", top_k=3, current={},
                        chosen=[chosen])
    record = CycleRecord(1, 0.0, "period", instruction, decision=outcome, tuner=tuner,
                         committed=True)
    record.status = "committed"
    return record


def failed_once(instruction: str, behaviour: str, chosen: str, miss) -> IntentCheck:
    """An intent check (built-in memories judged) whose first attempt ``chosen`` missed."""
    intent = IntentCheck(IntentCheckSettings(within_s=2.0, max_attempts=3), PROFILE.behaviours,
                         window_s=2.0)
    intent.reset(instruction)
    intent.after_cycle(10.0, commit(instruction, behaviour, chosen))
    assert intent.excluded == frozenset()  # nothing is left out before a retry
    (event,) = intent.check(12.0, lambda: miss)
    assert event.kind == "intent_retry"
    return intent


def test_a_centerline_retry_leaves_the_wall_hugging_memory_out_and_says_why():
    intent = failed_once(CENTERLINE, "centerline", "racing_line", OFF_CENTER)
    assert intent.failed == {"racing_line"}
    assert {"racing_line", "near_wall"} <= intent.excluded
    assert "centerline" not in intent.excluded and "wall_safety_margin" not in intent.excluded
    assert "track_safety_margin" in intent.contradicting["near_wall"]


def test_the_retry_event_names_what_is_left_out():
    intent = IntentCheck(IntentCheckSettings(within_s=2.0), PROFILE.behaviours, window_s=2.0)
    intent.reset(CENTERLINE)
    intent.after_cycle(10.0, commit(CENTERLINE, "centerline", "racing_line"))
    (event,) = intent.check(12.0, lambda: OFF_CENTER)
    assert "near_wall" in event.detail and "working against centerline" in event.detail
    assert "near_wall" in event.extra["contradicting"] and "near_wall" in event.extra["excluded"]


def test_with_the_tuner_the_retry_cannot_pick_near_wall_any_more():
    """The defect, with the fake embedder: the retry's query (the centerline correction)
    used to offer near_wall, and a model that likes it picked it; with the contradicting
    memories left out it is not even offered (the tuner's own slot ranking,
    stages.memory_intent, now sets it aside as well)."""
    intent = failed_once(CENTERLINE, "centerline", "racing_line", OFF_CENTER)
    store = MemoryStore.from_settings(PROFILE.memories, PROFILE.parameters, WordEmbedder())
    tuner = TunerStage(PROFILE.parameters, ScriptedBackend([pick(memory="near_wall")],
                                                           cycle=True),
                       settings=PROFILE.tuner, memories=store)
    after = tuner.propose(CENTERLINE, exclude=intent.excluded, query=intent.query)
    assert "near_wall" not in [m.id for m in after.retrieved] + after.offered
    assert after.chosen and after.chosen[0] in {"centerline", "wall_safety_margin"}


def test_a_reverse_retry_leaves_the_forward_memories_out():
    intent = failed_once("Reverse the car slowly", "reverse", "smooth", window(s_speed=1.0))
    assert {"faster", "drive_normally", "stop"} <= intent.excluded
    assert "reverse" not in intent.excluded


def test_a_given_judge_is_used():
    own = Memory("mpc", "hug", "A small gap.", ("hug the wall",), {"track_safety_margin": "low"})
    mine = Memory("mpc", "middle", "Big gap.", ("stay in the middle",),
                  {"track_safety_margin": "high"})
    targets = MemoryTargets([own, mine], PROFILE.behaviours, PROFILE.parameters)
    intent = IntentCheck(IntentCheckSettings(within_s=2.0), PROFILE.behaviours, window_s=2.0,
                         targets=targets)
    intent.reset(CENTERLINE)
    intent.after_cycle(10.0, commit(CENTERLINE, "centerline", "other"))
    intent.check(12.0, lambda: OFF_CENTER)
    assert intent.excluded == {"other", "hug"}
