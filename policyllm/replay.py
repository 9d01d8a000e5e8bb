"""Replay an audit log (``policyllm drive --log``) through another model and compare.

For every recorded cycle that has a decision, the decision stage judges the recorded state
window against the recorded instruction with the new backend; for every cycle that has tuner
inputs, the tuner stage answers the recorded request from the recorded parameter set with the
recorded retrieved memories (no new retrieval: the inputs are exactly the recorded ones, so the
prompt is rebuilt identically; ``prompt_matches`` checks it) and the guard reviews the answer
against the recorded set. The report says, cycle by cycle, where the new model's decisions and
proposals differ from the recording.

With the same model, temperature 0 and the same seed, a replay reproduces the recording (the
test suite checks this with the scripted backend and with the built-in model). Windows are
stored rounded to 4 decimals, so a compiled condition within 5e-5 of its threshold could judge
differently on replay; such a cycle shows up as a difference, it is not hidden.

Format of the log: ``docs/audit-log.md``.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Collection, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from .guard import FeasibilityContext, Guard
from .llm import Backend
from .spec import (
    DecisionSettings,
    ParameterSpace,
    Profile,
    SpecError,
    TunerSettings,
    load_profile,
)
from .stages.audit import AuditFormatError, read_audit_log
from .stages.decision import DecisionStage
from .stages.tuner import RetrievedMemory, TunerResult, TunerStage
from .state import StateFormatError, StateWindow

__all__ = [
    "ReplayError",
    "CycleComparison",
    "ReplayReport",
    "profile_from_header",
    "replay_log",
]

log = logging.getLogger(__name__)

_VALUE_TOL = 1e-9  # proposals equal within this [parameter units]


class ReplayError(ValueError):
    """The log cannot be replayed (unreadable, wrong format, or its profile cannot load)."""


@dataclass
class CycleComparison:
    """One recorded cycle next to its replay."""

    cycle: int
    t_s: float
    instruction: str
    recorded_status: str
    recorded_decision: dict[str, Any] | None = None  # adhering, action, instruction, behaviour
    replayed_decision: dict[str, Any] | None = None
    decision_same: bool | None = None  # None: not compared
    recorded_proposal: dict[str, float] | None = None
    replayed_proposal: dict[str, float] | None = None
    recorded_parsed: dict[str, Any] | None = None
    replayed_parsed: dict[str, Any] | None = None
    proposal_same: bool | None = None
    prompt_matches: bool | None = None  # the rebuilt tuner prompt equals the recorded one
    recorded_verdict: str | None = None
    replayed_verdict: str | None = None
    replayed_committed: dict[str, float] | None = None
    recorded_raw: str | None = None
    replayed_raw: str | None = None
    replay_error: str | None = None
    notes: list[str] = field(default_factory=list)

    @property
    def differs(self) -> bool:
        return self.decision_same is False or self.proposal_same is False


@dataclass
class ReplayReport:
    """The whole replay; ``to_dict`` is the JSON of ``policyllm replay --json``."""

    log: str
    recorded_backend: dict[str, Any]
    backend: str
    model: str
    cycles: list[CycleComparison]
    skipped: dict[str, int] = field(default_factory=dict)  # recorded cycles with nothing to replay

    def _rate(self, name: str) -> dict[str, Any]:
        values = [getattr(c, name) for c in self.cycles if getattr(c, name) is not None]
        same = sum(1 for v in values if v)
        return {"compared": len(values), "same": same, "different": len(values) - same,
                "agreement_pct": round(100.0 * same / len(values), 2) if values else None}

    def summary(self) -> dict[str, Any]:
        return {
            "decisions": self._rate("decision_same"),
            "proposals": self._rate("proposal_same"),
            "prompts_rebuilt_identically": self._rate("prompt_matches"),
            "replay_errors": sum(1 for c in self.cycles if c.replay_error),
            "cycles_replayed": len(self.cycles),
            "cycles_skipped": dict(self.skipped),
            "reproduced": all(not c.differs for c in self.cycles) and bool(self.cycles),
        }

    def differences(self) -> list[CycleComparison]:
        return [c for c in self.cycles if c.differs]

    def to_dict(self) -> dict[str, Any]:
        return {
            "log": self.log,
            "recorded_backend": self.recorded_backend,
            "backend": self.backend,
            "model": self.model,
            "summary": self.summary(),
            "differences": [c.cycle for c in self.differences()],
            "cycles": [asdict(c) for c in self.cycles],
        }


# ----------------------------------------------------------------------------- inputs
def profile_from_header(header: Mapping[str, Any], override: Path | None = None) -> Profile:
    """The profile a log was driven with: its file (or ``override``), with the recorded
    decision and tuner settings and the recorded parameter space put back, so a later edit of
    the file does not change the replay. Raises ReplayError when it cannot be rebuilt."""
    recorded = header.get("profile") or {}
    source = override if override is not None else recorded.get("source")
    try:
        profile = load_profile(source)
    except SpecError as exc:
        raise ReplayError(f"the log's profile cannot be loaded: {exc}") from None
    updates: dict[str, Any] = {}
    try:
        if isinstance(header.get("decision"), Mapping):
            updates["decision"] = DecisionSettings.model_validate(
                {**profile.decision.model_dump(), **_known(header["decision"], DecisionSettings)})
        if isinstance(header.get("tuner"), Mapping):
            updates["tuner"] = TunerSettings.model_validate(
                {**profile.tuner.model_dump(), **_known(header["tuner"], TunerSettings)})
        if isinstance(header.get("space"), Mapping):
            updates["parameters"] = ParameterSpace.model_validate(header["space"])
    except ValueError as exc:
        raise ReplayError(f"the log's header holds unusable settings: {exc}") from None
    return profile.model_copy(update=updates)


def _known(data: Mapping[str, Any], model: type) -> dict[str, Any]:
    """The fields of ``data`` that ``model`` declares (later format additions are ignored)."""
    fields = getattr(model, "model_fields", {})
    return {k: v for k, v in data.items() if k in fields}


def _decision_view(outcome: Mapping[str, Any] | None) -> dict[str, Any] | None:
    if not isinstance(outcome, Mapping) or not isinstance(outcome.get("decision"), Mapping):
        return None
    decision = outcome["decision"]
    return {
        "adhering": decision.get("adhering"),
        "action": decision.get("action"),
        "instruction": decision.get("instruction"),
        "behaviour": outcome.get("behaviour"),
        "mode": outcome.get("mode"),
        "fallback": outcome.get("fallback"),
    }


def _same_decision(a: Mapping[str, Any], b: Mapping[str, Any]) -> bool:
    if a.get("action") != b.get("action") or a.get("adhering") != b.get("adhering"):
        return False
    if a.get("mode") == b.get("mode") == "compiled":
        return a.get("behaviour") == b.get("behaviour")
    return True


def _same_numbers(a: Mapping[str, float] | None, b: Mapping[str, float] | None) -> bool:
    if a is None or b is None:
        return a is None and b is None
    if set(a) != set(b):
        return False
    return all(
        isinstance(a[k], int | float) and isinstance(b[k], int | float)
        and math.isclose(float(a[k]), float(b[k]), rel_tol=0.0, abs_tol=_VALUE_TOL)
        for k in a
    )


class _RecordedRetrievalTuner(TunerStage):
    """A tuner stage whose retrieval answers with the recorded memories."""

    recorded: tuple[list[RetrievedMemory], str | None] = ([], None)

    def retrieve(self, instruction: str, exclude: Collection[str] = ()
                 ) -> tuple[list[RetrievedMemory], str | None]:
        return [m for m in self.recorded[0] if m.id not in exclude], self.recorded[1]


def _retrieved(record: Mapping[str, Any]) -> list[RetrievedMemory]:
    out = []
    for item in record.get("retrieved") or []:
        out.append(RetrievedMemory(id=str(item["id"]), score=float(item["score"]),
                                   text=str(item["text"]), behaviour=str(item["behaviour"]),
                                   moves=dict(item.get("moves") or {})))
    return out


def _prompt_of(result: TunerResult) -> list[dict[str, str]]:
    return [{"role": m.role, "content": m.content} for m in result.prompt]


# ----------------------------------------------------------------------------- replay
def replay_log(
    path: str | Path,
    backend: Backend,
    *,
    profile: Profile | None = None,
    profile_path: Path | None = None,
    memories: Any = None,
    embedder: Any = None,
    limit: int | None = None,
    decisions: bool = True,
    proposals: bool = True,
) -> ReplayReport:
    """Replay the decisions and tuner requests of the audit log at ``path`` with ``backend``.

    ``profile``: use this profile (default: rebuilt from the header, see
    :func:`profile_from_header`, ``profile_path`` overriding the recorded file). ``memories`` /
    ``embedder``: retrieval for the decision stage when its mode or RAG needs one (default:
    built from the profile with the packaged embedder when needed). ``limit``: at most this
    many cycles. Raises ReplayError when the log is unusable.
    """
    try:
        records = read_audit_log(path)
    except AuditFormatError as exc:
        raise ReplayError(str(exc)) from None
    header = records[0]
    profile = profile or profile_from_header(header, profile_path)
    cycles = [r for r in records if r.get("record") == "cycle"]
    decision_stage = None
    if decisions:
        needs_retrieval = profile.decision.mode == "compiled" or profile.decision.rag
        store = memories
        if store is None and needs_retrieval:
            from .rag import EmbedderUnavailable, MemoryStore

            try:
                store = MemoryStore.from_settings(profile.memories, profile.parameters, embedder)
            except EmbedderUnavailable as exc:
                log.warning("replay: no retrieval for the decision stage (%s)", exc)
        decision_stage = DecisionStage(profile, backend, embedder=embedder, memory_store=store,
                                       cache_dir=False,
                                       **({"rag": False} if store is None else {}))
    guard = Guard(profile.parameters)
    tuner = _RecordedRetrievalTuner(profile.parameters, backend, settings=profile.tuner,
                                    memories=None, guard=guard,
                                    top_k=int(header.get("tuner", {}).get("top_k",
                                                                          profile.tuner.top_k)))
    out: list[CycleComparison] = []
    skipped: dict[str, int] = {}
    for record in cycles:
        if limit is not None and len(out) >= limit:
            break
        has_decision = isinstance(record.get("decision"), Mapping)
        has_tuner = isinstance(record.get("tuner"), Mapping)
        if not has_decision and not has_tuner:
            status = str(record.get("status"))
            skipped[status] = skipped.get(status, 0) + 1
            continue
        out.append(_replay_cycle(record, decision_stage if decisions else None,
                                 tuner if proposals else None, guard))
    return ReplayReport(
        log=str(path), recorded_backend=dict(header.get("backend") or {}),
        backend=str(getattr(backend, "kind", "?")), model=str(getattr(backend, "model_name", "?")),
        cycles=out, skipped=skipped,
    )


def _window_of(record: Mapping[str, Any]) -> StateWindow | None:
    data = record.get("window")
    if not isinstance(data, Mapping):
        return None
    try:
        return StateWindow.from_dict(dict(data), where=f"cycle {record.get('cycle')}.window")
    except StateFormatError as exc:
        log.warning("replay: %s", exc)
        return None


def _replay_cycle(record: Mapping[str, Any], decision_stage: DecisionStage | None,
                  tuner: _RecordedRetrievalTuner | None, guard: Guard) -> CycleComparison:
    comparison = CycleComparison(
        cycle=int(record.get("cycle", 0)), t_s=float(record.get("t_s") or 0.0),
        instruction=str(record.get("instruction", "")),
        recorded_status=str(record.get("status")),
    )
    window = _window_of(record)
    if decision_stage is not None and isinstance(record.get("decision"), Mapping):
        comparison.recorded_decision = _decision_view(record["decision"])
        if window is None:
            comparison.replay_error = "the recorded window cannot be read"
        else:
            try:
                outcome = decision_stage.decide(window, comparison.instruction)
            except Exception as exc:  # noqa: BLE001 - report it; a replay must go on
                comparison.replay_error = f"decision: {type(exc).__name__}: {exc}"
            else:
                comparison.replayed_decision = _decision_view(outcome.model_dump(mode="json"))
                if comparison.recorded_decision is not None and comparison.replayed_decision:
                    comparison.decision_same = _same_decision(comparison.recorded_decision,
                                                              comparison.replayed_decision)
    recorded = record.get("tuner")
    if tuner is not None and isinstance(recorded, Mapping):
        _replay_tuner(comparison, recorded, tuner, guard, window,
                      _context_of(record.get("context")))
    return comparison


def _context_of(data: Any) -> FeasibilityContext | None:
    """The recorded feasibility context (logs before it was recorded: None)."""
    if not isinstance(data, Mapping):
        return None
    try:
        return FeasibilityContext(**data)
    except (TypeError, ValueError) as exc:
        log.warning("the recorded feasibility context is unusable (%s); reviewing without", exc)
        return None


def _replay_tuner(comparison: CycleComparison, recorded: Mapping[str, Any],
                  tuner: _RecordedRetrievalTuner, guard: Guard, window: StateWindow | None,
                  context: FeasibilityContext | None = None) -> None:
    comparison.recorded_parsed = recorded.get("parsed")
    comparison.recorded_proposal = recorded.get("proposal")
    comparison.recorded_raw = recorded.get("raw_output")
    verdict = recorded.get("verdict")
    comparison.recorded_verdict = verdict.get("status") if isinstance(verdict, Mapping) else None
    current = recorded.get("current")
    if not isinstance(current, Mapping):
        comparison.replay_error = "the recorded tuner inputs lack the parameter set in force"
        return
    tuner.recorded = (_retrieved(recorded), recorded.get("retrieval_error"))
    instruction = str(recorded.get("instruction", comparison.instruction))
    try:
        result = tuner.propose(instruction, dict(current), window)
    except Exception as exc:  # noqa: BLE001 - report it; a replay must go on
        comparison.replay_error = f"tuner: {type(exc).__name__}: {exc}"
        return
    if isinstance(recorded.get("prompt"), Sequence):
        comparison.prompt_matches = _prompt_of(result) == list(recorded["prompt"])
        if not comparison.prompt_matches:
            comparison.notes.append("the rebuilt prompt differs from the recorded one (the "
                                    "templates or examples changed since the recording)")
    comparison.replayed_raw = result.raw_output
    comparison.replayed_parsed = result.parsed
    comparison.replayed_proposal = result.proposal
    if result.error is not None:
        comparison.notes.append(f"replayed tuner: {result.error}")
    if comparison.recorded_proposal is None and comparison.replayed_proposal is None:
        # neither answer became a proposal: the same only when the model said the same thing
        comparison.proposal_same = comparison.recorded_raw == comparison.replayed_raw
    else:
        comparison.proposal_same = (
            _same_numbers(comparison.recorded_proposal, comparison.replayed_proposal)
            and comparison.recorded_parsed == comparison.replayed_parsed
        )
    if result.proposal is not None:
        replayed = guard.review(result.proposal, dict(current), context)
        comparison.replayed_verdict = replayed.status
        comparison.replayed_committed = dict(replayed.committed)
