"""Quantize a GGUF with llama.cpp's own quantizer (``llama_model_quantize``), and measure speed.

Which type is fastest depends on the CPU's kernels (Q4_0 has repacked AVX-512 kernels, K-quants
do not), so pick by measuring: :func:`measure_speed` times prompt evaluation and decoding of a
rendered decision prompt.
"""

from __future__ import annotations

import ctypes
import os
import statistics
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

__all__ = ["QUANT_TYPES", "quantize_gguf", "measure_speed", "SpeedReport"]

QUANT_TYPES: dict[str, str] = {
    "Q4_0": "LLAMA_FTYPE_MOSTLY_Q4_0",
    "Q4_1": "LLAMA_FTYPE_MOSTLY_Q4_1",
    "Q4_K_M": "LLAMA_FTYPE_MOSTLY_Q4_K_M",
    "Q5_K_M": "LLAMA_FTYPE_MOSTLY_Q5_K_M",
    "Q6_K": "LLAMA_FTYPE_MOSTLY_Q6_K",
    "Q8_0": "LLAMA_FTYPE_MOSTLY_Q8_0",
    "F16": "LLAMA_FTYPE_MOSTLY_F16",
}


def quantize_gguf(source: Path, target: Path, quant_type: str, threads: int | None = None
                  ) -> dict[str, Any]:
    """Quantize ``source`` to ``target``; returns ``bytes_in``, ``bytes_out``, ``type``,
    ``quantize_s``. A quantized source is requantized (allowed, but quality is lost twice:
    quantize from an f16 GGUF such as ``policyllm train --merge`` writes where you can)."""
    import llama_cpp

    name = quant_type.upper()
    if name not in QUANT_TYPES:
        raise ValueError(f"unknown quant type {quant_type!r}; known: {', '.join(QUANT_TYPES)}")
    if not source.is_file():
        raise FileNotFoundError(f"input GGUF not found: {source}")
    if source.resolve() == target.resolve():
        raise ValueError("the output must be another file than the input")
    target.parent.mkdir(parents=True, exist_ok=True)
    params = llama_cpp.llama_model_quantize_default_params()
    params.ftype = getattr(llama_cpp, QUANT_TYPES[name])
    params.nthread = threads or max(1, os.cpu_count() or 1)
    params.allow_requantize = True
    started = time.perf_counter()
    code = llama_cpp.llama_model_quantize(str(source).encode(), str(target).encode(),
                                          ctypes.byref(params))
    elapsed = time.perf_counter() - started
    if code != 0 or not target.is_file():
        raise RuntimeError(f"llama.cpp could not quantize {source} to {name} (code {code})")
    return {"bytes_in": source.stat().st_size, "bytes_out": target.stat().st_size,
            "type": name, "quantize_s": round(elapsed, 2)}


@dataclass
class SpeedReport:
    """Prompt evaluation and decoding speed of one GGUF (medians over the repeats)."""

    prompt_tokens: int
    prompt_tokens_per_s: float
    decode_tokens_per_s: float
    repeats: int

    def to_json(self) -> dict[str, Any]:
        return {"prompt_tokens": self.prompt_tokens,
                "prompt_tokens_per_s": round(self.prompt_tokens_per_s, 1),
                "tokens_per_s": round(self.decode_tokens_per_s, 1),
                "repeats": self.repeats}


def measure_speed(model: Path, threads: int | None = None, repeats: int = 3,
                  decode_tokens: int = 32, adapter: Path | None = None) -> SpeedReport:
    """Time a rendered decision prompt (evaluated from an empty cache) and greedy decoding."""
    import numpy as np

    from ..llm.llamacpp import LlamaCppBackend
    from ..prompts import render_decision_prompt

    backend = LlamaCppBackend(str(model), n_ctx=2048, threads=threads,
                              adapter=None if adapter is None else str(adapter))
    rng = np.random.default_rng(0)
    window = {name: [round(float(v), 2) for v in rng.uniform(0, 5, 10)]
              for name in ("s_pos", "d_pos", "s_speed", "d_speed", "d_left", "d_right")}
    messages = render_decision_prompt("Drive on the centerline", window,
                                      flags={"reversing": False, "crashed": False})
    tokens = backend._prompt_tokens(messages)
    llm = backend._loaded.llm
    prompt_rates, decode_rates = [], []
    with backend._loaded.lock:
        for _ in range(repeats):
            llm.reset()
            start = time.perf_counter()
            llm.eval(tokens)
            prompt_rates.append(len(tokens) / (time.perf_counter() - start))
            start = time.perf_counter()
            for _ in range(decode_tokens):  # one token per step, as decoding evaluates
                llm.eval([tokens[-1]])
            decode_rates.append(decode_tokens / (time.perf_counter() - start))
        llm.reset()
    return SpeedReport(len(tokens), statistics.median(prompt_rates),
                       statistics.median(decode_rates), repeats)
