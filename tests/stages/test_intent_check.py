"""The post-commit intent check: reached, retried with the next memory, bounded, unchecked."""

from __future__ import annotations

import numpy as np
import pytest
from decision_fakes import WordEmbedder, window
from pipeline_fakes import pick

from policyllm.llm import Decision, ScriptedBackend
from policyllm.rag import MemoryStore
from policyllm.rag.memory import Memory
from policyllm.rag.targets import MemoryTargets
from policyllm.sim.registry import get_track
from policyllm.spec import IntentCheckSettings, default_profile
from policyllm.stages.decision import DecisionOutcome
from policyllm.stages.intent_check import MODEL_ATTEMPT, IntentCheck
from policyllm.stages.pipeline import Pipeline
from policyllm.stages.records import CycleRecord
from policyllm.stages.tuner import TunerResult, TunerStage

PROFILE = default_profile()
INSTRUCTION = "Reverse the car slowly"
FORWARD = window(s_speed=2.0)
BACKWARD = window(s_speed=-0.8)


def record(*, committed: bool, chosen: list[str], adhering: bool = False,
           behaviour: str | None = "reverse", status: str | None = None,
           mode: str = "compiled") -> CycleRecord:
    """A finished cycle of INSTRUCTION as the pipeline closes it."""
    decision = Decision(adhering=adhering, action="continue" if adhering else "change",
                        instruction="" if adhering else "Drive backwards slowly",
                        explanation="test")
    outcome = DecisionOutcome(decision=decision, mode=mode, instruction=INSTRUCTION,
                              behaviour=behaviour)
    tuner = TunerResult(instruction=INSTRUCTION, form="levels", top_k=3, current={},
                        chosen=chosen)
    rec = CycleRecord(1, 0.0, "period", INSTRUCTION, decision=outcome, tuner=tuner,
                      committed=committed)
    rec.status = status or ("committed" if committed else "unchanged")
    return rec


def check(**settings) -> IntentCheck:
    """The check over no memories to judge (the attempt logic alone)."""
    intent = IntentCheck(IntentCheckSettings(**settings), PROFILE.behaviours, window_s=2.0,
                         targets=MemoryTargets([], PROFILE.behaviours))
    intent.reset(INSTRUCTION)
    return intent


def kinds(events) -> list[str]:
    return [e.kind for e in events]


def test_a_commit_that_produces_the_behaviour_is_reached():
    intent = check(within_s=4.0)
    assert kinds(intent.after_cycle(10.0, record(committed=True, chosen=["reverse"]))) == [
        "intent_watch"]
    assert not intent.due(11.0)  # the first window wholly after the commit ends at 12 s
    assert intent.due(12.0)
    events = intent.check(12.0, lambda: BACKWARD)
    assert kinds(events) == ["intent_reached"] and intent.state == "reached"
    assert events[0].extra["attempts"] == ["reverse"] and events[0].extra["evidence"]
    assert not intent.due(13.0) and intent.tune


def test_further_commits_of_the_watched_memory_keep_the_attempt_and_its_deadline():
    intent = check(within_s=4.0, max_attempts=2)
    intent.after_cycle(10.0, record(committed=True, chosen=["centerline"]))
    assert intent.after_cycle(12.0, record(committed=True, chosen=["centerline"])) == []
    assert intent.attempts == ["centerline"] and intent.deadline_s == pytest.approx(14.0)
    intent.after_cycle(13.0, record(committed=True, chosen=["other"]))  # the tuner's own pick
    assert intent.attempts == ["centerline", "other"]
    assert intent.after_cycle(14.0, record(committed=True, chosen=["third"])) == []  # none left
    assert kinds(intent.check(17.0, lambda: FORWARD)) == ["intent_not_reached"]


def test_a_memory_that_fails_is_left_out_and_the_next_one_is_watched():
    intent = check(within_s=4.0)
    intent.after_cycle(10.0, record(committed=True, chosen=["reverse_gently"]))
    assert intent.check(12.0, lambda: FORWARD) == []  # not yet: the deadline is at 14 s
    events = intent.check(14.0, lambda: FORWARD)
    assert kinds(events) == ["intent_retry"] and intent.state == "retrying"
    assert intent.excluded == {"reverse_gently"}
    assert "mean s_speed" in events[0].detail  # the failed condition is named
    # the retry cycle commits the next memory: watched as attempt 2
    events = intent.after_cycle(14.1, record(committed=True, chosen=["reverse"]))
    assert kinds(events) == ["intent_watch"] and intent.attempts == ["reverse_gently", "reverse"]
    assert kinds(intent.check(16.1, lambda: BACKWARD)) == ["intent_reached"]


