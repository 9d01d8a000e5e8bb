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

Timeouts are per phase: the decision phase of a cycle may take ``decision.timeout_s`` wall
seconds and the tuner phase ``tuner.timeout_s`` (``cycle_timeout_s`` overrides both); a phase
past its limit ends the cycle as a timeout even when the backend ignores its own timeout, and
a late answer is dropped, never committed.

Hooks for fault injection (issue 7, the parts of ``policyllm.faults.PipelineParts``): any
``backend`` (hanging, raising, returning junk), an ``embedder_factory`` whose embedder fails
to load (retrieval is switched off and logged), a prebuilt ``mpc`` (e.g. with failing solves:
the MPC brakes after ``max_failures_before_brake``), ``window_filter`` to corrupt state windows
(unusable windows skip the cycle, logged) and ``profile_loader`` for scheduled reloads (an
invalid profile is refused and the old one kept, logged). :func:`pipeline_from_parts` builds a
pipeline from such parts.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import Future
from concurrent.futures import wait as futures_wait
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from ..guard import FeasibilityContext, Guard, ParameterStore
from ..llm import Backend
from ..sim.loop import FaultSpec, History, Trajectory, run_closed_loop, vehicle_params_for
from ..sim.track import Track
from ..sim.vehicle import CarState, StartPose
from ..spec import Profile, SpecError, load_profile
from ..state import StateWindow
from .audit import AuditLog
from .decision import DecisionOutcome, DecisionStage
from .tuner import TunerLatency, TunerResult, TunerStage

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
    "feasibility_context",
    "track_limits",
    "DEFAULT_INSTRUCTIONS",
    "CORRIDOR_BUFFER_M",
]

log = logging.getLogger(__name__)

LatencyMode = Literal["realtime", "instant"]
DEFAULT_INSTRUCTIONS = ("t=0:Drive normally", "t=10:Stay in the middle of the track",
                        "t=20:Reverse the car at -1 m/s")
CORRIDOR_BUFFER_M = 0.05  # corridor the guard leaves at the narrowest point of the track [m]
MAX_ABANDONED_WORKERS = 2  # cycles skipped while this many timed-out workers still run


# ----------------------------------------------------------------------------- inputs
@dataclass(frozen=True)
class ScheduledInstruction:
    """A person's instruction that arrives at simulated time ``t_s``."""

    t_s: float  # [s]
    text: str


def parse_instruction(spec: str) -> ScheduledInstruction:
    """``"t=20:Reverse the car"`` -> (20 s, "Reverse the car"); plain text arrives at t = 0.

    Raises ValueError for an empty text or a time that is not a finite, non-negative number.
    """
    text = spec.strip()
    t_s = 0.0
    if text.lower().startswith("t="):
        head, sep, rest = text[2:].partition(":")
        if not sep:
            raise ValueError(f"{spec!r}: write t=SECONDS:INSTRUCTION, e.g. 't=20:Reverse the car'")
        try:
            t_s = float(head.strip().rstrip("s"))
        except ValueError:
            raise ValueError(f"{spec!r}: {head!r} is not a time in seconds") from None
        text = rest.strip()
    if not math.isfinite(t_s) or t_s < 0:
        raise ValueError(f"{spec!r}: the time must be a finite number of seconds >= 0")
    if not text:
        raise ValueError(f"{spec!r}: the instruction text is empty")
    return ScheduledInstruction(t_s, text)


@dataclass(frozen=True)
class ProfileReload:
    """Reload the profile at simulated time ``t_s``: a file (None: the built-in default),
    read through the pipeline's ``profile_loader``, or a callable that returns a Profile (or
    raises SpecError)."""

    t_s: float
    source: str | Path | Callable[[], Profile] | None = None


@dataclass
class PipelineHooks:
    """Ways in for fault injection and live views (all optional)."""

    window_filter: Callable[[StateWindow], StateWindow] | None = None  # every window passes it
    solver_faults: FaultSpec = None  # control steps (or a predicate) whose MPC solve fails
    reloads: Sequence[ProfileReload] = ()
    on_cycle: Callable[[CycleRecord], None] | None = None  # after each cycle ends
    on_progress: Callable[[Snapshot], None] | None = None  # every ``progress_every_s``
    progress_every_s: float = 0.25  # [s] simulated


