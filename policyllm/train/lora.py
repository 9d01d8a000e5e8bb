"""Supervised LoRA fine-tuning (peft) with a plain torch loop: seeded, checkpointed, resumable.

The loss is the answer tokens' cross-entropy only (the prompt is context). A judge answer's
one informative token is its decision (``true``/``false`` after ``{"adhering":``); the rest of
the answer follows from it or from the prompt, is learnt within a few steps and then hides
the decision in the mean. So the decision token's loss and accuracy are tracked per step, and
``Recipe.key_weight`` weights it in the loss (1: a plain token mean). A checkpoint holds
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

__all__ = ["Recipe", "TrainResult", "encode_examples", "key_positions", "train_lora",
           "TARGET_MODULES", "KEY_PREFIXES"]

log = logging.getLogger(__name__)

TARGET_MODULES = ("q_proj", "k_proj", "v_proj", "o_proj", "gate_proj", "up_proj", "down_proj")
CHECKPOINT_NAME = "checkpoint.pt"
KEY_PREFIXES: dict[str, str] = {"judge": '{"adhering":'}
"""Per task: the answer text before its decision token (the token ``key_weight`` weights)."""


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
    key_weight: float = 1.0  # loss weight of the decision token vs 1 for other answer tokens

    def to_json(self) -> dict[str, Any]:
        data = asdict(self)
        data["target_modules"] = list(self.target_modules)
        return data


@dataclass
class TrainResult:
    """What a run did."""

    losses: list[float] = field(default_factory=list)  # per step, mean answer-token loss
    key_losses: list[float] = field(default_factory=list)  # per step, decision-token loss
    key_accuracy: list[float] = field(default_factory=list)  # per step, decision argmax right
    steps: int = 0
    examples: int = 0
    tokens: int = 0  # trained tokens (prompt + answer, all steps)
    train_s: float = 0.0  # [s] wall time of the optimisation steps (this process)
    resumed_from: int = 0

    @staticmethod
    def _tail(values: Sequence[float]) -> float:
        kept = [v for v in values[-max(1, len(values) // 10):] if not math.isnan(v)]
        return sum(kept) / len(kept) if kept else math.nan

    @property
    def loss(self) -> float:
        """Mean loss over the last tenth of the steps (at least one)."""
        return self._tail(self.losses)

    @property
    def key_loss(self) -> float:
        """Mean decision-token loss over the last tenth of the steps (nan: no decision)."""
        return self._tail(self.key_losses)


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


def key_positions(base: BaseModel, task: str, encoded: Sequence[tuple[list[int], int]]
                  ) -> list[int | None]:
    """Index of each example's decision token in its ids (None: the task has none, or the
    answer does not start with the task's key prefix as tokenized on its own)."""
    prefix = KEY_PREFIXES.get(task)
    if prefix is None:
        return [None] * len(encoded)
    head = base.answer_ids(prefix)[:-1]  # without end-of-generation
    out: list[int | None] = []
    for ids, start in encoded:
        at = start + len(head)
        out.append(at if at < len(ids) and ids[start:at] == head else None)
    missing = out.count(None)
    if missing:
        log.warning("%d of %d %s answers do not start with %r as its own tokens; their "
                    "decision token is not weighted", missing, len(out), task, prefix)
    return out


def _batch(items: Sequence[tuple[list[int], int]], pad_id: int,
           keys: Sequence[int | None] | None = None, key_weight: float = 1.0
           ) -> dict[str, Any]:
    import torch

    width = max(len(ids) for ids, _ in items)
    input_ids = torch.full((len(items), width), pad_id, dtype=torch.long)
    labels = torch.full((len(items), width), -100, dtype=torch.long)
    mask = torch.zeros((len(items), width), dtype=torch.long)
    weights = torch.zeros((len(items), width), dtype=torch.float32)
    is_key = torch.zeros((len(items), width), dtype=torch.bool)
    for row, (ids, start) in enumerate(items):
        input_ids[row, : len(ids)] = torch.tensor(ids)
        labels[row, start: len(ids)] = torch.tensor(ids[start:])
        mask[row, : len(ids)] = 1
        weights[row, start: len(ids)] = 1.0
        key = None if keys is None else keys[row]
        if key is not None:
            weights[row, key] = key_weight
            is_key[row, key] = True
    return {"input_ids": input_ids, "attention_mask": mask, "labels": labels,
            "weights": weights, "is_key": is_key}