def test_the_attempts_are_bounded_and_then_the_tuner_is_held():
    intent = check(within_s=2.0, max_attempts=2)
    intent.after_cycle(10.0, record(committed=True, chosen=["a"]))
    assert kinds(intent.check(12.0, lambda: FORWARD)) == ["intent_retry"]
    intent.after_cycle(12.1, record(committed=True, chosen=[]))  # no memory left: the model
    assert intent.attempts == ["a", MODEL_ATTEMPT]
    events = intent.check(14.1, lambda: FORWARD)
    assert kinds(events) == ["intent_not_reached"] and "not reached" in events[0].detail
    assert not intent.tune and intent.excluded == {"a"}
    # nothing more happens for this instruction, whatever the cycles do
    assert intent.after_cycle(16.0, record(committed=True, chosen=["b"])) == []
    assert not intent.due(100.0)
    intent.reset("Stop the car")  # a new instruction starts afresh
    assert intent.tune and intent.attempts == [] and intent.excluded == frozenset()


def test_a_retry_that_commits_nothing_counts_as_a_failed_attempt():
    intent = check(within_s=2.0, max_attempts=3)
    intent.after_cycle(10.0, record(committed=True, chosen=["a"]))
    intent.check(12.0, lambda: FORWARD)
    # an in-between cycle that reviewed nothing does not count
    assert intent.after_cycle(12.1, record(committed=False, chosen=[], status="continue")) == []
    events = intent.after_cycle(12.2, record(committed=False, chosen=["b"], status="rejected"))
    assert kinds(events) == ["intent_retry"] and intent.excluded == {"a", "b"}
    events = intent.after_cycle(12.3, record(committed=False, chosen=["c"], status="unchanged"))
    assert kinds(events) == ["intent_not_reached"] and len(intent.attempts) == 3


def test_a_retry_ends_when_the_car_now_does_it_without_a_commit():
    intent = check(within_s=2.0)
    intent.after_cycle(10.0, record(committed=True, chosen=["a"]))
    intent.check(12.0, lambda: FORWARD)
    events = intent.after_cycle(12.5, record(committed=False, chosen=[], adhering=True,
                                             status="continue"))
    assert kinds(events) == ["intent_reached"]


def test_unmatched_instructions_and_other_instructions_are_not_checked():
    intent = check()
    other = record(committed=True, chosen=["a"])
    other.instruction = "Stop the car"
    assert intent.after_cycle(1.0, other) == []
    events = intent.after_cycle(1.0, record(committed=True, chosen=["a"], behaviour=None,
                                            mode="llm"))
    assert kinds(events) == ["intent_unchecked"]
    assert intent.after_cycle(2.0, record(committed=True, chosen=["b"])) == []
    assert check(enabled=False).after_cycle(1.0, record(committed=True, chosen=["a"])) == []


def test_a_behaviour_may_declare_its_own_time():
    library = dict(PROFILE.behaviours)
    library["reverse"] = library["reverse"].model_copy(update={"reached_within_s": 9.0})
    intent = IntentCheck(IntentCheckSettings(within_s=3.0), library, window_s=2.0)
    intent.reset(INSTRUCTION)
    intent.after_cycle(10.0, record(committed=True, chosen=["a"]))
    assert intent.deadline_s == pytest.approx(19.0)


# ----------------------------------------------------------------------------- with the loop
def _memories() -> tuple[MemoryStore, WordEmbedder]:
    """The built-in memories plus one that names the instruction best and does not reverse."""
    embedder = WordEmbedder()
    base = MemoryStore.from_settings(PROFILE.memories, PROFILE.parameters, embedder)
    wrong = Memory("mpc", "reverse_gently", "A high qv tracks the speed tightly.",
                   ("reverse the car slowly",), {"qv": "high"})
    return MemoryStore([*base.memories(), wrong], embedder), embedder


def test_the_tuner_leaves_excluded_memories_out_and_asks_the_model_when_none_is_left():
    memories, _ = _memories()
    backend = ScriptedBackend([pick(proposal={"v_max": "low"})], cycle=True)
    tuner = TunerStage(PROFILE.parameters, backend, settings=PROFILE.tuner, memories=memories,
                       choice_margin=0.05)
    first = tuner.propose(INSTRUCTION)
    assert first.chosen == ["reverse_gently"] and not first.model_called
    second = tuner.propose(INSTRUCTION, exclude={"reverse_gently"})
    assert second.chosen and second.chosen != ["reverse_gently"]
    assert "reverse_gently" not in [m.id for m in second.retrieved]
    assert any("left out" in n for n in second.notes)
    last = tuner.propose(INSTRUCTION, exclude={m.id for m in memories.memories(kind="mpc")})
    assert last.retrieved == [] and last.model_called and len(backend.calls) == 1


