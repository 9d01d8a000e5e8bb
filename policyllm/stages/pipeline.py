"""The closed loop that joins the stages: sim + MPC at fixed rates, decisions, tuner, guard.

Timing model (simulated time, deterministic enough for tests)
--------------------------------------------------------------
The car and the MPC run in *simulated* time: the vehicle integrates at 100 Hz and the MPC steps
at ``profile.mpc.rate_hz`` (20 Hz: one step per 50 ms of simulated time). Every
``profile.decision.period_s`` of simulated time (and at once when a new instruction arrives)
the last ``window_s`` seconds become a state window and a *cycle* starts: decision, and on
"change" the tuner and the guard review. A cycle runs in a worker thread (a
``concurrent.futures.Future`` on a daemon thread), never in the control step. Two latency modes
decide when its result reaches the car:

``realtime`` (``policyllm drive``)
    The model's wall-clock latency is charged in simulated time: a cycle started at simulated
    time ``t0`` that took ``L`` wall seconds is applied at the first control step at or after
    ``t0 + L``, and the MPC keeps stepping with the set in force meanwhile. While a cycle is in
    flight the simulation may not run ahead of the wall clock (it sleeps between steps until
    the wall clock catches up: a real car cannot outrun its model). A cycle still running
    ``cycle_timeout_s`` wall seconds after it started is abandoned and logged as a timeout;
    the set in force stays.
``instant`` (tests, ``eval``)
    Simulated time stands still while a cycle runs: the loop waits for the worker (up to the
    timeout) and applies its result before the next control step. The run is then independent
    of the machine's speed: the same backend outputs give the same trajectory.

In both modes a committed set reaches the MPC only through the guard's
:class:`~policyllm.guard.ParameterStore` (review in the worker, atomic commit in the loop
between two control steps; a verdict reviewed against a set that is no longer current is
refused by the store), and the MPC step itself never waits for a model.

Timeouts are per phase (:mod:`policyllm.stages.worker`); a late answer is dropped, never
committed. The hooks (:class:`PipelineHooks`, and :func:`pipeline_from_parts` for the parts of
``policyllm.faults.PipelineParts``) inject faults: any backend, an embedder that fails to load,
an MPC with failing solves, corrupted windows and scheduled (possibly invalid) profile reloads.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, fields
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

from ..guard.context import context_from_window
from ..guard.feasibility import PLAN_FIELDS
from ..llm import Backend
from ..rag.targets import MemoryTargets
from ..sim.loop import FaultSpec, History, run_closed_loop, vehicle_params_for
from ..sim.track import Track
from ..sim.vehicle import CarState, StartPose
from ..spec import Profile, SpecError, load_profile
from ..state import StateWindow
from .assembly import StageBuilder, pipeline_from_parts
from .audit import AuditLog
from .decision import DecisionOutcome, DecisionStage
from .fallback import CONFIRM_AFTER_S, LastKnownGood
from .intent_check import IntentCheck
from .records import CycleRecord, DriveResult, Snapshot, drive_header
from .schedule import DEFAULT_INSTRUCTIONS, ProfileReload, ScheduledInstruction, parse_instruction
from .tuner import TunerResult, TunerStage
from .windows import clean_window, window_from_states
from .worker import MAX_ABANDONED_WORKERS as MAX_BUSY
from .worker import CycleWork, Job, LoopState, Phase, run_cycle, start_worker, watch_job

if TYPE_CHECKING:  # imported lazily below: policyllm.mpc and policyllm.sim import each other
    from ..mpc.controller import KinematicMPC

__all__ = [
    "LatencyMode",
    "ScheduledInstruction",
    "ProfileReload",
    "PipelineHooks",
    "CycleRecord",
    "Snapshot",
    "DriveResult",
    "Pipeline",
    "parse_instruction",
    "pipeline_from_parts",
    "window_from_states",
    "DEFAULT_INSTRUCTIONS",
]

log = logging.getLogger(__name__)

LatencyMode = Literal["realtime", "instant"]


@dataclass
class PipelineHooks:
    """Ways in for fault injection and live views (all optional)."""

    window_filter: Callable[[StateWindow], StateWindow] | None = None  # every window passes it
    solver_faults: FaultSpec = None  # control steps (or a predicate) whose MPC solve fails
    reloads: Sequence[ProfileReload] = ()
    on_cycle: Callable[[CycleRecord], None] | None = None  # after each cycle ends
    on_event: Callable[[dict[str, Any]], None] | None = None  # after each event is logged
    on_progress: Callable[[Snapshot], None] | None = None  # every ``progress_every_s``
    progress_every_s: float = 0.25  # [s] simulated


# ----------------------------------------------------------------------------- pipeline
class Pipeline:
    """Drive a track with the decision and tuner stages in the loop (see module docstring)."""

    def __init__(
        self,
        profile: Profile,
        track: Track,
        backend: Backend,
        *,
        mpc: KinematicMPC | None = None,
        memories: Any = None,
        embedder: Any = None,
        embedder_factory: Callable[[], Any] | None = None,
        profile_loader: Callable[..., Profile] = load_profile,
        audit: AuditLog | None = None,
        hooks: PipelineHooks | None = None,
        latency: LatencyMode = "realtime",
        cycle_timeout_s: float | None = None,
        decision_cache_dir: Path | None | bool = None,
        start: StartPose | None = None,
        tuner_options: Mapping[str, Any] | None = None,
        track_limits: bool = True,
        tuner_class: type[TunerStage] = TunerStage,
    ) -> None:
        """``mpc``: a prebuilt controller for ``track`` (default: built from the profile).
        ``memories``: a MemoryStore shared by both stages (None: built from the profile with
        ``embedder``, or with what ``embedder_factory()`` returns; when that raises
        EmbedderUnavailable both stages run without retrieval, logged). ``profile_loader``
        reads reloaded profile files. ``cycle_timeout_s``: wall seconds each phase of a cycle
        may take (default: ``decision.timeout_s`` / ``tuner.timeout_s``).
        ``decision_cache_dir``: the compiled-spec cache (None: the profile's/default folder;
        False: memory only). ``track_limits``: give the guard the track's limits with every
        feasibility context. ``tuner_class``: a TunerStage subclass (the soak's raw path)."""
        if latency not in ("realtime", "instant"):
            raise ValueError(f"unknown latency mode {latency!r}; use realtime or instant")
        self.track = track
        self.track_limits = track_limits
        self.backend = backend
        self.audit = audit or AuditLog(None)
        self.hooks = hooks or PipelineHooks()
        self.latency: LatencyMode = latency
        self.start = start
        self._profile_loader = profile_loader
        self._builder = StageBuilder(
            backend, embedder=embedder, embedder_factory=embedder_factory, memories=memories,
            decision_cache_dir=decision_cache_dir, tuner_options=dict(tuner_options or {}),
            cycle_timeout_s=cycle_timeout_s, tuner_class=tuner_class,
        )
        self.events: list[dict[str, Any]] = []
        self.cycles: list[CycleRecord] = []
        self._proposals: dict[tuple[Any, ...], TunerResult] = {}
        self._install(profile, initial=None)
        if mpc is None:
            from ..mpc.controller import KinematicMPC

            mpc = KinematicMPC(track, profile.mpc, profile.parameters)
        self.mpc = mpc
        self.mpc.set_parameters(dict(self.store.values))

    def _install(self, profile: Profile, initial: Mapping[str, float] | None) -> None:
        """Build guard, store and stages for ``profile`` (raises SpecError when unusable)."""
        built = self._builder.build(profile, initial)
        self.profile, self.guard, self.store = built.profile, built.guard, built.store
        self.decision, self.tuner, self.memories = built.decision, built.tuner, built.memories
        self.decision_timeout_s = built.decision_timeout_s
        self.tuner_timeout_s = built.tuner_timeout_s
        targets = (MemoryTargets(self.memories.memories("mpc"), profile.behaviours,
                                 profile.parameters) if self.memories is not None else None)
        self._intent = IntentCheck(profile.intent_check, profile.behaviours,  # a reload: anew
                                   profile.decision.window_s, targets=targets)
        previous = getattr(self, "_lkg", None)
        self._lkg = LastKnownGood(
            failures=profile.mpc.max_failures_before_brake,
            confirm_steps=max(1, round(CONFIRM_AFTER_S * profile.mpc.rate_hz)),
            failed_sets=previous.failed_sets if previous is not None else set(),
        )

    # ------------------------------------------------------------ events
    def _event(self, t_s: float, kind: str, detail: str, **extra: Any) -> None:
        event = {"t_s": round(t_s, 4), "kind": kind, "detail": detail, **extra}
        self.events.append(event)
        self.audit.write("event", **event)
        level = logging.WARNING if kind in ("profile_refused", "retrieval_off", "brake",
                                            "crash", "worker_busy", "rollback") else logging.INFO
        log.log(level, "t=%.2f s %s: %s", t_s, kind, detail)
        if self.hooks.on_event is not None:
            self.hooks.on_event(event)

    # ------------------------------------------------------------ the run
    def run(
        self,
        seconds: float,
        instructions: Sequence[ScheduledInstruction | str] = (),
        header: Mapping[str, Any] | None = None,
    ) -> DriveResult:
        """Drive for ``seconds`` simulated seconds with the scripted instructions."""
        if not math.isfinite(seconds) or seconds <= 0:
            raise ValueError("seconds must be a positive number")
        schedule = sorted(
            (parse_instruction(i) if isinstance(i, str) else i for i in instructions),
            key=lambda s: s.t_s,
        )
        reloads = sorted(self.hooks.reloads, key=lambda r: r.t_s)
        self.audit.write("header", **drive_header(
            self.profile, self.track.name, self.backend, self.tuner, self.latency, seconds,
            dict(self.store.values), schedule), **dict(header or {}))
        state = LoopState(schedule=list(schedule), reloads=list(reloads))
        if self._builder.retrieval_note is not None:
            self._event(0.0, "retrieval_off", self._builder.retrieval_note)
            state.retrieval_logged = True
        wall_start = time.perf_counter()
        trajectory = run_closed_loop(
            self.track,
            self.mpc,
            vehicle_params=vehicle_params_for(self.profile.mpc, self.profile.sim),
            seconds=seconds,
            start=self.start,
            on_step=lambda t, car, history: self._on_step(t, car, history, state),
            solver_faults=self.hooks.solver_faults,
        )
        if state.job is not None:
            self._finish_unapplied(state.job, trajectory.duration_s)
        self._trajectory_events(state, trajectory.events, math.inf)
        result = DriveResult(
            trajectory=trajectory, cycles=list(self.cycles), events=list(self.events),
            parameters=dict(self.store.values), deadline_ms=1000.0 / self.profile.mpc.rate_hz,
            wall_s=time.perf_counter() - wall_start,
        )
        self.audit.write("summary", **result.summary())
        return result

    def _on_step(self, t: float, car: CarState, history: History, state: LoopState
                 ) -> dict[str, float] | None:
        self._trajectory_events(state, history.events, t)
        rolled_back = self._lkg.observe(history.successes, self.store)
        if rolled_back is not None:
            self._event(t, "rollback", rolled_back, parameters=dict(self.store.values))
        while state.schedule and state.schedule[0].t_s <= t + 1e-9:
            item = state.schedule.pop(0)
            state.instruction = item.text
            state.triggered = True
            self._intent.reset(item.text)
            self._event(t, "instruction", item.text)
        while state.reloads and state.reloads[0].t_s <= t + 1e-9:
            self._reload(state.reloads.pop(0), t, state)
        update: dict[str, float] | None = None
        if state.job is not None:
            update = self._poll(state, t)
        if state.job is None and self._intent.due(t):
            self._intent_events(t, state, self._intent.check(t, lambda: clean_window(
                history.window(self.profile.decision.window_s), self.profile.decision.window_s,
                self.profile.decision.samples, self.track), dict(self.store.values)))
        if state.job is None and state.instruction and (state.triggered or t >= state.next_due):
            if self._start_cycle(state, t, car, history):
                state.triggered = False
                state.next_due = t + self.profile.decision.period_s
            if state.job is not None and self.latency == "instant":
                update = self._poll(state, t) or update
        if state.version != self.store.version:  # a commit or a profile swap
            state.version = self.store.version
            update = dict(self.store.values)
            self._lkg.applied(len(history.successes), self.store)
        self._progress(state, t, car)
        return update

    # ------------------------------------------------------------ cycles
    def _start_cycle(self, state: LoopState, t: float, car: CarState, history: History
                     ) -> bool:
        """Build the window and start a worker; False when the cycle cannot start yet."""
        busy = [th for th in state.abandoned if th.is_alive()]
        state.abandoned = busy
        window_s = self.profile.decision.window_s
        if car.time < window_s - 1e-9:
            return False  # the first full window is not there yet: try again next step
        states = history.window(window_s)
        state.cycle += 1
        record = CycleRecord(state.cycle, t, "instruction" if state.triggered else "period",
                             state.instruction, version=self.store.version)
        if len(busy) >= MAX_BUSY:
            record.status = "skipped"
            record.error = f"{len(busy)} timed-out model calls still run; cycle skipped"
            self._event(t, "worker_busy", record.error)
            self._close(record)
            return True
        reading = window_from_states(states, self.profile.decision.samples, self.track)
        window = reading
        if self.hooks.window_filter is not None:  # what the stages see may be corrupted;
            window = self.hooks.window_filter(reading)  # the guard keeps the car's reading
        record.window = window.to_dict()
        clean = window.sanitize(min_samples=2)
        record.window_problems = list(clean.problems)
        if clean.window is None:
            record.status = "skipped"
            record.error = "state window unusable: " + "; ".join(clean.problems)
            self._close(record)
            return True
        try:
            context = context_from_window(reading, self.profile.mpc, self.track,
                                          limits=self.track_limits,
                                          plan=self.mpc.horizon_plan())
            record.context = {f.name: getattr(context, f.name) for f in fields(context)
                              if f.name not in PLAN_FIELDS}  # no deep copy of the plans
        except ValueError as exc:
            context = None
            record.window_problems.append(f"no feasibility context: {exc}")
        current = dict(self.store.values)
        instruction = state.instruction
        decision, tuner = self.decision, self.tuner
        usable = clean.window
        phase = Phase("decision", self.decision_timeout_s)
        tuner_limit = self.tuner_timeout_s
        exclude, tune, self._context = self._intent.excluded, self._intent.tune, context
        query = self._intent.query

        def work() -> CycleWork:
            return run_cycle(lambda w, i: self._decide(decision, w, i), tuner, usable,
                             instruction, current, context, phase, tuner_limit, self._proposals,
                             exclude, tune, query)

        future, thread = start_worker(work, f"policyllm-cycle-{state.cycle}")
        state.job = Job(record, future, thread, time.perf_counter(), self.guard, phase, tune)
        return True

    def _decide(self, decision: DecisionStage, window: StateWindow, instruction: str
                ) -> tuple[DecisionOutcome, str | None]:
        """Decide; when retrieval cannot load, switch the stage to no retrieval and retry."""
        from ..rag import EmbedderUnavailable

        try:
            return decision.decide(window, instruction), None
        except EmbedderUnavailable as exc:
            note = f"decision retrieval unavailable ({exc}); deciding without retrieval"
            with self._swap_lock:
                if decision is self.decision:
                    self.decision = self._builder.decision_stage(self.profile, self.memories,
                                                                 rag=False)
                fallback = self.decision
            return fallback.decide(window, instruction), note

    _swap_lock = threading.Lock()
    _context = None  # the feasibility context of the last cycle (the intent fallback's)

    def _poll(self, state: LoopState, t: float) -> dict[str, float] | None:
        """Apply the cycle in flight when it is due; handle timeouts (see module docstring)."""
        job = state.job
        assert job is not None
        outcome = watch_job(job, self.latency == "instant", t - job.record.t_s)
        if outcome == "timeout":
            return self._timeout(state, t)
        if outcome == "due":
            return self._apply(state, t)
        return None

    def _timeout(self, state: LoopState, t: float) -> None:
        job = state.job
        assert job is not None
        record = job.record
        record.status = "timeout"
        record.error = (f"the {job.phase.name} phase ran past its {job.phase.limit_s:g} s "
                        "timeout; the parameters in force stay")
        record.applied_t_s = t
        record.wall_ms = (time.perf_counter() - job.wall_start) * 1e3
        state.abandoned.append(job.thread)
        state.job = None
        self._close(record)

    def _apply(self, state: LoopState, t: float) -> None:
        """Read the worker's result and commit its verdict (between two control steps)."""
        job = state.job
        assert job is not None
        state.job = None
        record = job.record
        record.applied_t_s = t
        try:
            work: CycleWork = job.future.result(timeout=0)
        except Exception as exc:  # noqa: BLE001 - a stage bug: log it, keep the set in force
            log.exception("cycle %d failed", record.cycle)
            record.status = "error"
            record.error = f"{type(exc).__name__}: {exc}"
            record.wall_ms = (time.perf_counter() - job.wall_start) * 1e3
            self._close(record)
            return None
        if work.retrieval_note:
            self._event(t, "retrieval_off", work.retrieval_note)
        record.decision, record.tuner = work.decision, work.tuner
        record.decision_ms, record.tuner_ms, record.wall_ms = (
            work.decision_ms, work.tuner_ms, work.wall_ms)
        if work.tuner is not None:
            if work.tuner.retrieval_error and not state.retrieval_logged:
                state.retrieval_logged = True
                self._event(t, "retrieval_off", work.tuner.retrieval_error)
            record.llm_ms = work.tuner.latency.llm_ms
            record.guard_ms = work.tuner.latency.guard_ms
        record.status = self._commit(record, job)
        record.version = self.store.version
        self._close(record)
        self._intent_events(t, state, self._intent.after_cycle(t, record))

    def _intent_events(self, t: float, state: LoopState, events: Sequence[Any]) -> None:
        """Log the intent check's steps; a retry starts a cycle at once."""
        for event in events:
            self._event(t, event.kind, event.detail, **event.extra)
            if event.kind == "intent_retry":
                state.triggered = True
            elif "fallback" in event.extra and self.store.submit(
                    event.extra["fallback"]["values"], self._context).accepted:
                self._event(t, "intent_fallback", f"back to {event.extra['fallback']['memory']}"
                            f"'s set", parameters=dict(self.store.values))

    def _commit(self, record: CycleRecord, job: Job) -> str:
        decision, tuner = record.decision, record.tuner
        if decision is not None and decision.decision.action == "change" and not job.tune:
            record.error = "intent not reached: tuning held until a new instruction"
            return "held"
        if decision is None or decision.decision.action != "change" or tuner is None:
            return "continue"
        if tuner.error is not None or tuner.verdict is None:
            record.error = tuner.error
            return "error"
        verdict = tuner.verdict
        if not verdict.accepted:
            return "rejected"
        if not verdict.changed():
            return "unchanged"
        if job.guard is not self.guard:
            record.error = "the profile was reloaded while the model ran; proposal dropped"
            return "stale"
        if self._lkg.has_failed(verdict.committed):
            record.error = "the MPC failed with this set before and it was rolled back"
            return "rejected"
        if not self.store.commit(verdict):
            record.error = "the store refused the verdict (the set changed meanwhile)"
            return "stale"
        tuner.committed = True
        record.committed = True
        record.diff = verdict.changed()
        return "committed"

    def _finish_unapplied(self, job: Job, t: float) -> None:
        record = job.record
        job.thread.join(max(job.phase.remaining_s(), 0.0))  # a model call must not outlive us
        record.status = "unfinished"
        record.error = "the drive ended before the cycle's result was due"
        record.wall_ms = (time.perf_counter() - job.wall_start) * 1e3
        self._close(record)

    def _close(self, record: CycleRecord) -> None:
        self.cycles.append(record)
        self.audit.write("cycle", **record.to_dict())
        if self.hooks.on_cycle is not None:
            self.hooks.on_cycle(record)

    # ------------------------------------------------------------ profile reloads
    def _reload(self, reload: ProfileReload, t: float, state: LoopState) -> None:
        source = reload.source
        label = (getattr(source, "__name__", "profile") if callable(source)
                 else str(source or "builtin:default"))
        try:
            profile = source() if callable(source) else self._profile_loader(source)
            self._install(profile, initial=dict(self.store.values))
        except SpecError as exc:
            problems = [p.describe(exc.source) for p in exc.problems]
            self._event(t, "profile_refused", f"{label}: {len(problems)} problem(s); the "
                        f"profile {self.profile.name!r} stays", problems=problems)
            return
        except (OSError, ValueError) as exc:
            self._event(t, "profile_refused", f"{label}: {type(exc).__name__}: {exc}; the "
                        f"profile {self.profile.name!r} stays")
            return
        note = ""
        if profile.mpc != self.mpc.settings:
            note = " (MPC settings take effect on the next drive)"
        self._event(t, "profile_reloaded", f"{label}: now {profile.name!r}{note}",
                    parameters=dict(self.store.values))
        state.version = -1  # push the (possibly projected) set to the MPC

    # ------------------------------------------------------------ bookkeeping
    def _trajectory_events(self, state: LoopState, events: Sequence[Any], t: float) -> None:
        while state.events_seen < len(events):
            event = events[state.events_seen]
            state.events_seen += 1
            if event.kind in ("brake", "crash", "lap", "solver_failure"):
                self._event(event.time, event.kind, event.detail)

    def _progress(self, state: LoopState, t: float, car: CarState) -> None:
        hook = self.hooks.on_progress
        if hook is None or t + 1e-9 < state.next_progress:
            return
        state.next_progress = t + self.hooks.progress_every_s
        hook(Snapshot.of(self.cycles, t, car.v, car.d_pos, state.instruction,
                         in_flight=state.job is not None))
