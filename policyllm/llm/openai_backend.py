"""Any OpenAI-compatible chat-completions server (llama.cpp server, vLLM, Ollama, OpenAI).

Structured output goes through ``response_format = {"type": "json_schema", ...}``; lark
grammars have no standard HTTP form and raise ConstraintUnsupported. Replies are streamed
(server-sent events) so time to first token is measured and the timeout is checked between
chunks; a server that ignores ``stream`` and answers with one JSON body works too.
Standard library only (urllib).
"""

from __future__ import annotations

import json
import os
import time
import urllib.error
import urllib.request
from collections.abc import Sequence
from typing import Any

from .errors import BackendResponseError, BackendTimeout, BackendUnavailable, ConstraintUnsupported
from .types import (
    Constraint,
    GenerationResult,
    GrammarConstraint,
    JsonSchemaConstraint,
    Prompt,
    as_messages,
)

__all__ = ["OpenAIBackend"]


class OpenAIBackend:
    """Chat completions over HTTP; ``api_key_env`` names the variable holding the key."""

    kind = "openai"
    supports_grammar = False

    def __init__(self, base_url: str, model: str, *, api_key_env: str | None = None,
                 temperature: float = 0.0, seed: int | None = 0, timeout_s: float = 30.0,
                 stream: bool = True, strict_schema: bool = False) -> None:
        if not base_url:
            raise BackendUnavailable("the openai backend needs backend.base_url")
        self.base_url = base_url.rstrip("/")
        self.model_name = model
        self.api_key_env = api_key_env
        self.temperature = temperature
        self.seed = seed
        self.timeout_s = timeout_s  # [s] default per call
        self.stream = stream
        self.strict_schema = strict_schema

    def _headers(self) -> dict[str, str]:
        headers = {"Content-Type": "application/json", "Accept": "text/event-stream, application/json"}
        if self.api_key_env:
            key = os.environ.get(self.api_key_env)
            if not key:
                raise BackendUnavailable(
                    f"the environment variable {self.api_key_env} (backend.api_key_env) is not set"
                )
            headers["Authorization"] = f"Bearer {key}"
        return headers

    def _body(self, prompt: Prompt, constraint: Constraint | None, max_tokens: int,
              temperature: float | None, seed: int | None, stop: Sequence[str] | None
              ) -> dict[str, Any]:
        messages = as_messages(prompt)
        if messages is None:
            messages_json = [{"role": "user", "content": str(prompt)}]
        else:
            messages_json = [{"role": m.role, "content": m.content} for m in messages]
        body: dict[str, Any] = {
            "model": self.model_name,
            "messages": messages_json,
            "max_tokens": max_tokens,
            "temperature": self.temperature if temperature is None else temperature,
            "stream": self.stream,
        }
        if self.stream:
            body["stream_options"] = {"include_usage": True}
        chosen_seed = self.seed if seed is None else seed
        if chosen_seed is not None:
            body["seed"] = chosen_seed
        if stop:
            body["stop"] = list(stop)
        if isinstance(constraint, GrammarConstraint):
            raise ConstraintUnsupported(
                f"the openai backend cannot apply the lark grammar {constraint.name!r}; "
                "use a JSON schema constraint"
            )
        if isinstance(constraint, JsonSchemaConstraint):
            body["response_format"] = {
                "type": "json_schema",
                "json_schema": {"name": _schema_name(constraint.name), "schema": constraint.schema,
                                "strict": self.strict_schema},
            }
        return body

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
        limit = self.timeout_s if timeout_s is None else timeout_s
        body = self._body(prompt, constraint, max_tokens, temperature, seed, stop)
        request = urllib.request.Request(
            f"{self.base_url}/chat/completions", data=json.dumps(body).encode(),
            headers=self._headers(), method="POST",
        )
        start = time.perf_counter()
        deadline = start + limit

        def timed_out() -> BackendTimeout:
            elapsed = time.perf_counter() - start
            return BackendTimeout(f"{self.base_url} did not finish within {limit:g} s",
                                  elapsed, limit)

        try:
            response = urllib.request.urlopen(request, timeout=max(limit, 1e-3))  # noqa: S310
        except urllib.error.HTTPError as exc:
            detail = exc.read()[:300].decode(errors="replace")
            raise BackendResponseError(f"HTTP {exc.code} from {self.base_url}: {detail}") from None
        except TimeoutError:
            raise timed_out() from None
        except urllib.error.URLError as exc:
            if isinstance(exc.reason, TimeoutError):
                raise timed_out() from None
            raise BackendUnavailable(f"cannot reach {self.base_url}: {exc.reason}") from None
        except OSError as exc:
            raise BackendUnavailable(f"cannot reach {self.base_url}: {exc}") from None
        with response:
            kind = response.headers.get("Content-Type", "")
            try:
                if "text/event-stream" in kind:
                    parts = self._read_stream(response, start, deadline, timed_out)
                else:
                    parts = self._read_body(response, start, deadline, timed_out)
            except TimeoutError:
                raise timed_out() from None
        text, ttft, usage, finish = parts
        for marker in stop or ():  # servers apply stop themselves; this covers those that don't
            if marker and marker in text:
                text = text[: text.index(marker)]
                finish = "stop"
        latency = time.perf_counter() - start
        prompt_tokens = int(usage.get("prompt_tokens", 0) or 0)
        output_tokens = int(usage.get("completion_tokens", 0) or 0)
        return GenerationResult(
            text=text,
            prompt_tokens=prompt_tokens,
            output_tokens=output_tokens,
            ttft_s=latency if ttft is None else ttft,
            latency_s=latency,
            finish_reason="length" if finish == "length" else "stop",
            backend=self.kind,
            model=self.model_name,
            constrained=constraint is not None,
            extra={"usage_reported": bool(usage)},
        )

    @staticmethod
    def _set_read_timeout(response: Any, seconds: float) -> None:
        """Shrink the socket's read timeout to the time left (best effort)."""
        raw = getattr(getattr(response, "fp", None), "raw", None)
        sock = getattr(raw, "_sock", None)
        if sock is not None:
            sock.settimeout(max(seconds, 1e-3))

    def _read_stream(self, response: Any, start: float, deadline: float, timed_out: Any
                     ) -> tuple[str, float | None, dict[str, Any], str]:
        pieces: list[str] = []
        ttft: float | None = None
        usage: dict[str, Any] = {}
        finish = ""
        while True:
            left = deadline - time.perf_counter()
            if left <= 0:
                raise timed_out()
            self._set_read_timeout(response, left)
            line = response.readline()
            if not line:
                break
            line = line.strip()
            if not line.startswith(b"data:"):
                continue
            payload = line[5:].strip()
            if payload == b"[DONE]":
                break
            chunk = _json_object(payload, "stream chunk")
            if chunk.get("usage"):
                usage = chunk["usage"]
            for choice in chunk.get("choices") or []:
                delta = (choice.get("delta") or {}).get("content") or ""
                if delta:
                    if ttft is None:
                        ttft = time.perf_counter() - start
                    pieces.append(delta)
                finish = choice.get("finish_reason") or finish
        if time.perf_counter() > deadline:
            raise timed_out()
        return "".join(pieces), ttft, usage, finish

    def _read_body(self, response: Any, start: float, deadline: float, timed_out: Any
                   ) -> tuple[str, float | None, dict[str, Any], str]:
        self._set_read_timeout(response, deadline - time.perf_counter())
        data = _json_object(response.read(), "response")
        if time.perf_counter() > deadline:
            raise timed_out()
        choices = data.get("choices") or []
        if not choices:
            raise BackendResponseError(f"{self.base_url} answered without choices: {data!r:.200}")
        message = choices[0].get("message") or {}
        text = message.get("content")
        if not isinstance(text, str):
            raise BackendResponseError(f"{self.base_url} answered without message content")
        return text, None, data.get("usage") or {}, choices[0].get("finish_reason") or ""


def _json_object(raw: bytes, what: str) -> dict[str, Any]:
    try:
        data = json.loads(raw)
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise BackendResponseError(f"the server sent a malformed {what}: {exc}") from None
    if not isinstance(data, dict):
        raise BackendResponseError(f"the server sent a {what} that is not a JSON object")
    return data


def _schema_name(name: str) -> str:
    cleaned = "".join(c if c.isalnum() or c in "_-" else "_" for c in name)
    return cleaned[:64] or "output"
