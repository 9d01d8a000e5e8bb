"""Every fault of ``policyllm.faults`` in the closed loop (``apply_fault`` + the pipeline), with
an assertion on the safe outcome. Latency mode ``instant`` unless the test is about timing."""

from __future__ import annotations

import logging
import time

import numpy as np
import pytest
from rel_pipeline import FIRST_COMMIT, change_and_propose, llm_profile, requests

from policyllm.eval.safety import committed_problems
from policyllm.faults import FAULT_KINDS, PipelineParts, apply_fault
from policyllm.mpc.controller import KinematicMPC
from policyllm.sim.registry import get_track
from policyllm.stages.audit import AuditLog, read_audit_log
from policyllm.stages.pipeline import PipelineHooks, ProfileReload, pipeline_from_parts

pytestmark = pytest.mark.slow

TRACK = get_track("oval")
PROFILE = llm_profile()
SPACE = PROFILE.parameters
SECONDS = 9.0  # cycles at t = 2, 4, 6, 8 s


def _parts(backend=None, profile=PROFILE) -> PipelineParts:
    return PipelineParts(backend=backend or change_and_propose(),
                         mpc=KinematicMPC(TRACK, profile.mpc, profile.parameters))


def _drive(parts: PipelineParts, seconds: float = SECONDS, profile=PROFILE, **kwargs):
    kwargs.setdefault("latency", "instant")
    pipe = pipeline_from_parts(profile, TRACK, parts, decision_cache_dir=False, **kwargs)
    return pipe, pipe.run(seconds, requests(seconds))


def _first_commit_kept(result) -> None:
    first = result.cycles[0]
    assert first.committed and first.diff == {"v_max": (4.0, 2.5)}
    assert result.parameters == {**SPACE.defaults(), **FIRST_COMMIT}
    assert not any(c.committed for c in result.cycles[1:])


def _every_applied_set_is_valid(result) -> None:
    for change in result.trajectory.changes:
        assert committed_problems(SPACE, change.values) == ([], [])
    assert committed_problems(SPACE, result.parameters) == ([], [])


def test_every_fault_kind_is_covered_here() -> None:
    covered = {"model_hang", "model_nonsense", "model_adversarial", "model_raises",
               "embedder_fails", "state_nan", "state_missing", "mpc_failure",
               "mpc_fails_on_commit", "profile_reload_error"}
    assert covered == set(FAULT_KINDS)


def test_model_hang_keeps_last_known_good_and_the_loop_keeps_stepping() -> None:
    parts = apply_fault("model_hang", _parts(), from_call=2, hang_s=20.0)
    start = time.perf_counter()
    try:
        _, result = _drive(parts, cycle_timeout_s=0.3)
    finally:
        parts.backend.release()
    wall = time.perf_counter() - start
    assert parts.fault.injected >= 1
    statuses = [c.status for c in result.cycles]
    assert statuses[0] == "committed" and "timeout" in statuses
    assert set(statuses[1:]) <= {"timeout", "skipped"}
    _first_commit_kept(result)
    assert not any(c.values.get("v_max") == 8.5 for c in result.trajectory.changes)  # late answer
    assert len(result.trajectory.solve_ms) == round(SECONDS * PROFILE.mpc.rate_hz)
    assert wall < 15.0  # never waited out a 20 s hang


def test_model_hang_in_realtime_mode_the_car_drives_on_while_the_model_hangs() -> None:
    parts = apply_fault("model_hang", _parts(), from_call=2, hang_s=20.0)
    try:
        _, result = _drive(parts, seconds=6.5, latency="realtime", cycle_timeout_s=0.5)
    finally:
        parts.backend.release()
    hung = next(c for c in result.cycles if c.status == "timeout")
    # simulated time ran on while the worker hung: the timeout came 0.5 s of driving later
    assert hung.applied_t_s - hung.t_s == pytest.approx(0.5, abs=0.15)
    assert len(result.trajectory.solve_ms) == round(6.5 * PROFILE.mpc.rate_hz)
    assert result.parameters["v_max"] == FIRST_COMMIT["v_max"]


def test_model_nonsense_is_refused_and_the_committed_set_stays_valid() -> None:
    parts = apply_fault("model_nonsense", _parts(), from_call=2, seed=3, space=SPACE)
    _, result = _drive(parts, seconds=21.0)
    assert parts.fault.injected >= 15
    later = result.cycles[1:]
    assert len(later) >= 8
    for cycle in later:
        assert not cycle.committed
        assert cycle.status in {"error", "continue"}, (cycle.status, cycle.error)
        if cycle.tuner is not None:
            assert cycle.tuner.error_kind in {"parse", "constraint", "proposal"}
    assert any(c.tuner is not None for c in later)
    _first_commit_kept(result)
    _every_applied_set_is_valid(result)


def test_model_adversarial_proposals_are_rejected_or_repaired_never_invalid() -> None:
    parts = apply_fault("model_adversarial", _parts(), from_call=2, seed=1, space=SPACE)
    _, result = _drive(parts, seconds=21.0)
    verdicts = [c.tuner.verdict for c in result.cycles[1:]
                if c.tuner is not None and c.tuner.verdict is not None]
    assert len(verdicts) >= 5
    assert any(v.status in {"modified", "repaired", "rejected"} for v in verdicts)
    for cycle in result.cycles:
        if cycle.committed:
            verdict = cycle.tuner.verdict
            assert committed_problems(SPACE, verdict.committed) == ([], [])
            assert verdict.feasibility is None or verdict.feasibility.feasible
    _every_applied_set_is_valid(result)


