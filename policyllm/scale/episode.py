"""One episode of a sweep: (profile, model, track, instruction, seed) -> one result row.

A control episode is one instruction of the control-adaptability evaluation
(:mod:`policyllm.eval.control`): the tuner runs once from the profile's defaults, the guard
reviews the proposal, and the committed set drives the protocol's closed-loop run; the row
carries the case metric of the baseline and of the tuned run, exactly as ``eval control``
scores it. A :class:`ControlWorker` loads each model, memory store (with its embedder) and
track once, and keeps the baseline run and every simulated parameter set per (profile, track,
protocol), so one worker runs many episodes cheaply. The simulation is deterministic and the
tuner decodes greedily with a fixed seed, so a row depends only on its episode, not on which
worker ran it (timing columns excepted: :data:`TIMING_COLUMNS`). One caution: the default MPC
solver, ``rti``, caps the wall time of a cold start (35 ms), so on a loaded machine a run can
brake where an idle one would not; ``mpc_solver: fatrop`` (iteration-limited, no wall-time
cap) makes a row independent of the load as well. The llama.cpp backend evaluates a prompt
in fixed chunks aligned to absolute positions and reuses only whole earlier chunks
(:mod:`policyllm.llm.llamacpp_prefill`), so its logits do not depend on the worker's history
or the load; each episode still starts from an empty prompt cache, so that an episode's
``llm_ms`` does not depend on which episode its worker ran before.
"""

from __future__ import annotations

import json
import logging
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ConfigDict, Field

__all__ = [
    "ModelChoice",
    "Episode",
    "ControlWorker",
    "ControlResultWorker",
    "control_instruction",
    "control_instruction_ids",
    "TIMING_COLUMNS",
]

log = logging.getLogger(__name__)

TIMING_COLUMNS = ("llm_ms", "episode_s", "worker", "worker_load_s")  # wall-clock columns: differ run to run


class ModelChoice(BaseModel):
    """A model (and optional LoRA adapter) of a sweep, with a short label for the table."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    label: str = Field(min_length=1, max_length=80)
    backend: str = Field("llamacpp", pattern="^(llamacpp|openai|scripted)$")
    model: str = "builtin"
    adapter: str | None = None
    base_url: str | None = None
    threads: int | None = Field(None, ge=1, le=256)
    timeout_s: float | None = Field(None, gt=0, le=3600)  # per model call; None: profile's [s]


class Episode(BaseModel):
    """One row of a sweep; ``index`` orders the results table."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    index: int = Field(ge=0)
    kind: str = Field("control", pattern="^control$")
    profile: str | None = None  # profile YAML path; None: the built-in default profile
    model: ModelChoice
    track: str = "twisty"  # a built-in track name or a track file
    instruction: str  # a control instruction id "E_V/2" (see control_instruction_ids)
    seed: int = 0
    form: str | None = Field(None, pattern="^(numeric|levels)$")  # None: the profile's
    top_k: int | None = Field(None, ge=0, le=50)  # None: the profile's
    seconds: float = Field(15.0, ge=1.0, le=600.0)  # simulated seconds of the run [s]
    mpc_solver: str | None = Field(None, pattern="^(rti|fatrop|ipopt|sqp_qrqp)$")  # None: profile's


def control_instruction_ids() -> list[str]:
    """Every control instruction id, ``CASE/n`` in the evaluation's order (20 of them)."""
    from ..eval.control import CASES

    return [f"{case.key}/{n}" for case in CASES for n in range(len(case.instructions))]


def control_instruction(instruction_id: str) -> tuple[Any, Any]:
    """The (case, instruction) of an id ``CASE/n``; ValueError naming the valid ids."""
    from ..eval.control import CASES

    key, _, number = instruction_id.partition("/")
    for case in CASES:
        if case.key == key and number.isdigit() and int(number) < len(case.instructions):
            return case, case.instructions[int(number)]
    raise ValueError(f"unknown control instruction {instruction_id!r}; use one of "
                     f"{', '.join(control_instruction_ids())}")


@dataclass
class _Baseline:
    """Per (profile, track, protocol): the baseline run, feasibility context, run cache."""

    runs: Any
    baseline: Any
    context: Any


