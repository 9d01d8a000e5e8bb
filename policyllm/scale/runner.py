"""Run a list of episodes serially, on a local process pool, or on Ray actors.

Every backend runs the same worker object (``worker_factory()``, built once per process or
actor, so a model and an embedder load once per worker) and returns one
:class:`EpisodeOutcome` per episode, sorted by episode index: the results are the same, in
value and in order, for any worker count. An episode that raises is retried once, after the
first pass over all episodes (in a fresh process pool, or on the same Ray actors, restarted
if one died); if it fails again it is reported with its error, never dropped.
"""

from __future__ import annotations

import logging
import multiprocessing
import os
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from typing import Any, Protocol

__all__ = ["EpisodeError", "EpisodeOutcome", "EpisodeWorker", "run_episodes", "run_rows",
           "RETRIES"]

log = logging.getLogger(__name__)

RETRIES = 1  # a failed episode runs once more, then is reported as failed


class EpisodeWorker(Protocol):
    """What a worker does: one episode -> its result row (raising on failure)."""

    def run(self, episode: Any) -> dict[str, Any]: ...


@dataclass
class EpisodeOutcome:
    """The result of one episode: its row, or its last error after every attempt."""

    index: int
    episode: Any
    row: dict[str, Any] | None
    error: str | None
    attempts: int

    @property
    def failed(self) -> bool:
        return self.row is None


Progress = Callable[[EpisodeOutcome, bool], None]  # (outcome, final) after every attempt


def _describe(exc: BaseException) -> str:
    """``Type: message`` (the same text whichever backend ran the episode)."""
    log.debug("episode error", exc_info=exc)
    return f"{type(exc).__name__}: {exc}"


def run_episodes(
    episodes: Sequence[Any],
    worker_factory: Callable[[], EpisodeWorker],
    *,
    workers: int = 1,
    ray: str | None = None,
    progress: Progress | None = None,
) -> list[EpisodeOutcome]:
    """Run ``episodes`` (each with an ``index``) and return their outcomes by index.

    ``ray``: None for no Ray (``workers`` == 1 runs serially in this process, more on a spawn
    process pool), ``"local"`` for a new local cluster, ``"auto"`` or an address for an
    existing one (a cluster this process already joined is reused); ``workers`` is then the
    number of actors.
    """
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    indices = [e.index for e in episodes]
    if len(set(indices)) != len(indices):
        raise ValueError("episode indices must be unique")
    if ray is not None:
        attempt = _RayPass(worker_factory, workers, ray)
    elif workers == 1:
        attempt = _SerialPass(worker_factory)
    else:
        attempt = _PoolPass(worker_factory, workers)
    outcomes: dict[int, EpisodeOutcome] = {}
    pending = list(episodes)
    try:
        for round_number in range(RETRIES + 1):
            final = round_number == RETRIES
            for episode, row, error in attempt.run(pending):
                previous = outcomes.get(episode.index)
                outcome = EpisodeOutcome(episode.index, episode, row, error,
                                         (previous.attempts if previous else 0) + 1)
                outcomes[episode.index] = outcome
                if error is not None:
                    log.warning("episode %d failed (attempt %d): %s", episode.index,
                                outcome.attempts, error)
                if progress is not None:
                    progress(outcome, final or error is None)
            pending = [o.episode for o in outcomes.values() if o.failed]
            if not pending:
                break
    finally:
        attempt.close()
    return [outcomes[i] for i in sorted(outcomes)]


def run_rows(episodes: Sequence[Any], worker_factory: Callable[[], EpisodeWorker], what: str,
             name: Callable[[Any], str], runner: Callable[..., list[EpisodeOutcome]] | None = None,
             **run_options: Any) -> list[dict[str, Any]]:
    """Every episode's row in order, by ``runner(episodes, worker_factory)`` (default
    :func:`run_episodes` with ``run_options``); RuntimeError naming the first episode (by
    ``name``) that failed its retry, for an evaluation that reports only on every episode."""
    outcomes = (runner(episodes, worker_factory) if runner is not None
                else run_episodes(episodes, worker_factory, **run_options))
    failed = [o for o in outcomes if o.failed]
    if failed:
        raise RuntimeError(f"{len(failed)} {what} failed after a retry; first: "
                           f"{name(failed[0].episode)}: {failed[0].error}")
    return [o.row for o in outcomes]  # type: ignore[misc]


_Result = tuple[Any, dict[str, Any] | None, str | None]


