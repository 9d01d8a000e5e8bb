"""Typed behaviour specs: conditions over state-window features, combined with all/any/not.

A condition reads ``<over>(<feature>) <op> <threshold>``, e.g. ``mean(abs_s_speed) < 0.1``
(the car is stopped) or ``every(abs_d_pos) <= 0.3`` (every sample within 0.3 m of the racing
line). ``over`` is a reduction of the window (``mean``, ``min``, ``max``, ``last``) or a
quantifier over its samples (``every``, ``any``); scalar features (flags, sign changes) have
one value per window and ignore it. A threshold is a number or the name of a parameter whose
value is copied from the instruction ("faster than 4.5 m/s").

Evaluation is deterministic and cheap: a bound behaviour has no parameters and no ``not``
left (negations are pushed into the conditions), and returns the evidence: every condition
with its measured value, and the ones that made the behaviour fail, with by how much.
"""

from __future__ import annotations

import logging
import math
import string
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Annotated, Any, Literal

from pydantic import (
    BaseModel,
    ConfigDict,
    Discriminator,
    Field,
    Tag,
    field_validator,
    model_validator,
)

from .intent import BehaviourIntent
from .state import FEATURES, StateWindow

__all__ = [
    "Comparison",
    "Over",
    "Condition",
    "AllOf",
    "AnyOf",
    "NotOf",
    "Expr",
    "BehaviourParameter",
    "BehaviourSpec",
    "BoundBehaviour",
    "ConditionResult",
    "Evaluation",
    "negate",
    "normalize",
    "evaluate",
    "holds",
    "conditions_of",
]

log = logging.getLogger(__name__)

Comparison = Literal["<", "<=", ">", ">=", "==", "!="]
Over = Literal["mean", "every", "any", "last", "min", "max"]

_NEGATED_OP: dict[str, Comparison] = {
    "<": ">=", "<=": ">", ">": "<=", ">=": "<", "==": "!=", "!=": "==",
}
_NEGATED_OVER: dict[str, Over] = {
    "every": "any", "any": "every", "mean": "mean", "min": "min", "max": "max", "last": "last",
}
_COMPARE: dict[str, Callable[[float, float], bool]] = {
    "<": lambda a, b: a < b,
    "<=": lambda a, b: a <= b,
    ">": lambda a, b: a > b,
    ">=": lambda a, b: a >= b,
    "==": lambda a, b: a == b,
    "!=": lambda a, b: a != b,
}


class Condition(BaseModel):
    """``<over>(<feature>) <op> <threshold>``, e.g. mean |s_speed| < 0.1 m/s."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    feature: str = Field(description="a feature name such as s_speed, abs_d_pos or crashed")
    op: Comparison
    threshold: float | str = Field(
        description="a number in the feature's unit, or the name of a behaviour parameter"
    )
    over: Over = "mean"
    offset: float = Field(0.0, description="added to a parameter threshold (feature's unit)")

    @field_validator("feature")
    @classmethod
    def _known_feature(cls, value: str) -> str:
        if value not in FEATURES:
            raise ValueError(
                f"unknown feature {value!r}; known: {', '.join(FEATURES)}"
            )
        return value

    @field_validator("threshold")
    @classmethod
    def _finite_threshold(cls, value: float | str) -> float | str:
        if isinstance(value, float) and not math.isfinite(value):
            raise ValueError("the threshold must be a finite number")
        return value

    @property
    def unit(self) -> str:
        return FEATURES[self.feature].unit

    def text(self) -> str:
        """``mean(s_speed) > 3`` — compact, for prompts and logs."""
        threshold = self.threshold if isinstance(self.threshold, str) else f"{self.threshold:g}"
        if isinstance(self.threshold, str) and self.offset:
            threshold = f"{threshold} {'+' if self.offset > 0 else '-'} {abs(self.offset):g}"
        if FEATURES[self.feature].kind == "scalar":
            return f"{self.feature} {self.op} {threshold}"
        return f"{self.over}({self.feature}) {self.op} {threshold}"


class AllOf(BaseModel):
    """Holds when every part holds."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    all: list[Expr] = Field(min_length=1)


