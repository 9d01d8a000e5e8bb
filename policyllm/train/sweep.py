"""A small LoRA hyperparameter sweep (rank × learning rate × epochs or steps) as parallel
trials, keeping the adapter that is best on a dev split.

Every trial is one :func:`~policyllm.train.run.run_training` of the recipe with its
hyperparameters, on the runner of :mod:`policyllm.scale` (serially, on a spawn process pool,
or on Ray actors, one trial at a time each; a failed trial is retried once, then reported).
The training examples and the dev examples are built once, before the trials:

- ``judge``: the dev windows come from their own simulator seed (:data:`DEV_WINDOW_SEED`),
  neither a training seed nor the evaluation datasets' seed 0;
- ``compile``: a seeded share (``dev_share``) of the examples is held out as dev.

A trial's score is its dev loss, the mean answer-token cross-entropy of the trained model on
the dev examples (the same loss it trained on, under teacher forcing), and the share of answer
tokens it predicts exactly. The trial with the lowest dev loss wins (the first one on a tie):
its adapter, recipe and loss curve are copied to ``OUT``; every trial's files stay under
``OUT.sweep/`` (OUT without ``.gguf``) with the table ``OUT.sweep.json``. Each trial uses ``threads`` torch threads,
whatever the worker count, so that a trial's numbers do not depend on how many run at once.
"""

from __future__ import annotations

import itertools
import json
import random
import shutil
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from functools import partial
from pathlib import Path
from typing import Annotated, Any

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from ..spec import Profile
from .lora import Recipe

__all__ = ["DEV_WINDOW_SEED", "TrainSweep", "Trial", "TrialWorker", "SweepOutcome",
           "load_train_sweep", "sweep_trials", "split_examples", "dev_scores",
           "run_train_sweep"]

DEV_WINDOW_SEED = 505  # judge dev windows; training uses TRAIN_WINDOW_SEEDS, evaluation 0


class TrainSweep(BaseModel):
    """The grid of a sweep (each a list; the trials are their product) and the dev split."""

    model_config = ConfigDict(extra="forbid")

    rank: list[Annotated[int, Field(ge=1, le=256)]] = Field(
        default_factory=lambda: [8, 16], min_length=1)
    learning_rate: list[Annotated[float, Field(ge=1e-6, le=1.0)]] = Field(
        default_factory=lambda: [1e-4, 3e-4], min_length=1)
    epochs: list[Annotated[float, Field(gt=0.0)]] | None = Field(None, min_length=1)  # None: recipe's
    steps: list[Annotated[int, Field(ge=1)]] | None = Field(None, min_length=1)  # overrides epochs
    dev_windows_per_seed: int = Field(20, ge=1, le=2000)  # judge: dev windows
    dev_share: float = Field(0.2, gt=0.0, lt=1.0)  # compile: share held out as dev
    threads: int = Field(1, ge=1, le=64)  # torch threads per trial


def load_train_sweep(path: Path) -> TrainSweep:
    """Read and validate a sweep YAML; ValueError listing every problem."""
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8")) or {}
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
        raise ValueError(f"{path}: cannot read: {exc}") from None
    if not isinstance(data, dict):
        raise ValueError(f"{path}: a train sweep is a mapping, got {type(data).__name__}")
    try:
        return TrainSweep.model_validate(data)
    except ValidationError as exc:
        problems = "; ".join(f"{'.'.join(str(p) for p in e['loc']) or '(top)'}: {e['msg']}"
                             for e in exc.errors())
        raise ValueError(f"{path}: {problems}") from None


@dataclass(frozen=True)
class Trial:
    """One training run of the sweep."""

    index: int
    recipe: Recipe