class _SerialPass:
    def __init__(self, worker_factory: Callable[[], EpisodeWorker]) -> None:
        self._factory = worker_factory
        self._worker: EpisodeWorker | None = None

    def run(self, episodes: Sequence[Any]) -> list[_Result]:
        results: list[_Result] = []
        for episode in episodes:
            try:
                if self._worker is None:
                    self._worker = self._factory()
                results.append((episode, self._worker.run(episode), None))
            except Exception as exc:  # noqa: BLE001 - any failure: reported, retried once
                results.append((episode, None, _describe(exc)))
        return results

    def close(self) -> None:
        self._worker = None


_PROCESS_WORKER: EpisodeWorker | None = None


def _init_process(worker_factory: Callable[[], EpisodeWorker]) -> None:
    global _PROCESS_WORKER
    os.environ.setdefault("TOKENIZERS_PARALLELISM", "false")
    _PROCESS_WORKER = worker_factory()


class EpisodeError(RuntimeError):
    """An episode's failure, carried across a process boundary as plain text (some library
    exceptions cannot be unpickled, which would break the whole pool)."""


def _run_in_process(episode: Any) -> dict[str, Any]:
    if _PROCESS_WORKER is None:
        raise EpisodeError("process worker was not initialised")
    try:
        return _PROCESS_WORKER.run(episode)
    except Exception as exc:  # noqa: BLE001 - sent back as text, reported by the caller
        raise EpisodeError(_describe(exc)) from None


class _PoolPass:
    """A spawn process pool per pass: a retry never reuses a pool a crash has broken."""

    def __init__(self, worker_factory: Callable[[], EpisodeWorker], workers: int) -> None:
        self._factory, self._workers = worker_factory, workers

    def run(self, episodes: Sequence[Any]):
        context = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(max_workers=min(self._workers, len(episodes)) or 1,
                                 mp_context=context, initializer=_init_process,
                                 initargs=(self._factory,)) as pool:
            futures = {pool.submit(_run_in_process, e): e for e in episodes}
            for future in as_completed(futures):
                episode = futures[future]
                try:
                    yield episode, future.result(), None
                except EpisodeError as exc:
                    yield episode, None, str(exc)
                except Exception as exc:  # noqa: BLE001 - a broken pool: its episodes are reported
                    yield episode, None, _describe(exc)

    def close(self) -> None:
        return None


class _RayPass:
    """Ray actors, each building one worker; one episode in flight per actor."""

    def __init__(self, worker_factory: Callable[[], EpisodeWorker], workers: int,
                 address: str) -> None:
        import ray

        self._ray = ray
        self._started = False
        if not ray.is_initialized():
            if address == "local":
                ray.init(include_dashboard=False, log_to_driver=False)
            else:
                ray.init(address=address, log_to_driver=False)
            self._started = True

        class _EpisodeActor:
            def __init__(self, factory: Callable[[], EpisodeWorker]) -> None:
                os.environ.setdefault("TOKENIZERS_PARALLELISM", "false")
                self._worker = factory()

            def run(self, episode: Any) -> dict[str, Any]:
                try:
                    return self._worker.run(episode)
                except Exception as exc:  # noqa: BLE001 - sent back as text (see EpisodeError)
                    raise EpisodeError(_describe(exc)) from None

        actor_class = ray.remote(num_cpus=1, max_restarts=1)(_EpisodeActor)
        self._actors = [actor_class.remote(worker_factory) for _ in range(workers)]

    def run(self, episodes: Sequence[Any]):
        ray = self._ray
        queue = list(episodes)
        in_flight: dict[Any, tuple[Any, Any]] = {}
        idle = list(self._actors)
        while queue or in_flight:
            while queue and idle:
                actor, episode = idle.pop(0), queue.pop(0)
                in_flight[actor.run.remote(episode)] = (actor, episode)
            ready, _ = ray.wait(list(in_flight), num_returns=1)
            actor, episode = in_flight.pop(ready[0])
            idle.append(actor)
            try:
                yield episode, ray.get(ready[0]), None
            except Exception as exc:  # noqa: BLE001 - task error or dead actor (restarts once)
                cause = getattr(exc, "cause", None)
                yield episode, None, (str(cause) if isinstance(cause, EpisodeError)
                                      else _describe(exc))

    def close(self) -> None:
        for actor in self._actors:
            self._ray.kill(actor)
        self._actors = []
        if self._started:
            self._ray.shutdown()
