"""The base model to fine-tune: the built-in GGUF, any GGUF path, or a Hugging Face folder.

A GGUF base is loaded by transformers from the GGUF file itself (its dequantization to fp32)
and its prompts are rendered and tokenized by the llama.cpp backend that runs it at drive time,
so training sees exactly the run-time tokens. A Hugging Face folder uses its tokenizer's chat
template.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..llm.types import ChatMessage

__all__ = ["BaseModel", "resolve_base", "load_base"]

log = logging.getLogger(__name__)


@dataclass
class BaseModel:
    """A loaded base: the torch model, how to tokenize prompts and answers, and its origin."""

    model: Any  # transformers PreTrainedModel
    arch: str  # transformers model_type, e.g. "llama"
    source: str  # "builtin", a GGUF path or a folder
    gguf_path: Path | None  # the GGUF file it came from (None: a Hugging Face folder)
    eos_id: int
    _backend: Any = None  # LlamaCppBackend for GGUF bases
    _tokenizer: Any = None  # Hugging Face tokenizer for folder bases
    config: dict[str, Any] = field(default_factory=dict)

    def prompt_ids(self, messages: Sequence[ChatMessage]) -> list[int]:
        """Token ids of the rendered chat prompt, generation prompt included."""
        if self._backend is not None:
            return self._backend._prompt_tokens(list(messages))
        payload = [{"role": m.role, "content": m.content} for m in messages]
        return list(self._tokenizer.apply_chat_template(payload, tokenize=True,
                                                        add_generation_prompt=True))

    def answer_ids(self, answer: str) -> list[int]:
        """Token ids of the answer (no special tokens), then end-of-generation."""
        if self._backend is not None:
            llm = self._backend._loaded.llm
            ids = list(llm.tokenize(answer.encode("utf-8"), add_bos=False, special=False))
        else:
            ids = list(self._tokenizer(answer, add_special_tokens=False)["input_ids"])
        return ids + [self.eos_id]


def resolve_base(base: str | Path | None) -> tuple[str, Path | None, Path]:
    """(source label, GGUF file or None, folder) of ``builtin``, a GGUF path or an HF folder."""
    from ..llm.llamacpp import builtin_model_path

    if base is None or str(base) == "builtin":
        path = builtin_model_path()
        return "builtin", path, path.parent
    path = Path(base).expanduser().resolve()
    if path.is_file() and path.suffix == ".gguf":
        return str(path), path, path.parent
    if path.is_dir() and (path / "config.json").is_file():
        return str(path), None, path
    raise FileNotFoundError(f"--base {base}: neither a .gguf file nor a Hugging Face model "
                            "folder (with config.json)")


def load_base(base: str | Path | None = None, device: str = "cpu") -> BaseModel:
    """Load the base model in fp32 on ``device`` with its tokenization."""
    import torch
    from transformers import AutoModelForCausalLM, AutoTokenizer

    source, gguf_path, folder = resolve_base(base)
    kwargs: dict[str, Any] = {"dtype": torch.float32}
    if gguf_path is not None:
        kwargs["gguf_file"] = gguf_path.name
    model = AutoModelForCausalLM.from_pretrained(str(folder), **kwargs).to(device)
    arch = str(model.config.model_type)
    if gguf_path is not None:
        from ..llm.llamacpp import LlamaCppBackend

        backend = LlamaCppBackend(str(gguf_path), n_ctx=2048, threads=1)
        eos = int(backend._loaded.llm.token_eos())
        return BaseModel(model=model, arch=arch, source=source, gguf_path=gguf_path,
                         eos_id=eos, _backend=backend, config=model.config.to_dict())
    tokenizer = AutoTokenizer.from_pretrained(str(folder))
    if tokenizer.chat_template is None:
        raise ValueError(f"{folder}: the tokenizer has no chat template")
    eos = tokenizer.eos_token_id
    if eos is None:
        raise ValueError(f"{folder}: the tokenizer has no end-of-sequence token")
    return BaseModel(model=model, arch=arch, source=source, gguf_path=None, eos_id=int(eos),
                     _tokenizer=tokenizer, config=model.config.to_dict())