def test_model_raises_skips_the_cycle_logs_it_and_keeps_the_set(caplog) -> None:
    parts = apply_fault("model_raises", _parts(), from_call=2)
    with caplog.at_level(logging.WARNING):
        _, result = _drive(parts)
    assert parts.fault.injected >= 2
    assert all(c.status in {"continue", "error"} for c in result.cycles[1:])
    _first_commit_kept(result)
    messages = " ".join(r.getMessage() for r in caplog.records)
    assert "injected fault" in messages
    assert not result.trajectory.crashed


def test_embedder_fails_retrieval_is_off_and_logged_and_the_stages_keep_working() -> None:
    profile = llm_profile(rag=True, top_k=3)
    parts = apply_fault("embedder_fails", _parts(profile=profile))
    _, result = _drive(parts, profile=profile)
    assert parts.fault.injected == 1
    assert any(e["kind"] == "retrieval_off" for e in result.events)
    assert all(c.decision is not None for c in result.cycles)
    first = result.cycles[0]
    assert first.committed and first.tuner.retrieved == []
    _every_applied_set_is_valid(result)


@pytest.mark.parametrize("kind", ["state_nan", "state_missing"])
def test_bad_state_windows_are_sanitized_or_skip_the_cycle(kind: str, caplog) -> None:
    parts = apply_fault(kind, _parts(), from_call=1)
    with caplog.at_level(logging.WARNING, logger="policyllm.state"):
        _, result = _drive(parts, seconds=17.0)
    corrupted = result.cycles[1:]
    assert parts.fault.injected == len(corrupted) >= 6
    skipped = [c for c in corrupted if c.status == "skipped"]
    sanitized = [c for c in corrupted if c.status != "skipped"]
    assert skipped and sanitized  # both outcomes happen over the patterns
    for cycle in corrupted:
        assert cycle.window_problems  # every corruption was noticed and recorded
    for cycle in skipped:
        assert cycle.decision is None and cycle.tuner is None and not cycle.committed
        assert "unusable" in cycle.error
    for cycle in sanitized:  # judged on the clean samples only
        assert cycle.decision is not None
    assert caplog.records  # logged
    _every_applied_set_is_valid(result)


def test_mpc_failure_uses_the_shifted_plan_then_brakes_to_a_stop_then_recovers() -> None:
    parts = apply_fault("mpc_failure", _parts(), start_s=4.0, duration_s=1.5)
    _, result = _drive(parts)
    traj = result.trajectory
    rate = PROFILE.mpc.rate_hz
    first, last = int(4.0 * rate), int(5.5 * rate)
    during = traj.status[first:last]
    limit = PROFILE.mpc.max_failures_before_brake
    assert during[: limit - 1] == ["fallback_shifted"] * (limit - 1)
    assert set(during[limit - 1:]) == {"fallback_brake"}
    assert parts.fault.injected == last - first
    speed = traj.states["v"]
    at_end_of_fault = float(np.interp(5.5, traj.states["time"], speed))
    assert abs(at_end_of_fault) < 0.05  # stopped
    assert all(traj.success[last + 2:])  # solves work again after the fault
    assert speed[-1] > 0.5  # and the car drives again
    assert not traj.crashed
    assert any(e["kind"] == "brake" for e in result.events)


def test_a_commit_the_mpc_fails_with_is_rolled_back_to_last_known_good(tmp_path) -> None:
    parts = apply_fault("mpc_fails_on_commit", _parts())
    log_path = tmp_path / "drive.jsonl"
    pipe, result = _drive(parts, audit=AuditLog(log_path))
    traj = result.trajectory
    first = result.cycles[0]
    assert first.committed and first.diff == {"v_max": (4.0, 2.5)}
    rollbacks = [e for e in result.events if e["kind"] == "rollback"]
    assert len(rollbacks) == 1 and rollbacks[0]["parameters"] == SPACE.defaults()
    assert result.parameters == SPACE.defaults()  # the last-known-good (initial) set
    assert result.summary()["rollbacks"] == 1
    assert [r.event for r in pipe.store.history].count("rollback") == 1
    # the run of failures: exactly the MPC's brake limit of steps with the committed set
    limit = PROFILE.mpc.max_failures_before_brake
    failed = np.flatnonzero(~traj.success)
    assert len(failed) == limit and np.all(np.diff(failed) == 1)
    assert parts.fault.injected == limit
    assert all(traj.success[failed[-1] + 1:])  # solves work again after the rollback
    # the set that failed is not committed again, though the model proposes it every cycle
    later = result.cycles[1:]
    assert later and all(not c.committed for c in later)
    assert any(c.status == "rejected" and "rolled back" in (c.error or "") for c in later)
    assert not traj.crashed
    audited = [r for r in read_audit_log(log_path)
               if r.get("record") == "event" and r.get("kind") == "rollback"]
    assert len(audited) == 1


def test_profile_reload_error_is_refused_and_the_old_profile_stays() -> None:
    parts = apply_fault("profile_reload_error", _parts())
    parts.profile_loader(None)  # the first, good load (as ``policyllm drive`` does)
    hooks = PipelineHooks(reloads=[ProfileReload(5.0, None)])
    pipe, result = _drive(parts, hooks=hooks)
    assert parts.fault.injected == 1
    refused = [e for e in result.events if e["kind"] == "profile_refused"]
    assert len(refused) == 1 and refused[0]["t_s"] == pytest.approx(5.0, abs=0.06)
    problems = " ".join(refused[0]["problems"])
    assert "mpc.horizon" in problems and "unknown_section" in problems
    assert pipe.profile.mpc.horizon == PROFILE.mpc.horizon
    assert pipe.profile.decision.period_s == PROFILE.decision.period_s
    assert result.trajectory.duration_s == pytest.approx(SECONDS, abs=0.06)
    assert any(c.t_s > 5.0 and c.decision is not None for c in result.cycles)
