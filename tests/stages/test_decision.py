"""The decision stage in both modes, with the scripted backend and a word-hashing embedder."""

from __future__ import annotations

import json
import logging
import math

import pytest
from decision_fakes import WordEmbedder, choose, first_choice, window, without_intents

from policyllm.llm import BackendTimeout, Decision, GrammarConstraint, ScriptedBackend
from policyllm.spec import default_profile
from policyllm.stages.decision import DecisionOutcome, DecisionStage, numbers_in

ADHERING = '{"adhering":true,"action":"continue","instruction":""}'
CHANGE = '{"adhering":false,"action":"change","instruction":"Stop the car now"}'


@pytest.fixture(scope="module")
def embedder() -> WordEmbedder:
    return WordEmbedder()


@pytest.fixture()
def profile():
    """Retrieval and the model's choice are tested on the library without slot intents (the
    slot path is tested in test_compile.py)."""
    return without_intents(default_profile())


def stage(profile, replies, embedder, margin: float | None = 2.0, **kw
          ) -> tuple[DecisionStage, ScriptedBackend]:
    """A stage over the scripted backend; ``margin`` 2.0 (default here) always offers the
    top_k candidates to the model, None keeps the profile's choice_margin."""
    if margin is not None:
        decision = profile.decision.model_copy(update={"choice_margin": margin})
        profile = profile.model_copy(update={"decision": decision})
    backend = ScriptedBackend(replies, cycle=True)
    kw.setdefault("cache_dir", False)
    return DecisionStage(profile, backend, embedder=embedder, **kw), backend


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("Drive faster than 3 m/s", [3.0]),
        ("Go above 4.5m/s", [4.5]),
        ("between 2 and 4 m/s", [2.0, 4.0]),
        ("2-4 m/s", [2.0, 4.0]),
        ("reverse at -1 m/s", [-1.0]),
        ("faster than three m/s", [3.0]),
        ("Oscillate!", []),
        ("drive at .5 m/s, not 0.5 again", [0.5]),
        ("v2 speed", [2.0]),
    ],
)
def test_numbers_are_read_from_the_instruction(text, expected) -> None:
    assert numbers_in(text) == expected


# --- compiled mode --------------------------------------------------------------------------
def test_compiled_mode_makes_one_model_call_per_instruction(profile, embedder) -> None:
    st, backend = stage(profile, [choose("faster_than")], embedder)
    slow, fast = window(s_speed=2.1), window(s_speed=3.5)
    outcomes = [st.decide(w, "Drive faster than 3 m/s") for w in [slow, fast, slow, fast]]
    assert len(backend.calls) == 1
    assert [o.model_calls for o in outcomes] == [1, 0, 0, 0]
    assert [o.decision.adhering for o in outcomes] == [False, True, False, True]
    first = outcomes[0]
    assert first.mode == "compiled" and first.behaviour == "faster_than"
    assert first.values == {"speed": 3.0}
    assert first.decision.action == "change"
    assert first.decision.instruction == "Drive faster than 3 m/s (now mean s_speed 2.10 m/s)"
    assert first.failed[0].condition == "mean(s_speed) > 3" and first.failed[0].margin < 0
    assert outcomes[1].decision == Decision(adhering=True, action="continue", instruction="",
                                            explanation="all conditions hold")


def test_the_choice_schema_is_built_per_call_and_bounded(profile, embedder) -> None:
    st, backend = stage(profile, [choose("speed_between")], embedder)
    st.decide(window(s_speed=3.0), "Keep the speed between 2 and 4 m/s")
    schema = backend.calls[0].constraint.schema
    props = schema["properties"]
    assert "speed between" in props["behaviour"]["enum"]
    assert len(props["behaviour"]["enum"]) <= profile.decision.top_k
    assert props["words"]["const"] == "keep the speed between 2 and 4 m/s"
    assert props["low"]["enum"] == [2, 4] and props["high"]["enum"] == [2, 4]
    assert schema["additionalProperties"] is False
    # nothing is free text: numbers can only be copied from the instruction
    assert all("enum" in v or "const" in v for v in props.values())
    user = backend.calls[0].prompt[-1].content
    assert user.rstrip().endswith("Instruction: Keep the speed between 2 and 4 m/s\nAnswer:")
    assert "Examples:" in user  # RAG on: worked examples of the candidates
    assert '"behaviour":"speed between","low":2,"high":4' in user


