"""``policyllm train``: LoRA fine-tuning of the deployed model (a thin call into the library)."""

from __future__ import annotations

import logging
import math
from pathlib import Path
from typing import Annotated

import typer

from .common import (
    AdapterOpt,
    JsonOpt,
    ModelOpt,
    ProfileOpt,
    RagOpt,
    console,
    err_console,
    fail,
    load_profile_or_exit,
    progress_bar,
    write_json,
)
from .sweep import RayOpt, WorkersOpt, train_sweep


def train_command(
    out: Annotated[Path, typer.Option("--out", help="adapter GGUF to write")],
    task: Annotated[str, typer.Option("--task", help="compile | judge | tune")] = "judge",
    base: Annotated[str | None, typer.Option(
        "--base", help="'builtin' (default), a GGUF path or a Hugging Face model folder")] = None,
    seed: Annotated[int, typer.Option("--seed", help="seed of data order, init and hints")] = 0,
    steps: Annotated[int | None, typer.Option("--steps", min=1,
                                              help="optimizer steps (overrides --epochs)")] = None,
    epochs: Annotated[float, typer.Option("--epochs", min=0.01, help="passes over the data")
                      ] = 1.0,
    batch_size: Annotated[int, typer.Option("--batch-size", min=1)] = 8,
    rank: Annotated[int, typer.Option("--rank", min=1, max=256, help="LoRA rank")] = 16,
    learning_rate: Annotated[float, typer.Option("--lr", min=1e-6, max=1.0)] = 3e-4,
    windows: Annotated[int, typer.Option(
        "--windows", min=1, help="judge: simulator windows per training seed (4 seeds)")] = 60,
    top_layers: Annotated[int | None, typer.Option(
        "--top-layers", min=1, help="LoRA on the last N blocks only (faster; default: all)")
    ] = None,
    hints_share: Annotated[float, typer.Option(
        "--hints-share", min=0.0, max=1.0, help="judge: share of examples with RAG hints")
    ] = 0.5,
    per_class: Annotated[int | None, typer.Option(
        "--per-class", min=1, help="judge: at most N adhering and N not-adhering examples per "
        "behaviour (default: as many as the rarer class has)")] = None,
    draws: Annotated[int, typer.Option(
        "--draws", min=1, help="judge: wordings drawn per window and behaviour")] = 2,
    warmup: Annotated[int, typer.Option("--warmup", min=0, help="warm-up steps")] = 10,
    max_tokens: Annotated[int, typer.Option("--max-tokens", min=32,
                                            help="leave out longer examples")] = 512,
    time_budget: Annotated[float | None, typer.Option(
        "--time-budget", min=1.0, help="[s] stop optimising after this long (the steps done "
        "are recorded; --steps N repeats the run exactly)")] = None,
    key_weight: Annotated[float, typer.Option(
        "--key-weight", min=0.0, help="judge: loss weight of the decision token (true/false) "
        "against 1 for every other answer token")] = 1.0,
    device: Annotated[str, typer.Option("--device", help="cpu | cuda")] = "cpu",
    merge: Annotated[bool, typer.Option("--merge/--no-merge",
                                        help="also write a merged f16 GGUF")] = False,
    checkpoints: Annotated[Path | None, typer.Option(
        "--checkpoints", help="checkpoint directory (default: OUT.ckpt/); a run resumes "
        "from it")] = None,
    sweep: Annotated[Path | None, typer.Option(
        "--sweep", help="a hyperparameter sweep YAML (rank, learning_rate, epochs or steps "
        "lists); the best adapter on the dev split is written to --out")] = None,
    workers: WorkersOpt = 1,
    ray: RayOpt = None,
    profile: ProfileOpt = None,
    json_out: JsonOpt = None,
) -> None:
    """Fine-tune LoRA adapters for one job of the model; writes a llama.cpp adapter GGUF.
    With --sweep or --ray: a small sweep (default rank 8, 16 x lr 1e-4, 3e-4) as parallel
    trials, keeping the adapter that is best on the dev split."""
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    from ..train.data import TASKS
    from ..train.lora import Recipe
    from ..train.run import run_training

    if task not in TASKS:
        raise fail(f"--task must be one of {', '.join(TASKS)}, got {task!r}")
    if device not in ("cpu", "cuda"):
        raise fail(f"--device must be cpu or cuda, got {device!r}")
    if device == "cuda":
        import torch

        if not torch.cuda.is_available():
            raise fail("--device cuda: torch sees no CUDA device")
    if out.suffix != ".gguf":
        raise fail(f"--out must end in .gguf, got {out}")
    loaded = load_profile_or_exit(profile)
    recipe = Recipe(task=task, seed=seed, rank=rank, alpha=2.0 * rank,
                    learning_rate=learning_rate, batch_size=batch_size, epochs=epochs,
                    steps=steps, max_tokens=max_tokens, windows_per_seed=windows,
                    top_layers=top_layers, hints_share=hints_share, warmup_steps=warmup,
                    per_class=per_class, draws=draws, time_budget_s=time_budget,
                    key_weight=key_weight)
    logging.getLogger("transformers").setLevel(logging.ERROR)
    if sweep is not None or ray is not None:  # policyllm.train.sweep, on the scale runner
        train_sweep(loaded, out, recipe, sweep, base=base, device=device, workers=workers,
                    ray=ray, json_out=json_out)
        return
    bar = Progress(TextColumn("[progress.description]{task.description}"), BarColumn(),
                   MofNCompleteColumn(), TextColumn("loss {task.fields[loss]}"),
                   TimeElapsedColumn(), TimeRemainingColumn(), console=err_console)
    state: dict[str, int] = {}

    def on_phase(text: str) -> None:
        err_console.print(f"[cyan]{text}[/cyan]", highlight=False)

    def on_step(step: int, total: int, loss: float, key_loss: float) -> None:
        if "task" not in state:
            state["task"] = bar.add_task("training", total=total, completed=step - 1,
                                         loss="-")
        bar.update(state["task"], completed=step, loss=f"{loss:.4f}")
        if not err_console.is_terminal:  # a log file sees the bar only at the end
            decision = "" if math.isnan(key_loss) else f" decision-token loss {key_loss:.4f}"
            err_console.print(f"step {step}/{total} loss {loss:.4f}{decision}",
                              highlight=False)

    try:
        with bar:
            run = run_training(loaded, out, recipe, base=base, device=device, merge=merge,
                               checkpoint_dir=checkpoints or out.with_suffix(".ckpt"),
                               on_phase=on_phase, progress=on_step)
    except NotImplementedError as exc:
        raise fail(str(exc)) from None
    except (FileNotFoundError, ValueError) as exc:
        raise fail(str(exc)) from None
    data = run.to_json()
    console.print(
        f"{run.result.steps} steps on {run.result.examples} examples in "
        f"{run.result.train_s:.0f} s; loss {data['first_loss']} -> {data['loss']} "
        f"(decision token {data['decision_loss']}); "
        f"adapter {run.adapter} ({run.adapter_bytes / 1e6:.2f} MB)"
        + (f"; merged {run.merged} ({run.merged_bytes / 1e6:.1f} MB)" if run.merged else "")
        + f"; loss curve {run.loss_png}; peak RSS {run.peak_rss_mb:.0f} MB",
        highlight=False, soft_wrap=True,
    )
    write_json(json_out, data)


