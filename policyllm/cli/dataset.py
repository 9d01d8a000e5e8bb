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


def register(app: typer.Typer, groups: dict[str, typer.Typer]) -> None:
    """Add the dataset commands to the app."""
    groups["dataset"].command("decision")(dataset_decision_command)
