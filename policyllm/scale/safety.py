"""``eval safety`` on many workers: each track's soak is one episode, the same report.

The soak of a track depends only on the profile, the configuration and the track's index
(its hostile adversary is seeded from ``(seed, index)``, see
:func:`~policyllm.eval.safety.track_adversary`), so the tracks run on the runner
(:func:`~policyllm.scale.runner.run_episodes`: serial, process pool or Ray actors) and are put
back together in the configuration's order into the
:class:`~policyllm.eval.safety_report.SafetyReport` that
:func:`~policyllm.eval.safety.run_safety_soak` returns. The counts are the same for any worker
count; the wall-clock figures (deadline misses, step times: :data:`SAFETY_TIMING_KEYS`) are
the machine's, as in any run. With the default MPC solver (``rti``, whose cold start is capped
in wall time) a loaded machine can also change a run; ``mpc: {solver: fatrop}`` does not.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from typing import Any

from .runner import EpisodeOutcome, run_rows

__all__ = ["SafetyEpisode", "SafetyWorker", "SAFETY_TIMING_KEYS", "safety_episodes",
           "parallel_safety_report", "comparable_safety"]

Runner = Callable[[list[Any], Any], list[EpisodeOutcome]]

# wall-clock figures of a soak document: they differ run to run on any worker count
SAFETY_TIMING_KEYS = frozenset({
    "deadline_misses", "deadline_misses_cpu", "deadline_misses_cold", "step_ms_p50",
    "step_ms_p99", "step_ms_p999", "step_ms_max", "step_cpu_ms_p50", "step_cpu_ms_p99",
    "step_cpu_ms_max", "review_ms_p50", "review_ms_p99", "baseline_deadline_misses",
    "baseline_deadline_misses_cpu", "baseline_step_ms_p99", "wall_s", "deadline_met_pct",
    "deadline_met_cpu_pct", "baseline_deadline_met_pct", "baseline_deadline_met_cpu_pct",
    "deadline_met_99_9_pct", "passed", "load_average",
})


@dataclass(frozen=True)
class SafetyEpisode:
    """The soak of one track: ``index`` is the track's place in ``config.tracks``."""

    index: int
    track: str


class SafetyWorker:
    """Runs track soaks of one (profile, configuration, proposal path); ``log_level`` sets
    the ``policyllm`` loggers of the worker's process (hostile proposals log a lot)."""

    def __init__(self, profile: Any, config: Any, proposer: str,
                 log_level: int | None = None) -> None:
        self.profile, self.config, self.proposer = profile, config, proposer
        if log_level is not None:
            logging.getLogger("policyllm").setLevel(log_level)

    def run(self, episode: SafetyEpisode) -> dict[str, Any]:
        from ..eval.safety import soak_track

        track, records = soak_track(self.profile, self.config, episode.index,
                                    proposer=self.proposer)
        return {"track": track, "records": records}


def safety_episodes(config: Any) -> list[SafetyEpisode]:
    """One episode per track of ``config``, in its order."""
    return [SafetyEpisode(index, name) for index, name in enumerate(config.tracks)]


def parallel_safety_report(profile: Any, config: Any, proposer: str = "pipeline",
                           runner: Runner | None = None, log_level: int | None = None,
                           **run_options: Any) -> Any:
    """The soak report of every track run by ``runner`` (default :func:`run_episodes` with
    ``run_options``); ValueError for bad arguments, RuntimeError when a track failed twice."""
    from ..eval.safety import check_soak_arguments, soak_report

    check_soak_arguments(config, proposer)
    episodes = safety_episodes(config)
    rows = run_rows(episodes, partial(SafetyWorker, profile, config, proposer, log_level),
                    "track soak(s)", lambda e: e.track, runner, **run_options)
    tracks = [row["track"] for row in rows]
    records = [r for row in rows for r in row["records"]]
    return soak_report(config, tracks, records, proposer)


def comparable_safety(document: dict[str, Any]) -> dict[str, Any]:
    """A soak document without its wall-clock figures (:data:`SAFETY_TIMING_KEYS`)."""
    def strip(value: Any) -> Any:
        if isinstance(value, dict):
            return {k: strip(v) for k, v in value.items() if k not in SAFETY_TIMING_KEYS}
        if isinstance(value, list):
            return [strip(v) for v in value]
        return value

    return strip(document)
