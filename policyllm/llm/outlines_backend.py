"""llama.cpp with outlines as the constraint engine (``backend: {constraint_engine: outlines}``).

The same GGUF, loaded once per process and shared with ``LlamaCppBackend``, generates through
outlines' llama-cpp-python model; outlines' logits processors hold the output:

- a lark grammar goes to ``llguidance`` (outlines' CFG backend) as written;
- a JSON schema is compiled by our schema compiler (every string and number bounded, compact)
  and handed to llguidance as lark text, so outlines holds the output to exactly the language
  llama.cpp's grammar gets. (outlines_core's own JSON schema route left numbers unbounded, so
  answers ran past ``max_tokens``; its regex route took 42 s to compile a proposal schema.)

Chat messages are rendered here with the GGUF's chat template (as the llama.cpp backend does,
so both engines read the same prompt tokens) and sent as a plain prompt; the prompt is read in
timed chunks by the llama.cpp backend first. A probe of outlines 1.3 found its chat path
(``chat_mode=True``) applying no constraint; the plain path avoids depending on it, and the
first-use self-check catches an engine that ignores the constraint. Needs ``[outlines]``.
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Sequence
from typing import Any

from .constraints import constraint_grammar
from .errors import BackendResponseError, BackendTimeout, BackendUnavailable, ConstraintUnsupported
from .lark_gbnf import grammar_to_lark
from .llamacpp import LlamaCppBackend
from .types import (
    Constraint,
    GenerationResult,
    GrammarConstraint,
    Prompt,
    as_messages,
)

__all__ = ["OutlinesBackend", "outlines_available"]

_ENGINES: dict[int, tuple[Any, dict[str, Any]]] = {}  # id(llama) -> (outlines model, backends)


def outlines_available() -> str | None:
    """None when the [outlines] extra is importable, else what is missing."""
    try:
        import llguidance  # noqa: F401
        import outlines  # noqa: F401
        import outlines_core  # noqa: F401
    except ImportError as exc:
        return f"{exc.name or exc}: pip install -e '.[outlines]'"
    return None


class OutlinesBackend:
    """A GGUF model run by llama.cpp, its output held by outlines' logits processors."""

    kind = "llamacpp"
    engine = "outlines"
    supports_grammar = True

    def __init__(self, model: str = "builtin", *, n_ctx: int = 4096, threads: int | None = None,
                 temperature: float = 0.0, seed: int = 0, timeout_s: float = 30.0) -> None:
        missing = outlines_available()
        if missing is not None:
            raise BackendUnavailable(f"constraint_engine outlines needs the [outlines] extra "
                                     f"({missing})")
        import outlines

        # the llama.cpp backend owns loading, the chat template and the model lock
        self.base = LlamaCppBackend(model, n_ctx=n_ctx, threads=threads,
                                    temperature=temperature, seed=seed, timeout_s=timeout_s)
        self.model_name = self.base.model_name
        self.n_ctx, self.threads = n_ctx, self.base.threads
        self.temperature, self.seed, self.timeout_s = temperature, seed, timeout_s
        llm = self.base._loaded.llm
        if id(llm) not in _ENGINES:
            _ENGINES[id(llm)] = (outlines.from_llamacpp(llm, chat_mode=False), {})
        self._outlines_model, self._backends = _ENGINES[id(llm)]
        self._processors: dict[str, Any] = {}

    def _engine(self, name: str) -> Any:
        if name not in self._backends:
            from outlines.backends import LLGuidanceBackend, OutlinesCoreBackend

            cls = {"llguidance": LLGuidanceBackend, "outlines_core": OutlinesCoreBackend}[name]
            with warnings.catch_warnings():  # its vocabulary scan calls a deprecated alias
                warnings.simplefilter("ignore", DeprecationWarning)
                self._backends[name] = cls(self._outlines_model)
        return self._backends[name]

    def processor_for(self, constraint: Constraint) -> Any:
        """outlines' logits processor of a constraint (built once, reset before each use)."""
        key = constraint.key
        if key not in self._processors:
            try:
                if isinstance(constraint, GrammarConstraint):
                    lark_text = constraint.lark
                else:
                    lark_text = grammar_to_lark(constraint_grammar(constraint))
                processor = self._engine("llguidance").get_cfg_logits_processor(lark_text)
            except (ValueError, RuntimeError, TypeError) as exc:
                raise ConstraintUnsupported(
                    f"outlines cannot compile {constraint.name!r}: {exc}") from exc
            self._processors[key] = processor
        processor = self._processors[key]
        processor.reset()
        return processor

    def reset_cache(self) -> None:
        """Forget the evaluated prompt, so the next call pays its full prompt time."""
        self.base.reset_cache()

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
        messages = as_messages(prompt)
        text_prompt = str(prompt) if messages is None else self.base.format_chat(messages)
        processor = self.processor_for(constraint) if constraint is not None else None
        loaded = self.base._loaded
        tokens = list(loaded.llm.tokenize(text_prompt.encode("utf-8"), add_bos=loaded.add_bos,
                                          special=True))
        n_prompt = len(tokens)
        if n_prompt + max_tokens > self.n_ctx:
            raise BackendResponseError(
                f"prompt of {n_prompt} tokens plus max_tokens={max_tokens} does not fit the "
                f"context of {self.n_ctx} tokens (backend.n_ctx)")
        start = time.perf_counter()
        if not loaded.lock.acquire(timeout=max(limit, 0.0)):
            raise self._timeout(start, limit, "waiting for the model (another call holds it)")
        pieces: list[str] = []
        chunks, ttft, finish = 0, None, "length"
        try:
            # the prompt is read in timed chunks (as the llama.cpp backend does); llama-cpp-
            # python then finds it in its cache and outlines only generates
            self.base._prefill(tokens, start, start + limit, limit)
            stream = self._outlines_model.generate_stream(
                text_prompt, processor, max_tokens=max_tokens,
                temperature=self.temperature if temperature is None else temperature,
                seed=self.seed if seed is None else seed, stop=list(stop or ()) or None)
            try:
                for piece in stream:
                    now = time.perf_counter()
                    if now - start > limit:
                        raise self._timeout(start, limit, f"after {chunks} tokens")
                    chunks += 1
                    if ttft is None:
                        ttft = now - start
                    pieces.append(piece or "")
            finally:
                stream.close()
        finally:
            loaded.lock.release()
        text = "".join(pieces)
        if chunks < max_tokens:
            finish = "stop"
        for marker in stop or ():
            if marker and marker in text:
                text, finish = text[: text.index(marker)], "stop"
        latency = time.perf_counter() - start
        return GenerationResult(
            text=text, prompt_tokens=n_prompt, output_tokens=chunks,
            ttft_s=latency if ttft is None else ttft, latency_s=latency, finish_reason=finish,
            backend=self.kind, model=self.model_name, constrained=constraint is not None,
            extra={"engine": "outlines"},
        )

    def _timeout(self, start: float, limit: float, where: str) -> BackendTimeout:
        return BackendTimeout(f"outlines over llama.cpp ({self.model_name}) ran past "
                              f"{limit:g} s {where}", time.perf_counter() - start, limit)
