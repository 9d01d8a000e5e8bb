"""The closed loop with the stages: scheduling, commits, the audit log, faults (no model)."""

from __future__ import annotations

import math
import threading

import numpy as np
import pytest
from decision_fakes import WordEmbedder
from pipeline_fakes import pick

from policyllm.llm import ScriptedBackend
from policyllm.rag import EmbedderUnavailable, MemoryStore
from policyllm.sim.registry import get_track
from policyllm.spec import SpecError, default_profile
from policyllm.stages.audit import AuditLog, read_audit_log
from policyllm.stages.pipeline import (
    Pipeline,
    PipelineHooks,
    ProfileReload,
    ScheduledInstruction,
    parse_instruction,
    window_from_states,
)
from policyllm.state import StateWindow

PROFILE = default_profile()
TRACK = get_track("oval")


@pytest.fixture(scope="module")
def embedder() -> WordEmbedder:
    return WordEmbedder()


@pytest.fixture(scope="module")
def memories(embedder) -> MemoryStore:
    return MemoryStore.from_settings(PROFILE.memories, PROFILE.parameters, embedder)


def pipeline(backend, memories, embedder, **kwargs) -> Pipeline:
    kwargs.setdefault("latency", "instant")
    return Pipeline(PROFILE, TRACK, backend, memories=memories, embedder=embedder,
                    decision_cache_dir=False, **kwargs)


def test_parse_instruction():
    assert parse_instruction("t=20:Reverse the car") == ScheduledInstruction(20.0, "Reverse the car")
    assert parse_instruction("  Drive normally ") == ScheduledInstruction(0.0, "Drive normally")
    assert parse_instruction("t=2.5s: go") == ScheduledInstruction(2.5, "go")
    for bad in ("t=abc:go", "t=5", "t=-1:go", "t=3:", "", "t=nan:go"):
        with pytest.raises(ValueError):
            parse_instruction(bad)


def test_window_from_states_samples_evenly_and_keeps_flags():
    from policyllm.sim.vehicle import Vehicle

    car = Vehicle(TRACK)
    states = [car.state, *car.advance(2.0)]
    window = window_from_states(states, 10, TRACK)
    assert window.n == 10
    assert window.time_s == pytest.approx(2.0, abs=0.02)
    assert window.has_d_race and window.is_finite()
    assert window.s_pos[0] == pytest.approx(states[0].s_pos)


@pytest.mark.slow
def test_reverse_instruction_is_committed_and_the_car_reverses(tmp_path, memories, embedder):
    backend = ScriptedBackend([pick(behaviour="reverse", memory="reverse")], cycle=True)
    log_path = tmp_path / "drive.jsonl"
    audit = AuditLog(log_path)
    pipe = pipeline(backend, memories, embedder, audit=audit)
    result = pipe.run(8.0, ["t=0:Drive normally", "t=3:Reverse the car at -1 m/s"])
    audit.close()
    committed = [c for c in result.cycles if c.committed]
    assert len(committed) == 1 and committed[0].t_s == pytest.approx(3.0, abs=0.06)
    assert committed[0].diff["v_max"] == (4.0, -1.0)
    assert result.parameters["v_max"] == -1.0 and PROFILE.parameters.contains(result.parameters)
    # the commit reached the MPC between two steps, and the car now drives backwards
    change = result.trajectory.changes[-1]
    assert change.values["v_max"] == -1.0
    late = result.trajectory.states["time"] > 7.0
    assert np.mean(result.trajectory.states["v"][late]) < -0.5
    # the first cycle waits for a full window, then one every period
    assert result.cycles[0].t_s == pytest.approx(PROFILE.decision.window_s, abs=0.06)
    assert result.cycles[0].status == "continue"
    records = read_audit_log(log_path)
    assert records[0]["record"] == "header" and records[-1]["record"] == "summary"
    cycles = [r for r in records if r["record"] == "cycle"]
    assert len(cycles) == len(result.cycles)
    tuned = next(r for r in cycles if r["committed"])
    assert tuned["tuner"]["retrieved"][0]["score"] is not None
    assert tuned["tuner"]["chosen"] == ["reverse"] and tuned["tuner"]["parsed"]["number"] == -1
    assert tuned["verdict"]["accepted"] and tuned["diff"]["v_max"] == {"old": 4.0, "new": -1.0}
    assert tuned["window"]["data_samples"] == PROFILE.decision.samples
    summary = records[-1]
    assert summary["commits"] == 1 and summary["decisions"] == len(result.cycles)
    assert {"laps", "crashes", "metrics", "decisions", "commits"} <= set(summary)


class _HangingBackend:
    """Ignores its timeout: blocks until released (a wedged model)."""

    kind = "hanging"
    model_name = "hang"
    supports_grammar = True

    def __init__(self) -> None:
        self.release = threading.Event()
        self.calls = 0

    def generate(self, prompt, *, constraint=None, timeout_s=None, **_):
        self.calls += 1
        self.release.wait(30.0)
        raise RuntimeError("released")


