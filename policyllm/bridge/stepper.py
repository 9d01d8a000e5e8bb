"""The pipeline ``drive`` uses, stepped by an outside clock instead of our simulator.

:class:`~policyllm.stages.pipeline.Pipeline` normally steps inside
:func:`~policyllm.sim.loop.run_closed_loop`, which calls its per-step hook with the car's state
and the recorded history. On a robot the car is somewhere else: this adapter calls the very
same hook with states built from odometry, so cycles, timeouts, the guard, the store's atomic
commits and the audit log are exactly the ones of ``policyllm drive`` (realtime latency mode).
All access to the pipeline's step machinery is here, in one place.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from dataclasses import replace
from typing import Any

from ..guard import ParameterStore
from ..sim.loop import History
from ..sim.vehicle import CarState
from ..stages.pipeline import Pipeline, ScheduledInstruction
from ..stages.worker import LoopState

__all__ = ["PipelineStepper"]


class PipelineStepper:
    """Feeds car states and instructions to a :class:`Pipeline` and returns committed sets."""

    def __init__(self, pipeline: Pipeline, history_s: float | None = None) -> None:
        if pipeline.latency != "realtime":
            raise ValueError("a pipeline on a robot runs in realtime latency mode")
        self.pipeline = pipeline
        self.history = History()
        self._state = LoopState(schedule=[], reloads=[])
        self._state.version = pipeline.store.version
        self._keep_s = history_s if history_s is not None else 4.0 * pipeline.profile.decision.window_s
        self._t0: float | None = None

    # ------------------------------------------------------------ inputs
    @property
    def time_s(self) -> float:
        """Time of the newest state, relative to the first one [s] (0 before any)."""
        return self.history.states[-1].time if self.history.states else 0.0

    def add_state(self, state: CarState) -> CarState:
        """Record one state (its time is an absolute stamp [s]); returns it on the
        stepper's clock (seconds since the first state). A stamp that goes back in time (a
        restarted publisher) starts a fresh history."""
        if self._t0 is None:
            self._t0 = state.time
        relative = state.time - self._t0
        if self.history.states:
            last = self.history.states[-1].time
            if relative <= last:
                if relative > last - 1.0:
                    return self.history.states[-1]  # a duplicate or reordered message
                self._t0 = state.time - (last + 1e-3)  # restarted: keep our clock monotonic
                self.history.states.clear()
                relative = last + 1e-3
        moved = _with_time(state, relative)
        self.history.states.append(moved)
        self._trim()
        return moved

    def instruct(self, text: str) -> None:
        """A person's instruction, in force from the next step."""
        self._state.schedule.append(ScheduledInstruction(self.time_s, text))

    # ------------------------------------------------------------ stepping
    def step(self) -> dict[str, float] | None:
        """One step at the newest state: starts, polls and applies cycles as ``drive`` does.

        Returns the whole committed set when it changed since the last step (a commit of a
        guard verdict, or a rollback), else None.
        """
        if not self.history.states:
            return None
        car = self.history.states[-1]
        return self.pipeline._on_step(car.time, car, self.history, self._state)

    @property
    def in_flight(self) -> bool:
        return self._state.job is not None

    @property
    def instruction(self) -> str:
        return self._state.instruction

    def abandon(self, reason: str) -> bool:
        """Drop the cycle in flight (its result is never committed); False when none."""
        job = self._state.job
        if job is None:
            return False
        record = job.record
        record.status = "stale"
        record.error = reason
        record.applied_t_s = self.time_s
        record.wall_ms = (time.perf_counter() - job.wall_start) * 1e3
        self._state.abandoned.append(job.thread)
        self._state.job = None
        self.pipeline._close(record)
        return True

    def event(self, kind: str, detail: str, **extra: Any) -> None:
        """Log an event in the pipeline's audit log and event list."""
        self.pipeline._event(self.time_s, kind, detail, **extra)

    def roll_back(self, reason: str) -> Mapping[str, float]:
        """Return the store to its last-known-good set (the one the controller has) without
        reporting it as a new set; returns the set in force."""
        store = self.pipeline.store
        store.rollback(reason)
        self._state.version = store.version
        return store.values

    def seed(self, values: Mapping[str, float]) -> Mapping[str, float]:
        """Start from ``values`` (the set the controller runs) instead of the defaults; the
        guard makes it safe first (:meth:`Guard.safe_current`). Returns the set in force."""
        pipeline = self.pipeline
        pipeline.store = ParameterStore(pipeline.guard, dict(values))
        pipeline.mpc.set_parameters(dict(pipeline.store.values))
        self._state.version = pipeline.store.version
        return pipeline.store.values

    def confirm(self) -> None:
        """The controller took the set in force: make it the last-known-good set."""
        self.pipeline.store.confirm()

    # ------------------------------------------------------------ bookkeeping
    def _trim(self) -> None:
        states = self.history.states
        if len(states) > 64 and states[-1].time - states[0].time > self._keep_s * 1.5:
            cut = states[-1].time - self._keep_s
            keep = next(i for i, s in enumerate(states) if s.time >= cut)
            del states[:keep]


def _with_time(state: CarState, t: float) -> CarState:
    return replace(state, time=t)
