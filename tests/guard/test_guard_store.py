"""The parameter store: atomic, guard-only commits, staleness, rollback, history."""

from __future__ import annotations

import threading
from dataclasses import replace

import pytest
from guard_strategies import default_space, violations

from policyllm.guard import Guard, ParameterStore


@pytest.fixture(scope="module")
def guard() -> Guard:
    return Guard(default_space())


def test_submit_commits_accepted_verdicts(guard):
    store = ParameterStore(guard)
    verdict = store.submit({"qv": 4.0})
    assert verdict.accepted
    assert store.values["qv"] == 4.0 and store.version == 1


def test_rejected_verdicts_change_nothing(guard):
    store = ParameterStore(guard)
    before = dict(store.values)
    verdict = store.submit({"nonsense": 1})
    assert not verdict.accepted
    assert dict(store.values) == before and store.version == 0
    assert store.history[-1].event == "refused"


def test_raw_dicts_and_foreign_verdicts_are_refused(guard):
    store = ParameterStore(guard)
    with pytest.raises(TypeError):
        store.commit({"qv": 4.0})  # type: ignore[arg-type]
    other = Guard(default_space())
    foreign = other.review({"qv": 4.0}, dict(store.values))
    with pytest.raises(TypeError):
        store.commit(foreign)
    forged = replace(guard.review({"qv": 4.0}, dict(store.values)))  # a copy carries no seal
    with pytest.raises(TypeError):
        store.commit(forged)


def test_stale_verdicts_are_refused(guard):
    store = ParameterStore(guard)
    early = store.review({"qn": 20.0})
    assert store.commit(store.review({"qv": 4.0}))
    assert not store.commit(early)  # reviewed against the set before the qv commit
    assert store.values["qn"] == default_space().defaults()["qn"]
    assert store.history[-1].status == "stale"


def test_the_values_are_read_only_and_swapped_whole(guard):
    store = ParameterStore(guard)
    snapshot = store.values
    with pytest.raises(TypeError):
        snapshot["qv"] = 1.0  # type: ignore[index]
    store.submit({"qv": 4.0, "qn": 30.0})
    assert snapshot["qv"] == default_space().defaults()["qv"]  # the old snapshot is intact
    assert store.values["qv"] == 4.0 and store.values["qn"] == 30.0


def test_confirm_and_rollback(guard):
    store = ParameterStore(guard)
    store.submit({"qv": 4.0})
    store.confirm()
    store.submit({"qv": 6.0})
    assert store.rollback("the MPC failed with the new set")
    assert store.values["qv"] == 4.0
    assert not store.rollback("nothing to undo")
    assert [r.event for r in store.history][-2:] == ["commit", "rollback"]


def test_an_invalid_initial_set_is_projected(guard):
    store = ParameterStore(guard, {"v_min": 6.0, "v_max": 1.0})
    assert violations(default_space(), dict(store.values)) == []


def test_concurrent_submits_never_expose_a_mixed_set(guard):
    store = ParameterStore(guard)
    sets = [{"qv": 1.0, "qn": 1.0}, {"qv": 9.0, "qn": 90.0}]
    seen: list[tuple[float, float]] = []
    stop = threading.Event()

    def reader() -> None:
        while not stop.is_set():
            values = store.values
            seen.append((values["qv"], values["qn"]))

    def writer(k: int) -> None:
        for i in range(30):
            store.submit(sets[(i + k) % 2])

    threads = [threading.Thread(target=reader)] + [
        threading.Thread(target=writer, args=(k,)) for k in range(2)
    ]
    for t in threads:
        t.start()
    for t in threads[1:]:
        t.join()
    stop.set()
    threads[0].join()
    allowed = {(2.0, 10.0), (1.0, 1.0), (9.0, 90.0)}
    assert seen and set(seen) <= allowed
