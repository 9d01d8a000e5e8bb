"""A backend that replays given outputs: for tests and for CLI runs without a model."""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from .errors import BackendResponseError, BackendTimeout, BackendUnavailable
from .types import Constraint, GenerationResult, Prompt, as_messages

__all__ = ["ScriptedBackend", "ScriptedCall", "load_script"]

Reply = str | Callable[[Prompt, Constraint | None], str]


@dataclass(frozen=True)
class ScriptedCall:
    """What the scripted backend was asked (tests inspect these)."""

    prompt: Prompt
    constraint: Constraint | None
    max_tokens: int
    timeout_s: float | None


def _words(prompt: Prompt) -> int:
    messages = as_messages(prompt)
    text = prompt if messages is None else " ".join(m.content for m in messages)
    return len(str(text).split())


class ScriptedBackend:
    """Replays ``outputs`` in order (each a string or a function of prompt and constraint).

    It does not apply constraints: it returns exactly what it was given, which is what the
    self-check tests need. ``delay_s`` simulates a slow model; a delay past the call's timeout
    waits out the timeout and raises BackendTimeout, like a hanging model would.
    Token counts are whitespace-separated words (there is no tokenizer).
    """

    kind = "scripted"
    supports_grammar = True

    def __init__(self, outputs: Sequence[Reply], *, cycle: bool = False, delay_s: float = 0.0,
                 model_name: str = "scripted", timeout_s: float = 30.0) -> None:
        if not outputs:
            raise ValueError("a scripted backend needs at least one output")
        self.outputs = list(outputs)
        self.cycle = cycle
        self.delay_s = delay_s  # [s]
        self.model_name = model_name
        self.timeout_s = timeout_s  # [s] default per call
        self.calls: list[ScriptedCall] = []
        self._next = 0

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
        start = time.perf_counter()
        limit = self.timeout_s if timeout_s is None else timeout_s
        self.calls.append(ScriptedCall(prompt, constraint, max_tokens, timeout_s))
        if self._next >= len(self.outputs):
            if not self.cycle:
                raise BackendResponseError(
                    f"scripted backend has no output left (it had {len(self.outputs)})"
                )
            self._next = 0
        reply = self.outputs[self._next]
        self._next += 1
        if self.delay_s > limit:
            time.sleep(limit)
            elapsed = time.perf_counter() - start
            raise BackendTimeout(
                f"scripted backend did not answer within {limit:g} s", elapsed, limit
            )
        if self.delay_s:
            time.sleep(self.delay_s)
        text = reply(prompt, constraint) if callable(reply) else reply
        for marker in stop or ():
            if marker and marker in text:
                text = text[: text.index(marker)]
        latency = time.perf_counter() - start
        return GenerationResult(
            text=text,
            prompt_tokens=_words(prompt),
            output_tokens=len(text.split()),
            ttft_s=latency,
            latency_s=latency,
            finish_reason="stop",
            backend=self.kind,
            model=self.model_name,
            constrained=constraint is not None,
        )


def load_script(path: str | Path) -> list[str]:
    """Outputs for a scripted backend from a JSON file holding a list of strings (or of JSON
    values, which are written back as compact JSON text)."""
    file = Path(path)
    try:
        data = json.loads(file.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise BackendUnavailable(f"scripted outputs file not found: {file}") from None
    except (OSError, json.JSONDecodeError) as exc:
        raise BackendUnavailable(f"cannot read scripted outputs from {file}: {exc}") from None
    if not isinstance(data, list) or not data:
        raise BackendUnavailable(f"{file} must hold a non-empty JSON list of outputs")
    return [item if isinstance(item, str) else json.dumps(item, separators=(",", ":"))
            for item in data]