# ----------------------------------------------------------------------------- outputs
@dataclass
class CycleRecord:
    """One decision period, as the audit log records it."""

    cycle: int
    t_s: float  # simulated time the cycle started [s]
    trigger: str  # period | instruction
    instruction: str
    status: str = "pending"  # continue | committed | unchanged | rejected | error | timeout
    #                          | skipped | stale
    window: dict[str, Any] | None = None  # LLMxRobot robot-state object
    window_problems: list[str] = field(default_factory=list)
    decision: DecisionOutcome | None = None
    tuner: TunerResult | None = None
    committed: bool = False
    diff: dict[str, tuple[float, float]] = field(default_factory=dict)
    applied_t_s: float | None = None  # simulated time the result reached the loop [s]
    version: int = 0  # store version after the cycle
    error: str | None = None
    wall_ms: float = 0.0  # worker wall time [ms]
    decision_ms: float = 0.0
    tuner_ms: float = 0.0
    guard_ms: float = 0.0
    llm_ms: float = 0.0  # model time in the tuner [ms]

    def to_dict(self) -> dict[str, Any]:
        decision = None
        if self.decision is not None:
            decision = self.decision.model_dump(mode="json")
        return {
            "cycle": self.cycle,
            "t_s": round(self.t_s, 4),
            "trigger": self.trigger,
            "instruction": self.instruction,
            "status": self.status,
            "window": self.window,
            "window_problems": list(self.window_problems),
            "decision": decision,
            "tuner": self.tuner.to_dict() if self.tuner is not None else None,
            "verdict": (self.tuner.verdict.to_dict()
                        if self.tuner is not None and self.tuner.verdict is not None else None),
            "committed": self.committed,
            "diff": {k: {"old": a, "new": b} for k, (a, b) in self.diff.items()},
            "applied_t_s": None if self.applied_t_s is None else round(self.applied_t_s, 4),
            "version": self.version,
            "error": self.error,
            "latency": {
                "wall_ms": self.wall_ms,
                "decision_ms": self.decision_ms,
                "tuner_ms": self.tuner_ms,
                "llm_ms": self.llm_ms,
                "guard_ms": self.guard_ms,
            },
        }


@dataclass(frozen=True)
class Snapshot:
    """What a live view shows."""

    t_s: float
    speed_mps: float
    lateral_offset_m: float  # from the centerline, + left
    instruction: str
    last_decision: str
    last_commit: str
    cycles: int
    commits: int
    in_flight: bool


@dataclass
class DriveResult:
    """A finished drive."""

    trajectory: Trajectory
    cycles: list[CycleRecord]
    events: list[dict[str, Any]]
    parameters: dict[str, float]  # in force at the end
    deadline_ms: float  # the control period [ms]
    wall_s: float

    @property
    def decisions(self) -> int:
        return sum(1 for c in self.cycles if c.decision is not None)

    @property
    def commits(self) -> int:
        return sum(1 for c in self.cycles if c.committed)

    @property
    def rejected(self) -> int:
        return sum(1 for c in self.cycles if c.status == "rejected")

    @property
    def modified(self) -> int:
        """Commits the guard changed on the way (projection, rate limit, repair, drops)."""
        return sum(1 for c in self.cycles if c.committed and c.tuner is not None
                   and c.tuner.verdict is not None and c.tuner.verdict.status != "accepted")

    def count(self, status: str) -> int:
        return sum(1 for c in self.cycles if c.status == status)

    def model_latencies_ms(self) -> list[float]:
        """Model time of every cycle that called a model (decision compile or tuner) [ms]."""
        out = []
        for c in self.cycles:
            model_ms = c.llm_ms + (c.decision.model_ms if c.decision is not None else 0.0)
            if model_ms > 0:
                out.append(model_ms)
        return out

    def deadline_misses(self) -> int:
        return int(np.sum(self.trajectory.solve_ms > self.deadline_ms))

    def summary(self) -> dict[str, Any]:
        """The JSON summary (``--json``): laps, crashes, metrics, decisions, commits, ..."""
        from ..eval.metrics import compute_metrics

        traj = self.trajectory
        metrics = compute_metrics(traj, scope="all")
        latencies = self.model_latencies_ms()
        solve = traj.solve_ms
        return {
            "laps": traj.laps_completed,
            "crashes": sum(1 for e in traj.events if e.kind == "crash"),
            "metrics": metrics.as_dict(),
            "decisions": self.decisions,
            "commits": self.commits,
            "rejected_proposals": self.rejected,
            "modified_commits": self.modified,
            "cycles": len(self.cycles),
            "cycle_status": {s: self.count(s) for s in sorted({c.status for c in self.cycles})},
            "model_latency_ms": _percentiles(latencies),
            "mpc_step_ms": _percentiles(list(solve)),
            "mpc_deadline_ms": self.deadline_ms,
            "mpc_deadline_misses": self.deadline_misses(),
            "mpc_steps": int(len(solve)),
            "solver_failures": int(np.sum(~traj.success)),
            "simulated_s": traj.duration_s,
            "wall_s": self.wall_s,
            "track": traj.track,
            "parameters": dict(self.parameters),
        }


