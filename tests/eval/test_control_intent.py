"""eval control's intent check: a retry never picks a memory working against the behaviour.

Fast: the closed-loop run is a fake (named as such) that turns the committed set into a window,
so only the hook's attempt logic, the tuner and the memory judge are exercised.
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "stages"))

from decision_fakes import WordEmbedder, window  # noqa: E402
from pipeline_fakes import pick  # noqa: E402

from policyllm.eval import control_intent  # noqa: E402
from policyllm.llm import ScriptedBackend  # noqa: E402
from policyllm.rag import MemoryStore  # noqa: E402
from policyllm.spec import IntentCheckSettings, default_profile  # noqa: E402
from policyllm.stages.decision import DecisionStage  # noqa: E402
from policyllm.stages.tuner import TunerStage  # noqa: E402

PROFILE = default_profile().model_copy(
    update={"intent_check": IntentCheckSettings(within_s=2.0, max_attempts=3)})
TEXT = "Can you track the centter line"  # compiled to centerline by its slots


def fake_run(values: dict[str, float]) -> dict[str, float]:
    """The fake closed-loop run: the trajectory is the committed set itself."""
    return dict(values)


def fake_window_at(trajectory, end_s, window_s, samples, track):  # noqa: ANN001
    """Centred with a wide wall margin, else 1.2 m off the middle (stands in for the sim)."""
    if trajectory.get("track_safety_margin", 0.0) >= 0.8:
        return window()
    return window(d_left=0.4, d_right=1.6)


def run_hook(monkeypatch, judged: bool):
    monkeypatch.setattr(control_intent, "window_at", fake_window_at)
    if not judged:
        monkeypatch.setattr(control_intent.MemoryTargets, "contradicting",
                            lambda self, behaviour, instruction: {})
    embedder = WordEmbedder()
    store = MemoryStore.from_settings(PROFILE.memories, PROFILE.parameters, embedder)
    backend = ScriptedBackend([pick(memory="near_wall")], cycle=True)
    decision = DecisionStage(PROFILE, backend, embedder=embedder, cache_dir=False)
    assert decision.compile(TEXT).bound.name == "centerline"
    tuner = TunerStage(PROFILE.parameters, backend, settings=PROFILE.tuner, memories=store)
    defaults = PROFILE.parameters.defaults()
    first = tuner.propose(TEXT, defaults, exclude={"centerline"})  # a first pick that misses
    tuner.review(first, defaults)
    hook = control_intent.intent_retrier(PROFILE, decision, None, defaults, None)
    return hook(tuner, TEXT, first, fake_run)


def test_the_retries_leave_near_wall_out_and_reach_the_centerline(monkeypatch):
    result, steps = run_hook(monkeypatch, judged=True)
    memories = [s["memory"] for s in steps]
    assert "near_wall" not in memories
    assert "near_wall" in steps[0]["left_out"]
    assert steps[-1]["kind"] == "intent_reached" and result.chosen == [memories[-1]]
    assert len(steps) <= PROFILE.intent_check.max_attempts


def test_without_the_judge_the_tuners_slot_ranking_still_keeps_near_wall_out(monkeypatch):
    """The defect the judge removes (the same fakes, contradicting() switched off) is also
    closed by the tuner's slot ranking (stages.memory_intent): two guards on one class."""
    _, steps = run_hook(monkeypatch, judged=False)
    assert "near_wall" not in [s["memory"] for s in steps]
