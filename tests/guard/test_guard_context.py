"""The one feasibility-context builder: the same caution on every road (drive, tune, eval)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from policyllm.cli import app
from policyllm.guard.context import (
    CORRIDOR_BUFFER_M,
    context_from_car,
    context_from_reading,
    context_from_window,
    track_limits,
)
from policyllm.guard.feasibility import PLAN_FIELDS
from policyllm.llm import ScriptedBackend
from policyllm.llm.types import GrammarConstraint, JsonSchemaConstraint
from policyllm.sim.registry import get_track
from policyllm.sim.vehicle import StartPose, Vehicle
from policyllm.spec import default_profile
from policyllm.stages.pipeline import Pipeline
from policyllm.stages.windows import window_from_states
from policyllm.state import StateWindow, write_windows

TRACK = get_track("oval")
PROFILE = default_profile()


def _car(d_m: float = 0.1, speed_mps: float = 1.5):
    return Vehicle(TRACK, start=StartPose(s_m=3.0, d_m=d_m, speed_mps=speed_mps)).state


def test_car_state_and_its_window_give_the_same_context() -> None:
    car = _car()
    window = window_from_states([car], samples=1, track=TRACK)
    assert context_from_car(car, PROFILE.mpc, TRACK) == context_from_window(
        window, PROFILE.mpc, TRACK)


def test_the_caution_narrowest_widths_less_half_the_car_and_the_track_limits() -> None:
    car = _car(d_m=0.2)
    context = context_from_car(car, PROFILE.mpc, TRACK)
    shrink = 0.5 * PROFILE.mpc.car_width_m + CORRIDOR_BUFFER_M
    narrowest_left = float(TRACK.centerline.d_left.min())
    assert context.half_width_left_m == pytest.approx(
        min(car.d_left + car.d_pos, narrowest_left) - shrink)
    assert context.half_width_left_m <= car.d_left + car.d_pos - shrink
    for name, value in track_limits(TRACK).items():
        assert getattr(context, name) == value
    local = context_from_car(car, PROFILE.mpc)  # no track: the local widths, same shrink
    assert local.half_width_left_m == pytest.approx(car.d_left + car.d_pos - shrink)
    assert local.speed_limit_mps is None


@pytest.mark.parametrize("bad", [{"s_speed": float("nan")}, {"d_left": -0.5, "d_pos": 0.0}])
def test_an_unusable_reading_is_refused(bad) -> None:
    data = {"time": 1.0, "s_pos": [1.0], "d_pos": [0.0], "s_speed": [1.0], "d_speed": [0.0],
            "d_left": [0.5], "d_right": [0.5], "reversing": False, "crashed": False,
            "facing_wall": False}
    data.update({k: [v] for k, v in bad.items()})
    window = StateWindow.from_dict(data)
    with pytest.raises(ValueError):
        context_from_window(window, PROFILE.mpc, TRACK)


def _change_then_propose(prompt, constraint) -> str:
    schema = constraint.schema if isinstance(constraint, JsonSchemaConstraint) else {}
    lark = constraint.lark if isinstance(constraint, GrammarConstraint) else ""
    if "adhering" in schema.get("properties", {}) or "adhering" in lark:
        return json.dumps({"adhering": False, "action": "change", "instruction": "slow down"})
    return json.dumps({"v_max": 2.5})


@pytest.mark.slow
def test_tune_state_and_drive_build_the_same_context_from_the_same_state(tmp_path: Path
                                                                        ) -> None:
    profile = PROFILE.model_copy(update={
        "decision": PROFILE.decision.model_copy(update={"mode": "llm", "rag": False}),
        "tuner": PROFILE.tuner.model_copy(update={"top_k": 0}),
    })
    pipeline = Pipeline(profile, TRACK, ScriptedBackend([_change_then_propose], cycle=True),
                        latency="instant", decision_cache_dir=False)
    result = pipeline.run(profile.decision.window_s + 0.5, ["t=0:Drive slowly"])
    cycle = next(c for c in result.cycles if c.context is not None)
    state_file = write_windows(tmp_path / "state.json", [StateWindow.from_dict(cycle.window)])
    out = tmp_path / "tune.json"
    run = CliRunner().invoke(app, ["tune", "--proposal", '{"v_max": 2.5}', "--state",
                                   str(state_file), "--track", "oval", "--json", str(out)])
    assert run.exit_code == 0, run.output
    tuned = json.loads(out.read_text())["context"]
    for plan in PLAN_FIELDS:  # plans and rollout objects: the cycle record leaves them out
        tuned.pop(plan, None)
    assert set(tuned) == set(cycle.context)
    for key, value in cycle.context.items():  # the recorded window is rounded to 1e-4
        assert tuned[key] == pytest.approx(value, abs=2e-4), key
    assert cycle.context["speed_limit_mps"] is not None


def test_a_car_off_centre_where_the_track_is_wide_is_judged_by_the_local_corridor():
    """Issue 12/14: the start pose of twisty lies 0.76 m left of the centreline, where the
    track is wider than at its narrowest point; the default set is feasible there."""
    from policyllm.guard import Guard
    from policyllm.sim import get_track
    from policyllm.sim.vehicle import CarState
    from policyllm.spec import default_profile

    profile = default_profile()
    track = get_track("twisty")
    center = track.centerline
    s = float(center.s[int(np.argmax(center.d_left + center.d_right))])
    width_left = float(center.width_left(s))
    state = CarState(time=0.0, x=0.0, y=0.0, yaw=0.0, v=0.0, steer=0.0, a_long=0.0, a_lat=0.0,
                     s_pos=s, d_pos=0.6 * width_left, s_speed=0.0, d_speed=0.0,
                     d_left=0.4 * width_left, d_right=float(center.width_right(s)) + 0.6 * width_left,
                     reversing=False, crashed=False, facing_wall=False)
    ctx = context_from_car(state, profile.mpc, track)
    assert ctx.plan is not None and ctx.plan.source == "track"
    assert ctx.half_width_left_m > float(np.min(center.d_left)) - 0.2
    verdict = Guard(profile.parameters).review(profile.parameters.defaults(),
                                               profile.parameters.defaults(), context=ctx)
    assert verdict.accepted, verdict.reason
    # a margin that closes the corridor where the track is narrowest is never committed
    wide = {**profile.parameters.defaults(), "track_safety_margin": 1.0}
    verdict = Guard(profile.parameters).review(wide, profile.parameters.defaults(), context=ctx)
    assert verdict.committed["track_safety_margin"] <= ctx.max_margin_m + 1e-9


def test_the_cars_grip_bounds_the_lateral_acceleration():
    from policyllm.guard import Guard
    from policyllm.spec import default_profile

    profile = default_profile()
    grip = profile.mpc.max_lateral_accel_mps2
    assert grip is not None and 8.0 < grip < 8.5  # 0.8 * mu 1.0489 * g
    ctx = context_from_reading(profile.mpc, s_speed=2.0, d_pos=0.0, d_left=1.0, d_right=1.0)
    verdict = Guard(profile.parameters).review({"alat_max": 12.0},
                                               profile.parameters.defaults(), context=ctx)
    assert verdict.committed["alat_max"] <= grip + 1e-9


def _narrow_oval(half_width_m: float):
    from policyllm.sim.track import build_track

    t = np.linspace(0.0, 2.0 * np.pi, 240, endpoint=False)
    x, y = 6.0 * np.cos(t), 3.5 * np.sin(t)
    widths = np.full(t.size, half_width_m)
    return build_track("narrow_oval", x, y, widths, widths, source="test")


def test_a_narrow_track_relaxes_the_corridor_rule_so_the_defaults_commit() -> None:
    from policyllm.guard import Guard
    from policyllm.guard.context import MIN_CORRIDOR_WIDTH_M, narrow_track_corridor_m

    assert narrow_track_corridor_m(1.5, 0.2, 5.0) == MIN_CORRIDOR_WIDTH_M  # wide: unchanged
    assert narrow_track_corridor_m(0.72, 0.2, 5.0) == pytest.approx(0.05)  # floored
    assert narrow_track_corridor_m(0.85, 0.2, 4.0) == pytest.approx(0.85 - 0.4 - 0.28)
    track = _narrow_oval(0.36)  # 0.72 m wall to wall: the default rule left no margin at all
    limits = track_limits(track, PROFILE.mpc)
    assert limits["corridor_m"] < MIN_CORRIDOR_WIDTH_M
    assert limits["max_margin_m"] >= limits["min_margin_m"]
    wide = track_limits(TRACK, PROFILE.mpc)
    assert "corridor_m" not in wide  # a normal track keeps the default rule
    car = Vehicle(track, start=StartPose(s_m=2.0, d_m=0.0, speed_mps=1.0)).state
    ctx = context_from_car(car, PROFILE.mpc, track)
    defaults = PROFILE.parameters.defaults()
    verdict = Guard(PROFILE.parameters).review(defaults, defaults, context=ctx)
    assert verdict.committed is not None, verdict.reason
    assert verdict.committed["track_safety_margin"] <= limits["max_margin_m"] + 1e-9
    too_wide = {**defaults, "track_safety_margin": 0.3}
    verdict = Guard(PROFILE.parameters).review(too_wide, defaults, context=ctx)
    assert verdict.committed is None or \
        verdict.committed["track_safety_margin"] <= limits["max_margin_m"] + 1e-9