def _percentiles(values: Sequence[float]) -> dict[str, float | int | None]:
    if not values:
        return {"n": 0, "p50": None, "p90": None, "p99": None, "max": None}
    arr = np.asarray(values, dtype=float)
    return {"n": int(arr.size), "p50": float(np.percentile(arr, 50)),
            "p90": float(np.percentile(arr, 90)), "p99": float(np.percentile(arr, 99)),
            "max": float(arr.max())}


# ----------------------------------------------------------------------------- helpers
def window_from_states(states: Sequence[CarState], samples: int, track: Track | None = None
                       ) -> StateWindow:
    """A LLMxRobot state window of ``samples`` evenly spaced states (oldest first).

    ``d_pos`` is the centerline offset; with ``track`` the racing-line offset goes to
    ``d_race``. Flags hold when any chosen sample has them.
    """
    if len(states) < 1:
        raise ValueError("no states to build a window from")
    count = min(samples, len(states))
    index = np.unique(np.linspace(0, len(states) - 1, count).round().astype(int))
    picked = [states[i] for i in index]
    channels: dict[str, list[float]] = {
        "s_pos": [s.s_pos for s in picked],
        "d_pos": [s.d_pos for s in picked],
        "s_speed": [s.s_speed for s in picked],
        "d_speed": [s.d_speed for s in picked],
        "d_left": [s.d_left for s in picked],
        "d_right": [s.d_right for s in picked],
    }
    if track is not None:
        channels["d_race"] = [float(track.raceline.to_frenet(s.x, s.y)[1]) for s in picked]
    return StateWindow(
        picked[-1].time - picked[0].time,
        channels,
        reversing=any(s.reversing for s in picked),
        crashed=any(s.crashed for s in picked),
        facing_wall=any(s.facing_wall for s in picked),
    )


MIN_BRAKE_MPS2 = 1.0  # braking a committed set must keep available [m/s^2]
MIN_MARGIN_M = 0.05  # smallest track_safety_margin: the plan never runs along the wall [m]


def track_limits(track: Track) -> dict[str, float]:
    """The guard's track-level limits: the slowest speed of the track's reference profile
    (the MPC never plans faster than that profile unless v_min lifts it), the braking a set
    must keep, the racing line's sharpest curvature and the smallest safety margin (see
    :class:`~policyllm.guard.FeasibilityContext`). Without them the declared space admits
    sets that cannot brake or that force a corner speed the car cannot hold."""
    return {"speed_limit_mps": float(np.min(track.v_ref)), "min_brake_mps2": MIN_BRAKE_MPS2,
            "max_curvature_radpm": float(np.max(np.abs(track.raceline.kappa))),
            "min_margin_m": MIN_MARGIN_M}


