"""The tuning layer without ROS: odometry -> the drive pipeline -> one whole set per call, and
its faults (stale odometry, master or controller gone, a call that fails or times out)."""

from __future__ import annotations

import math
import time

import pytest
from decision_fakes import WordEmbedder
from pipeline_fakes import pick

from policyllm.bridge import ControllerError, FrenetConverter, TuningLayer
from policyllm.bridge.tuning import RemoteController
from policyllm.llm import ScriptedBackend
from policyllm.rag import MemoryStore
from policyllm.sim.loop import simulate
from policyllm.sim.registry import get_track
from policyllm.sim.vehicle import CarState
from policyllm.spec import RosSettings, default_profile
from policyllm.stages.audit import AuditLog
from policyllm.stages.pipeline import Pipeline

PROFILE = default_profile()
TRACK = get_track("oval")
SETTINGS = RosSettings(parameters={"v_max": "max_speed", "v_min": "min_speed"},
                       stale_odometry_s=0.5, reconfigure_timeout_s=0.2)


class Clock:
    def __init__(self) -> None:
        self.now = 1000.0

    def __call__(self) -> float:
        return self.now


class FakeController:
    """A controller link that takes sets, refuses them, or answers late (for unit tests)."""

    def __init__(self) -> None:
        self.sets: list[dict[str, float]] = []
        self.refuse = False
        self.late_s = 0.0

    def apply(self, values, timeout_s):
        if self.refuse:
            raise ControllerError("service call failed")
        if self.late_s > timeout_s:
            time.sleep(timeout_s)
            self.sets.append(dict(values))  # lands after the caller gave up
            raise ControllerError(f"no answer within {timeout_s} s")
        self.sets.append(dict(values))


@pytest.fixture(scope="module")
def states() -> list[CarState]:
    traj = simulate(PROFILE, TRACK, seconds=6.0)
    names = list(traj.states)
    return [CarState(**{n: traj.states[n][i].item() for n in names})
            for i in range(0, len(traj.states["time"]), 5)]  # 20 Hz, as a stack publishes


@pytest.fixture(scope="module")
def memories():
    return MemoryStore.from_settings(PROFILE.memories, PROFILE.parameters, WordEmbedder())


def make_layer(memories, link, clock, backend=None):
    backend = backend or ScriptedBackend([pick(behaviour="reverse", memory="reverse")],
                                         cycle=True)
    pipe = Pipeline(PROFILE, TRACK, backend, mpc=RemoteController(PROFILE.mpc),
                    memories=memories, embedder=WordEmbedder(), decision_cache_dir=False,
                    latency="realtime", audit=AuditLog(None))
    return TuningLayer(pipe, SETTINGS, link, clock=clock)


def feed(layer, states, clock, start: int, stop: int, instruction_at: int | None = None,
         text: str = "Reverse the car at -1 m/s") -> list[str]:
    """Feed 20 Hz odometry with the clock moving in step; a tick after each sample."""
    out = []
    sender = FrenetConverter(TRACK, SETTINGS.frame)
    for i in range(start, stop):
        layer.on_odometry(sender.to_sample(states[i]))
        if instruction_at == i:
            layer.on_instruction(text)
        out.append(layer.tick())
        clock.now += 0.05
        if layer.stepper.in_flight:  # let the worker finish within "a control period"
            deadline = time.monotonic() + 5.0
            while layer.stepper._state.job.future.done() is False and time.monotonic() < deadline:
                time.sleep(0.005)
    return out


def kinds(layer) -> list[str]:
    return [e["kind"] for e in layer.pipeline.events]


def test_a_reverse_instruction_reaches_the_controller_as_one_whole_set(states, memories):
    clock, link = Clock(), FakeController()
    layer = make_layer(memories, link, clock)
    statuses = feed(layer, states, clock, 0, 80, instruction_at=50)
    assert statuses.count("committed") == 1
    assert len(link.sets) == 1
    sent = link.sets[0]
    # the whole set, in the controller's names
    assert set(sent) == {SETTINGS.their_name(n) for n in PROFILE.parameters.parameters}
    assert sent["max_speed"] == pytest.approx(-1.0, abs=1e-6) and "v_max" not in sent
    committed = [c for c in layer.pipeline.cycles if c.committed]
    assert len(committed) == 1
    assert SETTINGS.to_theirs(dict(committed[0].tuner.verdict.committed)) == sent
    assert layer.pipeline.store.last_known_good["v_max"] == pytest.approx(-1.0, abs=1e-6)
    assert "reconfigured" in kinds(layer)


