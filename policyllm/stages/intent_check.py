"""The post-commit intent check: after a tuner commit, does the car do what was asked in time?

A commit is the tuner's guess at parameters that produce the instruction's behaviour. After
each commit for the instruction in force, the loop checks the *compiled* behaviour (the one the
decision stage bound the instruction to) over the state window, every
``intent_check.check_every_s`` simulated seconds, from the first window that lies wholly after
the commit. The behaviour has ``within_s`` seconds (the behaviour's ``reached_within_s``, else
the profile's ``intent_check.within_s``) to hold:

- it holds: ``intent_reached``; the check ends for this instruction;
- the time runs out: ``intent_retry``; the memories the tuner picked are left out of its next
  proposal (``exclude``) and its retrieval looks up the compiled behaviour's correction (what
  the behaviour means in the library's words; the wording itself already led to a memory that
  failed), so the next memory in RAG ranking order is tried, or the model is asked when none is
  left, and a cycle starts at once;
- a retry never picks a memory that works against the compiled behaviour: the memories
  :class:`~policyllm.rag.targets.MemoryTargets` finds contradicting it (a wall-hugging memory
  for a centerline request, a forward one for reverse: by the slots of their behaviour
  phrases, or by moves opposite to those of a memory that serves the behaviour) are left out
  of every retry too, and the retry event names them with the reason;
- a retry that commits nothing (the guard rejected it, or it changes nothing) counts as a
  failed attempt too;
- a further commit of the memory being watched (the guard's rate limit or repair moving the
  set on step by step) is the same attempt and keeps its deadline.

It never loops: at most ``max_attempts`` commits per instruction (the first included) are
checked; after the last one fails the loop logs ``intent_not_reached``, goes back to the
attempt that came closest (the smallest shortfall of the failed conditions, through the guard
again: ``intent_fallback``) and holds the tuner (cycles still decide, nothing more is proposed)
until a new instruction arrives. Every step is
an event (``drive`` shows them; the audit log and ``--json`` carry them). Instructions without
a compiled behaviour (unmatched, llm mode) are not checked (``intent_unchecked``, once).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, Literal

from ..behaviours import BehaviourSpec, BoundBehaviour, Evaluation
from ..rag.targets import MemoryTargets
from ..spec import IntentCheckSettings
from ..state import StateWindow
from .records import CycleRecord

__all__ = ["IntentCheck", "IntentEvent", "IntentState", "MODEL_ATTEMPT", "shortfall"]

IntentState = Literal["idle", "watching", "retrying", "reached", "not_reached", "unchecked"]
MODEL_ATTEMPT = "model"  # what the attempts list names a proposal made without memories


@dataclass(frozen=True)
class IntentEvent:
    """One step of the check, for the pipeline's event log."""

    kind: str  # intent_watch | intent_reached | intent_retry | intent_not_reached | ...
    detail: str
    extra: dict[str, Any] = field(default_factory=dict)


