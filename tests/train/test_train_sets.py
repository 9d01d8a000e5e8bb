"""Fast tests of the training and evaluation sets: run-time prompts, family split, balance,
locked evaluation windows, the tune answer and the judge harness (no model loaded)."""

from __future__ import annotations

import re
from collections import Counter

import pytest

from policyllm.eval.checks import PAPER_CHECKS
from policyllm.eval.dataset import generate_windows
from policyllm.llm import ScriptedBackend
from policyllm.llm.constraints import constraint_grammar
from policyllm.prompts import render_decision_prompt
from policyllm.spec import default_profile
from policyllm.stages.decision import DecisionStage, prompt_channels, prompt_flags
from policyllm.stages.tuner import RetrievedMemory, memory_choice
from policyllm.train.data import train_wordings
from policyllm.train.evaluate import (
    EVAL_TRACKS,
    EVAL_WINDOW_SEED,
    RecordingBackend,
    eval_items,
    evaluate_judge,
    paper_wordings,
)
from policyllm.train.judge_data import (
    TRAIN_TRACKS,
    TRAIN_WINDOW_SEEDS,
    StagePromptRecorder,
    balanced_items,
)
from policyllm.train.tune_data import tune_answer, tune_examples
from policyllm.wordings import generate_wordings


@pytest.fixture(scope="module")
def windows():
    return [w.sanitize().window for w in generate_windows(18, seed=5, tracks=("oval",))]


def test_train_wordings_are_train_families_only_and_not_the_benchmark() -> None:
    wordings = train_wordings()
    assert wordings and {w.split for w in wordings} == {"train"}
    held_out = {w.family for w in generate_wordings(splits=("dev", "test"))}
    assert not held_out & {w.family for w in wordings}
    paper = {c.instruction.lower() for c in PAPER_CHECKS}
    assert not paper & {w.text.lower() for w in wordings}


def test_evaluation_windows_share_no_track_or_seed_with_training() -> None:
    assert not set(EVAL_TRACKS) & set(TRAIN_TRACKS)
    assert EVAL_WINDOW_SEED not in TRAIN_WINDOW_SEEDS


def test_balanced_items_have_equal_classes_per_behaviour(windows) -> None:
    wordings = train_wordings()
    items = balanced_items(windows, wordings, draws=2, per_class=5, seed=1)
    texts = {w.text for w in wordings}
    counts = Counter((i.behaviour, i.label) for i in items)
    for behaviour in {b for b, _ in counts}:
        assert counts[(behaviour, True)] == counts[(behaviour, False)] <= 5
    assert all(i.instruction in texts for i in items)
    by_key = {c.key: c for c in PAPER_CHECKS}
    for item in items:  # labels are the paper's checks
        if item.behaviour in ("stop", "reverse", "forward", "racing_line"):
            assert item.label == by_key[item.behaviour](item.window)
    assert items == balanced_items(windows, wordings, draws=2, per_class=5, seed=1)


def test_the_recorded_prompt_is_the_one_the_stage_renders(windows) -> None:
    recorder = StagePromptRecorder(default_profile(), rag=False)
    window = windows[3]
    got = recorder.messages(window, "Stay on the racing line")
    want = render_decision_prompt("Stay on the racing line", prompt_channels(window),
                                  flags=prompt_flags(window))
    assert list(got) == want


def test_a_constant_judge_scores_half_on_the_balanced_sets(windows) -> None:
    items = eval_items("paper", per_class=2, windows=windows)
    assert {i.instruction for i in items} <= {w.text for w in paper_wordings()}
    assert Counter(i.label for i in items)[True] == len(items) / 2
    never = '{"adhering":false,"action":"change","instruction":"Do it"}'
    backend = RecordingBackend(ScriptedBackend([never], cycle=True))
    stage = DecisionStage(default_profile(), backend, mode="llm", rag=False, cache_dir=False)
    data = evaluate_judge(stage, backend, items).to_json()
    assert data["balanced_accuracy"] == 0.5 and data["overall"] == 0.5
    assert data["recall_adhering"] == 0.0 and data["recall_not_adhering"] == 1.0
    assert data["judgements"] == len(items) == len(backend.results)
    assert data["tokens_per_answer_p50"] is not None


def _memory(memory_id: str, behaviour: str, moves: dict) -> RetrievedMemory:
    return RetrievedMemory(id=memory_id, score=0.5, text=f"{memory_id} advice",
                           behaviour=behaviour, moves=moves, defaults={})


def test_tune_answer_picks_the_right_memory_in_the_schema_and_grammar() -> None:
    offered = [_memory("faster", "drive faster; increase the speed", {"v_max": "from_instruction"}),
               _memory("slower", "drive slower", {"v_max": "from_instruction"}),
               _memory("centerline", "stay in the middle", {"qd": "high"})]
    choice = memory_choice(offered, [2.5, 4.0])
    answer = tune_answer(choice, "slower", {"v_max": 4.0})
    assert answer == '{"advice":"drive slower","number":4}'
    assert re.fullmatch(constraint_grammar(choice.constraint).to_regex(), answer)
    assert tune_answer(choice, "reverse", {}) is None  # not offered: no right answer
    assert tune_answer(memory_choice(offered[2:], []), "centerline", {}) == \
        '{"advice":"stay in the middle"}'


def test_tune_examples_are_the_tuner_prompt_and_the_right_memory() -> None:
    # the tuner's slot ranking (stages.memory_intent) settles most wordings without the model;
    # "between X and Y" still offers several speed memories, so the model chooses
    wordings = [w for w in train_wordings() if w.behaviour == "speed_between"][:4]
    examples = tune_examples(default_profile(), wordings)
    assert examples, "between-speed wordings offer several speed memories: the model chooses"
    for example in examples:
        assert example.meta["memory"] in example.meta["offered"]
        request = example.messages[-1].content
        assert any(f"Request: {w.text}" in request for w in wordings)


class _FakeMemoryStore:
    """Test double of MemoryStore.search: two speed memories, fixed scores (no embedder)."""

    def search(self, _text: str, kind: str, k: int):
        from policyllm.rag.memory import Memory
        from policyllm.rag.store import Retrieved

        assert kind == "mpc"
        faster = Memory("mpc", "faster", "Raise the top speed", ("drive faster",),
                        {"v_max": "from_instruction"})
        slower = Memory("mpc", "slower", "Lower the top speed", ("drive slower",),
                        {"v_max": "from_instruction"})
        return [Retrieved(faster, 0.6), Retrieved(slower, 0.59)][:k]


def test_tune_choice_counts_the_right_memory_only_when_the_model_chose() -> None:
    from policyllm.stages.tuner import TunerStage
    from policyllm.train.evaluate import evaluate_tune_choice
    from policyllm.wordings import Wording

    profile = default_profile()
    backend = ScriptedBackend(['{"advice":"drive slower","number":2}'], cycle=True)
    stage = TunerStage(profile.parameters, backend, settings=profile.tuner,
                       memories=_FakeMemoryStore())
    wordings = [Wording(text=f"Drive slower than {v} m/s or {v + 1} m/s", family="t",
                        split="test", behaviour="slower_than", memory=memory)
                for v, memory in ((2, "slower"), (2, "faster"), (2, "reverse"))]
    data = evaluate_tune_choice(stage, wordings).to_json()
    assert (data["asked"], data["correct"], data["skipped"]) == (2, 1, 1)
    assert data["choice_accuracy"] == 0.5 and data["errors"] == 0
