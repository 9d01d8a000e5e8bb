"""Supervised LoRA fine-tuning (peft) with a plain torch loop: seeded, checkpointed, resumable.

The loss is the answer tokens' cross-entropy only (the prompt is context). A checkpoint holds
the LoRA weights, the optimizer and scheduler state, the step and the shuffled order, so a run
continues where it stopped and ends with the same weights as an uninterrupted run.
"""

from __future__ import annotations

import json
import logging
import math
import random
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from .base import BaseModel
from .data import TrainExample

__all__ = ["Recipe", "TrainResult", "encode_examples", "train_lora", "TARGET_MODULES"]

log = logging.getLogger(__name__)

TARGET_MODULES = ("q_proj", "k_proj", "v_proj", "o_proj", "gate_proj", "up_proj", "down_proj")
CHECKPOINT_NAME = "checkpoint.pt"


@dataclass
class Recipe:
    """Everything that determines a training run (written into the adapter's metadata)."""

    task: str = "judge"
    seed: int = 0
    rank: int = 16
    alpha: float = 32.0
    dropout: float = 0.0
    learning_rate: float = 3e-4
    warmup_steps: int = 10
    batch_size: int = 8
    epochs: float = 1.0
    steps: int | None = None  # overrides epochs when given
    max_tokens: int = 512  # longer examples are left out
    windows_per_seed: int = 60
    hints_share: float = 0.5
    per_class: int | None = None  # judge: at most this many examples per class and behaviour
    draws: int = 2  # judge: wordings drawn per window and behaviour
    target_modules: tuple[str, ...] = TARGET_MODULES
    top_layers: int | None = None  # LoRA on the last N blocks only (no backward below them)
    time_budget_s: float | None = None  # stop after this much optimisation time (steps kept)

    def to_json(self) -> dict[str, Any]:
        data = asdict(self)
        data["target_modules"] = list(self.target_modules)
        return data