def _answer_loss(model: Any, batch: dict[str, Any]) -> tuple[Any, float, float]:
    """(weighted mean cross-entropy of the answer tokens, decision-token loss, decision-token
    accuracy; both nan without decision tokens). The vocabulary projection runs on the answer
    positions only (the prompt's logits are never needed, and they are most of the memory)."""
    import torch

    inner = model.get_base_model()
    hidden = inner.model(input_ids=batch["input_ids"],
                         attention_mask=batch["attention_mask"]).last_hidden_state
    targets = batch["labels"][:, 1:]
    keep = targets != -100
    logits = inner.lm_head(hidden[:, :-1][keep]).float()
    losses = torch.nn.functional.cross_entropy(logits, targets[keep], reduction="none")
    weights = batch["weights"][:, 1:][keep]
    loss = (losses * weights).sum() / weights.sum()
    key = batch["is_key"][:, 1:][keep]
    if not bool(key.any()):
        return loss, math.nan, math.nan
    key_loss = float(losses[key].detach().mean())
    right = (logits[key].argmax(-1) == targets[keep][key]).float().mean()
    return loss, key_loss, float(right)


def _interleave(classes: Sequence[Sequence[int]]) -> list[int]:
    """The indices of every class, merged so that each stretch holds the classes in
    proportion to their sizes (each class keeps its own order)."""
    total = sum(len(c) for c in classes)
    taken = [0] * len(classes)
    out: list[int] = []
    for position in range(1, total + 1):
        behind = [(len(c) * position / total - taken[k], -k)
                  for k, c in enumerate(classes) if taken[k] < len(c)]
        k = -max(behind)[1]
        out.append(classes[k][taken[k]])
        taken[k] += 1
    return out


def _order(n: int, total_steps: int, batch_size: int, seed: int,
           lengths: Sequence[int] | None = None,
           classes: Sequence[Any] | None = None) -> list[list[int]]:
    """Batches of example indices for every step: reshuffled each epoch, by seed.

    ``lengths``: similar lengths share a batch (less padding; sorted within chunks of 16
    batches). ``classes``: each example's class (the judge's decision token); every batch
    then holds the classes in proportion. Without it, length sorting alone made one-class
    batches: a not-adhering answer is longer (it repeats the instruction), so its examples
    sort together, and the model was pushed to "yes" and "no" in turn instead of reading
    the window.
    """
    rng = random.Random(seed)
    groups = [list(range(n))] if classes is None else [
        [i for i in range(n) if classes[i] == c] for c in sorted(set(classes), key=repr)]
    batches: list[list[int]] = []
    while len(batches) < total_steps:
        ordered = []
        for group in groups:
            order = list(group)
            rng.shuffle(order)
            if lengths is not None:
                chunk = 16 * max(1, batch_size * len(order) // n)
                order = [i for c in range(0, len(order), chunk)
                         for i in sorted(order[c: c + chunk], key=lambda j: lengths[j])]
            ordered.append(order)
        order = _interleave(ordered)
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
    keys: Sequence[int | None] | None = None,
    progress: Callable[[int, float, float], None] | None = None,
) -> tuple[Any, TrainResult]:
    """Fine-tune LoRA adapters on ``encoded``; returns the peft model and the result.

    ``keys``: each example's decision-token index (:func:`key_positions`), weighted by
    ``recipe.key_weight`` and tracked. ``progress(step, loss, decision-token loss)``.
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
    classes = None if keys is None or all(k is None for k in keys) else [
        None if k is None else ids[k] for (ids, _), k in zip(encoded, keys, strict=True)]
    batches = _order(n, total, recipe.batch_size, recipe.seed,
                     [len(ids) for ids, _ in encoded], classes)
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
            result.key_losses = list(state.get("key_losses", []))
            result.key_accuracy = list(state.get("key_accuracy", []))
            result.tokens = int(state["tokens"])
            result.resumed_from = start_step
            log.info("resuming from step %d of %d (%s)", start_step, total, ckpt)
        else:
            log.warning("ignoring checkpoint %s: it was made by another recipe", ckpt)
    pad_id = base.eos_id
    started = time.perf_counter()
    for step in range(start_step, total):
        rows = batches[step]
        batch = {k: v.to(device) for k, v in _batch(
            [encoded[i] for i in rows], pad_id,
            None if keys is None else [keys[i] for i in rows], recipe.key_weight).items()}
        loss, key_loss, key_right = _answer_loss(model, batch)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(params, 1.0)
        optimizer.step()
        scheduler.step()
        value = float(loss.detach())
        result.losses.append(value)
        result.key_losses.append(key_loss)
        result.key_accuracy.append(key_right)
        result.tokens += int(batch["attention_mask"].sum())
        if progress is not None:
            progress(step + 1, value, key_loss)
        done = step + 1
        over = (recipe.time_budget_s is not None
                and time.perf_counter() - started >= recipe.time_budget_s)
        if ckpt is not None and (done % save_every == 0 or done == total or over):
            ckpt.parent.mkdir(parents=True, exist_ok=True)
            tmp = ckpt.with_suffix(".tmp")
            torch.save({
                "recipe": recipe_key, "step": done, "losses": result.losses,
                "key_losses": result.key_losses, "key_accuracy": result.key_accuracy,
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
