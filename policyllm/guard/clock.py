"""Bookkeeping of one guard review: per-step times, solver time, and the proposal's mapping view."""

from __future__ import annotations

import time
from collections.abc import Mapping
from typing import Any

from .projection import ProjectionOutcome
from .verdict import StepTiming

__all__ = ["ReviewClock", "as_mapping"]


def _ms(start: float) -> float:
    return (time.perf_counter() - start) * 1e3


def as_mapping(value: Any) -> Mapping[Any, Any] | None:
    """A mapping view of a proposal: dicts as they are, pydantic models through model_dump."""
    if isinstance(value, Mapping):
        return value
    dump = getattr(value, "model_dump", None)
    if callable(dump) and not isinstance(value, type):
        dumped = dump(exclude_none=True)
        if isinstance(dumped, Mapping):
            return dumped
    return None


class ReviewClock:
    """Accumulates per-step times and solver time within one review."""

    def __init__(self) -> None:
        self.start = time.perf_counter()
        self.steps: dict[str, float] = {}
        self.solve_call_ms = 0.0
        self.solver_ms = 0.0
        self.solves = 0

    def add(self, step: str, since: float) -> float:
        now = time.perf_counter()
        self.steps[step] = self.steps.get(step, 0.0) + (now - since) * 1e3
        return now

    def solved(self, outcome: ProjectionOutcome) -> None:
        self.solve_call_ms += outcome.call_ms
        self.solver_ms += outcome.solver_ms
        self.solves += 1

    def timing(self) -> StepTiming:
        s = self.steps
        return StepTiming(
            coerce_ms=s.get("coerce", 0.0),
            merge_ms=s.get("merge", 0.0),
            rate_limit_ms=s.get("rate_limit", 0.0),
            project_ms=s.get("project", 0.0),
            feasibility_ms=s.get("feasibility", 0.0),
            rollout_ms=s.get("rollout", 0.0),
            total_ms=_ms(self.start),
            solve_call_ms=self.solve_call_ms,
            solver_ms=self.solver_ms,
            solves=self.solves,
        )
