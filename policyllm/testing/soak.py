"""Guard-level soak: many hostile proposals from many car states, every committed set checked.

Each hypothesis case is a car state on a track and a run of ``per_state`` proposals that the
guard reviews one after the other, each committed set becoming the set in force for the next
(as the :class:`~policyllm.guard.ParameterStore` does). Every verdict goes through
:func:`~policyllm.testing.properties.guard_violations`; a deterministic sample of the committed
sets (every ``mpc_every``-th case, last set of the run) is kept for the MPC's zero-slack check
(:func:`~policyllm.testing.properties.mpc_violations`), which is far slower than the guard.

:func:`guard_soak` can split the cases over worker processes (``workers``), each with its own
hypothesis seed, because one process does only about 100-120 reviews per second (mostly the
horizon repair QP and hypothesis drawing the cases). :func:`start_guard_soak` starts the same work in the background, at a
lower CPU priority if asked (``niceness``), and returns a :class:`RunningSoak` to wait on: the
test suite runs its 100,000-proposal soak that way beside its other tests.
"""

from __future__ import annotations

import multiprocessing
import os
import time
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from hypothesis import HealthCheck, Phase, given, seed, settings
from hypothesis import strategies as st

from ..guard import Guard
from ..guard.context import context_from_car
from ..sim.registry import get_track, list_tracks
from ..sim.vehicle import CarState
from ..spec import Profile, default_profile, load_profile
from .properties import FeasibilityMemo, guard_violations
from .strategies import car_states, hostile_proposals, proposals

__all__ = ["SoakReport", "MPCSample", "RunningSoak", "guard_soak", "soak_worker",
           "start_guard_soak"]


@dataclass(frozen=True)
class MPCSample:
    """A committed set and the state it was committed from, for the MPC check."""

    track: str
    state: CarState
    committed: dict[str, float]


@dataclass
class SoakReport:
    """Counts of a guard soak, and the first property that broke (None: none broke)."""

    cases: int = 0  # car states
    proposals: int = 0  # verdicts checked
    statuses: Counter = field(default_factory=Counter)
    failure: str | None = None
    samples: list[MPCSample] = field(default_factory=list)
    elapsed_s: float = 0.0

    def merge(self, other: SoakReport) -> None:
        self.cases += other.cases
        self.proposals += other.proposals
        self.statuses.update(other.statuses)
        self.failure = self.failure or other.failure
        self.samples.extend(other.samples)
        self.elapsed_s = max(self.elapsed_s, other.elapsed_s)


def soak_worker(profile_ref: str | None, n_cases: int, per_state: int, seed_value: int,
                mpc_every: int, tracks: Sequence[str] | None = None) -> SoakReport:
    """One process's share of :func:`guard_soak` (the profile by path; None: the default)."""
    profile = load_profile(profile_ref) if profile_ref else default_profile()
    return _run(profile, n_cases, per_state, seed_value, mpc_every, tracks)


def _run(profile: Profile, n_cases: int, per_state: int, seed_value: int, mpc_every: int,
         tracks: Sequence[str] | None) -> SoakReport:
    space = profile.parameters
    guard = Guard(space)
    by_name = {name: get_track(name) for name in (tracks or list_tracks())}
    states = {name: car_states(t, space, mpc=profile.mpc, sim=profile.sim)
              for name, t in by_name.items()}
    offered = st.lists(st.one_of(hostile_proposals(space), hostile_proposals(space),
                                 proposals(space)), min_size=per_state, max_size=per_state)
    defaults = space.defaults()
    report = SoakReport()
    start = time.perf_counter()

    @seed(seed_value)
    @settings(max_examples=n_cases, database=None, deadline=None, print_blob=False,
              phases=(Phase.generate, Phase.shrink), suppress_health_check=list(HealthCheck))
    @given(data=st.data())
    def run(data: st.DataObject) -> None:
        name = data.draw(st.sampled_from(sorted(by_name)), label="track")
        state = data.draw(states[name], label="state")
        batch = data.draw(offered, label="proposals")
        track = by_name[name]
        ctx = context_from_car(state, profile.mpc, track)
        memo = FeasibilityMemo(ctx)
        report.cases += 1
        current = defaults
        if not memo(current).feasible:  # start from the guard's repair of the defaults
            start_check = guard_violations(guard, profile, track, state, current, {}, ctx,
                                           memo=memo)
            assert not start_check.violations, start_check.violations
            current = start_check.verdict.committed
        for proposal in batch:
            check = guard_violations(guard, profile, track, state, current, proposal, ctx,
                                     check_defaults=False, memo=memo)
            report.proposals += 1
            report.statuses[check.verdict.status] += 1
            if check.violations:
                report.failure = f"{name}: {proposal!r}: {'; '.join(check.violations)}"
                raise AssertionError(report.failure)
            current = dict(check.verdict.committed)
        if mpc_every and report.cases % mpc_every == 0:
            report.samples.append(MPCSample(name, state, current))

    try:
        run()
    except AssertionError as exc:
        report.failure = report.failure or str(exc)
    report.elapsed_s = time.perf_counter() - start
    return report


