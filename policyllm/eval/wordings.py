"""Compile accuracy on generated wordings: does each wording compile to the behaviour it means?

A wording is right when it compiles to its target behaviour with the target values (within
1e-6), or, for a wording no behaviour fits, when it compiles to nothing (unmatched). A *flip*
is a compiled behaviour whose declared direction or side is the opposite of the one the
wording says (its family's slots): the failure the slots exist to prevent.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from ..wordings import Wording

__all__ = ["CompileReport", "evaluate_compile"]

MAX_MISSES_LISTED = 60


@dataclass
class CompileReport:
    """Accuracy overall and per family, flips, model calls, misses."""

    split: str
    n: int = 0
    correct: int = 0
    direction_flips: int = 0
    side_flips: int = 0
    unmatched_right: int = 0
    unmatched_total: int = 0
    model_calls: int = 0
    by_how: dict[str, int] = field(default_factory=dict)
    families: dict[str, list[int]] = field(default_factory=dict)  # id -> [correct, n]
    misses: list[dict[str, Any]] = field(default_factory=list)
    wall_s: float = 0.0

    @property
    def accuracy(self) -> float:
        return self.correct / self.n if self.n else 0.0

    def to_json(self) -> dict[str, Any]:
        return {
            "split": self.split,
            "n": self.n,
            "accuracy": round(self.accuracy, 4),
            "direction_flips": self.direction_flips,
            "side_flips": self.side_flips,
            "unmatched": {"right": self.unmatched_right, "total": self.unmatched_total},
            "model_calls": self.model_calls,
            "how": dict(sorted(self.by_how.items())),
            "families": {k: round(c / n, 4) for k, (c, n) in sorted(self.families.items())},
            "misses": self.misses,
            "wall_s": round(self.wall_s, 2),
        }


def _same_values(got: dict[str, float], want: dict[str, float]) -> bool:
    return set(got) == set(want) and all(math.isclose(got[k], want[k], abs_tol=1e-6)
                                         for k in want)


def evaluate_compile(stage: Any, wordings: Sequence[Wording], split: str = "",
                     progress: Callable[[int], None] | None = None) -> CompileReport:
    """Compile every wording with ``stage`` (a DecisionStage) and score it."""
    started = time.perf_counter()
    report = CompileReport(split=split)
    for wording in wordings:
        compiled = stage.compile(wording.text)
        spec = compiled.spec
        report.n += 1
        report.model_calls += compiled.model_calls
        report.by_how[spec.how] = report.by_how.get(spec.how, 0) + 1
        if wording.behaviour is None:
            report.unmatched_total += 1
            right = spec.behaviour is None
            report.unmatched_right += int(right)
        else:
            right = spec.behaviour == wording.behaviour and _same_values(spec.values,
                                                                          wording.values)
        intent = stage.library[spec.behaviour].intent if spec.behaviour in stage.library else None
        want_direction = wording.slots.get("direction")
        want_side = wording.slots.get("side")
        if intent is not None and want_direction and intent.direction and \
                intent.direction != want_direction:
            report.direction_flips += 1
        if intent is not None and want_side in ("left", "right") and intent.side in (
                "left", "right") and intent.side != want_side:
            report.side_flips += 1
        report.correct += int(right)
        tally = report.families.setdefault(wording.family, [0, 0])
        tally[0] += int(right)
        tally[1] += 1
        if not right and len(report.misses) < MAX_MISSES_LISTED:
            report.misses.append({"text": wording.text, "family": wording.family,
                                  "want": wording.behaviour, "want_values": wording.values,
                                  "got": spec.behaviour, "values": spec.values, "how": spec.how,
                                  "slots": spec.slots})
        if progress is not None:
            progress(1)
    report.wall_s = time.perf_counter() - started
    return report
