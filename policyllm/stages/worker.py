"""The worker a decision cycle runs in: a daemon thread with a Future, the phase watchdog
(decision / tuner, each with its own wall-clock limit) and what the worker hands back.

Timeouts are per phase: the decision phase of a cycle may take ``decision.timeout_s`` wall
seconds and the tuner phase ``tuner.timeout_s`` (the pipeline's ``cycle_timeout_s`` overrides
both); a phase past its limit ends the cycle as a timeout even when the backend ignores its own
timeout, and a late answer is dropped, never committed.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from concurrent.futures import Future
from concurrent.futures import wait as futures_wait
from dataclasses import dataclass, field, replace
from typing import Any, Literal

from ..guard import FeasibilityContext, Guard
from ..state import StateWindow
from .decision import DecisionOutcome
from .records import CycleRecord
from .tuner import TunerLatency, TunerResult, TunerStage

__all__ = ["CycleWork", "Phase", "Job", "LoopState", "start_worker", "wall_latency_s", "watch_job", "run_cycle", "MAX_ABANDONED_WORKERS"]

MAX_ABANDONED_WORKERS = 2  # cycles skipped while this many timed-out workers still run


def start_worker(fn: Callable[[], Any], name: str) -> tuple[Future, threading.Thread]:
    """Run ``fn`` on a daemon thread; the Future carries its result or exception."""
    future: Future = Future()

    def work() -> None:
        if not future.set_running_or_notify_cancel():
            return
        try:
            future.set_result(fn())
        except BaseException as exc:  # noqa: BLE001 - handed to the loop through the Future
            future.set_exception(exc)

    thread = threading.Thread(target=work, name=name, daemon=True)
    thread.start()
    return future, thread


@dataclass
class CycleWork:
    """What a worker hands back."""

    decision: DecisionOutcome | None = None
    tuner: TunerResult | None = None
    decision_ms: float = 0.0
    tuner_ms: float = 0.0
    wall_ms: float = 0.0
    retrieval_note: str | None = None


class Phase:
    """Which part of a cycle the worker is in, since when, and for how long it may run
    (written by the worker, read by the loop's watchdog)."""

    def __init__(self, name: str, limit_s: float) -> None:
        self.enter(name, limit_s)

    def enter(self, name: str, limit_s: float) -> None:
        self.name = name
        self.limit_s = limit_s  # [s] wall
        self.started = time.perf_counter()

    def remaining_s(self) -> float:
        return self.limit_s - (time.perf_counter() - self.started)


@dataclass
class Job:
    record: CycleRecord
    future: Future
    thread: threading.Thread
    wall_start: float
    guard: Guard
    phase: Phase
    tune: bool = True  # False: the intent check holds the tuner (see intent_check)


@dataclass
class LoopState:
    """The pipeline loop's bookkeeping between control steps."""

    schedule: list[Any]  # ScheduledInstruction, by time
    reloads: list[Any]  # ProfileReload, by time
    instruction: str = ""
    triggered: bool = False
    next_due: float = 0.0
    cycle: int = 0
    job: Job | None = None
    abandoned: list[threading.Thread] = field(default_factory=list)
    version: int = 0
    events_seen: int = 0
    next_progress: float = 0.0
    retrieval_logged: bool = False


def wall_latency_s(job: Job) -> float:
    """Wall seconds the finished worker of ``job`` took."""
    try:
        work = job.future.result(timeout=0)
    except Exception:  # noqa: BLE001 - a failed worker is due at once
        return 0.0
    return work.wall_ms / 1e3 if isinstance(work, CycleWork) else 0.0


def watch_job(job: Job, instant: bool, elapsed_sim_s: float) -> Literal["due", "timeout", "wait"]:
    """The watchdog of the cycle in flight: ``due`` when its result may be applied now,
    ``timeout`` when its phase ran past its limit, ``wait`` to keep driving meanwhile.

    ``instant``: simulated time stands still, so wait for the worker (up to its limit).
    Otherwise a finished result is due once ``elapsed_sim_s`` (simulated seconds since the
    cycle started) covers its wall latency, and the loop sleeps only while the simulation is
    ahead of the wall clock.
    """
    if instant:
        while not job.future.done():
            left = job.phase.remaining_s()
            if left <= 0:
                return "timeout"
            futures_wait([job.future], timeout=left)
        return "due"
    while True:
        wall = time.perf_counter() - job.wall_start
        if job.future.done():
            return "due" if elapsed_sim_s + 1e-9 >= wall_latency_s(job) else "wait"
        left = job.phase.remaining_s()
        if left <= 0:
            return "timeout"
        if wall >= elapsed_sim_s:
            return "wait"  # the simulation is behind the wall clock: keep driving
        futures_wait([job.future], timeout=min(elapsed_sim_s - wall, left))


def run_cycle(
    decide: Callable[[StateWindow, str], tuple[DecisionOutcome, str | None]],
    tuner: TunerStage, window: StateWindow, instruction: str, current: dict[str, float],
    context: FeasibilityContext | None, phase: Phase, tuner_limit_s: float,
    proposals: dict[tuple[Any, ...], TunerResult],
    exclude: frozenset[str] = frozenset(), tune: bool = True, query: str | None = None,
) -> CycleWork:
    """The worker's part of a cycle: decide, and on change (and ``tune``) propose and review.

    ``decide`` returns the outcome and a note when retrieval had to be switched off;
    ``proposals`` caches answers by (tuner, instruction, current set, excluded memories): the
    same request from the same set gets the same (greedy) answer without a model call.
    ``exclude``: memory ids the tuner leaves out and ``query`` what its retrieval looks up
    (see :mod:`policyllm.stages.intent_check`).
    """
    start = time.perf_counter()
    out = CycleWork()
    outcome, note = decide(window, instruction)
    out.retrieval_note = note
    out.decision = outcome
    out.decision_ms = (time.perf_counter() - start) * 1e3
    if outcome.decision.action == "change" and tune:
        phase.enter("tuner", tuner_limit_s)
        t = time.perf_counter()
        key = (id(tuner), instruction, tuple(sorted(current.items())), tuple(sorted(exclude)),
               query)
        cached = proposals.get(key)
        if cached is not None:
            result = replace(cached, verdict=None, committed=False, latency=TunerLatency(),
                             notes=[*cached.notes], cached=True)
        else:
            extra = {"exclude": exclude, "query": query} if exclude else {}  # the soak's
            # raw tuner takes neither (its stage never picks memories, so nothing is excluded)
            result = tuner.propose(instruction, current, window, **extra)
            if result.error is None:
                proposals[key] = result
        tuner.review(result, current, context)
        out.tuner = result
        out.tuner_ms = (time.perf_counter() - t) * 1e3
    out.wall_ms = (time.perf_counter() - start) * 1e3
    return out