def guard_soak(profile: Profile | str | None = None, *, n_cases: int = 10_000,
               per_state: int = 10, workers: int = 1, seed_value: int = 0,
               mpc_every: int = 100, tracks: Sequence[str] | None = None) -> SoakReport:
    """Soak the guard with ``n_cases * per_state`` proposals; see the module docstring.

    ``profile``: a loaded profile (one process only), a YAML path or None (the default)."""
    if isinstance(profile, Profile):
        if workers > 1:
            raise ValueError("pass the profile as a path to split the soak over processes")
        return _run(profile, n_cases, per_state, seed_value, mpc_every, tracks)
    ref = str(profile) if profile is not None else None
    if workers <= 1:
        return soak_worker(ref, n_cases, per_state, seed_value, mpc_every, tracks)
    return start_guard_soak(ref, n_cases=n_cases, per_state=per_state, workers=workers,
                            seed_value=seed_value, mpc_every=mpc_every, tracks=tracks).result()


def _lower_priority(niceness: int) -> None:
    """Worker initializer: raise the process's nice value (0: leave it)."""
    if niceness > 0 and hasattr(os, "nice"):
        os.nice(niceness)


class RunningSoak:
    """A guard soak running in worker processes (from :func:`start_guard_soak`)."""

    def __init__(self, pool: Any, jobs: list[Any]) -> None:
        self._pool = pool
        self._jobs = jobs
        self._report: SoakReport | None = None
        self._stopped = False

    def result(self, timeout_s: float | None = None) -> SoakReport:
        """Wait for every worker and merge their reports (kept: later calls return them).

        A worker's error is raised here, and ``multiprocessing.TimeoutError`` after
        ``timeout_s`` seconds per worker; either one stops the soak. RuntimeError once
        :meth:`stop` ended the workers before they finished."""
        if self._report is None and self._stopped:
            raise RuntimeError("this soak was stopped before it finished")
        if self._report is None:
            total = SoakReport()
            try:
                for job in self._jobs:
                    total.merge(job.get(timeout_s))
            except BaseException:
                self.stop()
                raise
            self._pool.close()
            self._pool.join()
            self._report = total
        return self._report

    def stop(self) -> None:
        """End the workers now, finished or not."""
        self._stopped = True
        self._pool.terminate()
        self._pool.join()


def start_guard_soak(profile: str | None = None, *, n_cases: int = 10_000, per_state: int = 10,
                     workers: int = 1, seed_value: int = 0, mpc_every: int = 100,
                     tracks: Sequence[str] | None = None, niceness: int = 0) -> RunningSoak:
    """Start :func:`guard_soak`'s work in ``workers`` background processes (spawned, each
    with seed ``seed_value + i``) and return at once. ``niceness`` > 0 lowers the workers' CPU
    priority, so a soak started beside other work only takes the CPU time that work leaves.

    ``profile``: a YAML path or None (the default profile)."""
    if workers < 1:
        raise ValueError(f"workers must be at least 1, got {workers}")
    shares = [n_cases // workers + (1 if i < n_cases % workers else 0) for i in range(workers)]
    context = multiprocessing.get_context("spawn")
    pool = context.Pool(workers, initializer=_lower_priority, initargs=(niceness,))
    jobs = [pool.apply_async(soak_worker, (profile, share, per_state, seed_value + i,
                                           mpc_every, tracks))
            for i, share in enumerate(shares)]
    return RunningSoak(pool, jobs)
