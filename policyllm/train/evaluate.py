"""Judge accuracy of a model (+ adapter) on the locked, balanced evaluation windows.

The harness behind the Table II-style comparison (base, + RAG, + LoRA, + LoRA Q5_K_M):

- windows: :func:`locked_eval_windows`, the simulator on the **hairpin** track with seed
  :data:`EVAL_WINDOW_SEED`; training uses the other tracks and seeds
  (:data:`~policyllm.train.judge_data.TRAIN_TRACKS`), so no evaluation window, track or seed is
  trained on;
- instructions: the paper's eight sentences (``paper``) or the wording generator's locked
  **test** families (``test``); labels: the paper's checks;
- balance: per target behaviour as many adhering as not-adhering windows, so "always no" and
  "always yes" both score 50 %; accuracy, balanced accuracy (mean of the two class recalls)
  and per-class recall are reported side by side;
- cost: latency per model call, decode tokens/s and output tokens per answer, from the
  backend's own :class:`~policyllm.llm.types.GenerationResult` of every call.

Every judgement goes through a real :class:`~policyllm.stages.decision.DecisionStage` in llm
mode, as ``eval decision --mode llm`` does.
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from ..llm.types import GenerationResult
from ..state import StateWindow
from .judge_data import JudgeItem, balanced_items

__all__ = [
    "EVAL_TRACKS",
    "EVAL_WINDOW_SEED",
    "EVAL_WINDOWS",
    "RecordingBackend",
    "JudgeReport",
    "locked_eval_windows",
    "paper_wordings",
    "eval_items",
    "evaluate_judge",
    "TuneChoiceReport",
    "evaluate_tune_choice",
]

EVAL_TRACKS: tuple[str, ...] = ("hairpin",)  # locked: never a training track
EVAL_WINDOW_SEED = 0  # locked: never a training seed
EVAL_WINDOWS = 240
_PAPER_BEHAVIOURS = {"stop": "stop", "reverse": "reverse", "forward": "forward",
                     "oscillate": "oscillate", "left_wall": "left_wall",
                     "centerline": "centerline", "faster_than_3": "faster_than",
                     "racing_line": "racing_line"}


def locked_eval_windows(n: int = EVAL_WINDOWS) -> list[StateWindow]:
    """The locked evaluation windows (hairpin, seed 0), sanitized; never trained on."""
    from ..eval.dataset import generate_windows

    windows = generate_windows(n, seed=EVAL_WINDOW_SEED, tracks=EVAL_TRACKS)
    return [w for w in (x.sanitize().window for x in windows) if w is not None]


def paper_wordings() -> list[Any]:
    """The paper's eight instructions as wordings (family ``paper``) of their behaviours."""
    from ..eval.checks import PAPER_CHECKS
    from ..wordings import Wording

    return [Wording(text=c.instruction, family="paper", split="test",
                    behaviour=_PAPER_BEHAVIOURS[c.key],
                    values={"speed": 3.0} if c.key == "faster_than_3" else {})
            for c in PAPER_CHECKS]


def eval_items(instructions: str = "paper", per_class: int = 6, seed: int = 0,
               windows: Sequence[StateWindow] | None = None) -> list[JudgeItem]:
    """Balanced (window, instruction) pairs: ``per_class`` adhering and as many not-adhering
    windows per behaviour (fewer when the locked windows hold fewer of a class)."""
    from ..wordings import generate_wordings

    if instructions == "paper":
        wordings = paper_wordings()
    elif instructions == "test":
        wordings = generate_wordings(splits=("test",))
    else:
        raise ValueError(f"instructions must be paper or test, got {instructions!r}")
    windows = locked_eval_windows() if windows is None else windows
    return balanced_items(windows, wordings, draws=1, per_class=per_class, seed=seed)


class RecordingBackend:
    """Wraps a backend and keeps the :class:`GenerationResult` of every call (costs)."""

    def __init__(self, inner: Any) -> None:
        self.inner = inner
        self.results: list[GenerationResult] = []

    def __getattr__(self, name: str) -> Any:
        return getattr(self.inner, name)

    def generate(self, prompt: Any, **options: Any) -> GenerationResult:
        result = self.inner.generate(prompt, **options)
        self.results.append(result)
        return result


@dataclass
class _Tally:
    n: int = 0
    positives: int = 0
    tp: int = 0
    tn: int = 0

    def add(self, label: bool, got: bool) -> None:
        self.n += 1
        self.positives += int(label)
        self.tp += int(label and got)
        self.tn += int(not label and not got)

    def to_json(self) -> dict[str, Any]:
        negatives = self.n - self.positives
        yes = self.tp / self.positives if self.positives else None
        no = self.tn / negatives if negatives else None
        balanced = None if yes is None or no is None else 0.5 * (yes + no)
        return {"n": self.n, "positives": self.positives,
                "accuracy": round((self.tp + self.tn) / self.n, 4) if self.n else None,
                "recall_adhering": None if yes is None else round(yes, 4),
                "recall_not_adhering": None if no is None else round(no, 4),
                "balanced_accuracy": None if balanced is None else round(balanced, 4)}


