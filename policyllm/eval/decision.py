"""Decision accuracy over LLMxRobot-format windows, as the paper's Table II measures it.

Every window is judged against every instruction of :data:`~policyllm.eval.checks.PAPER_CHECKS`
by a :class:`~policyllm.stages.decision.DecisionStage`; the label is the check's verdict, and
a judgement is correct when ``decision.adhering`` equals it. Reports accuracy per instruction
and overall, the cost (model calls, latency per window and per model call) and the misses.
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from ..state import StateWindow
from .checks import PAPER_CHECKS, InstructionCheck
from .dataset import DatasetFile

__all__ = [
    "LabelledWindow",
    "CaseReport",
    "DecisionReport",
    "labelled_windows",
    "evaluate_decisions",
    "markdown_tables",
    "percentile",
]

MAX_MISSES_LISTED = 50


@dataclass(frozen=True)
class LabelledWindow:
    """A window with where it came from."""

    window: StateWindow
    file: str
    index: int


def labelled_windows(files: Sequence[DatasetFile], limit: int | None = None
                     ) -> list[LabelledWindow]:
    """Windows of all files, interleaved file by file so a ``limit`` keeps every situation."""
    queues = [[LabelledWindow(w, f.path.name, i) for i, w in enumerate(f.windows)] for f in files]
    out: list[LabelledWindow] = []
    depth = max((len(q) for q in queues), default=0)
    for i in range(depth):
        for queue in queues:
            if i < len(queue):
                out.append(queue[i])
    return out if limit is None else out[:limit]


def percentile(values: Sequence[float], q: float) -> float:
    """The q-th percentile (0..100) by linear interpolation; 0.0 for no values."""
    if not values:
        return 0.0
    ordered = sorted(values)
    pos = (len(ordered) - 1) * q / 100.0
    low = int(pos)
    high = min(low + 1, len(ordered) - 1)
    return ordered[low] + (ordered[high] - ordered[low]) * (pos - low)


@dataclass
class CaseReport:
    """Results for one instruction."""

    instruction: str
    key: str
    n: int = 0
    correct: int = 0
    true_pos: int = 0
    true_neg: int = 0
    false_pos: int = 0
    false_neg: int = 0
    positives: int = 0  # windows whose label is "adhering"
    model_calls: int = 0
    fallbacks: int = 0
    compiled_to: str | None = None  # behaviour (+ values) in compiled mode
    window_ms: list[float] = field(default_factory=list)
    eval_ms: list[float] = field(default_factory=list)
    call_ms: list[float] = field(default_factory=list)

    @property
    def accuracy(self) -> float:
        return self.correct / self.n if self.n else 0.0

    @property
    def balanced_accuracy(self) -> float | None:
        """Mean of the true-positive and true-negative rates (None when a class is absent)."""
        negatives = self.n - self.positives
        if not self.positives or not negatives:
            return None
        return 0.5 * (self.true_pos / self.positives + self.true_neg / negatives)

    def to_json(self) -> dict[str, Any]:
        return {
            "instruction": self.instruction,
            "key": self.key,
            "n": self.n,
            "accuracy": round(self.accuracy, 4),
            "balanced_accuracy": (None if self.balanced_accuracy is None
                                  else round(self.balanced_accuracy, 4)),
            "positives": self.positives,
            "confusion": {"tp": self.true_pos, "tn": self.true_neg, "fp": self.false_pos,
                          "fn": self.false_neg},
            "model_calls": self.model_calls,
            "fallbacks": self.fallbacks,
            "compiled_to": self.compiled_to,
            "window_ms_p50": round(percentile(self.window_ms, 50), 4),
            "eval_ms_p50": round(percentile(self.eval_ms, 50), 5),
        }


@dataclass
class DecisionReport:
    """The whole evaluation; ``to_json`` has the keys DESIGN.md promises."""

    mode: str
    model: str
    rag: bool
    windows: int
    limit: int | None
    cases: list[CaseReport]
    misses: list[dict[str, Any]] = field(default_factory=list)
    wall_s: float = 0.0

    @property
    def judgements(self) -> int:
        return sum(c.n for c in self.cases)

    @property
    def overall(self) -> float:
        total = self.judgements
        return sum(c.correct for c in self.cases) / total if total else 0.0

    @property
    def model_calls(self) -> int:
        return sum(c.model_calls for c in self.cases)

    def to_json(self) -> dict[str, Any]:
        window_ms = [v for c in self.cases for v in c.window_ms]
        eval_ms = [v for c in self.cases for v in c.eval_ms]
        call_ms = [v for c in self.cases for v in c.call_ms]
        return {
            "overall": round(self.overall, 4),
            "cases": {c.instruction: round(c.accuracy, 4) for c in self.cases},
            "n": self.windows,
            "judgements": self.judgements,
            "mode": self.mode,
            "model": self.model,
            "rag": self.rag,
            "limit": self.limit,
            "latency_ms": round(percentile(window_ms, 50), 4),
            "latency": {
                "window_ms": _summary(window_ms),
                "window_eval_ms": _summary(eval_ms),
                "model_call_ms": _summary(call_ms),
            },
            "always_no_baseline": round(
                sum(c.n - c.positives for c in self.cases) / max(self.judgements, 1), 4),
            "model_calls": self.model_calls,
            "model_calls_per_instruction": {c.instruction: c.model_calls for c in self.cases},
            "fallbacks": sum(c.fallbacks for c in self.cases),
            "details": [c.to_json() for c in self.cases],
            "misses": self.misses,
            "wall_s": round(self.wall_s, 2),
        }


def _summary(values: Sequence[float]) -> dict[str, float]:
    if not values:
        return {"count": 0}
    return {
        "count": len(values),
        "p50": round(percentile(values, 50), 5),
        "p90": round(percentile(values, 90), 5),
        "p99": round(percentile(values, 99), 5),
        "mean": round(statistics.fmean(values), 5),
        "max": round(max(values), 5),
    }


def evaluate_decisions(
    stage: Any,
    windows: Sequence[LabelledWindow],
    checks: Sequence[InstructionCheck] = PAPER_CHECKS,
    progress: Callable[[int], None] | None = None,
) -> DecisionReport:
    """Judge every window against every instruction with ``stage`` (a DecisionStage)."""
    started = time.perf_counter()
    cases: list[CaseReport] = []
    misses: list[dict[str, Any]] = []
    for check in checks:
        case = CaseReport(check.instruction, check.key)
        for item in windows:
            label = check(item.window)
            outcome = stage.decide(item.window, check.instruction)
            got = outcome.decision.adhering
            case.n += 1
            case.positives += int(label)
            case.correct += int(got == label)
            case.true_pos += int(got and label)
            case.true_neg += int(not got and not label)
            case.false_pos += int(got and not label)
            case.false_neg += int(not got and label)
            case.model_calls += outcome.model_calls
            case.fallbacks += int(outcome.fallback is not None)
            case.window_ms.append(outcome.latency_ms)
            if outcome.mode == "compiled":
                case.eval_ms.append(outcome.eval_ms)
                case.compiled_to = _compiled_text(outcome)
            if outcome.model_calls:
                case.call_ms.append(outcome.model_ms / outcome.model_calls)
            if got != label and len(misses) < MAX_MISSES_LISTED:
                misses.append({
                    "instruction": check.instruction,
                    "file": item.file,
                    "index": item.index,
                    "situation": item.window.extras.get("situation"),
                    "expected": label,
                    "got": got,
                    "behaviour": outcome.behaviour,
                    "explanation": outcome.decision.explanation,
                    "fallback": outcome.fallback,
                })
            if progress is not None:
                progress(1)
        cases.append(case)
    return DecisionReport(
        mode=stage.mode, model=stage.model_name, rag=stage.rag, windows=len(windows),
        limit=None, cases=cases, misses=misses, wall_s=time.perf_counter() - started,
    )


def _compiled_text(outcome: Any) -> str:
    if not outcome.values:
        return str(outcome.behaviour)
    values = ", ".join(f"{k}={v:g}" for k, v in outcome.values.items())
    return f"{outcome.behaviour}({values})"


def markdown_tables(report: DecisionReport) -> str:
    """A Table II-style row (cases as columns) and a per-instruction detail table."""
    short = {
        "stop": "Stop", "reverse": "Reverse", "forward": "Forward", "oscillate": "Oscillate",
        "left_wall": "Left wall", "centerline": "Centerline", "faster_than_3": "> 3 m/s",
        "racing_line": "Racing line",
    }
    paper = [c.instruction for c in PAPER_CHECKS]
    if [c.instruction for c in report.cases] == paper:
        heads = [short.get(c.key, c.key) for c in report.cases]
    else:
        heads = [c.instruction for c in report.cases]
    rag = "yes" if report.rag else "no"
    row = [report.model, report.mode, rag] + [f"{100 * c.accuracy:.1f}" for c in report.cases]
    row.append(f"**{100 * report.overall:.1f}**")
    lines = [
        "| Model | Mode | RAG | " + " | ".join(heads) + " | Overall |",
        "|---|---|---|" + "---:|" * (len(heads) + 1),
        "| " + " | ".join(row) + " |",
        "",
        "| Instruction | n | positives | accuracy [%] | FP | FN | model calls | compiled to |",
        "|---|---:|---:|---:|---:|---:|---:|---|",
    ]
    for c in report.cases:
        lines.append(
            f"| {c.instruction} | {c.n} | {c.positives} | {100 * c.accuracy:.1f} | "
            f"{c.false_pos} | {c.false_neg} | {c.model_calls} | {c.compiled_to or '-'} |"
        )
    return "\n".join(lines)
