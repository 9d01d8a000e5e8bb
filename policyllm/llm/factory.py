"""Build the backend a profile (or --backend/--model) asks for."""

from __future__ import annotations

from collections.abc import Sequence

from ..spec import BackendSettings
from .errors import BackendUnavailable
from .packaged import PACKAGED_MODELS, packaged_model_path
from .types import Backend

__all__ = ["make_backend"]


def make_backend(settings: BackendSettings | None = None, *,
                 outputs: Sequence[str] | None = None) -> Backend:
    """The backend of ``settings`` (default: llama.cpp with the built-in model; a name of
    :data:`~policyllm.llm.packaged.PACKAGED_MODELS` runs that packaged GGUF).

    ``scripted`` replays ``outputs`` once, or cycles through the JSON list of outputs in the
    file ``settings.model``.
    """
    settings = settings or BackendSettings()
    if settings.kind == "llamacpp" and settings.model in PACKAGED_MODELS:
        # a model shipped as a package (e.g. gemma3-270m): its assembled GGUF's path
        settings = settings.model_copy(update={"model": str(packaged_model_path(settings.model))})
    if settings.kind == "llamacpp" and settings.constraint_engine == "outlines":
        from .outlines_backend import OutlinesBackend

        return OutlinesBackend(settings.model, n_ctx=settings.n_ctx, threads=settings.threads,
                               temperature=settings.temperature, seed=settings.seed,
                               timeout_s=settings.timeout_s)
    if settings.kind == "llamacpp":
        from .llamacpp import LlamaCppBackend

        return LlamaCppBackend(settings.model, n_ctx=settings.n_ctx, threads=settings.threads,
                               temperature=settings.temperature, seed=settings.seed,
                               timeout_s=settings.timeout_s, adapter=settings.adapter)
    if settings.kind == "openai":
        from .openai_backend import OpenAIBackend

        if not settings.base_url:
            raise BackendUnavailable("backend.kind openai needs backend.base_url")
        return OpenAIBackend(settings.base_url, settings.model, api_key_env=settings.api_key_env,
                             temperature=settings.temperature, seed=settings.seed,
                             timeout_s=settings.timeout_s,
                             structured_output=settings.structured_output)
    if settings.kind == "scripted":
        from .scripted import ScriptedBackend, load_script

        replies = list(outputs) if outputs is not None else None
        if replies is None:
            if settings.model == "builtin":
                raise BackendUnavailable(
                    "the scripted backend replays outputs: pass outputs=... or set --model to a "
                    "JSON file holding a list of outputs"
                )
            replies = load_script(settings.model)
        return ScriptedBackend(replies, cycle=outputs is None, model_name=settings.model,
                               timeout_s=settings.timeout_s)
    raise BackendUnavailable(f"unknown backend kind {settings.kind!r}")