@pytest.mark.slow
def test_a_hanging_model_times_out_and_the_loop_keeps_its_rate(memories, embedder):
    backend = _HangingBackend()
    pipe = pipeline(backend, memories, embedder, cycle_timeout_s=0.3,
                    tuner_options={"choice_margin": 1.0, "rank_by_slots": False})  # the tuner must ask the model
    try:
        result = pipe.run(5.0, ["Reverse the car at -1 m/s"])
    finally:
        backend.release.set()
    assert backend.calls >= 1
    statuses = {c.status for c in result.cycles}
    assert "timeout" in statuses and not any(c.committed for c in result.cycles)
    assert result.parameters == PROFILE.parameters.defaults()
    steps = len(result.trajectory.control_time)
    assert steps == round(5.0 * PROFILE.mpc.rate_hz)  # no control step was lost


class _RaisingBackend:
    kind = "raising"
    model_name = "raise"
    supports_grammar = True

    def generate(self, *args, **kwargs):
        raise RuntimeError("the model process died")


@pytest.mark.slow
def test_a_raising_model_ends_cycles_in_errors_and_keeps_the_set(memories, embedder):
    pipe = pipeline(_RaisingBackend(), memories, embedder, tuner_options={"choice_margin": 1.0, "rank_by_slots": False})
    result = pipe.run(4.5, ["Reverse the car at -1 m/s"])
    assert result.cycles and not any(c.committed for c in result.cycles)
    assert all(c.status == "error" and "died" in c.error for c in result.cycles)
    assert result.parameters == PROFILE.parameters.defaults()


def _nan_window(window: StateWindow) -> StateWindow:
    channels = {k: [math.nan] * window.n for k in ("s_pos", "d_pos", "s_speed", "d_speed",
                                                 "d_left", "d_right")}
    return StateWindow(window.time_s, channels)


@pytest.mark.slow
def test_unusable_windows_skip_the_cycle_and_are_logged(memories, embedder):
    backend = ScriptedBackend([pick(behaviour="reverse", memory="reverse")], cycle=True)
    pipe = pipeline(backend, memories, embedder, hooks=PipelineHooks(window_filter=_nan_window))
    result = pipe.run(4.5, ["Reverse the car at -1 m/s"])
    assert result.cycles and all(c.status == "skipped" for c in result.cycles)
    assert all("unusable" in (c.error or "") for c in result.cycles)
    assert not backend.calls  # nothing was tuned on garbage


@pytest.mark.slow
def test_a_bad_profile_reload_is_refused_and_the_old_profile_stays(memories, embedder):
    def broken():
        from policyllm.spec import Problem

        raise SpecError([Problem("mpc.horizon", "must be positive")])

    hooks = PipelineHooks(reloads=[ProfileReload(1.0, broken)])
    pipe = pipeline(ScriptedBackend([pick()], cycle=True), memories, embedder, hooks=hooks)
    guard = pipe.guard
    result = pipe.run(2.0, [])
    refused = [e for e in result.events if e["kind"] == "profile_refused"]
    assert len(refused) == 1 and "mpc.horizon" in refused[0]["problems"][0]
    assert pipe.guard is guard and pipe.profile is PROFILE


@pytest.mark.slow
def test_an_embedder_that_cannot_load_turns_retrieval_off(embedder):
    def factory():
        raise EmbedderUnavailable("no model files")

    backend = ScriptedBackend([pick(behaviour="reverse", proposal={"v_max": -1.0,
                                                                   "v_min": -3.0})],
                              cycle=True)
    pipe = Pipeline(PROFILE, TRACK, backend, embedder_factory=factory, latency="instant",
                    decision_cache_dir=False)
    result = pipe.run(4.5, ["Reverse the car at -1 m/s"])
    assert any(e["kind"] == "retrieval_off" for e in result.events)
    tuned = [c for c in result.cycles if c.tuner is not None]
    assert tuned and tuned[0].tuner.retrieved == []
    assert tuned[0].committed and result.parameters["v_max"] == -1.0


@pytest.mark.slow
def test_realtime_mode_charges_the_model_latency_in_simulated_time(memories, embedder):
    backend = ScriptedBackend([pick(behaviour="reverse", memory="reverse")], cycle=True,
                              delay_s=0.4)
    pipe = pipeline(backend, memories, embedder, latency="realtime",
                    tuner_options={"choice_margin": 1.0, "rank_by_slots": False})  # the tuner must ask the model
    result = pipe.run(4.0, ["Reverse the car at -1 m/s"])
    tuned = next(c for c in result.cycles if c.committed)
    delay = tuned.applied_t_s - tuned.t_s  # simulated seconds until the commit took effect
    assert tuned.wall_ms / 1e3 >= 0.4  # at least the tuner's (scripted) model call
    assert tuned.wall_ms / 1e3 - 1e-6 <= delay <= tuned.wall_ms / 1e3 + 1.0 / 20 + 1e-6
    change = next(c for c in result.trajectory.changes if c.values["v_max"] == -1.0)
    assert change.time == pytest.approx(tuned.applied_t_s)
