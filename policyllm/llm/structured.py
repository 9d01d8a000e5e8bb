"""Typed generation: generate under a constraint, parse into a pydantic model, self-check.

The first call of a backend under a given constraint is its self-check: when that output does
not parse into the typed model, the backend evidently ignores the constraint and
ConstraintNotApplied is raised (instead of handing junk to the stage). Later failures raise
OutputParseError. Parsing is ``json.loads`` + ``model_validate``, nothing else.

A backend that can send a constraint in several forms (``structured_forms`` / ``use_form``, the
OpenAI-compatible backend: ``json_schema``, ``json_object`` + ``schema``, ``grammar``) has the
form negotiated here: at the self-check each form is tried in turn, and the first one the server
accepts and whose answer parses is kept.
"""

from __future__ import annotations

import logging
import threading
import weakref
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Generic, TypeVar

from pydantic import BaseModel

from .constraints import longest_output_chars
from .errors import BackendResponseError, ConstraintNotApplied, OutputParseError
from .outputs import parse_output
from .types import Backend, Constraint, GenerationResult, JsonSchemaConstraint, Prompt

__all__ = ["TypedResult", "generate_typed", "self_check", "is_verified", "forget_checks",
           "token_budget"]

M = TypeVar("M", bound=BaseModel)
log = logging.getLogger(__name__)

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
    options = {"constraint": constraint, "max_tokens": max_tokens, "temperature": temperature,
               "seed": seed, "stop": stop, "timeout_s": timeout_s}
    forms = _forms(backend, constraint) if first else ()
    if len(forms) > 1:
        return _negotiate(backend, prompt, model, forms, options)
    result = backend.generate(prompt, **options)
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


def _forms(backend: Backend, constraint: Constraint) -> tuple[str, ...]:
    forms = getattr(backend, "structured_forms", None)
    return tuple(forms(constraint)) if callable(forms) else ()


def _negotiate(backend: Backend, prompt: Prompt, model: type[M], forms: Sequence[str],
               options: dict[str, object]) -> TypedResult[M]:
    """Try each structured-output form; keep the first the server takes and applies."""
    failures: list[str] = []
    last_text = ""
    for form in forms:
        backend.use_form(form)  # type: ignore[attr-defined]
        try:
            result = backend.generate(prompt, **options)  # type: ignore[arg-type]
            value = parse_output(result.text, model, result.finish_reason)
        except BackendResponseError as exc:  # e.g. HTTP 500: the server refuses this form
            failures.append(f"{form}: {exc}")
            continue
        except OutputParseError as exc:  # taken but not applied
            failures.append(f"{form}: {exc}")
            last_text = exc.text
            continue
        log.info("%s backend (%s): structured output as %s (tried: %s)", backend.kind,
                 backend.model_name, form, "; ".join(failures) or "first form worked")
        _mark(backend, options["constraint"], model)  # type: ignore[arg-type]
        return TypedResult(value, result)
    backend.use_form(None)  # type: ignore[attr-defined]
    constraint = options["constraint"]
    raise ConstraintNotApplied(
        f"self-check failed: the {backend.kind} backend ({backend.model_name}) applied the "
        f"{getattr(constraint, 'name', '')!r} constraint in none of its forms: "
        + " | ".join(failures),
        last_text,
    )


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