def feasibility_context(profile: Profile, track: Track, state: CarState,
                        limits: bool = True) -> FeasibilityContext:
    """The guard's view of the car: its speed and offset now, and the *narrowest* half-widths
    of the whole track, shrunk by half the car and :data:`CORRIDOR_BUFFER_M`.

    The narrowest widths make the check conservative on purpose: a committed
    ``track_safety_margin`` then leaves a corridor everywhere on the track, not only here.
    ``limits`` adds :func:`track_limits` (on by default).
    """
    center = track.centerline
    shrink = 0.5 * profile.mpc.car_width_m + CORRIDOR_BUFFER_M
    left = max(float(np.min(center.d_left)) - shrink, 1e-3)
    right = max(float(np.min(center.d_right)) - shrink, 1e-3)
    speed = state.v if math.isfinite(state.v) else 0.0
    offset = state.d_pos if math.isfinite(state.d_pos) else 0.0
    return FeasibilityContext.from_mpc(
        profile.mpc, speed_mps=float(speed), lateral_offset_m=float(offset),
        half_width_left_m=left, half_width_right_m=right,
        **(track_limits(track) if limits else {}),
    )


def _start_worker(fn: Callable[[], Any], name: str) -> tuple[Future, threading.Thread]:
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
class _Work:
    """What a worker hands back."""

    decision: DecisionOutcome | None = None
    tuner: TunerResult | None = None
    decision_ms: float = 0.0
    tuner_ms: float = 0.0
    wall_ms: float = 0.0
    retrieval_note: str | None = None


