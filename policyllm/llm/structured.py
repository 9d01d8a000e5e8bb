"""Typed generation: generate under a constraint, parse into a pydantic model, self-check.

The first call of a backend under a given constraint is its self-check: when that output does
not parse into the typed model, the backend evidently ignores the constraint and
ConstraintNotApplied is raised (instead of handing junk to the stage). Later failures raise
OutputParseError. Parsing is ``json.loads`` + ``model_validate``, nothing else.
"""

from __future__ import annotations

import threading
import weakref
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Generic, TypeVar

from pydantic import BaseModel

from .constraints import longest_output_chars
from .errors import ConstraintNotApplied, OutputParseError
from .outputs import parse_output
from .types import Backend, Constraint, GenerationResult, JsonSchemaConstraint, Prompt

__all__ = ["TypedResult", "generate_typed", "self_check", "is_verified", "forget_checks",
           "token_budget"]

M = TypeVar("M", bound=BaseModel)

_verified: weakref.WeakKeyDictionary[object, set[str]] = weakref.WeakKeyDictionary()
_lock = threading.Lock()


@dataclass
class TypedResult(Generic[M]):
    """The parsed value and the raw generation it came from."""

    value: M
    result: GenerationResult


_budgets: dict[str, int] = {}
FALLBACK_MAX_TOKENS = 256  # for a constraint whose longest output is unbounded


def token_budget(constraint: Constraint) -> int:
    """A ``max_tokens`` that can never cut an answer under ``constraint`` short."""
    key = constraint.key
    if key not in _budgets:
        longest = longest_output_chars(constraint)
        _budgets[key] = FALLBACK_MAX_TOKENS if longest is None else max(1, longest)
    return _budgets[key]


def _check_key(constraint: Constraint, model: type[BaseModel]) -> str:
    return f"{constraint.key}|{model.__module__}.{model.__qualname__}"


def is_verified(backend: Backend, constraint: Constraint, model: type[BaseModel]) -> bool:
    """True once ``backend`` produced a parsing output under ``constraint``."""
    with _lock:
        return _check_key(constraint, model) in _verified.get(backend, set())


def forget_checks(backend: Backend) -> None:
    """Make the next call of ``backend`` a self-check again."""
    with _lock:
        _verified.pop(backend, None)


def _mark(backend: Backend, constraint: Constraint, model: type[BaseModel]) -> None:
    with _lock:
        _verified.setdefault(backend, set()).add(_check_key(constraint, model))


def generate_typed(
    backend: Backend,
    prompt: Prompt,
    model: type[M],
    constraint: Constraint | None = None,
    *,
    max_tokens: int | None = None,
    temperature: float | None = None,
    seed: int | None = None,
    stop: Sequence[str] | None = None,
    timeout_s: float | None = None,
) -> TypedResult[M]:
    """Generate under ``constraint`` (default: the model's JSON schema) and parse into ``model``.

    ``max_tokens`` defaults to the longest output the constraint allows (in characters, which
    bounds the tokens), so the grammar always ends before the token limit.

    Raises ConstraintNotApplied when the first output of this backend + constraint does not
    parse, OutputParseError for a later bad output, BackendTimeout past ``timeout_s``.
    """
    if constraint is None:
        constraint = JsonSchemaConstraint(model.model_json_schema(), name=model.__name__)
    first = not is_verified(backend, constraint, model)
    if max_tokens is None:
        max_tokens = token_budget(constraint)
    result = backend.generate(prompt, constraint=constraint, max_tokens=max_tokens,
                              temperature=temperature, seed=seed, stop=stop, timeout_s=timeout_s)
    try:
        value = parse_output(result.text, model, result.finish_reason)
    except OutputParseError as exc:
        if first:
            raise ConstraintNotApplied(
                f"self-check failed: the {backend.kind} backend ({backend.model_name}) returned "
                f"output that does not parse under the {constraint.name!r} constraint, so it "
                f"does not apply the constraint: {exc}",
                exc.text,
                exc.finish_reason,
            ) from None
        raise
    if first:
        _mark(backend, constraint, model)
    return TypedResult(value, result)


def self_check(
    backend: Backend,
    model: type[M],
    constraint: Constraint,
    prompt: Prompt,
    *,
    max_tokens: int | None = None,
    timeout_s: float | None = None,
) -> TypedResult[M]:
    """Run the self-check now (forgetting any earlier pass) and return its output."""
    with _lock:
        checks = _verified.get(backend)
        if checks is not None:
            checks.discard(_check_key(constraint, model))
    return generate_typed(backend, prompt, model, constraint, max_tokens=max_tokens,
                          timeout_s=timeout_s)
