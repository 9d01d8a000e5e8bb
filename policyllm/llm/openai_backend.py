"""Any OpenAI-compatible chat-completions server (OpenAI, vLLM, llama.cpp's llama-server,
llama-cpp-python's server, Ollama), through the ``openai`` client.

Servers take structured output in different forms, so the form is negotiated at the first-use
self-check (``structured.generate_typed``), in this order:

- ``json_schema``: ``response_format = {"type": "json_schema", ...}`` (OpenAI, vLLM,
  llama-server);
- ``json_object``: ``response_format = {"type": "json_object", "schema": ...}``
  (llama-cpp-python's server, which answers ``json_schema`` with HTTP 500);
- ``grammar``: a GBNF ``grammar`` field compiled by our own compilers (llama-server and
  llama-cpp-python's server take one); a lark grammar constraint can only go this way.

The first form whose answer parses into the typed model is kept for the backend's life;
``structured_output`` fixes it instead. Replies are streamed so that the time to the first token
is measured and the timeout is checked between chunks.
"""

from __future__ import annotations

import logging
import os
import time
from collections.abc import Sequence
from typing import Any, Literal, get_args

from .errors import BackendResponseError, BackendTimeout, BackendUnavailable, ConstraintUnsupported
from .types import (
    Constraint,
    GenerationResult,
    GrammarConstraint,
    JsonSchemaConstraint,
    Prompt,
    as_messages,
)

__all__ = ["OpenAIBackend", "StructuredForm", "STRUCTURED_FORMS"]

log = logging.getLogger(__name__)

StructuredForm = Literal["json_schema", "json_object", "grammar"]
STRUCTURED_FORMS: tuple[StructuredForm, ...] = get_args(StructuredForm)