class _Phase:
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
class _Job:
    record: CycleRecord
    future: Future
    thread: threading.Thread
    wall_start: float
    guard: Guard
    phase: _Phase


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
    ) -> None:
        """``mpc``: a prebuilt controller for ``track`` (default: built from the profile).
        ``memories``: a MemoryStore shared by both stages (None: built from the profile with
        ``embedder``, or with what ``embedder_factory()`` returns; when that raises
        EmbedderUnavailable both stages run without retrieval, logged). ``profile_loader``
        reads reloaded profile files. ``cycle_timeout_s``: wall seconds each phase of a cycle
        may take (default: ``decision.timeout_s`` / ``tuner.timeout_s``).
        ``decision_cache_dir``: the compiled-spec cache (None: the profile's/default folder;
        False: memory only). ``track_limits``: give the guard the track's limits
        (:func:`track_limits`) with every feasibility context."""
        if latency not in ("realtime", "instant"):
            raise ValueError(f"unknown latency mode {latency!r}; use realtime or instant")
        self.track = track
        self.track_limits = track_limits
        self.backend = backend
        self.audit = audit or AuditLog(None)
        self.hooks = hooks or PipelineHooks()
        self.latency: LatencyMode = latency
        self.start = start
        self._embedder = embedder
        self._embedder_factory = embedder_factory
        self._profile_loader = profile_loader
        self._retrieval_note: str | None = None
        self._memories = memories
        self._decision_cache_dir = decision_cache_dir
        self._tuner_options = dict(tuner_options or {})
        self._explicit_timeout = cycle_timeout_s
        self.events: list[dict[str, Any]] = []
        self.cycles: list[CycleRecord] = []
        self._proposals: dict[tuple[Any, ...], TunerResult] = {}
        self._install(profile, initial=None)
        if mpc is None:
            from ..mpc.controller import KinematicMPC

            mpc = KinematicMPC(track, profile.mpc, profile.parameters)
        self.mpc = mpc
        self.mpc.set_parameters(dict(self.store.values))

    # ------------------------------------------------------------ building the stages
    def _memory_store(self, profile: Profile) -> Any:
        """The memories both stages retrieve from; None when the embedder cannot load."""
        if self._memories is not None:
            return self._memories
        from ..rag import EmbedderUnavailable, MemoryStore

        if self._embedder is None and self._embedder_factory is not None:
            try:
                self._embedder = self._embedder_factory()
            except EmbedderUnavailable as exc:
                self._retrieval_note = (f"the embedder cannot load ({exc}); both stages run "
                                        "without retrieval")
                log.warning(self._retrieval_note)
                return None
        return MemoryStore.from_settings(profile.memories, profile.parameters, self._embedder)

    def _install(self, profile: Profile, initial: Mapping[str, float] | None) -> None:
        """Build guard, store and stages for ``profile`` (raises SpecError when unusable)."""
        guard = Guard(profile.parameters)
        store = ParameterStore(guard, initial)
        memories = self._memory_store(profile)
        cache: Any = self._decision_cache_dir
        decision = DecisionStage(
            profile, self.backend, embedder=self._embedder, memory_store=memories,
            cache_dir=False if cache is False else cache,
            **({"rag": False} if memories is None else {}),
        )
        tuner = TunerStage(profile.parameters, self.backend, settings=profile.tuner,
                           memories=memories, guard=guard, **self._tuner_options)
        self.profile, self.guard, self.store = profile, guard, store
        self.decision, self.tuner, self.memories = decision, tuner, memories
        explicit = self._explicit_timeout
        self.decision_timeout_s = explicit if explicit is not None else profile.decision.timeout_s
        self.tuner_timeout_s = explicit if explicit is not None else profile.tuner.timeout_s

    # ------------------------------------------------------------ events
    def _event(self, t_s: float, kind: str, detail: str, **extra: Any) -> None:
        event = {"t_s": round(t_s, 4), "kind": kind, "detail": detail, **extra}
        self.events.append(event)
        self.audit.write("event", **event)
        level = logging.WARNING if kind in ("profile_refused", "retrieval_off", "brake",
                                            "crash", "worker_busy") else logging.INFO
        log.log(level, "t=%.2f s %s: %s", t_s, kind, detail)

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
        self.audit.write(
            "header",
            profile={"name": self.profile.name, "source": self.profile.source},
            track=self.track.name,
            backend={"kind": getattr(self.backend, "kind", "?"), "model": self.tuner.model_name},
            latency=self.latency,
            seconds=seconds,
            decision=self.profile.decision.model_dump(mode="json"),
            tuner={**self.profile.tuner.model_dump(mode="json"), "form": self.tuner.form,
                   "top_k": self.tuner.top_k},
            mpc=self.profile.mpc.model_dump(mode="json"),
            space=self.profile.parameters.model_dump(mode="json"),
            initial=dict(self.store.values),
            instructions=[{"t_s": s.t_s, "text": s.text} for s in schedule],
            **dict(header or {}),
        )
        state = _LoopState(schedule=list(schedule), reloads=list(reloads))
        if self._retrieval_note is not None:
            self._event(0.0, "retrieval_off", self._retrieval_note)
            state.retrieval_logged = True
        wall_start = time.perf_counter()
        trajectory = run_closed_loop(
            self.track,
            self.mpc,
            vehicle_params=vehicle_params_for(self.profile.mpc),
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

    def _on_step(self, t: float, car: CarState, history: History, state: _LoopState
                 ) -> dict[str, float] | None:
        self._trajectory_events(state, history.events, t)
        while state.schedule and state.schedule[0].t_s <= t + 1e-9:
            item = state.schedule.pop(0)
            state.instruction = item.text
            state.triggered = True
            self._event(t, "instruction", item.text)
        while state.reloads and state.reloads[0].t_s <= t + 1e-9:
            self._reload(state.reloads.pop(0), t, state)
        update: dict[str, float] | None = None
        if state.job is not None:
            update = self._poll(state, t)
        if state.job is None and state.instruction and (state.triggered or t >= state.next_due):
            if self._start_cycle(state, t, car, history):
                state.triggered = False
                state.next_due = t + self.profile.decision.period_s
            if state.job is not None and self.latency == "instant":
                update = self._poll(state, t) or update
        if state.version != self.store.version:  # a commit or a profile swap
            state.version = self.store.version
            update = dict(self.store.values)
        self._progress(state, t, car)
        return update

    # ------------------------------------------------------------ cycles
    def _start_cycle(self, state: _LoopState, t: float, car: CarState, history: History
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
        if len(busy) >= MAX_ABANDONED_WORKERS:
            record.status = "skipped"
            record.error = f"{len(busy)} timed-out model calls still run; cycle skipped"
            self._event(t, "worker_busy", record.error)
            self._close(record)
            return True
        window = window_from_states(states, self.profile.decision.samples, self.track)
        if self.hooks.window_filter is not None:
            window = self.hooks.window_filter(window)
        record.window = window.to_dict()
        clean = window.sanitize(min_samples=2)
        record.window_problems = list(clean.problems)
        if clean.window is None:
            record.status = "skipped"
            record.error = "state window unusable: " + "; ".join(clean.problems)
            self._close(record)
            return True
        try:
            context = feasibility_context(self.profile, self.track, car, self.track_limits)
        except ValueError as exc:
            context = None
            record.window_problems.append(f"no feasibility context: {exc}")
        current = dict(self.store.values)
        instruction = state.instruction
        decision, tuner = self.decision, self.tuner
        clean_window = clean.window

        phase = _Phase("decision", self.decision_timeout_s)
        tuner_limit = self.tuner_timeout_s

        def work() -> _Work:
            return self._work(decision, tuner, clean_window, instruction, current, context,
                              phase, tuner_limit)

        future, thread = _start_worker(work, f"policyllm-cycle-{state.cycle}")
        state.job = _Job(record, future, thread, time.perf_counter(), self.guard, phase)
        return True

    def _work(self, decision: DecisionStage, tuner: TunerStage, window: StateWindow,
              instruction: str, current: dict[str, float],
              context: FeasibilityContext | None, phase: _Phase, tuner_limit_s: float
              ) -> _Work:
        """The worker's part of a cycle: decide, and on change propose and review."""
        start = time.perf_counter()
        out = _Work()
        outcome, note = self._decide(decision, window, instruction)
        out.retrieval_note = note
        out.decision = outcome
        out.decision_ms = (time.perf_counter() - start) * 1e3
        if outcome.decision.action == "change":
            phase.enter("tuner", tuner_limit_s)
            t = time.perf_counter()
            key = (id(tuner), instruction, tuple(sorted(current.items())))
            cached = self._proposals.get(key)
            if cached is not None:  # same request from the same set: the same (greedy) answer
                result = replace(cached, verdict=None, committed=False, latency=TunerLatency(),
                                 notes=[*cached.notes], cached=True)
            else:
                result = tuner.propose(instruction, current, window)
                if result.error is None:
                    self._proposals[key] = result
            tuner.review(result, current, context)
            out.tuner = result
            out.tuner_ms = (time.perf_counter() - t) * 1e3
        out.wall_ms = (time.perf_counter() - start) * 1e3
        return out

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
                    self.decision = DecisionStage(
                        self.profile, self.backend, rag=False, embedder=self._embedder,
                        memory_store=self.memories,
                        cache_dir=False if self._decision_cache_dir is False
                        else self._decision_cache_dir,
                    )
                fallback = self.decision
            return fallback.decide(window, instruction), note

    _swap_lock = threading.Lock()

    def _poll(self, state: _LoopState, t: float) -> dict[str, float] | None:
        """Apply the cycle in flight when it is due; handle timeouts (see module docstring)."""
        job = state.job
        assert job is not None
        if self.latency == "instant":
            while not job.future.done():
                left = job.phase.remaining_s()
                if left <= 0:
                    return self._timeout(state, t)
                futures_wait([job.future], timeout=left)
            return self._apply(state, t)
        elapsed_sim = t - job.record.t_s
        while True:
            wall = time.perf_counter() - job.wall_start
            if job.future.done():
                if elapsed_sim + 1e-9 >= wall_latency_s(job):
                    return self._apply(state, t)
                return None
            left = job.phase.remaining_s()
            if left <= 0:
                return self._timeout(state, t)
            if wall >= elapsed_sim:
                return None  # the simulation is behind the wall clock: keep driving
            futures_wait([job.future], timeout=min(elapsed_sim - wall, left))

    def _timeout(self, state: _LoopState, t: float) -> None:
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
        return None

    def _apply(self, state: _LoopState, t: float) -> None:
        """Read the worker's result and commit its verdict (between two control steps)."""
        job = state.job
        assert job is not None
        state.job = None
        record = job.record
        record.applied_t_s = t
        try:
            work: _Work = job.future.result(timeout=0)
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
        return None

    def _commit(self, record: CycleRecord, job: _Job) -> str:
        decision, tuner = record.decision, record.tuner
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
        if not self.store.commit(verdict):
            record.error = "the store refused the verdict (the set changed meanwhile)"
            return "stale"
        tuner.committed = True
        record.committed = True
        record.diff = verdict.changed()
        return "committed"

    def _finish_unapplied(self, job: _Job, t: float) -> None:
        record = job.record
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
    def _reload(self, reload: ProfileReload, t: float, state: _LoopState) -> None:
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
    def _trajectory_events(self, state: _LoopState, events: Sequence[Any], t: float) -> None:
        while state.events_seen < len(events):
            event = events[state.events_seen]
            state.events_seen += 1
            if event.kind in ("brake", "crash", "lap", "solver_failure"):
                self._event(event.time, event.kind, event.detail)

    def _progress(self, state: _LoopState, t: float, car: CarState) -> None:
        hook = self.hooks.on_progress
        if hook is None or t + 1e-9 < state.next_progress:
            return
        state.next_progress = t + self.hooks.progress_every_s
        last = next((c for c in reversed(self.cycles) if c.decision is not None), None)
        commit = next((c for c in reversed(self.cycles) if c.committed), None)
        hook(Snapshot(
            t_s=t, speed_mps=car.v, lateral_offset_m=car.d_pos, instruction=state.instruction,
            last_decision=_describe_decision(last), last_commit=_describe_commit(commit),
            cycles=len(self.cycles), commits=sum(1 for c in self.cycles if c.committed),
            in_flight=state.job is not None,
        ))


def wall_latency_s(job: _Job) -> float:
    """Wall seconds the finished worker of ``job`` took."""
    try:
        work = job.future.result(timeout=0)
    except Exception:  # noqa: BLE001 - a failed worker is due at once
        return 0.0
    return work.wall_ms / 1e3 if isinstance(work, _Work) else 0.0


def _describe_decision(record: CycleRecord | None) -> str:
    if record is None or record.decision is None:
        return "-"
    d = record.decision.decision
    text = "adhering" if d.adhering else f"change: {d.instruction}"
    return f"t={record.t_s:.1f}s {text}"


def _describe_commit(record: CycleRecord | None) -> str:
    if record is None:
        return "-"
    parts = ", ".join(f"{k} {a:g}->{b:g}" for k, (a, b) in record.diff.items())
    return f"t={record.t_s:.1f}s {parts}"


@dataclass
class _LoopState:
    schedule: list[ScheduledInstruction]
    reloads: list[ProfileReload]
    instruction: str = ""
    triggered: bool = False
    next_due: float = 0.0
    cycle: int = 0
    job: _Job | None = None
    abandoned: list[threading.Thread] = field(default_factory=list)
    version: int = 0
    events_seen: int = 0
    next_progress: float = 0.0
    retrieval_logged: bool = False


def pipeline_from_parts(profile: Profile, track: Track, parts: Any, **kwargs: Any) -> Pipeline:
    """A pipeline from ``policyllm.faults.PipelineParts`` (backend, embedder_factory, mpc,
    profile_loader, window_filter); ``kwargs`` go to :class:`Pipeline` (``hooks`` included:
    the parts' window filter is added to them)."""
    hooks = kwargs.pop("hooks", None) or PipelineHooks()
    if getattr(parts, "window_filter", None) is not None:
        hooks.window_filter = parts.window_filter
    backend = parts.backend if parts.backend is not None else kwargs.pop("backend")
    return Pipeline(
        profile, track, backend, mpc=parts.mpc, embedder_factory=parts.embedder_factory,
        profile_loader=parts.profile_loader, hooks=hooks, **kwargs,
    )