def test_out_of_order_numbers_are_sorted(profile, embedder) -> None:
    def reply(prompt, constraint):
        words = constraint.schema["properties"]["words"]["const"]
        extra = ',"speed":2' if "speed" in constraint.schema["properties"] else ""
        return f'{{"words":"{words}","behaviour":"speed between","low":4,"high":2{extra}}}'

    st, _ = stage(profile, [reply], embedder)
    outcome = st.decide(window(s_speed=3.0), "Keep the speed between 2 and 4 m/s")
    assert outcome.values == {"low": 2.0, "high": 4.0} and outcome.decision.adhering


def test_behaviours_needing_numbers_are_not_offered_without_numbers(profile, embedder) -> None:
    st, backend = stage(profile, [first_choice], embedder)
    st.decide(window(), "Drive on the racing line")
    names = backend.calls[0].constraint.schema["properties"]["behaviour"]["enum"]
    assert not {"faster than", "slower than", "speed between"} & set(names)
    assert list(backend.calls[0].constraint.schema["properties"]) == ["words", "behaviour"]


def test_without_rag_every_fitting_behaviour_is_offered_without_examples(profile,
                                                                          embedder) -> None:
    st, backend = stage(profile, [choose("stop")], embedder, rag=False)
    outcome = st.decide(window(s_speed=0.0), "Don't move")
    names = backend.calls[0].constraint.schema["properties"]["behaviour"]["enum"]
    assert set(names) == {n.replace("_", " ") for n, b in profile.behaviours.items()
                          if not b.parameters}
    assert "Examples:" not in backend.calls[0].prompt[-1].content
    assert outcome.decision.adhering and outcome.behaviour == "stop"


def test_a_clear_retrieval_winner_needs_no_model_call(profile, embedder) -> None:
    st, backend = stage(profile, [first_choice], embedder, margin=None)
    outcome = st.decide(window(), "Zig-zag across the track")  # an example of oscillate
    assert outcome.behaviour == "oscillate" and outcome.model_calls == 0
    assert backend.calls == []
    assert st.compile("Zig-zag across the track").spec.how == "clear_match"


def test_close_candidates_go_to_the_model(profile, embedder) -> None:
    st, backend = stage(profile, [choose("right_wall")], embedder, margin=None)
    outcome = st.decide(window(d_right=0.3, d_left=1.7), "Hug a wall")
    offered = backend.calls[0].constraint.schema["properties"]["behaviour"]["enum"]
    assert {"left wall", "right wall"} <= set(offered)
    assert outcome.behaviour == "right_wall" and outcome.decision.adhering
    assert st.compile("Hug a wall").spec.how == "model"


def test_retrieval_weighs_shared_words_against_antonyms(profile, embedder) -> None:
    st, _ = stage(profile, [first_choice], embedder)
    ranked = dict(st.rank("Go quicker than 3 m/s, faster"))
    assert ranked["faster_than"] > ranked["slower_than"]


def test_no_match_falls_back_to_model_judgement(profile, embedder) -> None:
    st, backend = stage(profile, [CHANGE], embedder)
    outcome = st.decide(window(), "Sing lullabies loudly")
    assert outcome.mode == "llm" and outcome.behaviour is None
    assert "no behaviour matches" in outcome.fallback
    assert isinstance(backend.calls[0].constraint, GrammarConstraint)
    assert outcome.decision.instruction == "Stop the car now"


