"""Build what a profile needs in the loop: guard, parameter store, memories and both stages.

The pipeline calls :meth:`StageBuilder.build` at start and again on every profile reload; the
builder keeps what outlives a profile (the backend, the embedder once loaded, the options).
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..guard import Guard, ParameterStore
from ..llm import Backend
from ..spec import Profile
from .decision import DecisionStage
from .tuner import TunerStage

__all__ = ["StageBuilder", "StageSet", "pipeline_from_parts"]

log = logging.getLogger(__name__)


@dataclass
class StageSet:
    """Everything built for one profile."""

    profile: Profile
    guard: Guard
    store: ParameterStore
    decision: DecisionStage
    tuner: TunerStage
    memories: Any  # a MemoryStore, or None when retrieval is off
    decision_timeout_s: float  # [s] wall
    tuner_timeout_s: float  # [s] wall


@dataclass
class StageBuilder:
    """Builds a :class:`StageSet` per profile (see :class:`~policyllm.stages.pipeline.Pipeline`
    for the meaning of the options)."""

    backend: Backend
    embedder: Any = None
    embedder_factory: Callable[[], Any] | None = None
    memories: Any = None
    decision_cache_dir: Path | None | bool = None
    tuner_options: Mapping[str, Any] = field(default_factory=dict)
    cycle_timeout_s: float | None = None
    tuner_class: type[TunerStage] = TunerStage  # a subclass only for evaluations
    retrieval_note: str | None = None  # why retrieval is off, once the embedder failed

    def memory_store(self, profile: Profile) -> Any:
        """The memories both stages retrieve from; None when the embedder cannot load."""
        if self.memories is not None:
            return self.memories
        from ..rag import EmbedderUnavailable, MemoryStore

        if self.embedder is None and self.embedder_factory is not None:
            try:
                self.embedder = self.embedder_factory()
            except EmbedderUnavailable as exc:
                self.retrieval_note = (f"the embedder cannot load ({exc}); both stages run "
                                       "without retrieval")
                log.warning(self.retrieval_note)
                return None
        return MemoryStore.from_settings(profile.memories, profile.parameters, self.embedder)

    def decision_stage(self, profile: Profile, memories: Any, rag: bool | None = None
                       ) -> DecisionStage:
        """The decision stage (``rag=False``: without retrieval; None: the profile's choice,
        off when there are no memories)."""
        cache: Any = self.decision_cache_dir
        if rag is None and memories is None:
            rag = False
        return DecisionStage(
            profile, self.backend, embedder=self.embedder, memory_store=memories,
            cache_dir=False if cache is False else cache,
            **({} if rag is None else {"rag": rag}),
        )

    def build(self, profile: Profile, initial: Mapping[str, float] | None) -> StageSet:
        """Guard, store and stages for ``profile`` (raises SpecError when unusable)."""
        guard = Guard(profile.parameters, mpc=profile.mpc)
        store = ParameterStore(guard, initial)
        memories = self.memory_store(profile)
        decision = self.decision_stage(profile, memories)
        tuner = self.tuner_class(profile.parameters, self.backend, settings=profile.tuner,
                           memories=memories, guard=guard, **dict(self.tuner_options))
        explicit = self.cycle_timeout_s
        return StageSet(
            profile, guard, store, decision, tuner, memories,
            decision_timeout_s=explicit if explicit is not None else profile.decision.timeout_s,
            tuner_timeout_s=explicit if explicit is not None else profile.tuner.timeout_s,
        )


def pipeline_from_parts(profile: Any, track: Any, parts: Any, **kwargs: Any) -> Any:
    """A pipeline from ``policyllm.faults.PipelineParts`` (backend, embedder_factory, mpc,
    profile_loader, window_filter); ``kwargs`` go to :class:`Pipeline` (``hooks`` included:
    the parts' window filter is added to them)."""
    from .pipeline import Pipeline, PipelineHooks  # the pipeline imports this module

    hooks = kwargs.pop("hooks", None) or PipelineHooks()
    if getattr(parts, "window_filter", None) is not None:
        hooks.window_filter = parts.window_filter
    backend = parts.backend if parts.backend is not None else kwargs.pop("backend")
    return Pipeline(
        profile, track, backend, mpc=parts.mpc, embedder_factory=parts.embedder_factory,
        profile_loader=parts.profile_loader, hooks=hooks, **kwargs,
    )
