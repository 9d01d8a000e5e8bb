"""The committed parameter set: swapped all-or-nothing, only from a guard's verdict.

The MPC reads :attr:`ParameterStore.values` (an immutable mapping; reading it is one atomic
reference load, so a reader never sees half an update) and :attr:`ParameterStore.version`
between two steps. Writers go through :meth:`submit` (review + commit under one lock) or
:meth:`commit` with a verdict made by the store's own guard against the store's current set.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any

from .feasibility import FeasibilityContext
from .guard import Guard
from .verdict import Verdict

__all__ = ["ParameterStore", "CommitRecord"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class CommitRecord:
    """One entry of the store's history."""

    time_s: float  # time.time() of the event [s]
    version: int  # store version after the event
    event: str  # commit | refused | rollback | confirm
    status: str  # verdict status, or the event's own
    reason: str
    values: Mapping[str, float]


class ParameterStore:
    """Holds the committed set; commits are atomic and only accept this guard's verdicts."""

    def __init__(
        self, guard: Guard, initial: Mapping[str, float] | None = None, history_size: int = 256
    ) -> None:
        self.guard = guard
        seed = initial if initial is not None else guard.space.defaults()
        start, notes = guard.safe_current(seed)
        for note in notes:
            log.warning("initial parameter set: %s", note)
        self._lock = threading.RLock()
        self._values: Mapping[str, float] = MappingProxyType(dict(start))
        self._good: Mapping[str, float] = self._values
        self._version = 0
        self._history: deque[CommitRecord] = deque(maxlen=history_size)
        self._record("commit", "initial", "; ".join(notes) or "initial set")

    # ------------------------------------------------------------ reading
    @property
    def values(self) -> Mapping[str, float]:
        """The committed set (read-only; replaced as a whole on each commit)."""
        return self._values

    @property
    def version(self) -> int:
        """Increases by one on every commit or rollback."""
        return self._version

    @property
    def last_known_good(self) -> Mapping[str, float]:
        """The latest set confirmed to work (:meth:`confirm`), or the initial set."""
        return self._good

    @property
    def history(self) -> list[CommitRecord]:
        with self._lock:
            return list(self._history)

    # ------------------------------------------------------------ writing
    def review(self, proposal: Any, context: FeasibilityContext | None = None) -> Verdict:
        """Review ``proposal`` against the committed set without committing."""
        return self.guard.review(proposal, dict(self._values), context)

    def submit(self, proposal: Any, context: FeasibilityContext | None = None) -> Verdict:
        """Review against the committed set and commit when accepted, as one atomic step."""
        with self._lock:
            verdict = self.guard.review(proposal, dict(self._values), context)
            self.commit(verdict)
            return verdict

    def commit(self, verdict: Verdict) -> bool:
        """Swap in ``verdict.committed`` when it is an accepted, fresh verdict of this guard.

        Returns False (and records why) for a rejected verdict or one reviewed against a set
        that is no longer current; raises TypeError for anything that is not this guard's
        verdict (raw dicts included).
        """
        if not isinstance(verdict, Verdict):
            raise TypeError(
                f"only a guard's Verdict can be committed, got {type(verdict).__name__}"
            )
        if not self.guard.issued(verdict):
            raise TypeError("this verdict was not made by the store's guard")
        with self._lock:
            if not verdict.accepted:
                self._record("refused", verdict.status, verdict.reason)
                return False
            if dict(verdict.current) != dict(self._values):
                self._record("refused", "stale",
                             "the verdict was reviewed against a set that is no longer current")
                return False
            problems = self.guard.space.violations(verdict.committed, tol=self.guard.tolerance)
            if problems:  # a verdict is immutable, so this only guards against misuse
                self._record("refused", "invalid", "; ".join(problems))
                return False
            self._values = MappingProxyType(dict(verdict.committed))
            self._version += 1
            self._record("commit", verdict.status, verdict.reason)
            return True

    def confirm(self) -> None:
        """Mark the committed set as known to work (e.g. the MPC solved with it)."""
        with self._lock:
            if self._good is not self._values:
                self._good = self._values
                self._record("confirm", "confirmed", "the committed set works")

    def rollback(self, reason: str) -> bool:
        """Go back to the last-known-good set; False when it is already in use."""
        with self._lock:
            if dict(self._good) == dict(self._values):
                return False
            self._values = self._good
            self._version += 1
            self._record("rollback", "rollback", reason)
            return True

    def _record(self, event: str, status: str, reason: str) -> None:
        self._history.append(
            CommitRecord(time.time(), self._version, event, status, reason, self._values)
        )