def test_a_model_error_while_compiling_binds_nothing(profile, embedder, caplog) -> None:
    st, _ = stage(profile, ["not json at all"], embedder)
    with caplog.at_level(logging.INFO):
        outcome = st.decide(window(s_speed=0.0), "Stop the car")
    # never the nearest behaviour: unmatched, then judged by the (failing) model -> continue
    assert outcome.behaviour is None and outcome.mode == "llm"
    assert st.compile("Stop the car").spec.how == "no_match"
    assert "model failed" in st.compile("Stop the car").spec.note
    assert "no behaviour matches" in caplog.text and st.stats.unmatched == 1


def test_values_outside_the_declared_range_are_judged_by_the_model(profile, embedder) -> None:
    st, backend = stage(profile, [choose("faster_than"), ADHERING], embedder)
    outcome = st.decide(window(), "Go faster than 50 m/s")
    assert outcome.mode == "llm" and outcome.decision.adhering
    assert len(backend.calls) == 2


# --- the spec cache ---------------------------------------------------------------------------
def test_compiled_specs_are_cached_on_disk(profile, embedder, tmp_path) -> None:
    first, backend_a = stage(profile, [choose("left_wall")], embedder, cache_dir=tmp_path)
    first.decide(window(d_left=0.3), "Hug the left wall")
    assert len(backend_a.calls) == 1
    files = list(tmp_path.glob("*.json"))
    assert len(files) == 1 and json.loads(files[0].read_text())["behaviour"] == "left_wall"
    second, backend_b = stage(profile, [choose("stop")], embedder, cache_dir=tmp_path)
    outcome = second.decide(window(d_left=0.3), "  hug the LEFT wall ")  # same after normalising
    assert backend_b.calls == [] and outcome.behaviour == "left_wall" and outcome.model_calls == 0
    assert second.cache.hits_disk == 1
    # a different retrieval setting is a different key: compiled again
    third, backend_c = stage(profile, [choose("left_wall")], embedder, cache_dir=tmp_path,
                             rag=False)
    third.decide(window(), "Hug the left wall")
    assert len(backend_c.calls) == 1


def test_a_corrupt_cache_file_is_ignored(profile, embedder, tmp_path, caplog) -> None:
    first, _ = stage(profile, [choose("stop")], embedder, cache_dir=tmp_path)
    first.decide(window(), "Stop the car")
    (path,) = tmp_path.glob("*.json")
    path.write_text("{broken")
    second, backend = stage(profile, [choose("stop")], embedder, cache_dir=tmp_path)
    with caplog.at_level(logging.WARNING):
        second.decide(window(), "Stop the car")
    assert len(backend.calls) == 1 and "unreadable" in caplog.text


def test_the_memory_cache_is_an_lru(profile, embedder) -> None:
    st, _ = stage(profile, [first_choice], embedder)
    st.cache.size = 2
    for text in ("Stop the car", "Hug the left wall", "Drive backwards", "Stop the car"):
        st.decide(window(), text)
    assert st.cache.misses == 4  # the first instruction was evicted before it came back
    assert st.stats.compile_calls == 4


# --- llm mode ---------------------------------------------------------------------------------
def test_llm_mode_judges_every_window_with_the_model(profile, embedder) -> None:
    class Hints:
        def search(self, query, kind, k):
            assert kind == "hints"
            return ["Below 0.1 m/s the car is stopped."]

    backend = ScriptedBackend([CHANGE, ADHERING])
    st = DecisionStage(profile, backend, mode="llm", embedder=embedder, memory_store=Hints(),
                       cache_dir=False)
    a = st.decide(window(), "Don't move")
    b = st.decide(window(s_speed=0.0), "Don't move")
    assert (a.decision.adhering, b.decision.adhering) == (False, True)
    assert a.mode == b.mode == "llm" and a.model_calls == b.model_calls == 1
    user = backend.calls[0].prompt[-1].content
    assert "Instruction: Don't move" in user and "s_speed 2," in user
    assert "Below 0.1 m/s the car is stopped." in user