@pytest.mark.slow
def test_in_closed_loop_a_memory_that_does_not_reverse_is_replaced_by_the_next_one():
    memories, embedder = _memories()
    profile = PROFILE.model_copy(update={"intent_check": IntentCheckSettings(within_s=5.0)})
    backend = ScriptedBackend([pick(behaviour="reverse")], cycle=True)
    pipe = Pipeline(profile, get_track("oval"), backend, memories=memories, embedder=embedder,
                    decision_cache_dir=False, latency="instant",
                    tuner_options={"choice_margin": 0.05})
    result = pipe.run(16.0, [f"t=2:{INSTRUCTION}"])
    steps = [e for e in result.events if e["kind"].startswith("intent_")]
    assert [e["kind"] for e in steps] == ["intent_watch", "intent_retry", "intent_watch",
                                          "intent_reached"], steps
    assert steps[0]["attempts"] == ["reverse_gently"]
    assert "reverse_gently" in steps[1]["excluded"] and steps[1]["t_s"] >= 2.0 + 5.0
    assert "faster" in steps[1]["contradicting"]  # the built-in memories are judged too
    assert steps[3]["attempts"] == ["reverse_gently", "reverse"]
    commits = [c for c in result.cycles if c.committed]
    assert [c.tuner.chosen for c in commits] == [["reverse_gently"], ["reverse"]]
    assert result.parameters["v_max"] == -1.0
    late = result.trajectory.states["time"] > steps[3]["t_s"] - 1.0
    assert np.mean(result.trajectory.states["v"][late]) < -0.3
    summary = result.summary()
    assert [e["kind"] for e in summary["intent"]] == [e["kind"] for e in steps]


def test_the_drive_summary_counts_model_calls_and_tokens():
    from policyllm.stages.records import DriveResult

    judged = record(committed=False, chosen=[], status="continue")
    judged.decision = judged.decision.model_copy(update={
        "model_calls": 1, "prompt_tokens": 300, "completion_tokens": 20})
    judged.tuner = None
    tuned = record(committed=True, chosen=["reverse"])
    tuned.tuner.prompt_tokens, tuned.tuner.output_tokens = 500, 12
    cached = record(committed=False, chosen=["reverse"])
    cached.tuner.prompt_tokens, cached.tuner.cached = 500, True  # reused: no call
    determined = record(committed=False, chosen=["reverse"])
    determined.tuner.model_called = False
    result = DriveResult(trajectory=None, cycles=[judged, tuned, cached, determined],
                         events=[], parameters={}, deadline_ms=50.0, wall_s=1.0)
    assert result.model_usage() == {"calls": 2, "prompt_tokens": 800, "completion_tokens": 32}


def test_when_no_attempt_reaches_it_the_closest_one_is_named_for_the_fallback():
    intent = check(within_s=2.0, max_attempts=2)
    intent.after_cycle(10.0, record(committed=True, chosen=["near"]))
    intent.check(12.0, lambda: window(s_speed=0.3), {"v_max": 0.5})  # 0.3 m/s + the flag
    intent.after_cycle(12.1, record(committed=True, chosen=["far"]))
    (event,) = intent.check(14.1, lambda: window(s_speed=3.0), {"v_max": 4.0})
    assert event.kind == "intent_not_reached" and "closest attempt (near)" in event.detail
    assert event.extra["fallback"]["values"] == {"v_max": 0.5}
    assert event.extra["fallback"]["shortfall"] == pytest.approx(1.3)


@pytest.mark.slow
def test_in_closed_loop_no_memory_reaches_it_and_the_closest_set_is_restored():
    embedder = WordEmbedder()
    crawl = Memory("mpc", "crawl", "A tiny v_max.", ("reverse the car slowly",), {"v_max": 0.25})
    fast = Memory("mpc", "fast", "The top v_max.", ("reverse the car",), {"v_max": "max"})
    memories = MemoryStore([crawl, fast], embedder)
    profile = PROFILE.model_copy(update={
        "intent_check": IntentCheckSettings(within_s=4.0, max_attempts=2)})
    backend = ScriptedBackend([pick(behaviour="reverse")], cycle=True)
    pipe = Pipeline(profile, get_track("oval"), backend, memories=memories, embedder=embedder,
                    decision_cache_dir=False, latency="instant",
                    tuner_options={"choice_margin": 0.05})
    result = pipe.run(16.0, [f"t=2:{INSTRUCTION}"])
    kinds_seen = [e["kind"] for e in result.events if e["kind"].startswith("intent_")]
    assert kinds_seen == ["intent_watch", "intent_retry", "intent_watch", "intent_not_reached",
                          "intent_fallback"], kinds_seen
    fallback = next(e for e in result.events if e["kind"] == "intent_fallback")
    assert fallback["parameters"]["v_max"] < 0.5  # crawl's set (the guard may have trimmed it)
    assert result.parameters["v_max"] == fallback["parameters"]["v_max"]
    assert "held" in result.summary()["cycle_status"]  # nothing more is proposed