@dataclass
class JudgeReport:
    """Accuracy overall and per behaviour, with the costs of the model calls."""

    model: str
    adapter: str | None
    rag: bool
    instructions: str
    overall: _Tally = field(default_factory=_Tally)
    behaviours: dict[str, _Tally] = field(default_factory=dict)
    call_ms: list[float] = field(default_factory=list)
    output_tokens: list[int] = field(default_factory=list)
    prompt_tokens: list[int] = field(default_factory=list)
    tokens_per_s: list[float] = field(default_factory=list)
    fallbacks: int = 0
    wall_s: float = 0.0

    def to_json(self) -> dict[str, Any]:
        def median(values: Sequence[float]) -> float | None:
            return round(float(statistics.median(values)), 2) if values else None

        overall = self.overall.to_json()
        return {
            "model": self.model, "adapter": self.adapter, "rag": self.rag,
            "instructions": self.instructions,
            "overall": overall["accuracy"],
            "balanced_accuracy": overall["balanced_accuracy"],
            "recall_adhering": overall["recall_adhering"],
            "recall_not_adhering": overall["recall_not_adhering"],
            "judgements": self.overall.n,
            "behaviours": {k: v.to_json() for k, v in sorted(self.behaviours.items())},
            "latency_ms_p50": median(self.call_ms),
            "tokens_per_s_p50": median(self.tokens_per_s),
            "tokens_per_answer_p50": median(self.output_tokens),
            "prompt_tokens_p50": median(self.prompt_tokens),
            "fallbacks": self.fallbacks,
            "wall_s": round(self.wall_s, 1),
        }


def evaluate_judge(stage: Any, backend: RecordingBackend, items: Sequence[JudgeItem], *,
                   instructions: str = "paper", adapter: str | None = None,
                   progress: Callable[[int], None] | None = None) -> JudgeReport:
    """Judge every item with ``stage`` (a DecisionStage in llm mode whose backend is
    ``backend``); a judgement is right when ``decision.adhering`` equals the label."""
    report = JudgeReport(model=stage.model_name, adapter=adapter, rag=stage.rag,
                         instructions=instructions)
    started = time.perf_counter()
    for item in items:
        before = len(backend.results)
        outcome = stage.decide(item.window, item.instruction)
        got = bool(outcome.decision.adhering)
        report.overall.add(item.label, got)
        report.behaviours.setdefault(item.behaviour, _Tally()).add(item.label, got)
        report.fallbacks += int(outcome.fallback is not None)
        for result in backend.results[before:]:
            report.call_ms.append(result.latency_s * 1000.0)
            report.output_tokens.append(result.output_tokens)
            report.prompt_tokens.append(result.prompt_tokens)
            if result.tokens_per_s > 0:
                report.tokens_per_s.append(result.tokens_per_s)
        if progress is not None:
            progress(1)
    report.wall_s = time.perf_counter() - started
    return report


@dataclass
class TuneChoiceReport:
    """How often the tuner's model call picks the memory a wording names."""

    model: str
    adapter: str | None
    split: str
    asked: int = 0  # wordings whose memory was offered and that needed a model call
    correct: int = 0
    errors: int = 0
    skipped: int = 0  # memory not offered, or settled without the model
    call_ms: list[float] = field(default_factory=list)

    def to_json(self) -> dict[str, Any]:
        return {"model": self.model, "adapter": self.adapter, "split": self.split,
                "choice_accuracy": round(self.correct / self.asked, 4) if self.asked else None,
                "asked": self.asked, "correct": self.correct, "errors": self.errors,
                "skipped": self.skipped,
                "latency_ms_p50": (round(float(statistics.median(self.call_ms)), 1)
                                   if self.call_ms else None)}


def evaluate_tune_choice(stage: Any, wordings: Sequence[Any], *, split: str = "test",
                         adapter: str | None = None,
                         progress: Callable[[int], None] | None = None) -> TuneChoiceReport:
    """Propose for every wording with ``stage`` (a TunerStage, levels form with memories);
    a proposal is right when the model picks the wording's memory. Only wordings whose memory
    is offered and that need a model call count."""
    report = TuneChoiceReport(model=stage.model_name, adapter=adapter, split=split)
    for wording in wordings:
        if wording.memory is None:
            continue
        result = stage.propose(wording.text)
        if not result.model_called or wording.memory not in result.offered:
            report.skipped += 1
        else:
            report.asked += 1
            report.correct += int(result.chosen == [wording.memory])
            report.errors += int(result.error is not None)
            report.call_ms.append(result.latency.llm_ms)
        if progress is not None:
            progress(1)
    return report