def test_llm_mode_shows_the_racing_line_offset_as_d_pos(profile, embedder) -> None:
    backend = ScriptedBackend([ADHERING])
    st = DecisionStage(profile, backend, mode="llm", rag=False, cache_dir=False)
    w = window(d_pos=0.9, d_race=[0.1] * 6)
    st.decide(w, "Drive on the racing line")
    user = backend.calls[0].prompt[-1].content
    assert "d_pos 0.1, min 0.1, max 0.1," in user and "0.9" not in user


def test_a_model_failure_in_llm_mode_keeps_the_parameters(profile, embedder, caplog) -> None:
    backend = ScriptedBackend([ADHERING], delay_s=0.2)
    st = DecisionStage(profile, backend, mode="llm", rag=False, cache_dir=False)
    st.settings = st.settings.model_copy(update={"timeout_s": 0.05})
    with caplog.at_level(logging.WARNING):
        outcome = st.decide(window(), "Don't move")
    assert outcome.decision.action == "continue" and "BackendTimeout" in outcome.fallback
    assert BackendTimeout.__name__ in caplog.text


# --- both modes -------------------------------------------------------------------------------
@pytest.mark.parametrize("mode", ["compiled", "llm"])
def test_both_modes_return_the_same_typed_outcome(profile, embedder, mode) -> None:
    replies = [choose("stop")] if mode == "compiled" else [CHANGE]
    st, _ = stage(profile, replies, embedder, mode=mode)
    outcome = st.decide(window(), "Don't move")
    assert isinstance(outcome, DecisionOutcome) and isinstance(outcome.decision, Decision)
    assert outcome.decision.adhering is False and outcome.decision.action == "change"
    again = DecisionOutcome.model_validate_json(outcome.model_dump_json())
    assert again == outcome


@pytest.mark.parametrize("mode", ["compiled", "llm"])
def test_an_unusable_window_never_asks_for_a_change(profile, embedder, mode) -> None:
    st, backend = stage(profile, [choose("stop"), CHANGE], embedder, mode=mode)
    nan = math.nan
    bad = window(s_speed=[nan, nan, nan, nan, nan, 2.0])
    outcome = st.decide(bad, "Don't move")
    assert outcome.decision.action == "continue"
    assert outcome.fallback.startswith("state window unusable")
    assert backend.calls == []


def test_nan_samples_are_dropped_before_judging(profile, embedder) -> None:
    st, _ = stage(profile, [choose("stop")], embedder)
    w = window(s_speed=[0.0, 0.0, math.inf, 0.0, 0.0, 0.0])
    outcome = st.decide(w, "Don't move")
    assert outcome.dropped_samples == [2] and outcome.window_samples == 5
    assert outcome.decision.adhering


def _with_reverse_example(profile, example: str):
    reverse = profile.behaviours["reverse"]
    behaviours = dict(profile.behaviours)
    behaviours["reverse"] = reverse.model_copy(update={"examples": [*reverse.examples, example]})
    return profile.model_copy(update={"behaviours": behaviours})


def test_a_motion_only_match_needs_retrieval_to_confirm_unread_words(embedder) -> None:
    # "tailwise" is no grammar word: the slots only read "move", which selects the catch-all
    # forward behaviour; retrieval finds the word in a reverse example, so nothing is bound
    profile = _with_reverse_example(default_profile(), "Travel tailwise along the track")
    st, _ = stage(profile, [first_choice], embedder, margin=None)
    doubtful = st.compile("Move tailwise along the track").spec
    assert doubtful.behaviour is None and doubtful.how == "no_match"
    assert "tailwise" in doubtful.note and "reverse" in doubtful.note
    assert st.compile("Keep moving").spec.behaviour == "forward"  # nothing unread
    plain, _ = stage(profile, [first_choice], embedder, margin=None, rag=False)
    assert plain.compile("Move tailwise along the track").spec.behaviour == "forward"  # no RAG
