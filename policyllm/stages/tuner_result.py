"""What one tuner run saw and did: the retrieved memories, the timings, the result record and
the plain-language account of the guard's verdict (see :mod:`policyllm.stages.tuner`)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

from ..guard import Verdict
from ..llm import ChatMessage

__all__ = ["TunerForm", "ErrorKind", "RetrievedMemory", "TunerLatency", "TunerResult",
           "explain_verdict"]

TunerForm = Literal["numeric", "levels"]
ErrorKind = Literal["timeout", "backend", "parse", "constraint", "proposal"]


@dataclass(frozen=True)
class RetrievedMemory:
    """A memory the retrieval put into the prompt, with its cosine similarity."""

    id: str
    score: float
    text: str  # the prompt line (advice plus moves)
    behaviour: str
    moves: dict[str, str | float]
    defaults: dict[str, float] = field(default_factory=dict)  # for from_instruction moves


@dataclass
class TunerLatency:
    """Wall time of each part of one tuner run [ms]."""

    retrieval_ms: float = 0.0
    prompt_ms: float = 0.0
    llm_ms: float = 0.0
    parse_ms: float = 0.0
    guard_ms: float = 0.0
    total_ms: float = 0.0


@dataclass
class TunerResult:
    """Everything one tuner run saw and did (see the module docstring)."""

    instruction: str
    form: TunerForm
    top_k: int
    current: dict[str, float]
    retrieved: list[RetrievedMemory] = field(default_factory=list)
    retrieval_error: str | None = None
    prompt: list[ChatMessage] = field(default_factory=list)
    raw_output: str | None = None
    finish_reason: str | None = None
    parsed: dict[str, Any] | None = None  # the typed answer as written (level names kept)
    offered: list[str] = field(default_factory=list)  # memory ids the levels form could pick
    chosen: list[str] = field(default_factory=list)  # memory ids the levels form picked
    notes: list[str] = field(default_factory=list)  # how picked memories became numbers
    proposal: dict[str, float] | None = None  # numbers handed to the guard
    verdict: Verdict | None = None
    committed: bool = False
    error: str | None = None
    error_kind: ErrorKind | None = None
    latency: TunerLatency = field(default_factory=TunerLatency)
    prompt_tokens: int = 0
    output_tokens: int = 0
    model: str = ""
    cached: bool = False  # the proposal of an identical earlier request was reused
    model_called: bool = True  # False: the levels form's answer was determined by retrieval

    @property
    def status(self) -> str:
        """error | rejected | unchanged | committed | reviewed (accepted, not committed)."""
        if self.error is not None or self.verdict is None:
            return "error"
        if not self.verdict.accepted:
            return "rejected"
        if not self.verdict.changed():
            return "unchanged"
        return "committed" if self.committed else "reviewed"

    def diff(self) -> dict[str, tuple[float, float]]:
        """Parameters the verdict changes: name -> (old, new) (empty without a verdict)."""
        return self.verdict.changed() if self.verdict is not None else {}

    def explanation(self) -> list[str]:
        """Why the guard changed or rejected something (empty when it took the proposal)."""
        return explain_verdict(self.verdict) if self.verdict is not None else []

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form, as the audit log and ``--json`` write it."""
        return {
            "instruction": self.instruction,
            "form": self.form,
            "top_k": self.top_k,
            "model": self.model,
            "current": dict(self.current),
            "retrieved": [
                {"id": m.id, "score": round(m.score, 4), "text": m.text,
                 "behaviour": m.behaviour, "moves": dict(m.moves)}
                for m in self.retrieved
            ],
            "retrieval_error": self.retrieval_error,
            "prompt": [{"role": m.role, "content": m.content} for m in self.prompt],
            "raw_output": self.raw_output,
            "finish_reason": self.finish_reason,
            "parsed": self.parsed,
            "offered": list(self.offered),
            "chosen": list(self.chosen),
            "notes": list(self.notes),
            "proposal": self.proposal,
            "status": self.status,
            "error": self.error,
            "error_kind": self.error_kind,
            "verdict": self.verdict.to_dict() if self.verdict is not None else None,
            "committed": self.committed,
            "diff": {k: {"old": a, "new": b} for k, (a, b) in self.diff().items()},
            "guard_explanation": self.explanation(),
            "latency": self.latency.__dict__.copy(),
            "tokens": {"prompt": self.prompt_tokens, "output": self.output_tokens},
            "cached": self.cached,
            "model_called": self.model_called,
        }


def explain_verdict(verdict: Verdict) -> list[str]:
    """Plain lines saying what the guard did differently from the proposal, and why."""
    lines: list[str] = []
    if verdict.status == "rejected":
        lines.append(f"rejected: {verdict.reason}; the set in force is kept")
    for key, reason in verdict.dropped.items():
        lines.append(f"{key}: dropped ({reason})")
    for name, change in verdict.changes.items():
        if change.reason == "as proposed" or verdict.status == "rejected":
            continue
        proposed = "not proposed" if change.proposed is None else f"proposed {change.proposed:g}"
        lines.append(f"{name}: {proposed} -> {change.committed:g} ({change.reason})")
    for note in verdict.notes:
        lines.append(f"note: {note}")
    return lines
