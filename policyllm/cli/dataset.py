"""``policyllm dataset``: its commands, each a thin call into the library."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from .common import (
    BackendOpt,
    JsonOpt,
    ModelOpt,
    ProfileOpt,
    TrackOpt,
    console,
    err_console,
    load_profile_or_exit,
    progress_bar,
    write_json,
)


def dataset_decision_command(
    out: Annotated[Path, typer.Option("--out", help="directory to write the dataset into")],
    n: Annotated[int, typer.Option("--n", min=1, max=100000, help="windows to generate")] = 240,
    seed: Annotated[int, typer.Option("--seed", help="random seed")] = 0,
    profile: ProfileOpt = None,
    track: TrackOpt = None,
    backend: BackendOpt = None,
    model: ModelOpt = None,
    json_out: JsonOpt = None,
) -> None:
    """Generate labelled decision windows in the simulator (LLMxRobot format)."""
    from ..eval.dataset import write_dataset
    from ..sim.builtin_tracks import BUILTIN_TRACKS

    load_profile_or_exit(profile, backend, model)
    if track is not None and track not in BUILTIN_TRACKS:
        err_console.print(f"[red]--track must be a built-in track[/red] "
                          f"({', '.join(BUILTIN_TRACKS)}), got {track!r}")
        raise typer.Exit(2)
    tracks = (track,) if track else tuple(BUILTIN_TRACKS)
    with progress_bar() as bar:
        task = bar.add_task("simulating", total=n)
        summary = write_dataset(out, n=n, seed=seed, tracks=tracks,
                                progress=lambda k: bar.advance(task, k))
    console.print(f"wrote {summary.windows} windows to {out} "
                  f"({', '.join(f'{k}: {v}' for k, v in summary.files.items())})",
                  highlight=False, soft_wrap=True)
    for instruction, rate in summary.positive_rate.items():
        console.print(f"  {instruction}: {100 * rate:.0f}% adhering", highlight=False)
    write_json(json_out, summary.to_json())


def dataset_wordings_command(
    out: Annotated[Path, typer.Option("--out", help="directory to write the wordings into")],
    seed: Annotated[int, typer.Option("--seed", help="random seed")] = 0,
    json_out: JsonOpt = None,
) -> None:
    """Generated instruction wordings in template families, split by family (train/dev/test)."""
    from ..wordings import write_wordings

    manifest = write_wordings(out, seed=seed)
    console.print(f"wrote {manifest['wordings']} wordings to {out}: "
                  + ", ".join(f"{k} {v} ({manifest['families'][k]} families)"
                              for k, v in manifest["counts"].items()),
                  highlight=False, soft_wrap=True)
    write_json(json_out, manifest)


def dataset_from_recording_command(
    source: Annotated[Path, typer.Argument(help="directory of recorded drives (JSON arrays)")],
    out: Annotated[Path, typer.Option("--out", help="directory to write the windows into")],
    json_out: JsonOpt = None,
) -> None:
    """Slice labelled LLMxRobot windows (0.5-2 s) out of recorded drives."""
    from ..eval.recordings import write_from_recordings
    from ..state import StateFormatError

    try:
        manifest = write_from_recordings(source, out)
    except StateFormatError as exc:
        err_console.print(f"[red]bad recordings[/red]: {exc}", highlight=False)
        raise typer.Exit(2) from None
    console.print(f"wrote {manifest['windows']} windows to {out} ("
                  + ", ".join(f"{k}: {v}" for k, v in manifest["files"].items()) + ")",
                  highlight=False, soft_wrap=True)
    write_json(json_out, manifest)


def eval_compile_command(
    split: Annotated[str, typer.Option("--split", help="train, dev or test (test: the "
                                       "locked families; measure once, tune on nothing)")] = "dev",
    rag: Annotated[bool, typer.Option("--rag/--no-rag", help="retrieval for wordings the "
                                      "slots leave open")] = True,
    limit: Annotated[int | None, typer.Option("--limit", min=1, help="at most N wordings")] = None,
    misses: Annotated[int, typer.Option("--misses", min=0, help="misses to print")] = 10,
    profile: ProfileOpt = None,
    track: TrackOpt = None,
    backend: BackendOpt = None,
    model: ModelOpt = None,
    json_out: JsonOpt = None,
) -> None:
    """Compile accuracy on generated wordings: behaviour and values, flips, unmatched."""
    from ..eval.wordings import evaluate_compile
    from ..stages.decision import DecisionStage
    from ..wordings import generate_wordings

    if split not in ("train", "dev", "test"):
        err_console.print(f"[red]--split must be train, dev or test[/red], got {split!r}")
        raise typer.Exit(2)
    loaded = load_profile_or_exit(profile, backend, model)
    wordings = generate_wordings(splits=(split,))[:limit]
    stage = DecisionStage(loaded, rag=rag, cache_dir=False)
    with progress_bar() as bar:
        task = bar.add_task(f"compiling {split} wordings", total=len(wordings))
        report = evaluate_compile(stage, wordings, split, lambda k: bar.advance(task, k))
    data = report.to_json()
    console.print(
        f"{split}: {100 * report.accuracy:.1f}% of {report.n} wordings compile right; "
        f"direction flips {report.direction_flips}, side flips {report.side_flips}; "
        f"unmatched right {report.unmatched_right}/{report.unmatched_total}; "
        f"{report.model_calls} model calls; how {data['how']}", highlight=False, soft_wrap=True)
    for miss in report.misses[:misses]:
        console.print(f"  miss [{miss['family']}] {miss['text']!r}: want {miss['want']} "
                      f"{miss['want_values']}, got {miss['got']} {miss['values']} "
                      f"({miss['how']})", highlight=False, markup=False, soft_wrap=True)
    write_json(json_out, data)


def register(app: typer.Typer, groups: dict[str, typer.Typer]) -> None:
    """Add the dataset commands (and ``eval compile``, which reads the wordings) to the app."""
    groups["dataset"].command("decision")(dataset_decision_command)
    groups["dataset"].command("wordings")(dataset_wordings_command)
    groups["dataset"].command("from-recording")(dataset_from_recording_command)
    groups["eval"].command("compile")(eval_compile_command)
