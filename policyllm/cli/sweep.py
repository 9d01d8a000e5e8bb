"""``policyllm sweep SPEC.yaml``: the product of a spec's axes, run serially, on a process
pool or on Ray, into one results table (Parquet, CSV, JSON) and a summary plot."""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Annotated, Any

import typer

from .common import console, err_console, fail, progress_bar, write_json

__all__ = ["WorkersOpt", "RayOpt", "run_with_progress", "train_sweep", "register"]

WorkersOpt = Annotated[int, typer.Option(
    "--workers", min=1, help="episodes in parallel: processes, or Ray actors with --ray")]
RayOpt = Annotated[str | None, typer.Option(
    "--ray", help="run on Ray: 'local' (a new local cluster), 'auto' or ADDRESS (an existing "
                  "one); each actor loads the model and the embedder once")]


def run_with_progress(episodes: list[Any], factory: Any, workers: int, ray: str | None,
                      what: str) -> list[Any]:
    """:func:`~policyllm.scale.run_episodes` with a rich progress bar over every worker."""
    from ..scale import run_episodes

    if ray is not None and ray not in ("local", "auto") and ":" not in ray:
        raise fail(f"--ray must be local, auto or HOST:PORT, got {ray!r}")
    if ray is not None:
        try:
            import ray as _ray  # noqa: F401
        except ImportError:
            raise fail("--ray needs the [scale] extra: pip install 'policyllm[scale]'") from None
    failures = 0
    with progress_bar() as bar:
        task = bar.add_task(f"{what} ({workers} {'actor' if ray else 'worker'}"
                            f"{'s' if workers > 1 else ''})", total=len(episodes))

        def progress(outcome: Any, final: bool) -> None:
            nonlocal failures
            if final:
                bar.advance(task)
                failures += outcome.failed
                bar.update(task, description=f"{what} ({failures} failed)" if failures
                           else what)

        return run_episodes(episodes, factory, workers=workers, ray=ray, progress=progress)


def sweep_command(
    spec_path: Annotated[Path, typer.Argument(metavar="SPEC.yaml", help="sweep spec")],
    out: Annotated[Path, typer.Option("--out", help="directory of the table and plot")] =
    Path("sweep-results"),
    workers: WorkersOpt = 1,
    ray: RayOpt = None,
    limit: Annotated[int | None, typer.Option("--limit", min=1,
                                              help="run only the first N episodes")] = None,
    json_out: Annotated[Path | None, typer.Option("--json", help="write the summary here")] = None,
) -> None:
    """Run a sweep: one results table (NAME.parquet, .csv, .json) and NAME.png in --out."""
    from ..scale.sweep import (
        SweepSpecError,
        load_sweep_spec,
        plot_summary,
        results_table,
        sweep_episodes,
        worker_factory,
        write_results,
    )

    try:
        spec = load_sweep_spec(spec_path)
    except SweepSpecError as exc:
        raise fail(str(exc)) from None
    episodes = sweep_episodes(spec)[:limit]
    console.print(f"sweep {spec.name}: {len(episodes)} episodes ({len(spec.profiles)} profiles × "
                  f"{len(spec.models)} models × {len(spec.tracks)} tracks × "
                  f"{len(spec.instruction_ids())} instructions × {len(spec.seeds)} seeds)",
                  highlight=False)
    started = time.perf_counter()
    outcomes = run_with_progress(episodes, worker_factory(spec), workers, ray, "episodes")
    wall_s = time.perf_counter() - started
    rows = results_table(outcomes)
    load_by_worker: dict[str, float] = {}
    for row in rows:
        if row.get("worker"):
            load_by_worker[row["worker"]] = max(load_by_worker.get(row["worker"], 0.0),
                                                row["worker_load_s"])
    summary = {
        "name": spec.name, "episodes": len(rows), "failed": sum(r["failed"] for r in rows),
        "workers": workers, "ray": ray, "wall_s": wall_s,
        "load_average": list(os.getloadavg()),
        "worker_load_s": load_by_worker,
        "episode_s_sum": sum(r.get("episode_s") or 0.0 for r in rows),
        "spec": spec.model_dump(mode="json"),
    }
    paths = write_results(rows, out, spec.name, summary)
    plot = plot_summary(rows, out / f"{spec.name}.png",
                        f"{spec.name}: {len(rows)} episodes, {spec.seconds:g} s runs")
    for row in rows:
        if row["failed"]:
            err_console.print(f"[red]episode {row['index']} failed[/red] after "
                              f"{row['attempts']} attempts: {row['error']}", highlight=False,
                              markup=False)
    console.print(f"{len(rows)} episodes in {wall_s:.1f} s ({summary['failed']} failed); "
                  f"model/embedder loads per worker: "
                  + ", ".join(f"{v:.1f} s" for v in load_by_worker.values())
                  + f"; load average {summary['load_average'][0]:.1f}", highlight=False)
    console.print("wrote " + ", ".join(str(p) for p in [*paths.values(), plot]),
                  highlight=False)
    write_json(json_out, {**summary, "paths": {**{k: str(v) for k, v in paths.items()},
                                               "png": str(plot)}})
    if summary["failed"]:
        raise typer.Exit(1)


def train_sweep(profile: Any, out: Path, recipe: Any, sweep_path: Path | None, *,
                base: str | None, device: str, workers: int, ray: str | None,
                json_out: Path | None) -> None:
    """``policyllm train --sweep/--ray``: the trials of :mod:`policyllm.train.sweep` with a
    progress bar, a table of every trial and the best adapter in ``out``."""
    from rich.table import Table

    from ..train.sweep import TrainSweep, load_train_sweep, run_train_sweep

    try:
        sweep = load_train_sweep(sweep_path) if sweep_path is not None else TrainSweep()
    except ValueError as exc:
        raise fail(str(exc)) from None
    try:
        outcome = run_train_sweep(
            profile, out, recipe, sweep, base=base, device=device, workers=workers, ray=ray,
            runner=lambda trials, factory: run_with_progress(trials, factory, workers, ray,
                                                             "trials"),
            on_phase=lambda text: err_console.print(f"[cyan]{text}[/cyan]", highlight=False))
    except (FileNotFoundError, NotImplementedError, ValueError, RuntimeError) as exc:
        raise fail(str(exc)) from None
    table = Table(title=f"{recipe.task} LoRA sweep: best by dev loss")
    for column in ("trial", "rank", "lr", "steps", "train loss", "dev loss", "dev token acc",
                   "train s"):
        table.add_column(column, justify="right")
    for row in outcome.rows:
        if row["failed"]:
            table.add_row(str(row["trial"]), str(row["rank"]), f"{row['learning_rate']:g}",
                          "-", "-", f"failed: {row['error']}", "-", "-")
            continue
        mark = " *" if row is outcome.best else ""
        table.add_row(f"{row['trial']}{mark}", str(row["rank"]), f"{row['learning_rate']:g}",
                      str(row["steps"]), f"{row['train_loss']:.4f}", f"{row['dev_loss']:.4f}",
                      f"{100 * row['dev_token_accuracy']:.1f}%", f"{row['train_s']:.0f}")
    console.print(table)
    console.print(f"best: trial {outcome.best['trial']} -> {out}; all trials in "
                  f"{outcome.wall_s:.0f} s; table {outcome.table}", highlight=False)
    write_json(json_out, outcome.to_json())
    if any(row["failed"] for row in outcome.rows):
        raise typer.Exit(1)


def register(app: typer.Typer, groups: dict[str, typer.Typer]) -> None:
    """Add the sweep command to the app."""
    app.command("sweep")(sweep_command)
