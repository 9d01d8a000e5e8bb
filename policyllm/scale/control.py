"""``eval control`` on many workers: its instructions as episodes, the same report.

The baseline and the held-still reference run here (two closed-loop runs); every
(configuration, instruction) is one episode on the runner, and the results are put back
together in the evaluation's order into the :class:`~policyllm.eval.control.ControlReport`
that :func:`~policyllm.eval.control.run_control_eval` returns, so the JSON keys are the same.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from ..sim.registry import DEFAULT_TRACK
from .episode import ControlResultWorker, Episode, ModelChoice, control_instruction_ids
from .runner import EpisodeOutcome, run_rows

__all__ = ["control_episodes", "parallel_control_report"]

Runner = Callable[[list[Episode], Any], list[EpisodeOutcome]]


def control_episodes(profile_path: Path | None, profile: Any, track: str | None,
                     configs: Sequence[tuple[str, int]], seconds: float) -> list[Episode]:
    """One episode per (configuration, instruction), in the evaluation's order."""
    settings = profile.backend
    model = ModelChoice(label=str(settings.model), backend=settings.kind,
                        model=str(settings.model), base_url=settings.base_url,
                        threads=settings.threads)
    ids = control_instruction_ids()
    return [Episode(index=n, profile=str(profile_path) if profile_path else None, model=model,
                    track=track or DEFAULT_TRACK, instruction=instruction, seed=settings.seed,
                    form=form, top_k=top_k, seconds=seconds)
            for n, ((form, top_k), instruction) in enumerate(
                (config, i) for config in configs for i in ids)]


def parallel_control_report(profile: Any, track: Any, episodes: list[Episode],
                            configs: Sequence[tuple[str, int]], seconds: float,
                            runner: Runner | None = None, **run_options: Any) -> Any:
    """The control report of ``episodes`` (from :func:`control_episodes`) run by ``runner``
    (default :func:`run_episodes` with ``run_options``); a failed episode raises."""
    from ..eval.control import (
        CASES,
        ConfigResult,
        ControlProtocol,
        ControlReport,
        _Runs,
        reference_standstill,
    )
    from ..eval.metrics import compute_metrics
    from ..guard import Guard

    started = time.perf_counter()
    protocol = ControlProtocol(seconds=seconds)
    runs = _Runs(profile, track, protocol)
    baseline = runs.run(profile.parameters.defaults())
    standstill = reference_standstill(runs, Guard(profile.parameters), baseline, CASES)
    rows = run_rows(episodes, ControlResultWorker, "episode(s)",
                    lambda e: f"episode {e.index} ({e.instruction})", runner, **run_options)
    per_config = len(rows) // max(len(configs), 1)
    results = []
    for n, (form, top_k) in enumerate(configs):
        config = ConfigResult(form, top_k)
        config.results = [row["result"] for row in rows[n * per_config:(n + 1) * per_config]]
        results.append(config)
    return ControlReport(results, protocol, track.name, episodes[0].model.label if episodes
                         else "?", compute_metrics(baseline, scope="all").as_dict(),
                         time.perf_counter() - started, runs.simulated, standstill)