@dataclass
class TrainResult:
    """What a run did."""

    losses: list[float] = field(default_factory=list)  # per step, mean answer-token loss
    steps: int = 0
    examples: int = 0
    tokens: int = 0  # trained tokens (prompt + answer, all steps)
    train_s: float = 0.0  # [s] wall time of the optimisation steps (this process)
    resumed_from: int = 0

    @property
    def loss(self) -> float:
        """Mean loss over the last tenth of the steps (at least one)."""
        if not self.losses:
            return math.nan
        tail = self.losses[-max(1, len(self.losses) // 10):]
        return sum(tail) / len(tail)


def encode_examples(base: BaseModel, examples: Sequence[TrainExample], max_tokens: int
                    ) -> list[tuple[list[int], int]]:
    """(token ids, answer start) of every example that fits ``max_tokens``."""
    out = []
    for example in examples:
        prompt = base.prompt_ids(example.messages)
        ids = prompt + base.answer_ids(example.answer)
        if len(ids) <= max_tokens:
            out.append((ids, len(prompt)))
    dropped = len(examples) - len(out)
    if dropped:
        log.warning("left out %d of %d examples longer than %d tokens", dropped, len(examples),
                    max_tokens)
    if not out:
        raise ValueError(f"every example is longer than max_tokens={max_tokens}")
    return out


def _batch(items: Sequence[tuple[list[int], int]], pad_id: int) -> dict[str, Any]:
    import torch

    width = max(len(ids) for ids, _ in items)
    input_ids = torch.full((len(items), width), pad_id, dtype=torch.long)
    labels = torch.full((len(items), width), -100, dtype=torch.long)
    mask = torch.zeros((len(items), width), dtype=torch.long)
    for row, (ids, start) in enumerate(items):
        input_ids[row, : len(ids)] = torch.tensor(ids)
        labels[row, start: len(ids)] = torch.tensor(ids[start:])
        mask[row, : len(ids)] = 1
    return {"input_ids": input_ids, "attention_mask": mask, "labels": labels}


def _answer_loss(model: Any, batch: dict[str, Any]) -> Any:
    """Mean cross-entropy of the answer tokens; the vocabulary projection runs on the answer
    positions only (the prompt's logits are never needed, and they are most of the memory)."""
    import torch

    inner = model.get_base_model()
    hidden = inner.model(input_ids=batch["input_ids"],
                         attention_mask=batch["attention_mask"]).last_hidden_state
    targets = batch["labels"][:, 1:]
    keep = targets != -100
    logits = inner.lm_head(hidden[:, :-1][keep])
    return torch.nn.functional.cross_entropy(logits.float(), targets[keep])


def _order(n: int, total_steps: int, batch_size: int, seed: int,
           lengths: Sequence[int] | None = None) -> list[list[int]]:
    """Batches of example indices for every step: reshuffled each epoch, by seed."""
    rng = random.Random(seed)
    batches: list[list[int]] = []
    while len(batches) < total_steps:
        order = list(range(n))
        rng.shuffle(order)
        if lengths is not None:
            # similar lengths share a batch (less padding): sort within chunks of 16 batches
            chunk = 16 * batch_size
            order = [i for c in range(0, n, chunk)
                     for i in sorted(order[c: c + chunk], key=lambda j: lengths[j])]
        epoch = [order[i: i + batch_size]
                 for i in range(0, n - batch_size + 1 if n >= batch_size else 1, batch_size)]
        rng.shuffle(epoch)
        batches.extend(epoch[: total_steps - len(batches)])
    return batches


def train_lora(
    base: BaseModel,
    encoded: Sequence[tuple[list[int], int]],
    recipe: Recipe,
    *,
    checkpoint_dir: Path | None = None,
    save_every: int = 25,
    device: str = "cpu",
    progress: Callable[[int, float], None] | None = None,
) -> tuple[Any, TrainResult]:
    """Fine-tune LoRA adapters on ``encoded``; returns the peft model and the result.

    With ``checkpoint_dir`` holding a checkpoint of the same recipe, training resumes from it.
    """
    import torch
    from peft import (
        LoraConfig,
        get_peft_model,
        get_peft_model_state_dict,
        set_peft_model_state_dict,
    )

    random.seed(recipe.seed)
    torch.manual_seed(recipe.seed)
    blocks = int(base.config["num_hidden_layers"])
    layers = None if recipe.top_layers is None else list(
        range(max(0, blocks - recipe.top_layers), blocks))
    config = LoraConfig(r=recipe.rank, lora_alpha=recipe.alpha, lora_dropout=recipe.dropout,
                        target_modules=list(recipe.target_modules), bias="none",
                        layers_to_transform=layers, task_type="CAUSAL_LM")
    model = get_peft_model(base.model, config)
    model.train()
    n = len(encoded)
    steps_per_epoch = max(1, n // recipe.batch_size)
    total = recipe.steps if recipe.steps is not None else max(
        1, round(recipe.epochs * steps_per_epoch))
    batches = _order(n, total, recipe.batch_size, recipe.seed, [len(ids) for ids, _ in encoded])
    params = [p for p in model.parameters() if p.requires_grad]
    optimizer = torch.optim.AdamW(params, lr=recipe.learning_rate, weight_decay=0.0)

    def schedule(step: int) -> float:
        if step < recipe.warmup_steps:
            return (step + 1) / recipe.warmup_steps
        return max(0.0, (total - step) / max(1, total - recipe.warmup_steps))

    scheduler = torch.optim.lr_scheduler.LambdaLR(optimizer, schedule)
    result = TrainResult(examples=n)
    start_step = 0
    recipe_key = json.dumps({**recipe.to_json(), "examples": n, "total": total}, sort_keys=True)
    ckpt = checkpoint_dir / CHECKPOINT_NAME if checkpoint_dir is not None else None
    if ckpt is not None and ckpt.is_file():
        state = torch.load(ckpt, map_location=device, weights_only=False)
        if state.get("recipe") == recipe_key:
            set_peft_model_state_dict(model, state["lora"])
            optimizer.load_state_dict(state["optimizer"])
            scheduler.load_state_dict(state["scheduler"])
            torch.set_rng_state(state["torch_rng"])
            start_step = int(state["step"])
            result.losses = list(state["losses"])
            result.tokens = int(state["tokens"])
            result.resumed_from = start_step
            log.info("resuming from step %d of %d (%s)", start_step, total, ckpt)
        else:
            log.warning("ignoring checkpoint %s: it was made by another recipe", ckpt)
    pad_id = base.eos_id
    started = time.perf_counter()
    for step in range(start_step, total):
        batch = {k: v.to(device) for k, v in _batch([encoded[i] for i in batches[step]],
                                                     pad_id).items()}
        loss = _answer_loss(model, batch)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(params, 1.0)
        optimizer.step()
        scheduler.step()
        value = float(loss.detach())
        result.losses.append(value)
        result.tokens += int(batch["attention_mask"].sum())
        if progress is not None:
            progress(step + 1, value)
        done = step + 1
        over = (recipe.time_budget_s is not None
                and time.perf_counter() - started >= recipe.time_budget_s)
        if ckpt is not None and (done % save_every == 0 or done == total or over):
            ckpt.parent.mkdir(parents=True, exist_ok=True)
            tmp = ckpt.with_suffix(".tmp")
            torch.save({
                "recipe": recipe_key, "step": done, "losses": result.losses,
                "tokens": result.tokens, "lora": get_peft_model_state_dict(model),
                "optimizer": optimizer.state_dict(), "scheduler": scheduler.state_dict(),
                "torch_rng": torch.get_rng_state(),
            }, tmp)
            tmp.replace(ckpt)
        if over and done < total:
            log.warning("time budget of %.0f s used up after %d of %d steps; stopping",
                        recipe.time_budget_s, done, total)
            break
    result.train_s = time.perf_counter() - started
    result.steps = len(result.losses)  # all steps of the run (resumed ones included)
    model.eval()
    return model, result
