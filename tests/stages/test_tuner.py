"""The tuner stage: retrieval, both proposal forms, the guard, failures (scripted backends)."""

from __future__ import annotations

import json

import pytest
from decision_fakes import WordEmbedder
from pipeline_fakes import pick

from policyllm.guard import FeasibilityContext, Guard, ParameterStore
from policyllm.llm import ScriptedBackend
from policyllm.rag import EmbedderUnavailable, MemoryStore
from policyllm.spec import default_profile
from policyllm.stages.tuner import RetrievedMemory, TunerStage, memory_choice

PROFILE = default_profile()
SPACE = PROFILE.parameters


@pytest.fixture(scope="module")
def memories() -> MemoryStore:
    return MemoryStore.from_settings(PROFILE.memories, SPACE, WordEmbedder())


def stage(outputs, memories=None, **kwargs) -> TunerStage:
    backend = ScriptedBackend(outputs if isinstance(outputs, list) else [outputs], cycle=True)
    return TunerStage(SPACE, backend, settings=PROFILE.tuner, memories=memories, **kwargs)


def test_levels_form_picks_a_memory_and_copies_the_number(memories):
    tuner = stage(pick(memory="reference_speed"), memories, choice_margin=1.0)
    store = ParameterStore(tuner.guard)
    result = tuner.run("Hold a target velocity of 1.25 m/s", store)
    assert "reference_speed" in [m.id for m in result.retrieved]
    assert all(m.score == pytest.approx(m.score) and -1 <= m.score <= 1 for m in result.retrieved)
    assert result.parsed["number"] == 1.25
    assert result.chosen == ["reference_speed"]
    # the memory's moves: v_max from the instruction, qv at its "high" level
    assert result.proposal == {"v_max": 1.25, "qv": SPACE.parameters["qv"].levels["high"]}
    assert result.status == "committed" and result.committed
    assert store.values["v_max"] == 1.25 and store.version == 1
    assert result.diff() == {"qv": (2.0, 10.0), "v_max": (4.0, 1.25)}
    json.dumps(result.to_dict())  # the audit log can write it


def test_memory_choice_offers_the_phrases_of_the_offered_memories_and_the_numbers():
    retrieved = [
        RetrievedMemory("reverse", 0.9, "t", "drive backwards; back up",
                        {"v_max": "from_instruction"}),
        RetrievedMemory("stop", 0.5, "t", "stop the car", {"v_max": 0.25}),
    ]
    choice = memory_choice(retrieved, [-1.0, 2.5])
    props = choice.constraint.schema["properties"]
    assert props["advice"]["enum"] == ["drive backwards", "back up", "stop the car"]
    assert choice.owners["back up"] == "reverse" and choice.owners["stop the car"] == "stop"
    assert props["number"]["enum"] == [-1, 2.5]
    assert choice.constraint.schema["required"] == ["advice", "number"]
    assert choice.determined() is None
    no_numbers = memory_choice(retrieved, [])
    assert "number" not in no_numbers.constraint.schema["properties"]
    single = memory_choice(retrieved[:1], [-1.0])
    assert single.determined() == {"advice": "drive backwards", "number": -1.0}
    with pytest.raises(ValueError):
        memory_choice([], [1.0])


def test_a_clear_winner_is_offered_alone_and_needs_no_model_call(memories):
    backend = ScriptedBackend(["not used"])
    tuner = TunerStage(SPACE, backend, settings=PROFILE.tuner, memories=memories,
                       choice_margin=0.0)
    result = tuner.run("Reverse the car at -1 m/s")
    assert result.offered == [result.retrieved[0].id] and not result.model_called
    assert not backend.calls and result.raw_output is None
    assert result.chosen == result.offered


def test_a_move_that_needs_a_number_the_instruction_lacks_is_skipped_and_noted(memories):
    tuner = stage(pick(memory="slower"), memories, choice_margin=1.0)
    result = tuner.run("Please slow down a bit")
    assert result.chosen == ["slower"]
    assert "v_max" not in result.proposal
    assert any("v_max" in n and "none" in n for n in result.notes)
    assert result.proposal["a_max"] == SPACE.parameters["a_max"].levels["low"]


