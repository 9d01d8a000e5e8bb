"""The backend protocol: prompts, output constraints and generation results."""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal, Protocol, runtime_checkable

__all__ = [
    "ChatMessage",
    "Prompt",
    "JsonSchemaConstraint",
    "GrammarConstraint",
    "Constraint",
    "GenerationResult",
    "Backend",
    "as_messages",
]

Role = Literal["system", "user", "assistant"]


@dataclass(frozen=True)
class ChatMessage:
    """One chat turn."""

    role: Role
    content: str


Prompt = str | Sequence[ChatMessage] | Sequence[Mapping[str, str]]
"""A raw completion prompt (str) or chat messages (rendered with the model's chat template)."""


@dataclass(frozen=True, eq=False)
class JsonSchemaConstraint:
    """Hold the output to a JSON schema (a dict); ``name`` labels it in logs and HTTP requests."""

    schema: Mapping[str, Any]
    name: str = "output"

    @property
    def key(self) -> str:
        """Content hash identifying this constraint."""
        text = json.dumps(self.schema, sort_keys=True, separators=(",", ":"))
        return "json:" + hashlib.sha256(text.encode()).hexdigest()[:16]


@dataclass(frozen=True, eq=False)
class GrammarConstraint:
    """Hold the output to a context-free grammar written in lark syntax (``start`` rule)."""

    lark: str
    name: str = "grammar"

    @property
    def key(self) -> str:
        return "lark:" + hashlib.sha256(self.lark.encode()).hexdigest()[:16]


Constraint = JsonSchemaConstraint | GrammarConstraint


@dataclass
class GenerationResult:
    """What one generation produced and what it cost."""

    text: str
    prompt_tokens: int
    output_tokens: int
    ttft_s: float  # time to first output token [s]
    latency_s: float  # whole call [s]
    finish_reason: Literal["stop", "length"]  # "length": cut off by max_tokens
    backend: str = ""
    model: str = ""
    constrained: bool = False
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def tokens_per_s(self) -> float:
        """Decode speed: output tokens over the time after the first token [tokens/s]."""
        decode_s = self.latency_s - self.ttft_s
        if self.output_tokens <= 1 or decode_s <= 0:
            return 0.0
        return (self.output_tokens - 1) / decode_s


@runtime_checkable
class Backend(Protocol):
    """Anything that turns a prompt into text under an optional output constraint."""

    kind: str
    model_name: str

    def generate(
        self,
        prompt: Prompt,
        *,
        constraint: Constraint | None = None,
        max_tokens: int = 64,
        temperature: float | None = None,
        seed: int | None = None,
        stop: Sequence[str] | None = None,
        timeout_s: float | None = None,
    ) -> GenerationResult:
        """Generate; raise BackendTimeout past ``timeout_s`` and ConstraintUnsupported when the
        constraint kind cannot be applied."""
        ...


def as_messages(prompt: Prompt) -> list[ChatMessage] | None:
    """Chat messages of a prompt, or None when the prompt is raw text."""
    if isinstance(prompt, str):
        return None
    out: list[ChatMessage] = []
    for item in prompt:
        if isinstance(item, ChatMessage):
            out.append(item)
        elif isinstance(item, Mapping) and "role" in item and "content" in item:
            role = item["role"]
            if role not in ("system", "user", "assistant"):
                raise ValueError(f"unknown chat role {role!r}")
            out.append(ChatMessage(role, str(item["content"])))  # type: ignore[arg-type]
        else:
            raise TypeError(f"a chat message needs role and content, got {item!r}")
    return out