class AnyOf(BaseModel):
    """Holds when at least one part holds."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    any: list[Expr] = Field(min_length=1)


class NotOf(BaseModel):
    """Holds when its part does not."""

    model_config = ConfigDict(extra="forbid", frozen=True, populate_by_name=True)
    not_: Expr = Field(alias="not")


def _expr_kind(value: Any) -> str:
    """Which expression a mapping is: decided by its keys, so errors name one kind only.

    (Tags are class names: the spec loader leaves such union tags out of error locations.)
    """
    if isinstance(value, Mapping):
        keys = value.keys()
    elif isinstance(value, BaseModel):
        keys = set(type(value).model_fields)
    else:  # not a mapping at all: validated as a Condition, which names the wrong type
        return "Condition"
    for key, tag in (("all", "AllOf"), ("any", "AnyOf"), ("not", "NotOf"), ("not_", "NotOf")):
        if key in keys:
            return tag
    return "Condition"


Expr = Annotated[
    Annotated[Condition, Tag("Condition")]
    | Annotated[AllOf, Tag("AllOf")]
    | Annotated[AnyOf, Tag("AnyOf")]
    | Annotated[NotOf, Tag("NotOf")],
    Discriminator(_expr_kind),
]


def conditions_of(expr: Expr) -> list[Condition]:
    """Every condition (leaf) of an expression, in order."""
    if isinstance(expr, Condition):
        return [expr]
    if isinstance(expr, AllOf):
        return [c for part in expr.all for c in conditions_of(part)]
    if isinstance(expr, AnyOf):
        return [c for part in expr.any for c in conditions_of(part)]
    return conditions_of(expr.not_)


def negate(expr: Expr) -> Expr:
    """The logical negation of ``expr`` with the ``not`` pushed into the conditions.

    ``not mean(x) < t`` is ``mean(x) >= t``; ``not every(x) < t`` is ``any(x) >= t``;
    ``not all(a, b)`` is ``any(not a, not b)`` (De Morgan).
    """
    if isinstance(expr, Condition):
        return expr.model_copy(
            update={"op": _NEGATED_OP[expr.op], "over": _NEGATED_OVER[expr.over]}
        )
    if isinstance(expr, AllOf):
        return AnyOf(any=[negate(part) for part in expr.all])
    if isinstance(expr, AnyOf):
        return AllOf(all=[negate(part) for part in expr.any])
    return normalize(expr.not_)


def normalize(expr: Expr) -> Expr:
    """An equivalent expression without ``not`` (negations pushed into the conditions)."""
    if isinstance(expr, Condition):
        return expr
    if isinstance(expr, AllOf):
        return AllOf(all=[normalize(part) for part in expr.all])
    if isinstance(expr, AnyOf):
        return AnyOf(any=[normalize(part) for part in expr.any])
    return negate(expr.not_)


def _substitute(expr: Expr, values: Mapping[str, float]) -> Expr:
    if isinstance(expr, Condition):
        if isinstance(expr.threshold, str):
            value = float(values[expr.threshold]) + expr.offset
            return expr.model_copy(update={"threshold": value, "offset": 0.0})
        return expr
    if isinstance(expr, AllOf):
        return AllOf(all=[_substitute(p, values) for p in expr.all])
    if isinstance(expr, AnyOf):
        return AnyOf(any=[_substitute(p, values) for p in expr.any])
    return NotOf(not_=_substitute(expr.not_, values))


class BehaviourParameter(BaseModel):
    """A number the instruction supplies ("faster than X"), with the range it may take."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    description: str = ""
    unit: str = ""
    min: float = Field(description="smallest accepted value (bounds the model's output)")
    max: float = Field(description="largest accepted value (bounds the model's output)")

    @model_validator(mode="after")
    def _ordered(self) -> BehaviourParameter:
        if not (math.isfinite(self.min) and math.isfinite(self.max) and self.min < self.max):
            raise ValueError(f"min must be below max and both finite (got {self.min}, {self.max})")
        return self