class OpenAIBackend:
    """Chat completions over HTTP; ``api_key_env`` names the variable holding the key.

    ``structured_output`` is ``"auto"`` (negotiate at the self-check) or one of
    ``STRUCTURED_FORMS``.
    """

    kind = "openai"
    supports_grammar = False  # lark grammars are sent only once the "grammar" form is chosen

    def __init__(self, base_url: str, model: str, *, api_key_env: str | None = None,
                 temperature: float = 0.0, seed: int | None = 0, timeout_s: float = 30.0,
                 stream: bool = True, strict_schema: bool = False,
                 structured_output: str = "auto") -> None:
        if not base_url:
            raise BackendUnavailable("the openai backend needs backend.base_url")
        if structured_output != "auto" and structured_output not in STRUCTURED_FORMS:
            raise ValueError(f"structured_output must be auto or one of {STRUCTURED_FORMS}")
        self.base_url = base_url.rstrip("/")
        self.model_name = model
        self.api_key_env = api_key_env
        self.temperature = temperature
        self.seed = seed
        self.timeout_s = timeout_s  # [s] default per call
        self.stream = stream
        self.strict_schema = strict_schema
        self.fixed_form = structured_output != "auto"
        self.structured_form: StructuredForm | None = (
            structured_output if self.fixed_form else None)  # type: ignore[assignment]
        self._client: Any = None

    # ------------------------------------------------------------------ negotiation
    def structured_forms(self, constraint: Constraint) -> tuple[StructuredForm, ...]:
        """The forms worth trying for ``constraint``: one once settled, all before."""
        if isinstance(constraint, GrammarConstraint):
            return ("grammar",)
        if self.structured_form is not None:
            return (self.structured_form,)
        return STRUCTURED_FORMS

    def use_form(self, form: StructuredForm | None) -> None:
        """Send structured output as ``form`` from now on (None: undecided again)."""
        if self.fixed_form and form != self.structured_form:
            raise ValueError(f"structured_output is fixed to {self.structured_form}")
        self.structured_form = form

    def _constraint_fields(self, constraint: Constraint | None) -> dict[str, Any]:
        if constraint is None:
            return {}
        if isinstance(constraint, GrammarConstraint):
            form: StructuredForm = "grammar"
        elif isinstance(constraint, JsonSchemaConstraint):
            form = self.structured_form or STRUCTURED_FORMS[0]
        else:
            raise ConstraintUnsupported(f"unknown constraint type {type(constraint).__name__}")
        if form == "json_schema":
            return {"response_format": {
                "type": "json_schema",
                "json_schema": {"name": _schema_name(constraint.name),
                                "schema": dict(constraint.schema),  # type: ignore[union-attr]
                                "strict": self.strict_schema},
            }}
        if form == "json_object":
            return {"response_format": {"type": "json_object",
                                        "schema": dict(constraint.schema)}}  # type: ignore[union-attr]
        from .constraints import constraint_grammar

        return {"extra_body": {"grammar": constraint_grammar(constraint).to_gbnf()}}

    # ------------------------------------------------------------------ client
    def _get_client(self) -> Any:
        if self._client is None:
            try:
                import openai
            except ImportError as exc:
                raise BackendUnavailable(f"the openai client is not importable: {exc}") from exc
            key = "unused"  # local servers take any key; the client insists on one
            if self.api_key_env:
                key = os.environ.get(self.api_key_env, "")
                if not key:
                    raise BackendUnavailable(f"the environment variable {self.api_key_env} "
                                             "(backend.api_key_env) is not set")
            self._client = openai.OpenAI(base_url=self.base_url, api_key=key, max_retries=0,
                                         timeout=self.timeout_s)
        return self._client

    def _request(self, prompt: Prompt, constraint: Constraint | None, max_tokens: int,
                 temperature: float | None, seed: int | None, stop: Sequence[str] | None
                 ) -> dict[str, Any]:
        messages = as_messages(prompt)
        if messages is None:
            payload = [{"role": "user", "content": str(prompt)}]
        else:
            payload = [{"role": m.role, "content": m.content} for m in messages]
        request: dict[str, Any] = {
            "model": self.model_name,
            "messages": payload,
            "max_tokens": max_tokens,
            "temperature": self.temperature if temperature is None else temperature,
            "stream": self.stream,
        }
        if self.stream:
            request["stream_options"] = {"include_usage": True}
        chosen_seed = self.seed if seed is None else seed
        if chosen_seed is not None:
            request["seed"] = chosen_seed
        if stop:
            request["stop"] = list(stop)
        request.update(self._constraint_fields(constraint))
        return request

    # ------------------------------------------------------------------ generation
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
        import openai

        limit = self.timeout_s if timeout_s is None else timeout_s
        request = self._request(prompt, constraint, max_tokens, temperature, seed, stop)
        start = time.perf_counter()

        def timed_out() -> BackendTimeout:
            return BackendTimeout(f"{self.base_url} did not finish within {limit:g} s",
                                  time.perf_counter() - start, limit)

        try:
            reply = self._get_client().chat.completions.create(timeout=max(limit, 1e-3),
                                                               **request)
            if self.stream:
                text, ttft, usage, finish, chunks = self._read_stream(reply, start, limit,
                                                                      timed_out)
            else:
                text, ttft, usage, finish, chunks = self._read_reply(reply)
        except openai.APITimeoutError:
            raise timed_out() from None
        except openai.APIStatusError as exc:
            detail = str(exc.message)[:300]
            raise BackendResponseError(
                f"HTTP {exc.status_code} from {self.base_url}: {detail}") from None
        except openai.APIConnectionError as exc:
            raise BackendUnavailable(f"cannot reach {self.base_url}: {exc}") from None
        except openai.APIError as exc:
            raise BackendResponseError(f"{self.base_url} sent a bad reply: {exc}") from None
        if time.perf_counter() - start > limit:
            raise timed_out()
        for marker in stop or ():  # servers apply stop themselves; this covers those that don't
            if marker and marker in text:
                text = text[: text.index(marker)]
                finish = "stop"
        latency = time.perf_counter() - start
        # without usage (llama-cpp-python streams none) a content chunk counts as one token
        output_tokens = usage.get("completion_tokens") if usage else chunks
        return GenerationResult(
            text=text,
            prompt_tokens=int(usage.get("prompt_tokens") or 0) if usage else 0,
            output_tokens=int(output_tokens or 0),
            ttft_s=latency if ttft is None else min(ttft, latency),
            latency_s=latency,
            finish_reason="length" if finish == "length" else "stop",
            backend=self.kind,
            model=self.model_name,
            constrained=constraint is not None,
            extra={"usage_reported": bool(usage), "structured_form":
                   None if constraint is None else self._form_of(constraint)},
        )

    def _form_of(self, constraint: Constraint) -> str:
        if isinstance(constraint, GrammarConstraint):
            return "grammar"
        return self.structured_form or STRUCTURED_FORMS[0]

    @staticmethod
    def _read_stream(stream: Any, start: float, limit: float, timed_out: Any
                     ) -> tuple[str, float | None, dict[str, Any], str, int]:
        """Text, time to first token [s], usage, finish reason and content chunks."""
        pieces: list[str] = []
        ttft: float | None = None
        usage: dict[str, Any] = {}
        finish = ""
        deadline = start + limit
        try:
            for chunk in stream:
                now = time.perf_counter()
                if now > deadline:
                    raise timed_out()
                if chunk.usage is not None:
                    usage = chunk.usage.model_dump()
                for choice in chunk.choices or ():
                    delta = choice.delta.content if choice.delta is not None else None
                    if delta:
                        if ttft is None:
                            ttft = now - start
                        pieces.append(delta)
                    finish = choice.finish_reason or finish
        finally:
            stream.close()
        return "".join(pieces), ttft, usage, finish, len(pieces)

    def _read_reply(self, reply: Any) -> tuple[str, float | None, dict[str, Any], str, int]:
        if not reply.choices:
            raise BackendResponseError(f"{self.base_url} answered without choices")
        choice = reply.choices[0]
        text = choice.message.content if choice.message is not None else None
        if not isinstance(text, str):
            raise BackendResponseError(f"{self.base_url} answered without message content")
        usage = reply.usage.model_dump() if reply.usage is not None else {}
        return text, None, usage, choice.finish_reason or "", 0


def _schema_name(name: str) -> str:
    cleaned = "".join(c if c.isalnum() or c in "_-" else "_" for c in name)
    return cleaned[:64] or "output"
