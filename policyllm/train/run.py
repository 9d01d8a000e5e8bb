"""One training run end to end: examples -> LoRA -> adapter GGUF (+ merged f16) + loss curve."""

from __future__ import annotations

import json
import math
import resource
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..spec import Profile
from .lora import Recipe, TrainResult

__all__ = ["TrainRun", "run_training", "plot_losses"]


@dataclass
class TrainRun:
    """What ``run_training`` produced (``to_json`` has the contract keys)."""

    adapter: Path
    adapter_bytes: int
    result: TrainResult
    recipe: Recipe
    base: str
    merged: Path | None = None
    merged_bytes: int | None = None
    loss_png: Path | None = None
    timings_s: dict[str, float] = field(default_factory=dict)
    peak_rss_mb: float = 0.0
    model: Any = None  # the trained peft model (in memory only)
    loaded: Any = None  # the BaseModel it wraps (tokenization, source)

    def to_json(self) -> dict[str, Any]:
        return {
            "loss": round(self.result.loss, 5),
            "first_loss": round(self.result.losses[0], 5) if self.result.losses else None,
            "train_s": round(self.result.train_s, 1),
            "adapter_bytes": self.adapter_bytes,
            "adapter": str(self.adapter),
            "merged": None if self.merged is None else str(self.merged),
            "merged_bytes": self.merged_bytes,
            "loss_png": None if self.loss_png is None else str(self.loss_png),
            "steps": self.result.steps,
            "examples": self.result.examples,
            "tokens": self.result.tokens,
            "resumed_from": self.result.resumed_from,
            "base": self.base,
            "recipe": self.recipe.to_json(),
            "timings_s": {k: round(v, 1) for k, v in self.timings_s.items()},
            "peak_rss_mb": round(self.peak_rss_mb, 1),
            "losses": [round(v, 5) for v in self.result.losses],
            "decision_loss": _rounded(self.result.key_loss),
            "decision_losses": [_rounded(v) for v in self.result.key_losses],
            "decision_accuracy": [_rounded(v) for v in self.result.key_accuracy],
        }


def _rounded(value: float) -> float | None:
    """``value`` to 5 decimals; None for nan (JSON has no nan)."""
    return None if math.isnan(value) else round(value, 5)


def plot_losses(losses: list[float], path: Path, title: str,
                key_losses: list[float] | None = None) -> Path:
    """Loss per step and its running mean (and the decision token's loss), as a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.5))
    steps = list(range(1, len(losses) + 1))
    ax.plot(steps, losses, lw=0.8, alpha=0.5, label="step")
    window = max(1, len(losses) // 20)
    smooth = [sum(losses[max(0, i - window + 1): i + 1]) / len(losses[max(0, i - window + 1):
                                                                       i + 1])
              for i in range(len(losses))]
    ax.plot(steps, smooth, lw=1.6, label=f"mean of {window}")
    if key_losses and not all(math.isnan(v) for v in key_losses):
        ax.plot(steps, key_losses, lw=0.8, label="decision token")
    ax.set_xlabel("step")
    ax.set_ylabel("answer-token loss")
    ax.set_yscale("log")
    ax.set_title(title)
    ax.legend()
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def run_training(
    profile: Profile,
    out: Path,
    recipe: Recipe,
    *,
    base: str | None = None,
    device: str = "cpu",
    merge: bool = False,
    checkpoint_dir: Path | None = None,
    examples: list[Any] | None = None,
    on_phase: Callable[[str], None] | None = None,
    progress: Callable[[int, int, float, float], None] | None = None,
) -> TrainRun:
    """Build the task's examples (or take ``examples``), fine-tune, export next to ``out``.

    ``progress(step, total, loss, decision-token loss)`` after every step."""
    import torch

    from .base import load_base
    from .data import build_examples
    from .export import lora_tensors, write_adapter_gguf, write_merged_gguf
    from .lora import encode_examples, key_positions, train_lora

    def phase(text: str) -> None:
        if on_phase is not None:
            on_phase(text)

    torch.manual_seed(recipe.seed)
    timings: dict[str, float] = {}
    start = time.perf_counter()
    phase("loading the base model")
    loaded = load_base(base, device)
    timings["load_s"] = time.perf_counter() - start
    start = time.perf_counter()
    if examples is None:
        phase(f"building {recipe.task} examples")
        examples = build_examples(recipe.task, profile, windows_per_seed=recipe.windows_per_seed,
                                  hints_share=recipe.hints_share, seed=recipe.seed,
                                  per_class=recipe.per_class, draws=recipe.draws)
    encoded = encode_examples(loaded, examples, recipe.max_tokens)
    timings["data_s"] = time.perf_counter() - start
    phase(f"training on {len(encoded)} examples")
    steps_per_epoch = max(1, len(encoded) // recipe.batch_size)
    total = recipe.steps if recipe.steps is not None else max(
        1, round(recipe.epochs * steps_per_epoch))
    model, result = train_lora(
        loaded, encoded, recipe, checkpoint_dir=checkpoint_dir, device=device,
        keys=key_positions(loaded, recipe.task, encoded),
        progress=None if progress is None else (
            lambda step, loss, key: progress(step, total, loss, key)),
    )
    timings["train_s"] = result.train_s
    start = time.perf_counter()
    phase("exporting the adapter")
    from peft import get_peft_model_state_dict

    tensors = lora_tensors(get_peft_model_state_dict(model), loaded.arch, loaded.config)
    meta = {**recipe.to_json(), "base": loaded.source,
            "base_file": None if loaded.gguf_path is None else loaded.gguf_path.name,
            "examples": result.examples, "steps_done": result.steps,
            "final_loss": round(result.loss, 5),
            "final_decision_loss": _rounded(result.key_loss),
            "train_s": round(result.train_s, 1)}
    size = write_adapter_gguf(out, tensors, loaded.arch, recipe.alpha, meta)
    run = TrainRun(adapter=out, adapter_bytes=size, result=result, recipe=recipe,
                   base=loaded.source, model=model, loaded=loaded)
    out.with_suffix(".recipe.json").write_text(json.dumps(meta, indent=2) + "\n",
                                               encoding="utf-8")
    if merge:
        if loaded.gguf_path is None:
            raise ValueError("--merge needs a GGUF base (it merges into that file)")
        phase("writing the merged f16 GGUF")
        merged = out.with_name(out.stem + ".merged-f16.gguf")
        run.merged_bytes = write_merged_gguf(loaded.gguf_path, merged, tensors,
                                             recipe.alpha / recipe.rank, meta)
        run.merged = merged
    timings["export_s"] = time.perf_counter() - start
    run.loss_png = plot_losses(result.losses, out.with_suffix(".loss.png"),
                               f"{recipe.task} LoRA r={recipe.rank} on {Path(loaded.source).name}",
                               result.key_losses)
    run.timings_s = timings
    run.peak_rss_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    return run