def eval_judge_command(
    instructions: Annotated[str, typer.Option(
        "--instructions", help="paper: the paper's eight sentences; test: the wording "
        "generator's locked test families")] = "paper",
    per_class: Annotated[int, typer.Option(
        "--per-class", min=1, help="adhering and not-adhering windows per behaviour")] = 6,
    rag: RagOpt = None,
    model: ModelOpt = None,
    adapter: AdapterOpt = None,
    profile: ProfileOpt = None,
    json_out: JsonOpt = None,
) -> None:
    """llm-mode judge accuracy (plain and balanced) on the locked, balanced evaluation windows
    (hairpin track, seed 0: never trained on), with latency, tokens/s and tokens per answer."""
    from ..llm import LLMError, make_backend
    from ..stages.decision import DecisionStage
    from ..train.evaluate import RecordingBackend, eval_items, evaluate_judge

    if instructions not in ("paper", "test"):
        raise fail(f"--instructions must be paper or test, got {instructions!r}")
    loaded = load_profile_or_exit(profile, None, model, adapter)
    items = eval_items(instructions, per_class=per_class)
    backend = RecordingBackend(make_backend(loaded.backend))
    stage = DecisionStage(loaded, backend, mode="llm", rag=rag, cache_dir=False)
    try:
        with progress_bar() as bar:
            task = bar.add_task("llm judgements", total=len(items))
            report = evaluate_judge(stage, backend, items, instructions=instructions,
                                    adapter=loaded.backend.adapter,
                                    progress=lambda k: bar.advance(task, k))
    except LLMError as exc:
        raise fail(f"model failed: {exc}") from None
    data = report.to_json()
    console.print(
        f"{data['judgements']} judgements ({instructions}, rag {'on' if stage.rag else 'off'}"
        f", adapter {data['adapter']}): accuracy {data['overall']}, balanced "
        f"{data['balanced_accuracy']} (recall adhering {data['recall_adhering']}, not adhering "
        f"{data['recall_not_adhering']}); per call p50 {data['latency_ms_p50']} ms, "
        f"{data['tokens_per_s_p50']} tokens/s, {data['tokens_per_answer_p50']} tokens per "
        f"answer, {data['prompt_tokens_p50']} prompt tokens", highlight=False, soft_wrap=True)
    for name, row in data["behaviours"].items():
        console.print(f"  {name}: accuracy {row['accuracy']}, balanced "
                      f"{row['balanced_accuracy']} (n {row['n']})", highlight=False)
    write_json(json_out, data)