class ControlWorker:
    """Runs control episodes; loads each profile, model, memory store and track once."""

    def __init__(self) -> None:
        self._profiles: dict[tuple[str | None, ModelChoice, int], Any] = {}
        self._backends: dict[tuple[ModelChoice, int], Any] = {}
        self._memories: dict[str | None, Any] = {}
        self._tracks: dict[str, Any] = {}
        self._baselines: dict[tuple[str | None, str, float], _Baseline] = {}
        self._tuners: dict[tuple[Any, ...], Any] = {}
        self.load_s = 0.0  # wall time spent loading models and embedders [s]
        self.name = f"pid{os.getpid()}"

    def profile(self, episode: Episode) -> Any:
        from ..spec import load_profile

        key = (episode.profile, episode.model, episode.seed, episode.mpc_solver)
        if key not in self._profiles:
            loaded = load_profile(Path(episode.profile) if episode.profile else None)
            choice = episode.model
            settings = {**loaded.backend.model_dump(), "kind": choice.backend,
                        "model": choice.model, "seed": episode.seed}
            for name in ("adapter", "base_url", "threads", "timeout_s"):
                value = getattr(choice, name)
                if value is not None:
                    settings[name] = value  # an unknown field fails validation, clearly
            backend = type(loaded.backend).model_validate(settings)
            update: dict[str, Any] = {"backend": backend}
            if episode.mpc_solver is not None:
                update["mpc"] = loaded.mpc.model_copy(update={"solver": episode.mpc_solver})
            self._profiles[key] = loaded.model_copy(update=update)
        return self._profiles[key]

    def backend(self, episode: Episode) -> Any:
        from ..llm import make_backend

        key = (episode.model, episode.seed)
        if key not in self._backends:
            started = time.perf_counter()
            self._backends[key] = make_backend(self.profile(episode).backend)
            self.load_s += time.perf_counter() - started
        return self._backends[key]

    def memories(self, episode: Episode) -> Any:
        """The profile's memory store with its embedder loaded (one per profile)."""
        from ..rag import MemoryStore

        if episode.profile not in self._memories:
            started = time.perf_counter()
            profile = self.profile(episode)
            store = MemoryStore.from_settings(profile.memories, profile.parameters)
            store.warm()
            load = getattr(store.embedder, "load", None)
            if callable(load):
                load()
            self._memories[episode.profile] = store
            self.load_s += time.perf_counter() - started
        return self._memories[episode.profile]

    def track(self, name: str) -> Any:
        from ..sim.registry import get_track

        if name not in self._tracks:
            self._tracks[name] = get_track(name)
        return self._tracks[name]

    def baseline(self, episode: Episode) -> _Baseline:
        from ..eval.control import ControlProtocol, _Runs, baseline_state
        from ..guard.context import context_from_car

        key = (episode.profile, episode.track, episode.seconds, episode.mpc_solver)
        if key not in self._baselines:
            profile, track = self.profile(episode), self.track(episode.track)
            runs = _Runs(profile, track, ControlProtocol(seconds=episode.seconds))
            baseline = runs.run(profile.parameters.defaults())
            context = context_from_car(baseline_state(baseline), profile.mpc, track)
            self._baselines[key] = _Baseline(runs, baseline, context)
        return self._baselines[key]

    def score(self, episode: Episode) -> tuple[Any, str, int]:
        """The episode's :class:`~policyllm.eval.control.InstructionResult`, form and top_k."""
        from ..eval.control import _score
        from ..guard import Guard
        from ..stages.tuner import TunerStage

        case, instruction = control_instruction(episode.instruction)
        profile = self.profile(episode)
        top_k = profile.tuner.top_k if episode.top_k is None else episode.top_k
        form = episode.form or profile.tuner.form
        base = self.baseline(episode)
        space = profile.parameters
        key = (episode.profile, episode.model, episode.seed, episode.mpc_solver, form, top_k)
        if key not in self._tuners:
            self._tuners[key] = TunerStage(
                space, self.backend(episode), settings=profile.tuner,
                memories=self.memories(episode) if top_k > 0 else None,
                guard=Guard(space), form=form, top_k=top_k)  # type: ignore[arg-type]
        defaults = space.defaults()
        reset = getattr(self._tuners[key].backend, "reset_cache", None)
        if callable(reset):
            reset()  # no prompt prefix kept from this worker's previous episode: see module
        result = self._tuners[key].run(instruction.text, defaults, base.context)
        return (_score(case, instruction, result, base.baseline, base.runs, space, defaults),
                form, top_k)

    def run(self, episode: Episode) -> dict[str, Any]:
        """The episode's result row (raises on any failure; the runner retries once)."""
        started = time.perf_counter()
        scored, form, top_k = self.score(episode)
        return {
            "case": scored.case,
            "instruction_text": scored.instruction,
            "form": form,
            "top_k": top_k,
            "status": scored.status,
            "guard": "; ".join(scored.guard),  # the guard's findings: why a set was rejected
            "chosen": ",".join(scored.chosen),
            "baseline": scored.baseline,
            "tuned": scored.tuned,
            "improvement_pct": scored.improvement_pct,
            "done": scored.done,
            "crashed": scored.crashed,
            "unsafe": scored.unsafe,
            "model_called": scored.model_called,
            "committed": json.dumps(scored.committed_set, sort_keys=True),
            "raw_output": scored.raw_output,
            "tuner_error": scored.error,
            "llm_ms": scored.llm_ms,
            "episode_s": time.perf_counter() - started,
            "worker": self.name,
            "worker_load_s": self.load_s,  # this worker's model + embedder loads so far
        }


class ControlResultWorker(ControlWorker):
    """A :class:`ControlWorker` whose row is ``{"result": InstructionResult}`` (for
    ``eval control --workers``, which builds the usual report from them)."""

    def run(self, episode: Episode) -> dict[str, Any]:
        scored, _, _ = self.score(episode)
        return {"result": scored}
