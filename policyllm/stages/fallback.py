"""Last-known-good: a committed set the MPC keeps failing with is rolled back.

A commit is *on probation* until the MPC has solved with it for :data:`CONFIRM_AFTER_S`
simulated seconds; it then becomes the store's last-known-good set
(:meth:`~policyllm.guard.ParameterStore.confirm`). When, on probation, the MPC fails
``failures`` control steps in a row (the profile's ``mpc.max_failures_before_brake``: the
steps after which the MPC itself starts braking), the store rolls back to the last-known-good
set (:meth:`~policyllm.guard.ParameterStore.rollback`) and the set that failed is remembered,
so the same proposal is not committed again in this drive.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

from ..guard import ParameterStore

__all__ = ["LastKnownGood", "CONFIRM_AFTER_S"]

CONFIRM_AFTER_S = 1.0  # a commit the MPC solved with this long is known to work [s simulated]


def _key(values: Mapping[str, float]) -> tuple[tuple[str, float], ...]:
    return tuple(sorted((k, float(v)) for k, v in values.items()))


@dataclass
class LastKnownGood:
    """Watches the MPC's step results after each commit (see the module docstring)."""

    failures: int  # failed steps in a row, on probation, that trigger a rollback
    confirm_steps: int  # successful steps that end the probation
    start: int | None = None  # index of the first control step with the set on probation
    failed_sets: set[tuple[tuple[str, float], ...]] = field(default_factory=set)

    def applied(self, step_index: int, store: ParameterStore) -> None:
        """The store's set reaches the MPC at control step ``step_index``: on probation
        unless it is the last-known-good set."""
        unconfirmed = dict(store.values) != dict(store.last_known_good)
        self.start = step_index if unconfirmed else None

    def clear(self) -> None:
        """Forget the probation (a new store, e.g. after a profile reload)."""
        self.start = None

    def has_failed(self, values: Mapping[str, float]) -> bool:
        """Did the MPC fail with this set before in this drive (so it was rolled back)?"""
        return _key(values) in self.failed_sets

    def observe(self, successes: Sequence[bool], store: ParameterStore) -> str | None:
        """Check the steps run so far; confirm or roll back. Returns the rollback's reason
        when the store rolled back, else None."""
        if self.start is None:
            return None
        since = successes[self.start:]
        tail = 0
        for ok in reversed(since):
            if ok:
                break
            tail += 1
        if tail >= self.failures:
            failed = dict(store.values)
            reason = (f"the MPC failed {tail} steps in a row with the set committed "
                      f"{len(since)} steps ago; back to the last-known-good set")
            self.start = None
            if store.rollback(reason):
                self.failed_sets.add(_key(failed))
                return reason
            return None
        if len(since) >= self.confirm_steps and all(since[-self.confirm_steps:]):
            store.confirm()
            self.start = None
        return None