class IntentCheck:
    """The check's state for the instruction in force (see the module docstring)."""

    def __init__(self, settings: IntentCheckSettings,
                 library: Mapping[str, BehaviourSpec], window_s: float,
                 targets: MemoryTargets | None = None) -> None:
        """``targets``: judges the memories a retry may pick (None: the built-in memory files
        over the built-in parameter space). Loaded and parsed here, not in the loop."""
        self.settings = settings
        self.library = library
        self.window_s = window_s  # [s] a window wholly after the commit is needed
        self._targets = targets
        if settings.enabled:
            self.targets.warm()
        self.reset("")

    # ------------------------------------------------------------ state
    def reset(self, instruction: str) -> None:
        """A new instruction: forget everything about the previous one."""
        self.instruction = instruction
        self.state: IntentState = "idle"
        self.failed: frozenset[str] = frozenset()  # memories whose commit did not reach it
        self.contradicting: dict[str, str] = {}  # memory id -> why it works against it
        self.attempts: list[str] = []  # memory ids (or MODEL_ATTEMPT) per commit tried
        self.bound: BoundBehaviour | None = None
        self.committed_t_s = 0.0
        self.deadline_s = 0.0
        self.next_check_s = 0.0
        self.closest: tuple[float, str, dict[str, float]] | None = None  # shortfall, id, set

    @property
    def excluded(self) -> frozenset[str]:
        """The memory ids the tuner leaves out: none before a retry; then the failed ones and
        those that work against the compiled behaviour."""
        if not self.failed:
            return frozenset()
        return self.failed | frozenset(self.contradicting)

    @property
    def targets(self) -> MemoryTargets:
        """The memory judge (the built-in memories unless one was given; loaded once)."""
        if self._targets is None:
            self._targets = MemoryTargets.builtin(self.library)
        return self._targets

    @property
    def query(self) -> str | None:
        """What the tuner's retrieval looks up once a memory failed: the compiled behaviour's
        correction (its meaning in the library's words), not the instruction's wording."""
        if not self.failed or self.bound is None:
            return None
        return self.bound.correction or self.bound.description

    @property
    def tune(self) -> bool:
        """Whether the tuner may still propose for this instruction."""
        return self.state != "not_reached"

    def due(self, t_s: float) -> bool:
        """Whether the loop should evaluate the behaviour now."""
        return self.state == "watching" and t_s + 1e-9 >= self.next_check_s

    # ------------------------------------------------------------ after every cycle
    def after_cycle(self, t_s: float, record: CycleRecord) -> list[IntentEvent]:
        """Follow a finished cycle of the instruction in force: arm on a commit, count a retry
        that committed nothing as failed, end a retry the car no longer needs."""
        if not self.settings.enabled or record.instruction != self.instruction:
            return []
        if self.state in ("reached", "not_reached", "unchecked"):
            return []
        if record.committed:
            if self.state == "watching" and (self._picked(record) == self.attempts[-1]
                                             or len(self.attempts) >= self.settings.max_attempts):
                return []  # the same memory again (or no attempt left): the deadline stands
            return self._arm(t_s, record)
        if self.state != "retrying" or record.decision is None:
            return []
        if record.decision.decision.adhering:
            self.state = "reached"
            return [IntentEvent("intent_reached", f"{self._name()} holds after "
                                f"{len(self.attempts)} attempt(s) (no further commit needed)",
                                self._extra())]
        if record.status in ("continue", "held", "timeout", "skipped", "unfinished", "stale"):
            return []  # no proposal was reviewed in this cycle: the retry is still to come
        tried = self._picked(record)
        self.attempts.append(tried)
        self.failed = self.failed | ({tried} - {MODEL_ATTEMPT})
        reason = record.error or record.status
        return self._next(t_s, f"attempt {len(self.attempts)} ({tried}) committed nothing "
                               f"({reason})")

    def _arm(self, t_s: float, record: CycleRecord) -> list[IntentEvent]:
        outcome = record.decision
        if outcome is None or outcome.behaviour is None or outcome.mode != "compiled" \
                or outcome.behaviour not in self.library:
            self.state = "unchecked"
            return [IntentEvent("intent_unchecked", f"{self.instruction!r} has no compiled "
                                "behaviour; the commit is not checked")]
        spec = self.library[outcome.behaviour]
        self.bound = spec.bind(outcome.behaviour, outcome.values)
        within = spec.reached_within_s or self.settings.within_s
        self.attempts.append(self._picked(record))
        self.state = "watching"
        self.committed_t_s = t_s
        self.deadline_s = t_s + max(within, self.window_s)
        self.next_check_s = t_s + self.window_s
        return [IntentEvent(
            "intent_watch", f"attempt {len(self.attempts)}/{self.settings.max_attempts} "
            f"({self.attempts[-1]}): {self._name()} must hold by t={self.deadline_s:.1f}s",
            self._extra())]

    # ------------------------------------------------------------ in the loop
    def check(self, t_s: float, window: Callable[[], StateWindow | None],
              values: Mapping[str, float] | None = None) -> list[IntentEvent]:
        """Evaluate the compiled behaviour over the current window (call when :meth:`due`);
        ``values``: the set in force (remembered when it is the closest miss so far)."""
        self.next_check_s = t_s + self.settings.check_every_s
        clean = window()
        if clean is None or self.bound is None:
            return []  # no usable window now: try again at the next check
        evaluation = self.bound.evaluate(clean)
        if evaluation.holds:
            self.state = "reached"
            return [IntentEvent("intent_reached", f"{self._name()} holds "
                                f"{t_s - self.committed_t_s:.1f} s after the commit "
                                f"(attempt {len(self.attempts)}, {self.attempts[-1]})",
                                self._extra(evidence=_evidence(evaluation)))]
        if t_s + 1e-9 < self.deadline_s:
            return []
        miss = shortfall(evaluation)
        if values is not None and (self.closest is None or miss < self.closest[0]):
            self.closest = (miss, self.attempts[-1], dict(values))
        self.failed = self.failed | ({self.attempts[-1]} - {MODEL_ATTEMPT})
        return self._next(t_s, f"{self._name()} does not hold "
                               f"{t_s - self.committed_t_s:.1f} s after attempt "
                               f"{len(self.attempts)} ({self.attempts[-1]}): "
                               f"{evaluation.summary(2)}", _evidence(evaluation))

    def _next(self, t_s: float, why: str, evidence: list[str] | None = None
              ) -> list[IntentEvent]:
        """Retry with the next memory (or the model), or give up when the attempts are used."""
        if len(self.attempts) >= self.settings.max_attempts:
            self.state = "not_reached"
            extra = self._extra(evidence=evidence or [])
            if self.closest is not None and self.closest[1] != self.attempts[-1]:
                extra["fallback"] = {"memory": self.closest[1], "shortfall": self.closest[0],
                                     "values": self.closest[2]}
            return [IntentEvent("intent_not_reached", f"{why}; intent not reached after "
                                f"{len(self.attempts)} attempt(s); tuning held until a new "
                                "instruction" + (f"; back to the closest attempt "
                                                 f"({self.closest[1]})" if "fallback" in extra
                                                 else ""), extra)]
        self.state = "retrying"
        if self.bound is not None and not self.contradicting:
            self.contradicting = self.targets.contradicting(self.bound.name, self.instruction)
        against = sorted(set(self.contradicting) - self.failed)
        return [IntentEvent("intent_retry", f"{why}; next: the next retrieved memory (the model "
                            "when none is left)" + (f"; left out as working against "
                                                    f"{self.bound.name if self.bound else ''}: "
                                                    + ", ".join(against) if against else ""),
                            self._extra(evidence=evidence or [],
                                        contradicting=dict(self.contradicting)))]

    # ------------------------------------------------------------ helpers
    def _picked(self, record: CycleRecord) -> str:
        tuner = record.tuner
        if tuner is not None and tuner.chosen:
            return tuner.chosen[0]
        return MODEL_ATTEMPT

    def _name(self) -> str:
        if self.bound is None:
            return "the behaviour"
        values = ", ".join(f"{k}={v:g}" for k, v in self.bound.values.items())
        return f"{self.bound.name}({values})" if values else self.bound.name

    def _extra(self, **more: Any) -> dict[str, Any]:
        return {"instruction": self.instruction, "behaviour": self._name(),
                "attempts": list(self.attempts), "excluded": sorted(self.excluded), **more}


def shortfall(evaluation: Evaluation) -> float:
    """How far a failed behaviour is from holding: the sum of its failed conditions' shortfalls
    (in their features' units; 0 when it holds)."""
    return float(sum(-r.margin for r in evaluation.failed if r.margin < 0))


def _evidence(evaluation: Evaluation) -> list[str]:
    return [r.describe() for r in evaluation.conditions]
