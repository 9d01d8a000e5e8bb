"""The post-commit intent check inside ``eval control`` (``--intent-check``).

The pipeline checks after a commit that the car does what was asked
(:mod:`policyllm.stages.intent_check`); ``eval control`` tunes once from the defaults and
drives the protocol, so the same check is applied there to the protocol's closed-loop run:
the instruction is compiled by the decision stage, and the compiled behaviour must hold over
the state window that ends ``within_s`` seconds into the tuned run (the behaviour's
``reached_within_s``, else the profile's ``intent_check.within_s``). When it does not, the
memories the tuner picked are left out and it proposes again from the defaults, retrieval
looking up the compiled behaviour's correction (the next memory in RAG ranking order, or the
model when none is left; memories that work against the compiled behaviour,
:class:`~policyllm.rag.targets.MemoryTargets`, are left out of every retry), at most
``intent_check.max_attempts`` proposals per instruction in all. The first attempt that holds is scored; when none holds,
the one that came closest (the smallest shortfall of the failed conditions, as the pipeline
falls back to it). Every attempt is a step of the instruction's ``intent`` list.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from ..guard import FeasibilityContext
from ..rag.targets import MemoryTargets
from ..sim.loop import Trajectory
from ..sim.vehicle import CarState
from ..spec import Profile
from ..stages.intent_check import MODEL_ATTEMPT, shortfall
from ..stages.tuner import TunerResult, TunerStage
from ..stages.windows import clean_window

__all__ = ["window_at", "intent_retrier"]


def window_at(trajectory: Trajectory, end_s: float, window_s: float, samples: int,
              track: Any) -> Any:
    """The sanitized state window of ``trajectory`` ending at ``end_s`` (or its end) [s]."""
    states = trajectory.states
    time = states["time"]
    end = min(end_s, float(time[-1]))
    index = np.nonzero((time >= end - window_s - 1e-9) & (time <= end + 1e-9))[0]
    cars = [CarState(**{name: (bool(states[name][i]) if states[name].dtype == bool
                               else float(states[name][i]))
                        for name in CarState.__dataclass_fields__}) for i in index]
    return clean_window(cars, window_s, samples, track)


def intent_retrier(profile: Profile, decision: Any, track: Any, defaults: dict[str, float],
                   context: FeasibilityContext | None
                   ) -> Callable[[TunerStage, str, TunerResult, Callable], tuple]:
    """The hook ``run_control_eval(intent=...)`` calls after each instruction's first proposal:
    ``hook(tuner, text, result, run) -> (result, steps)`` with ``run(values) -> Trajectory``."""
    settings = profile.intent_check
    window_s, samples = profile.decision.window_s, profile.decision.samples

    def targets(tuner: TunerStage) -> MemoryTargets:
        """The judge of the memories this tuner retrieves from (over its parameter space)."""
        store = tuner.memories
        memories = store.memories("mpc") if store is not None else []
        return MemoryTargets(memories, profile.behaviours, tuner.space)

    def committed(result: TunerResult) -> dict[str, float]:
        verdict = result.verdict
        return dict(verdict.committed) if verdict is not None and verdict.accepted else defaults

    def hook(tuner: TunerStage, text: str, result: TunerResult,
             run: Callable[[dict[str, float]], Trajectory]) -> tuple[TunerResult, list[dict]]:
        bound = decision.compile(text).bound
        if bound is None or not settings.enabled:
            return result, [{"kind": "intent_unchecked", "detail": "no compiled behaviour"}]
        spec = profile.behaviours[bound.name]
        within = max(spec.reached_within_s or settings.within_s, window_s)
        steps: list[dict[str, Any]] = []
        excluded: set[str] = set()
        closest: tuple[float, TunerResult] | None = None
        for attempt in range(1, settings.max_attempts + 1):
            picked = result.chosen[0] if result.chosen else MODEL_ATTEMPT
            window = window_at(run(committed(result)), within, window_s, samples, track)
            evaluation = bound.evaluate(window) if window is not None else None
            holds = evaluation is not None and evaluation.holds
            miss = shortfall(evaluation) if evaluation is not None else float("inf")
            steps.append({"attempt": attempt, "memory": picked, "status": result.status,
                          "behaviour": bound.name, "holds": holds, "shortfall": miss,
                          "evidence": evaluation.summary(2) if evaluation is not None else ""})
            if closest is None or miss < closest[0]:
                closest = (miss, result)
            if holds:
                steps[-1]["kind"] = "intent_reached"
                return result, steps
            if attempt == settings.max_attempts:
                steps[-1]["kind"] = "intent_not_reached"
                steps[-1]["scored"] = closest[1].chosen[0] if closest[1].chosen \
                    else MODEL_ATTEMPT
                return closest[1], steps
            steps[-1]["kind"] = "intent_retry"
            excluded |= set(result.chosen)
            if attempt == 1:
                against = targets(tuner).contradicting(bound.name, text)
                excluded |= set(against)
                steps[-1]["left_out"] = sorted(set(against) - set(result.chosen))
            result = tuner.propose(text, defaults, exclude=frozenset(excluded),
                                   query=bound.correction or bound.description)
            tuner.review(result, defaults, context)
        return result, steps

    return hook
