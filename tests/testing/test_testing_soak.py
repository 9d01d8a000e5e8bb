"""The guard soak split over background worker processes (policyllm.testing.soak)."""

from __future__ import annotations

import multiprocessing

import pytest

from policyllm.testing.soak import guard_soak, start_guard_soak


@pytest.mark.slow
def test_a_background_soak_over_two_niced_workers_reports_every_proposal() -> None:
    running = start_guard_soak(None, n_cases=6, per_state=3, workers=2, mpc_every=2,
                               tracks=["oval"], niceness=5)
    report = running.result(timeout_s=300)
    assert report.failure is None, report.failure
    assert (report.cases, report.proposals) == (6, 18)
    assert sum(report.statuses.values()) == 18
    assert len(report.samples) == 2  # each worker keeps the last set of its 2nd state
    assert running.result() is report  # waited once, kept
    # the same share in this process (the first worker's seed) runs and passes too
    alone = guard_soak(None, n_cases=3, per_state=3, seed_value=0, mpc_every=2,
                       tracks=["oval"])
    assert alone.proposals == 9 and alone.failure is None


def test_a_soak_needs_a_worker() -> None:
    with pytest.raises(ValueError, match="at least 1"):
        start_guard_soak(None, n_cases=1, workers=0)


@pytest.mark.slow
def test_stopping_a_background_soak_ends_its_workers() -> None:
    before = set(multiprocessing.active_children())
    running = start_guard_soak(None, n_cases=10_000, per_state=10, workers=1,
                               tracks=["oval"], niceness=5)
    workers = set(multiprocessing.active_children()) - before
    assert len(workers) == 1
    running.stop()
    assert not any(worker.is_alive() for worker in workers)
    with pytest.raises(RuntimeError, match="stopped"):  # nothing to wait for
        running.result(timeout_s=5)
