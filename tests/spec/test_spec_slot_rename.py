"""The parameter space is the one source of names: rename a parameter in a copy of the space and
the prompt, the schema, the guard (feasibility included) and the MPC all follow."""

from __future__ import annotations

import json

import numpy as np
import pytest

from policyllm.guard import FeasibilityContext, Guard, check_feasibility
from policyllm.llm.outputs import proposal_json_schema
from policyllm.mpc import KinematicMPC
from policyllm.prompts.render import render_parameter_table
from policyllm.sim import StartPose, Vehicle, get_track
from policyllm.spec import MPCSettings, ParameterSpace, SpecError, builtin_parameter_space


def renamed_space(old: str, new: str, also: tuple[str, str]) -> ParameterSpace:
    """A copy of the built-in space with two parameters renamed (slots kept)."""
    renames = dict([(old, new), also])
    data = builtin_parameter_space().model_dump(mode="json")
    data["parameters"] = {renames.get(k, k): v for k, v in data["parameters"].items()}
    relations = data["relations"]
    for a, b in renames.items():
        relations = [r.replace(a, b) for r in relations]
    data["relations"] = relations
    return ParameterSpace.model_validate(data)


@pytest.fixture(scope="module")
def space() -> ParameterSpace:
    return renamed_space("v_max", "top_speed", also=("track_safety_margin", "wall_gap"))


def test_the_renamed_space_binds_the_same_slots(space) -> None:
    assert space.slot("speed_upper") == "top_speed"
    assert space.slot("wall_margin") == "wall_gap"
    assert "v_max" not in space.names and "track_safety_margin" not in space.names


def test_prompt_and_schema_follow(space) -> None:
    table = "\n".join(render_parameter_table(space))
    assert "top_speed" in table and "wall_gap" in table
    assert "v_max" not in table and "track_safety_margin" not in table
    for form in ("numeric", "levels"):
        text = json.dumps(proposal_json_schema(space, form))
        assert "top_speed" in text and "v_max" not in text


def test_guard_and_feasibility_follow(space) -> None:
    guard = Guard(space)
    verdict = guard.review({"top_speed": 2.5, "v_max": 1.0}, space.defaults())
    assert verdict.committed["top_speed"] == 2.5
    assert "v_max" in verdict.dropped  # the old name is now an unknown key
    # feasibility reads the bound through the slot: braking from 8 m/s at accel_lower -1
    # cannot reach top_speed 2 within the 2 s horizon, so the guard repairs the set
    context = FeasibilityContext(speed_mps=8.0, lateral_offset_m=0.0, half_width_left_m=1.0,
                                 half_width_right_m=1.0)
    values = {**space.defaults(), "a_min": -1.0, "top_speed": 2.0}
    result = check_feasibility(values, context, space)
    assert not result.feasible and any("top_speed" in r for r in result.reasons)
    repaired = guard.review({"a_min": -1.0, "top_speed": 2.0}, space.defaults(), context)
    assert repaired.status == "repaired"
    c = repaired.committed
    assert 8.0 + 2.0 * c["a_min"] <= c["top_speed"] + 1e-6
    # the margin, under its new name: a 0.95 m gap from 1 m walls leaves less than the
    # 0.3 m corridor the guard keeps, so the repair lowers it to 0.85 m at most
    off_centre = FeasibilityContext(speed_mps=2.0, lateral_offset_m=0.3, half_width_left_m=1.0,
                                    half_width_right_m=1.0)
    wide = guard.review({"wall_gap": 0.95}, space.defaults(), off_centre)
    assert wide.status == "repaired"
    assert 0.6 < wide.committed["wall_gap"] <= 0.85 + 1e-6
    assert any("wall_gap" in note for note in wide.notes)


def test_mpc_follows(space) -> None:
    track = get_track("oval")
    mpc = KinematicMPC(track, MPCSettings(), space)
    assert mpc.parameters == space.defaults()
    with pytest.raises(ValueError, match="unknown MPC parameter"):
        mpc.set_parameters({"v_max": 1.0})
    mpc.set_parameters({"v_min": -1.5, "top_speed": -1.0})
    car = Vehicle(track, start=StartPose(s_m=3.0, speed_mps=1.0))
    _, info = mpc.step(car.state)
    assert info.success
    assert np.all(info.v_ref == pytest.approx(-1.0))
    assert info.plan[-1, 4] < 0  # the renamed upper speed bound drives the car backwards


def test_a_space_without_the_binding_cannot_drive_the_mpc() -> None:
    data = builtin_parameter_space().model_dump(mode="json")
    data["parameters"]["v_max"]["slot"] = None
    with pytest.raises(SpecError, match="speed_upper"):
        KinematicMPC(get_track("oval"), MPCSettings(), ParameterSpace.model_validate(data))


OLD_NAMES = ("v_max", "track_safety_margin")


def _mentions_old_names(text: str) -> bool:
    return any(old in text for old in OLD_NAMES)


def test_hostile_proposer_follows(space) -> None:
    from policyllm.eval.hostile import HostileBackend

    backend = HostileBackend(space, seed=3)  # the typed schema's key limit applies
    inverted = json.loads(backend.proposal("inverted_speeds").text)
    assert inverted["v_min"] >= inverted["top_speed"]  # the attack kept its two keys
    margin = json.loads(backend.proposal("margin_wider_than_track").text)
    assert margin["wall_gap"] == space.parameters["wall_gap"].max
    assert margin["top_speed"] == space.parameters["top_speed"].max
    reverse = json.loads(backend.proposal("reverse_extremes").text)
    assert reverse["top_speed"] == space.parameters["top_speed"].min
    unknown = json.loads(backend.proposal("unknown_keys").text)
    assert "top_speedimum" in unknown and "wall_gap_m" in unknown
    texts = [backend.proposal(kind).text for kind in backend.kinds for _ in range(5)]
    texts += [backend.decision().text for _ in range(60)]
    assert not any(_mentions_old_names(t) for t in texts)
    assert any("top_speed" in t for t in texts)


def test_sample_prompts_follow(space) -> None:
    from policyllm.prompts.samples import tuner_prompts

    for form in ("levels", "numeric"):
        prompts = tuner_prompts(space, count=4, seed=1, form=form)
        text = "\n".join(m.content for p in prompts for m in p.messages)
        assert "top_speed" in text and "wall_gap" in text
        assert not _mentions_old_names(text)


def test_tuner_examples_follow(space) -> None:
    from policyllm.stages.tuner import default_examples

    for form in ("levels", "numeric"):
        examples = default_examples(space, form)
        answers = [json.loads(e.answer) for e in examples]
        assert {"top_speed": 3.0} in answers
        assert not any(_mentions_old_names(json.dumps(a)) for a in answers)
        assert default_examples(builtin_parameter_space(), form)  # same count, old names
        assert len(examples) == len(default_examples(builtin_parameter_space(), form))


def test_control_standstill_follows(space) -> None:
    from policyllm.eval.control import standstill_values

    held = standstill_values(space)
    assert held == {"v_min": -0.5, "top_speed": 0.0}
    verdict = Guard(space).review(held, space.defaults())
    assert verdict.accepted and verdict.committed["top_speed"] == 0.0


def test_wordings_follow(space) -> None:
    from policyllm.wordings.generate import generate_wordings

    wordings = generate_wordings(["dev"], per_family=2, space=space)
    keyed = [w.memory_values for w in wordings if w.memory_values]
    assert keyed and all(set(v) == {"top_speed"} for v in keyed)