def sweep_trials(recipe: Recipe, sweep: TrainSweep) -> list[Trial]:
    """The recipe under every (rank, learning rate, epochs or steps), numbered in order;
    alpha stays ``alpha / rank`` of the recipe times the trial's rank."""
    scale = recipe.alpha / recipe.rank
    lengths: Sequence[tuple[float, int | None]] = (
        [(recipe.epochs, s) for s in sweep.steps] if sweep.steps is not None
        else [(e, None) for e in sweep.epochs] if sweep.epochs is not None
        else [(recipe.epochs, recipe.steps)])
    product = itertools.product(sweep.rank, sweep.learning_rate, lengths)
    return [Trial(n, replace(recipe, rank=rank, alpha=scale * rank, learning_rate=lr,
                             epochs=epochs, steps=steps))
            for n, (rank, lr, (epochs, steps)) in enumerate(product)]


def split_examples(profile: Profile, recipe: Recipe, sweep: TrainSweep
                   ) -> tuple[list[Any], list[Any]]:
    """(training examples, dev examples) of the recipe's task (see module)."""
    from .data import build_examples

    # the recipe's data options that build_examples takes (as run_training passes them)
    options = {name: getattr(recipe, name) for name in ("per_class", "draws")
               if hasattr(recipe, name)}
    examples = build_examples(recipe.task, profile, windows_per_seed=recipe.windows_per_seed,
                              hints_share=recipe.hints_share, seed=recipe.seed, **options)
    if recipe.task == "judge":
        dev = build_examples("judge", profile, windows_per_seed=sweep.dev_windows_per_seed,
                             seeds=(DEV_WINDOW_SEED,), hints_share=recipe.hints_share,
                             seed=recipe.seed, **options)
        return examples, dev
    order = list(range(len(examples)))
    random.Random(recipe.seed).shuffle(order)
    cut = max(1, round(sweep.dev_share * len(examples)))
    if cut >= len(examples):
        raise ValueError(f"{len(examples)} {recipe.task} examples are too few to hold out dev")
    held = set(order[:cut])
    return ([e for i, e in enumerate(examples) if i not in held],
            [e for i, e in enumerate(examples) if i in held])


def dev_scores(model: Any, base: Any, examples: Sequence[Any], max_tokens: int
               ) -> tuple[float, float]:
    """(mean answer-token loss, share of answer tokens predicted exactly) on ``examples``."""
    import torch

    from .lora import encode_examples

    encoded = encode_examples(base, examples, max_tokens)
    total_loss, tokens, exact = 0.0, 0, 0
    model.eval()
    with torch.no_grad():
        for ids, start in encoded:
            input_ids = torch.tensor([ids])
            labels = input_ids.clone()
            labels[0, :start] = -100  # the prompt is context, not scored
            out = model(input_ids=input_ids, labels=labels)
            n = len(ids) - start
            total_loss += float(out.loss) * n
            predicted = out.logits[0, start - 1:len(ids) - 1].argmax(-1)
            exact += int((predicted == input_ids[0, start:]).sum())
            tokens += n
    return total_loss / tokens, exact / tokens


class TrialWorker:
    """Runs trials: trains with :func:`run_training` and scores the adapter on dev."""

    def __init__(self, profile: Profile, trial_dir: Path, train: list[Any], dev: list[Any],
                 base: str | None = None, device: str = "cpu", threads: int = 1) -> None:
        import torch

        torch.set_num_threads(threads)
        self.profile, self.trial_dir, self.base, self.device = profile, trial_dir, base, device
        self.train, self.dev = train, dev

    def run(self, trial: Trial) -> dict[str, Any]:
        from .run import run_training

        out = self.trial_dir / f"trial-{trial.index}.gguf"
        run = run_training(self.profile, out, trial.recipe, base=self.base, device=self.device,
                           checkpoint_dir=out.with_suffix(".ckpt"), examples=self.train)
        loss, exact = dev_scores(run.model, run.loaded, self.dev, trial.recipe.max_tokens)
        recipe = trial.recipe
        return {"rank": recipe.rank, "alpha": recipe.alpha, "learning_rate": recipe.learning_rate,
                "epochs": recipe.epochs, "steps": run.result.steps,
                "train_loss": run.result.loss, "dev_loss": loss, "dev_token_accuracy": exact,
                "adapter": str(out), "adapter_bytes": run.adapter_bytes,
                "train_s": run.result.train_s, "timings_s": run.timings_s}