def test_stale_odometry_stops_tuning_and_keeps_the_set(states, memories):
    clock, link = Clock(), FakeController()
    layer = make_layer(memories, link, clock)
    feed(layer, states, clock, 0, 45)
    before = dict(layer.values)
    layer.on_instruction("Reverse the car at -1 m/s")
    clock.now += 1.0  # no odometry for 1 s > 0.5 s
    assert layer.tick() == "paused"
    assert layer.health.problem() == "the odometry is stale"
    for _ in range(10):
        clock.now += 0.1
        assert layer.tick() == "paused"
    assert link.sets == [] and dict(layer.values) == before
    assert kinds(layer).count("tuning_paused") >= 1
    # fresh odometry again: tuning resumes and the waiting instruction is acted on
    feed(layer, states, clock, 45, 70)
    assert "tuning_resumed" in kinds(layer)
    assert len(link.sets) == 1 and link.sets[0]["max_speed"] == -1.0


def test_a_cycle_in_flight_when_odometry_goes_stale_is_dropped(states, memories):
    clock, link = Clock(), FakeController()
    slow = ScriptedBackend([pick(behaviour="reverse", memory="reverse")], cycle=True,
                           delay_s=0.5)
    layer = make_layer(memories, link, clock, backend=slow)
    sender = FrenetConverter(TRACK, SETTINGS.frame)
    for i in range(0, 45):
        layer.on_odometry(sender.to_sample(states[i]))
        layer.tick()
        clock.now += 0.05
    layer.on_instruction("Reverse the car, please")
    layer.tick()
    assert layer.stepper.in_flight
    clock.now += 2.0
    assert layer.tick() == "paused"
    assert not layer.stepper.in_flight
    dropped = layer.pipeline.cycles[-1]
    assert dropped.status == "stale" and not dropped.committed
    time.sleep(0.7)  # the worker finishes; its answer must never reach the controller
    clock.now += 2.0
    layer.tick()
    assert link.sets == []


def test_a_refused_call_leaves_nothing_half_applied_and_is_logged(states, memories):
    clock, link = Clock(), FakeController()
    link.refuse = True
    layer = make_layer(memories, link, clock)
    defaults = dict(layer.values)
    statuses = feed(layer, states, clock, 0, 60, instruction_at=45)
    assert "failed" in statuses
    assert link.sets == [] and dict(layer.values) == defaults  # the store went back
    assert layer.pipeline.store.last_known_good == layer.values
    failed = [e for e in layer.pipeline.events if e["kind"] == "reconfigure_failed"]
    assert failed and failed[0]["attempted"]["v_max"] == -1.0
    assert failed[0]["parameters"] == defaults


def test_a_timed_out_call_is_rolled_back_and_the_controller_resynced(states, memories):
    clock, link = Clock(), FakeController()
    link.late_s = 1.0
    layer = make_layer(memories, link, clock)
    defaults = dict(layer.values)
    statuses = feed(layer, states, clock, 0, 47, instruction_at=45)
    assert "failed" in statuses and dict(layer.values) == defaults
    assert link.sets[-1]["max_speed"] == -1.0  # the late call landed after all
    link.late_s = 0.0
    statuses = feed(layer, states, clock, 47, 49)
    assert "resynced" in statuses
    assert link.sets[-1] == SETTINGS.to_theirs(defaults)  # controller and store agree again
    assert "reconfigure_failed" in kinds(layer) and "resynced" in kinds(layer)


@pytest.mark.parametrize("lost", ["master", "controller"])
def test_master_or_controller_gone_pauses_tuning(states, memories, lost):
    clock, link = Clock(), FakeController()
    layer = make_layer(memories, link, clock)
    feed(layer, states, clock, 0, 45)
    getattr(layer, f"set_{lost}")(False)
    feed(layer, states, clock, 45, 60, instruction_at=45)
    assert link.sets == []
    paused = [e for e in layer.pipeline.events if e["kind"] == "tuning_paused"]
    assert paused and ("master" in paused[-1]["detail"]) == (lost == "master")
    getattr(layer, f"set_{lost}")(True)
    feed(layer, states, clock, 60, 80)
    assert len(link.sets) == 1  # the instruction is acted on once it is back


def test_bad_odometry_is_skipped_and_logged(states, memories):
    from policyllm.bridge import FrenetSample

    clock, link = Clock(), FakeController()
    layer = make_layer(memories, link, clock)
    layer.on_odometry(FrenetSample(1.0, math.nan, 0.0, 1.0, 0.0))
    layer.tick()
    assert layer.bad_samples == 1 and "bad_odometry" in kinds(layer)
