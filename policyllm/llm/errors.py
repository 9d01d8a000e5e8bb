"""Error types of the language-model layer; the pipeline catches ``LLMError`` and falls back."""

from __future__ import annotations

__all__ = [
    "LLMError",
    "BackendUnavailable",
    "BackendTimeout",
    "BackendResponseError",
    "ConstraintUnsupported",
    "ConstraintNotApplied",
    "OutputParseError",
]


class LLMError(Exception):
    """Base class of every error raised by a backend or by typed generation."""


class BackendUnavailable(LLMError):
    """The backend cannot run: missing model file, missing library, server unreachable."""


class BackendTimeout(LLMError):
    """A generation ran past its time limit and was aborted."""

    def __init__(self, message: str, elapsed_s: float, timeout_s: float) -> None:
        super().__init__(message)
        self.elapsed_s = elapsed_s  # [s]
        self.timeout_s = timeout_s  # [s]


class BackendResponseError(LLMError):
    """The backend answered, but not with something usable (HTTP error, malformed reply)."""


class ConstraintUnsupported(LLMError):
    """The backend (or the grammar compiler) cannot apply this kind of output constraint."""


class OutputParseError(LLMError):
    """A model output is not valid JSON or does not validate against the typed model."""

    def __init__(self, message: str, text: str, finish_reason: str = "") -> None:
        super().__init__(message)
        self.text = text
        self.finish_reason = finish_reason


class ConstraintNotApplied(OutputParseError):
    """The first output under a constraint did not parse: the backend ignores the constraint."""