def eval_tune_choice_command(
    split: Annotated[str, typer.Option("--split", help="wordings: train, dev or test")] = "test",
    limit: Annotated[int | None, typer.Option("--limit", min=1,
                                              help="at most N wordings (every k-th)")] = None,
    model: ModelOpt = None,
    adapter: AdapterOpt = None,
    profile: ProfileOpt = None,
    json_out: JsonOpt = None,
) -> None:
    """How often the tuner's model call picks the MPC memory a generated wording names."""
    from ..llm import make_backend
    from ..rag import EmbedderUnavailable
    from ..rag.store import MemoryStore
    from ..stages.tuner import TunerStage
    from ..train.evaluate import evaluate_tune_choice
    from ..wordings import generate_wordings

    if split not in ("train", "dev", "test"):
        raise fail(f"--split must be train, dev or test, got {split!r}")
    loaded = load_profile_or_exit(profile, None, model, adapter)
    wordings = [w for w in generate_wordings(splits=(split,)) if w.memory is not None]
    if limit is not None and limit < len(wordings):
        wordings = wordings[:: max(1, len(wordings) // limit)][:limit]
    try:
        memories = MemoryStore.from_settings(loaded.memories, loaded.parameters)
    except EmbedderUnavailable as exc:
        raise fail(f"embedder unavailable: {exc}") from None
    stage = TunerStage(loaded.parameters, make_backend(loaded.backend), settings=loaded.tuner,
                       memories=memories)
    with progress_bar() as bar:
        task = bar.add_task("tuner proposals", total=len(wordings))
        report = evaluate_tune_choice(stage, wordings, split=split,
                                      adapter=loaded.backend.adapter,
                                      progress=lambda k: bar.advance(task, k))
    data = report.to_json()
    console.print(f"{split}: the model picked the right memory in {data['correct']} of "
                  f"{data['asked']} calls ({data['choice_accuracy']}); {data['skipped']} "
                  f"settled without the model or not offered; {data['errors']} errors; p50 "
                  f"{data['latency_ms_p50']} ms", highlight=False, soft_wrap=True)
    write_json(json_out, data)


def register(app: typer.Typer, groups: dict[str, typer.Typer]) -> None:
    app.command("train")(train_command)
    groups["eval"].command("judge")(eval_judge_command)
    groups["eval"].command("tune-choice")(eval_tune_choice_command)
