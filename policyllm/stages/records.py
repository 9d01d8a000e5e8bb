"""What a drive records: one record per decision cycle, live snapshots, the drive's result
and its JSON summary (with latency statistics)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..sim.loop import Trajectory
from ..spec import Profile
from .decision import DecisionOutcome
from .schedule import ScheduledInstruction
from .tuner import TunerResult

__all__ = ["CycleRecord", "Snapshot", "DriveResult", "percentile_summary", "describe_decision",
           "describe_commit", "drive_header"]


@dataclass
class CycleRecord:
    """One decision period, as the audit log records it."""

    cycle: int
    t_s: float  # simulated time the cycle started [s]
    trigger: str  # period | instruction
    instruction: str
    status: str = "pending"  # continue | committed | unchanged | rejected | error | timeout
    #                          | skipped | stale | held (the intent check holds the tuner)
    window: dict[str, Any] | None = None  # LLMxRobot robot-state object
    window_problems: list[str] = field(default_factory=list)
    context: dict[str, Any] | None = None  # the guard's feasibility context (None: none)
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
            "context": self.context,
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

    @classmethod
    def of(cls, cycles: Sequence[CycleRecord], t_s: float, speed_mps: float,
           lateral_offset_m: float, instruction: str, in_flight: bool) -> Snapshot:
        """The snapshot after ``cycles`` with the car at the given speed and offset."""
        last = next((c for c in reversed(cycles) if c.decision is not None), None)
        commit = next((c for c in reversed(cycles) if c.committed), None)
        return cls(
            t_s=t_s, speed_mps=speed_mps, lateral_offset_m=lateral_offset_m,
            instruction=instruction, last_decision=describe_decision(last),
            last_commit=describe_commit(commit), cycles=len(cycles),
            commits=sum(1 for c in cycles if c.committed), in_flight=in_flight,
        )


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

    def model_usage(self) -> dict[str, int]:
        """Model calls made by the stages and their prompt / completion tokens (cached and
        retrieval-determined tuner answers made no call)."""
        calls = prompt = completion = 0
        for c in self.cycles:
            if c.decision is not None:
                calls += c.decision.model_calls
                prompt += c.decision.prompt_tokens
                completion += c.decision.completion_tokens
            if c.tuner is not None and c.tuner.model_called and not c.tuner.cached:
                calls += 1
                prompt += c.tuner.prompt_tokens
                completion += c.tuner.output_tokens
        return {"calls": calls, "prompt_tokens": prompt, "completion_tokens": completion}

    def deadline_misses(self) -> int:
        return int(np.sum(self.trajectory.solve_ms > self.deadline_ms))

    def summary(self) -> dict[str, Any]:
        """The JSON summary (``--json``): laps, crashes, metrics, decisions, commits, ..."""
        from ..eval.metrics import compute_metrics

        traj = self.trajectory
        metrics = compute_metrics(traj, scope="all")
        latencies = self.model_latencies_ms()
        solve = traj.solve_ms
        usage = self.model_usage()
        return {
            "laps": traj.laps_completed,
            "crashes": sum(1 for e in traj.events if e.kind == "crash"),
            "metrics": metrics.as_dict(),
            "decisions": self.decisions,
            "commits": self.commits,
            "rejected_proposals": self.rejected,
            "modified_commits": self.modified,
            "rollbacks": sum(1 for e in self.events if e.get("kind") == "rollback"),
            "cycles": len(self.cycles),
            "cycle_status": {s: self.count(s) for s in sorted({c.status for c in self.cycles})},
            "model_latency_ms": percentile_summary(latencies),
            "model_calls": usage["calls"],
            "model_tokens": {"prompt": usage["prompt_tokens"],
                             "completion": usage["completion_tokens"]},
            "intent": [e for e in self.events if str(e.get("kind", "")).startswith("intent_")],
            "mpc_step_ms": percentile_summary(list(solve)),
            "mpc_deadline_ms": self.deadline_ms,
            "mpc_deadline_misses": self.deadline_misses(),
            "mpc_steps": int(len(solve)),
            "solver_failures": int(np.sum(~traj.success)),
            "simulated_s": traj.duration_s,
            "wall_s": self.wall_s,
            "track": traj.track,
            "parameters": dict(self.parameters),
        }


def percentile_summary(values: Sequence[float]) -> dict[str, float | int | None]:
    if not values:
        return {"n": 0, "p50": None, "p90": None, "p99": None, "max": None}
    arr = np.asarray(values, dtype=float)
    return {"n": int(arr.size), "p50": float(np.percentile(arr, 50)),
            "p90": float(np.percentile(arr, 90)), "p99": float(np.percentile(arr, 99)),
            "max": float(arr.max())}


def describe_decision(record: CycleRecord | None) -> str:
    if record is None or record.decision is None:
        return "-"
    d = record.decision.decision
    text = "adhering" if d.adhering else f"change: {d.instruction}"
    return f"t={record.t_s:.1f}s {text}"


def describe_commit(record: CycleRecord | None) -> str:
    if record is None:
        return "-"
    parts = ", ".join(f"{k} {a:g}->{b:g}" for k, (a, b) in record.diff.items())
    return f"t={record.t_s:.1f}s {parts}"


def drive_header(profile: Profile, track: str, backend: Any, tuner: Any, latency: str,
                 seconds: float, initial: dict[str, float],
                 schedule: Sequence[ScheduledInstruction]) -> dict[str, Any]:
    """The audit log's ``header`` record of a drive (see docs/audit-log.md)."""
    return dict(
        profile={"name": profile.name, "source": profile.source},
        track=track,
        backend={"kind": getattr(backend, "kind", "?"), "model": tuner.model_name},
        latency=latency,
        seconds=seconds,
        decision=profile.decision.model_dump(mode="json"),
        tuner={**profile.tuner.model_dump(mode="json"), "form": tuner.form,
               "top_k": tuner.top_k},
        mpc=profile.mpc.model_dump(mode="json"),
        space=profile.parameters.model_dump(mode="json"),
        initial=initial,
        instructions=[{"t_s": s.t_s, "text": s.text} for s in schedule],
    )