@dataclass
class SweepOutcome:
    """Every trial's row (``failed`` and ``error`` for a trial that failed twice), the best."""

    rows: list[dict[str, Any]]
    best: dict[str, Any]
    adapter: Path
    table: Path
    wall_s: float = 0.0
    dev_examples: int = 0
    train_examples: int = 0
    meta: dict[str, Any] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        """``policyllm train``'s keys (``loss``, ``train_s``, ``adapter_bytes``: the best
        trial's) and the sweep's."""
        return {"loss": self.best["train_loss"], "train_s": self.best["train_s"],
                "adapter_bytes": self.best["adapter_bytes"], "dev_loss": self.best["dev_loss"],
                "best": self.best, "adapter": str(self.adapter), "table": str(self.table),
                "trials": self.rows, "wall_s": round(self.wall_s, 1),
                "train_examples": self.train_examples, "dev_examples": self.dev_examples,
                **self.meta}


def run_train_sweep(profile: Profile, out: Path, recipe: Recipe, sweep: TrainSweep, *,
                    base: str | None = None, device: str = "cpu", workers: int = 1,
                    ray: str | None = None, examples: tuple[list[Any], list[Any]] | None = None,
                    runner: Callable[[list[Any], Any], list[Any]] | None = None,
                    on_phase: Callable[[str], None] | None = None) -> SweepOutcome:
    """Train every trial of ``sweep`` on ``recipe`` and copy the best adapter to ``out``.

    ``examples``: (train, dev) instead of :func:`split_examples`; ``runner``: how the trials
    run (default :func:`~policyllm.scale.run_episodes` with ``workers`` and ``ray``).
    """
    import time

    from ..scale.runner import run_episodes

    started = time.perf_counter()
    if on_phase is not None:
        on_phase(f"building {recipe.task} training and dev examples")
    train, dev = examples if examples is not None else split_examples(profile, recipe, sweep)
    trials = sweep_trials(recipe, sweep)
    trial_dir = out.with_suffix(".sweep")
    trial_dir.mkdir(parents=True, exist_ok=True)
    factory = partial(TrialWorker, profile, trial_dir, train, dev, base, device, sweep.threads)
    if on_phase is not None:
        on_phase(f"{len(trials)} trials on {len(train)} examples, dev {len(dev)}")
    outcomes = (runner(trials, factory) if runner is not None
                else run_episodes(trials, factory, workers=workers, ray=ray))
    rows = [{"trial": o.index, "failed": o.failed, "error": o.error, "attempts": o.attempts,
             **(o.row or {"rank": o.episode.recipe.rank,
                          "learning_rate": o.episode.recipe.learning_rate})}
            for o in outcomes]
    done = [r for r in rows if not r["failed"]]
    if not done:
        raise RuntimeError(f"every trial failed; first: {rows[0]['error']}")
    best = min(done, key=lambda r: (r["dev_loss"], r["trial"]))
    source = Path(best["adapter"])
    shutil.copyfile(source, out)
    for suffix in (".recipe.json", ".loss.png"):
        if source.with_suffix(suffix).is_file():
            shutil.copyfile(source.with_suffix(suffix), out.with_suffix(suffix))
    table = out.with_name(out.stem + ".sweep.json")
    outcome = SweepOutcome(rows, best, out, table, time.perf_counter() - started, len(dev),
                           len(train), {"workers": workers, "ray": ray,
                                        "sweep": sweep.model_dump(mode="json")})
    table.write_text(json.dumps(outcome.to_json(), indent=2) + "\n", encoding="utf-8")
    return outcome