class BehaviourSpec(BaseModel):
    """A named behaviour the decision stage can check deterministically."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    description: str = Field(min_length=1, description="one sentence; retrieval matches on it")
    when: Expr
    correction: str = Field(
        default="",
        max_length=64,
        description="instruction for the tuner when the behaviour fails (short: it becomes the "
        "decision's instruction); {name} inserts a parameter value",
    )
    parameters: dict[str, BehaviourParameter] = Field(
        default_factory=dict,
        description="numbers copied from the instruction (e.g. speed for 'faster than X')",
    )
    ascending: list[str] = Field(
        default_factory=list,
        description="parameters whose values must not decrease in this order (low, high); "
        "values given out of order are sorted",
    )
    examples: list[str] = Field(
        default_factory=list, description="instructions that mean this behaviour (for retrieval)"
    )
    intent: BehaviourIntent | None = Field(
        None, description="the instruction slots that select this behaviour")
    reached_within_s: float | None = Field(
        None, gt=0, le=120, description="post-commit intent check: seconds the car may take "
        "to show this behaviour after a commit [s] (None: the profile's intent_check.within_s)")

    @model_validator(mode="after")
    def _references(self) -> BehaviourSpec:
        used = {c.threshold for c in conditions_of(self.when) if isinstance(c.threshold, str)}
        unknown = sorted(used - set(self.parameters))
        if unknown:
            raise ValueError(
                f"threshold(s) {', '.join(unknown)} name no parameter; declare them under "
                "'parameters' or write a number"
            )
        unused = sorted(set(self.parameters) - used)
        if unused:
            raise ValueError(f"parameter(s) {', '.join(unused)} are not used by any condition")
        fields = {f for _, f, _, _ in string.Formatter().parse(self.correction) if f}
        stray = sorted(fields - set(self.parameters))
        if stray:
            raise ValueError(f"correction uses {{{', '.join(stray)}}} but no such parameter")
        bad_order = sorted(set(self.ascending) - set(self.parameters))
        if bad_order:
            raise ValueError(f"ascending names unknown parameter(s): {', '.join(bad_order)}")
        return self

    def bind(self, name: str, values: Mapping[str, float] | None = None) -> BoundBehaviour:
        """Fix the parameters (copied from an instruction) and normalise for evaluation.

        Raises ValueError when a value is missing, not finite or outside its declared range.
        """
        values = dict(values or {})
        missing = sorted(set(self.parameters) - set(values))
        if missing:
            raise ValueError(f"behaviour {name!r} needs value(s) for: {', '.join(missing)}")
        extra = sorted(set(values) - set(self.parameters))
        if extra:
            raise ValueError(f"behaviour {name!r} has no parameter(s): {', '.join(extra)}")
        for key, value in values.items():
            spec = self.parameters[key]
            if not (isinstance(value, int | float) and math.isfinite(value)):
                raise ValueError(f"{name}.{key}: {value!r} is not a finite number")
            if not spec.min <= value <= spec.max:
                raise ValueError(
                    f"{name}.{key}: {value:g} is outside [{spec.min:g}, {spec.max:g}] {spec.unit}"
                )
        if self.ascending:
            ordered = sorted(values[k] for k in self.ascending)
            if ordered != [values[k] for k in self.ascending]:
                log.info("%s: sorted %s into ascending order", name, ", ".join(self.ascending))
                values.update(zip(self.ascending, ordered, strict=True))
        expr = normalize(_substitute(self.when, values))
        correction = self.correction.format(**{k: f"{v:g}" for k, v in values.items()})
        return BoundBehaviour(
            name=name,
            description=self.description,
            expr=expr,
            correction=correction,
            values={k: float(v) for k, v in values.items()},
        )


@dataclass(frozen=True)
class ConditionResult:
    """One condition measured on a window."""

    condition: Condition
    value: float  # the decisive measured value, in the feature's unit
    passed: bool
    margin: float  # > 0: passes by this much; < 0: fails by this much (feature's unit)

    def describe(self) -> str:
        """``mean s_speed is 2.1 m/s, needs > 3 m/s (short by 0.9)``."""
        c = self.condition
        info = FEATURES[c.feature]
        unit = "" if info.unit in ("count", "flag") else f" {info.unit}"
        label = c.feature if info.kind == "scalar" else f"{_OVER_WORDS[c.over]} {c.feature}"
        text = f"{label} is {self.value:.2f}{unit}, needs {c.op} {float(c.threshold):g}{unit}"
        if not self.passed and c.op not in ("==", "!="):
            text += f" (off by {abs(self.margin):.2f}{unit})"
        return text

    def brief(self, with_threshold: bool = False) -> str:
        """``mean s_speed 2.10 m/s`` (``, needs > 3`` appended with ``with_threshold``)."""
        c = self.condition
        info = FEATURES[c.feature]
        unit = "" if info.unit in ("count", "flag") else f" {info.unit}"
        label = c.feature if info.kind == "scalar" else f"{c.over} {c.feature}"
        text = f"{label} {self.value:.2f}{unit}"
        if with_threshold:
            text = f"{label} {self.value:.2f}, needs {c.op} {float(c.threshold):g}"
        return text


_OVER_WORDS = {
    "mean": "mean", "min": "min", "max": "max", "last": "last",
    "every": "worst sample of", "any": "best sample of",
}


@dataclass(frozen=True)
class Evaluation:
    """The outcome of a behaviour on a window, with the evidence."""

    holds: bool
    conditions: tuple[ConditionResult, ...]  # every condition measured
    failed: tuple[ConditionResult, ...]  # the conditions that made it fail (empty when it holds)

    def summary(self, limit: int = 3) -> str:
        """The failed conditions in words (at most ``limit``)."""
        return "; ".join(r.describe() for r in self.failed[:limit])

    def explanation(self, max_chars: int = 48) -> str:
        """A short reason: the first failed condition, or that every condition holds."""
        if self.holds:
            return "all conditions hold"[:max_chars]
        text = self.failed[0].brief(with_threshold=True)
        if len(text) > max_chars:
            text = self.failed[0].brief()
        return text[:max_chars]


def _measure(condition: Condition, window: StateWindow) -> ConditionResult:
    threshold = condition.threshold
    if isinstance(threshold, str):
        raise ValueError(f"unbound parameter {threshold!r}; call BehaviourSpec.bind first")
    op = condition.op
    info = FEATURES[condition.feature]
    if info.kind == "scalar" or condition.over not in ("every", "any"):
        reduction = "mean" if info.kind == "scalar" else condition.over
        value = window.stat(condition.feature, reduction)
    else:
        samples = window.samples_of(condition.feature)
        value = _decisive(samples, op, threshold, condition.over == "every")
    if value != value:
        raise ValueError(
            f"{condition.text()}: the value is NaN; sanitize the state window before judging it"
        )
    passed = _COMPARE[op](value, threshold)
    if op in ("<", "<="):
        margin = threshold - value
    elif op in (">", ">="):
        margin = value - threshold
    elif op == "==":
        margin = -abs(value - threshold)
    else:
        margin = abs(value - threshold)
    return ConditionResult(condition, value, passed, margin)


def _decisive(samples: tuple[float, ...], op: str, threshold: float, every: bool) -> float:
    """The sample that decides ``every``/``any``: the worst one for every, the best for any."""
    if op in ("<", "<="):
        return max(samples) if every else min(samples)
    if op in (">", ">="):
        return min(samples) if every else max(samples)
    distance = [abs(v - threshold) for v in samples]
    # '==' : every -> farthest sample, any -> closest; '!=' : every -> closest, any -> farthest
    pick_far = (op == "==") == every
    index = distance.index(max(distance) if pick_far else min(distance))
    return samples[index]


def _walk(expr: Expr, window: StateWindow, out: list[ConditionResult]) -> tuple[bool, list]:
    """Evaluate; returns (holds, the results responsible for the outcome)."""
    if isinstance(expr, Condition):
        result = _measure(expr, window)
        out.append(result)
        return result.passed, [result]
    if isinstance(expr, NotOf):
        return _walk(normalize(expr), window, out)
    parts = expr.all if isinstance(expr, AllOf) else expr.any
    outcomes = [_walk(part, window, out) for part in parts]
    if isinstance(expr, AllOf):
        ok = all(o for o, _ in outcomes)
        picked = outcomes if ok else [o for o in outcomes if not o[0]]
    else:
        ok = any(o for o, _ in outcomes)
        picked = [o for o in outcomes if o[0]] if ok else outcomes
    return ok, [r for _, responsible in picked for r in responsible]


def evaluate(expr: Expr, window: StateWindow) -> Evaluation:
    """Evaluate an expression (with numeric thresholds) on a clean window, with evidence.

    Raises ValueError when the window holds NaN/inf (sanitize it first) or a threshold is an
    unbound parameter name.
    """
    if not window.is_finite():
        raise ValueError("the state window holds NaN/inf samples; call window.sanitize() first")
    measured: list[ConditionResult] = []
    ok, responsible = _walk(expr, window, measured)
    failed = () if ok else tuple(r for r in responsible if not r.passed)
    return Evaluation(ok, tuple(measured), failed)


def holds(expr: Expr, window: StateWindow) -> bool:
    """Whether the expression holds on the window (see :func:`evaluate`)."""
    return evaluate(expr, window).holds


@dataclass(frozen=True)
class BoundBehaviour:
    """A behaviour with its parameters fixed: ready to evaluate on windows."""

    name: str
    description: str
    expr: Expr  # normalised: numeric thresholds, no 'not'
    correction: str
    values: dict[str, float]

    def evaluate(self, window: StateWindow) -> Evaluation:
        return evaluate(self.expr, window)

    def correction_instruction(self, evaluation: Evaluation, max_chars: int = 64) -> str:
        """The instruction for the tuner: the correction text and, when it fits, the measured
        value of the first failed condition (``Drive faster than 3 m/s (now mean s_speed
        2.10 m/s)``). Never longer than ``max_chars``."""
        head = self.correction or self.description
        if evaluation.failed:
            text = f"{head.rstrip('.')} (now {evaluation.failed[0].brief()})"
            if len(text) <= max_chars:
                return text
        return head if len(head) <= max_chars else head[: max_chars - 1].rstrip() + "…"


AllOf.model_rebuild()
AnyOf.model_rebuild()
NotOf.model_rebuild()
