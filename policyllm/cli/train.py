"""``policyllm train``: LoRA fine-tuning of the deployed model (a thin call into the library)."""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Annotated

import typer

from .common import (
    JsonOpt,
    ProfileOpt,
    console,
    err_console,
    fail,
    load_profile_or_exit,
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
    ] = 0.0,
    warmup: Annotated[int, typer.Option("--warmup", min=0, help="warm-up steps")] = 10,
    max_tokens: Annotated[int, typer.Option("--max-tokens", min=32,
                                            help="leave out longer examples")] = 512,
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
                    top_layers=top_layers, hints_share=hints_share, warmup_steps=warmup)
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

    def on_step(step: int, total: int, loss: float) -> None:
        if "task" not in state:
            state["task"] = bar.add_task("training", total=total, completed=step - 1,
                                         loss="-")
        bar.update(state["task"], completed=step, loss=f"{loss:.4f}")
        if not err_console.is_terminal:  # a log file sees the bar only at the end
            err_console.print(f"step {step}/{total} loss {loss:.4f}", highlight=False)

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
        f"{run.result.train_s:.0f} s; loss {data['first_loss']} -> {data['loss']}; "
        f"adapter {run.adapter} ({run.adapter_bytes / 1e6:.2f} MB)"
        + (f"; merged {run.merged} ({run.merged_bytes / 1e6:.1f} MB)" if run.merged else "")
        + f"; loss curve {run.loss_png}; peak RSS {run.peak_rss_mb:.0f} MB",
        highlight=False, soft_wrap=True,
    )
    write_json(json_out, data)


def register(app: typer.Typer, groups: dict[str, typer.Typer]) -> None:
    app.command("train")(train_command)
