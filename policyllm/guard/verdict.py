"""What the guard decided about one proposal, and why."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any, Literal

from .feasibility import FeasibilityResult
from .rollout import RolloutResult

__all__ = ["Verdict", "ParameterChange", "StepTiming", "Status", "STATUSES"]

Status = Literal["accepted", "modified", "repaired", "rejected"]
STATUSES: tuple[str, ...] = ("accepted", "modified", "repaired", "rejected")


@dataclass(frozen=True)
class ParameterChange:
    """One parameter's path through the guard (values in the parameter's unit)."""

    current: float
    proposed: float | None  # None: the proposal did not set it (or it was dropped)
    committed: float
    reason: str


@dataclass(frozen=True)
class StepTiming:
    """Wall time of each guard step [ms]."""

    coerce_ms: float = 0.0
    merge_ms: float = 0.0
    rate_limit_ms: float = 0.0
    project_ms: float = 0.0
    feasibility_ms: float = 0.0
    rollout_ms: float = 0.0  # closed-loop rollouts on the simulated car (when checked)
    total_ms: float = 0.0
    solve_call_ms: float = 0.0  # inside cvxpy's solve() calls (cvxpy's data path + solver)
    solver_ms: float = 0.0  # what the QP solver itself reports
    solves: int = 0  # QP solves in this review (0 when nothing needed projecting)


@dataclass(frozen=True)
class Verdict:
    """The guard's answer: the full committed set and the reason for every difference.

    ``committed`` always satisfies every range and relation. ``current`` is the set the
    proposal was reviewed against (the caller's current set, completed or projected when it
    was itself invalid; see ``notes``). Only verdicts made by a :class:`~policyllm.guard.Guard`
    can be committed to a :class:`~policyllm.guard.ParameterStore`.
    """

    accepted: bool
    status: Status
    reason: str
    committed: dict[str, float]
    current: dict[str, float]
    changes: dict[str, ParameterChange] = field(default_factory=dict)
    dropped: dict[str, str] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    feasibility: FeasibilityResult | None = None
    projection: str = "none"  # none | qp | repair | repair-without-max-step | fallback | ...
    timing: StepTiming = field(default_factory=StepTiming)
    internal_error: str | None = None
    rollout: RolloutResult | None = None  # the closed-loop check of the committed set

    def changed(self) -> dict[str, tuple[float, float]]:
        """Parameters whose committed value differs from ``current``: name -> (old, new)."""
        return {
            name: (self.current[name], value)
            for name, value in self.committed.items()
            if value != self.current.get(name)
        }

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form (plain dicts, lists and numbers)."""
        data = asdict(self)
        feas = data.get("feasibility")
        if feas is not None:
            for key in ("reachable_speed_mps", "speed_bounds_mps", "reachable_offset_m",
                        "corridor_m"):
                if feas.get(key) is not None:
                    feas[key] = list(feas[key])
        return data
