"""``eval decision`` on many workers: each instruction over every window is one episode.

A :class:`DecisionWorker` builds the decision stage (its model and embedder load once per
worker), the labelled windows and the instruction checks once from a
:class:`DecisionSetup`; an episode judges every window against one instruction with
:func:`~policyllm.eval.decision.evaluate_decisions`, from an empty llama.cpp prompt cache (so a
result does not depend on which instructions the worker judged before). The cases are put back
together in the checks' order into the :class:`~policyllm.eval.decision.DecisionReport` that
the serial evaluation returns (misses capped as there), so the JSON keys are the same and the
accuracies are the same for any worker count; latencies are the machine's.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any, Literal

from .runner import EpisodeOutcome, run_rows

__all__ = ["DecisionSetup", "DecisionEpisode", "DecisionWorker", "decision_checks",
           "parallel_decision_report", "DECISION_TIMING_KEYS"]

Runner = Callable[[list[Any], Any], list[EpisodeOutcome]]

# wall-clock figures of a decision report's JSON: they differ run to run on any worker count
DECISION_TIMING_KEYS = frozenset({"latency_ms", "latency", "window_ms_p50", "eval_ms_p50",
                                  "wall_s"})


def decision_checks(instructions: str = "paper", checks: str = "paper",
                    wordings: str | None = None) -> tuple[Any, ...]:
    """The instruction checks of ``eval decision``: the paper's eight wordings (or two other
    wordings of each, ``paraphrased``) under the ``paper`` or ``project`` definitions, or the
    generated wordings of a split (``train``, ``dev``, ``test``); ValueError when unknown."""
    from ..eval.checks import checks_named, paraphrased_checks, wording_checks

    if instructions not in ("paper", "paraphrased"):
        raise ValueError(f"instructions must be paper or paraphrased, got {instructions!r}")
    base = checks_named(checks)
    if wordings is None:
        return base if instructions == "paper" else paraphrased_checks(base)
    if wordings not in ("train", "dev", "test"):
        raise ValueError(f"wordings must be train, dev or test, got {wordings!r}")
    from ..wordings import generate_wordings

    return wording_checks(generate_wordings(splits=(wordings,)), checks)


@dataclass(frozen=True)
class DecisionSetup:
    """Everything a worker needs to rebuild the evaluation (plain data: it is pickled)."""

    profile: Any  # the loaded Profile (--backend/--model/--adapter applied)
    dataset: Path
    limit: int | None = None
    mode: str | None = None
    rag: bool | None = None
    spec_cache: Path | Literal[False] = False
    instructions: str = "paper"
    checks: str = "paper"
    wordings: str | None = None


@dataclass(frozen=True)
class DecisionEpisode:
    """One instruction (the ``index``-th check) judged on every window."""

    index: int
    instruction: str


class DecisionWorker:
    """Judges instructions; builds the stage, windows and checks of a setup once."""

    def __init__(self, setup: DecisionSetup) -> None:
        from ..eval.dataset import read_dataset
        from ..eval.decision import labelled_windows
        from ..stages.decision import DecisionStage

        self.windows = labelled_windows(read_dataset(setup.dataset), setup.limit)
        self.checks = decision_checks(setup.instructions, setup.checks, setup.wordings)
        self.stage = DecisionStage(setup.profile, mode=setup.mode, rag=setup.rag,
                                   cache_dir=setup.spec_cache)

    def run(self, episode: DecisionEpisode) -> dict[str, Any]:
        from ..eval.decision import evaluate_decisions

        check = self.checks[episode.index]
        if check.instruction != episode.instruction:
            raise ValueError(f"check {episode.index} is {check.instruction!r} in this worker, "
                             f"not {episode.instruction!r}")
        reset = getattr(self._loaded_backend(), "reset_cache", None)
        if callable(reset):
            reset()
        report = evaluate_decisions(self.stage, self.windows, [check])
        return {"case": report.cases[0], "misses": report.misses, "model": report.model,
                "mode": report.mode, "rag": report.rag,
                "loaded": self._loaded_backend() is not None}

    def _loaded_backend(self) -> Any:
        """The stage's backend if it has made one (it does on first need: compiled mode may
        never call the model, and then names the profile's model, as the serial run does)."""
        return getattr(self.stage, "_backend", None)


def parallel_decision_report(setup: DecisionSetup, runner: Runner | None = None,
                             **run_options: Any) -> Any:
    """The decision report of ``setup``, one episode per instruction run by ``runner``
    (default :func:`run_episodes` with ``run_options``); RuntimeError when one failed twice."""
    import time

    from ..eval.dataset import read_dataset
    from ..eval.decision import MAX_MISSES_LISTED, DecisionReport, labelled_windows

    started = time.perf_counter()
    checks = decision_checks(setup.instructions, setup.checks, setup.wordings)
    windows = labelled_windows(read_dataset(setup.dataset), setup.limit)
    episodes = [DecisionEpisode(n, c.instruction) for n, c in enumerate(checks)]
    rows = run_rows(episodes, partial(DecisionWorker, setup), "instruction(s)",
                    lambda e: repr(e.instruction), runner, **run_options)
    loaded = [r for r in rows if r["loaded"]]  # the serial stage names its loaded model
    model = (loaded or rows)[-1]["model"] if rows else "?"
    misses = [m for r in rows for m in r["misses"]][:MAX_MISSES_LISTED]
    first = rows[0] if rows else {"mode": setup.mode or "?", "rag": bool(setup.rag)}
    return DecisionReport(mode=first["mode"], model=model, rag=first["rag"],
                          windows=len(windows), limit=setup.limit,
                          cases=[r["case"] for r in rows], misses=misses,
                          wall_s=time.perf_counter() - started)