def test_levels_form_without_memories_takes_level_names_per_parameter():
    tuner = stage('{"qn":"high","v_max":3.0}', memories=None)
    result = tuner.run("Follow the racing line closely")
    assert result.retrieved == [] and result.chosen == []
    assert result.proposal == {"qn": SPACE.parameters["qn"].levels["high"], "v_max": 3.0}
    assert result.status == "reviewed" and not result.committed
    # the prompt holds the parameter table and the worked examples, the request last
    user = result.prompt[-1].content
    assert "track_safety_margin [m] 0..1" in user and "Examples:" in user
    assert user.rstrip().endswith("Request: Follow the racing line closely")


def test_numeric_form_and_a_guard_change_is_explained(memories):
    # v_min 3 and v_max 3 break "v_min + 0.5 <= v_max": the guard projects and says why
    tuner = stage('{"v_min":3.0,"v_max":3.0}', memories, form="numeric")
    result = tuner.run("Drive at exactly 3 m/s")
    assert result.form == "numeric" and result.retrieved  # memories go in as advice
    assert result.verdict is not None and result.verdict.status == "modified"
    committed = result.verdict.committed
    assert committed["v_min"] + 0.5 <= committed["v_max"] + 1e-9
    lines = result.explanation()
    assert any("v_min" in line or "v_max" in line for line in lines)
    assert any("relation" in line or "satisfy" in line for line in lines)
    assert result.to_dict()["guard_explanation"] == lines


def test_feasibility_context_trims_a_margin_wider_than_the_track(memories):
    tuner = stage(pick(memory="centerline"), memories)
    context = FeasibilityContext(speed_mps=2.0, lateral_offset_m=0.0, half_width_left_m=0.5,
                                 half_width_right_m=0.5)
    result = tuner.run("Drive on the centerline", SPACE.defaults(), context)
    assert result.proposal["track_safety_margin"] == SPACE.parameters["track_safety_margin"].max
    assert result.verdict.accepted
    assert result.verdict.committed["track_safety_margin"] <= 0.5 + 1e-9
    assert result.explanation()  # the repair is explained


def test_junk_output_commits_nothing():
    tuner = stage("this is not json", memories=None)  # no memory to pick: the model answers
    store = ParameterStore(tuner.guard)
    result = tuner.run("Drive on the centerline", store)
    assert result.status == "error" and result.error_kind in ("constraint", "parse")
    assert result.raw_output == "this is not json"
    assert store.version == 0 and dict(store.values) == SPACE.defaults()


def test_timeout_commits_nothing():
    backend = ScriptedBackend(['{"v_max":1.0}'], delay_s=5.0)
    settings = PROFILE.tuner.model_copy(update={"timeout_s": 0.05})
    tuner = TunerStage(SPACE, backend, settings=settings)
    store = ParameterStore(tuner.guard)
    result = tuner.run("Drive slower", store)
    assert result.error_kind == "timeout" and not result.committed
    assert store.version == 0


class _BrokenMemories:
    def search(self, query, kind=None, k=3):
        raise EmbedderUnavailable("no model files")


def test_retrieval_failure_falls_back_to_no_memories_once():
    tuner = stage('{"v_max":2.0}', _BrokenMemories())
    first = tuner.run("Drive slower than 2 m/s")
    assert first.retrieval_error is not None and "no model files" in first.retrieval_error
    assert first.retrieved == [] and first.proposal == {"v_max": 2.0}
    second = tuner.run("Drive slower than 2 m/s")
    assert second.retrieval_error == first.retrieval_error


def test_guard_of_another_space_is_refused():
    other = PROFILE.model_copy(deep=True).parameters.model_copy(
        update={"relations": ["v_min + 1.0 <= v_max"]})
    with pytest.raises(ValueError):
        TunerStage(SPACE, ScriptedBackend(["{}"]), guard=Guard(other))


@pytest.mark.parametrize(("instruction", "v_max"), [
    ("Reverse the vehicle", -1.0),  # no number: the reverse memory's declared default
    ("Back up at 0.5 m/s", -0.5),  # a positive number in a reverse memory drives backwards
    ("Reverse at -1.5 m/s", -1.5),
])
def test_reverse_without_a_number_takes_the_memory_default(memories, instruction, v_max):
    tuner = stage(pick(memory="reverse"), memories, choice_margin=1.0)
    store = ParameterStore(tuner.guard)
    result = tuner.run(instruction, store)
    assert result.chosen == ["reverse"]
    assert result.proposal["v_max"] == v_max and result.proposal["v_min"] < v_max
    assert result.committed and store.values["v_max"] == pytest.approx(v_max)
