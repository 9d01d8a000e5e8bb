"""The tuning layer on a robot, without ROS: odometry in, instructions in, whole sets out.

:class:`TuningLayer` is what ``policyllm ros node`` runs; the ROS node only moves messages.
Each :meth:`TuningLayer.tick` (at ``ros.tick_hz``)

1. turns the odometry received since the last tick into car states
   (:class:`~policyllm.bridge.frenet.FrenetConverter`) and feeds them to the pipeline ``drive``
   uses (:class:`~policyllm.bridge.stepper.PipelineStepper`);
2. stops tuning while the odometry is stale (no message for ``ros.stale_odometry_s``), the
   master is unreachable or the controller is gone: no cycle starts, a cycle in flight is
   dropped, the set in force stays (each change of health is one logged event);
3. otherwise steps the pipeline; a committed verdict goes to the controller as **one** call of
   :meth:`ControllerLink.apply` with the whole set, in the controller's names. When that call
   fails or times out, the store returns to the set the controller last took (nothing
   half-applied), the failure is logged, and on the next healthy tick that set is sent again
   (a timed-out call may still land late), before any new cycle's result.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, Protocol

from ..spec import MPCSettings, RosSettings
from ..stages.audit import AuditLog
from ..stages.pipeline import Pipeline
from .frenet import FrenetConverter, FrenetSample
from .stepper import PipelineStepper

__all__ = ["ControllerError", "ControllerLink", "ForwardingAuditLog", "Health", "RemoteController",
           "TuningLayer"]

log = logging.getLogger(__name__)


class ControllerError(RuntimeError):
    """The controller did not take a parameter set (call failed, timed out, or refused)."""


class ControllerLink(Protocol):
    """Where committed sets go: one call per whole set, all or nothing."""

    def apply(self, values: Mapping[str, float], timeout_s: float) -> None:
        """Send the whole set (controller names); raise ControllerError when it did not take."""
        ...


class ForwardingAuditLog(AuditLog):
    """An audit log that also hands every record to ``listener`` (e.g. a ROS publisher)."""

    def __init__(self, target: Any, listener: Callable[[dict[str, Any]], None] | None = None
                 ) -> None:
        super().__init__(target)
        self.listener = listener

    def write(self, record: str, **fields: Any) -> dict[str, Any]:
        data = super().write(record, **fields)
        if self.listener is not None:
            try:
                self.listener(data)
            except Exception:  # noqa: BLE001 - publishing must not break the log; logged
                log.exception("publishing an audit record failed")
        return data


class RemoteController:
    """The pipeline's view of a controller in another process: it holds the MPC settings
    and the set last handed over; the set reaches the real controller through the link."""

    def __init__(self, settings: MPCSettings) -> None:
        self.settings = settings
        self.parameters: dict[str, float] = {}

    def set_parameters(self, values: Mapping[str, float]) -> None:
        self.parameters = dict(values)

    def horizon_plan(self) -> None:
        """The remote MPC does not publish its plan: the guard checks feasibility without
        one (its conservative, plan-free check)."""
        return None


@dataclass
class Health:
    """What the tuning layer needs before it tunes."""

    master: bool = True
    controller: bool = True
    odometry: bool = False  # fresh odometry

    def problem(self) -> str | None:
        if not self.master:
            return "the ROS master is unreachable"
        if not self.controller:
            return "the controller's reconfigure server is gone"
        if not self.odometry:
            return "the odometry is stale"
        return None


class TuningLayer:
    """The pipeline between odometry and a controller (see module docstring)."""

    def __init__(
        self,
        pipeline: Pipeline,
        settings: RosSettings,
        link: ControllerLink,
        *,
        publish_set: Callable[[dict[str, Any]], None] | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.settings = settings
        self.link = link
        self.stepper = PipelineStepper(pipeline)
        self.converter = FrenetConverter(
            pipeline.track, settings.frame, car_width_m=pipeline.profile.mpc.car_width_m)
        self.publish_set = publish_set
        self.clock = clock
        self.health = Health()
        self._lock = threading.Lock()
        self._samples: list[FrenetSample] = []
        self._instructions: list[str] = []
        self._last_odometry: float | None = None  # clock time of the newest message [s]
        self._paused: str | None = "waiting for odometry"
        self.sent: list[dict[str, float]] = []  # every set the controller took (their names)
        self.failures = 0
        self.bad_samples = 0
        self._resync_due: float | None = None  # clock time to re-send the set in force [s]

    @property
    def pipeline(self) -> Pipeline:
        return self.stepper.pipeline

    @property
    def values(self) -> Mapping[str, float]:
        """The set in force (our names): the one the controller last took."""
        return self.pipeline.store.values

    def adopt(self, controller_values: Mapping[str, float]) -> None:
        """Start from the set the controller runs (our names). When the guard has to repair
        it to make it safe, the repaired set is sent on the first healthy tick."""
        kept = self.stepper.seed(controller_values)
        known = {k: v for k, v in controller_values.items() if k in kept}
        if any(abs(kept[k] - v) > 1e-9 for k, v in known.items()) or len(known) < len(kept):
            self._resync_due = self.clock()
            self.stepper.event("controller_set_repaired", "the controller's set is not safe "
                               "in the declared space; the guard's repair will be sent",
                               controller=dict(controller_values), parameters=dict(kept))

    # ------------------------------------------------------------ inputs (any thread)
    def on_odometry(self, sample: FrenetSample) -> None:
        with self._lock:
            self._samples.append(sample)
            self._last_odometry = self.clock()

    def on_instruction(self, text: str) -> None:
        text = text.strip()
        if not text:
            log.warning("empty instruction ignored")
            return
        with self._lock:
            self._instructions.append(text)

    def set_master(self, reachable: bool) -> None:
        self.health.master = reachable

    def set_controller(self, present: bool) -> None:
        self.health.controller = present

    # ------------------------------------------------------------ the tick
    def tick(self) -> str:
        """One step of the tuning layer; returns ``tuning``, ``committed`` or why it paused."""
        with self._lock:
            samples, self._samples = self._samples, []
            instructions, self._instructions = self._instructions, []
            last = self._last_odometry
        for sample in samples:
            try:
                self.stepper.add_state(self.converter.to_car_state(sample))
            except ValueError as exc:
                self.bad_samples += 1
                if self.bad_samples == 1 or self.bad_samples % 100 == 0:
                    self.stepper.event("bad_odometry", f"{exc} ({self.bad_samples} so far)")
        for text in instructions:
            self.stepper.instruct(text)
        self.health.odometry = (last is not None
                                and self.clock() - last <= self.settings.stale_odometry_s)
        problem = self.health.problem()
        if problem is not None:
            self._pause(problem)
            return "paused"
        if self._paused is not None:
            self.stepper.event("tuning_resumed", f"tuning again (was: {self._paused})")
            self._paused = None
        if self._resync_due is not None and self.clock() >= self._resync_due:
            return self._resync()
        update = self.stepper.step()
        if update is None:
            return "tuning"
        return self._send(update)

    def _resync(self) -> str:
        """After a failed call the controller may hold either set (a late answer may still
        have landed): send it the set in force again, whole."""
        values = dict(self.values)
        try:
            self.link.apply(self.settings.to_theirs(values), self.settings.reconfigure_timeout_s)
        except ControllerError as exc:
            self._resync_due = self.clock() + self.settings.master_check_s
            self.stepper.event("resync_failed", f"{exc}; trying again", parameters=values)
            return "failed"
        self._resync_due = None
        self.sent.append(self.settings.to_theirs(values))
        self.stepper.event("resynced", "the controller holds the set in force again",
                           parameters=values)
        return "resynced"

    def _pause(self, reason: str) -> None:
        if self._paused == reason:
            return
        self._paused = reason
        dropped = self.stepper.abandon(f"{reason}; the cycle's result is dropped")
        self.stepper.event("tuning_paused", f"{reason}: no tuning, the set in force stays"
                           + ("; the cycle in flight was dropped" if dropped else ""),
                           parameters=dict(self.values))

    def _send(self, update: Mapping[str, float]) -> str:
        theirs = self.settings.to_theirs(dict(update))
        try:
            self.link.apply(theirs, self.settings.reconfigure_timeout_s)
        except ControllerError as exc:
            self.failures += 1
            self._resync_due = self.clock()
            kept = self.stepper.roll_back(f"the controller did not take the set: {exc}")
            self.stepper.event("reconfigure_failed",
                               f"{exc}; the controller keeps its set, and so does the store",
                               attempted=dict(update), parameters=dict(kept))
            return "failed"
        self.stepper.confirm()
        self.sent.append(theirs)
        self.stepper.event("reconfigured", "the controller took the whole set",
                           parameters=dict(update))
        if self.publish_set is not None:
            self.publish_set(self.current_set())
        return "committed"

    def current_set(self) -> dict[str, Any]:
        """The set in force, for the parameters topic."""
        store = self.pipeline.store
        return {"version": store.version, "parameters": dict(store.values),
                "controller": self.settings.to_theirs(dict(store.values))}
