"""``policyllm decide``: its commands, each a thin call into the library."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from .common import (
    AdapterOpt,
    BackendOpt,
    JsonOpt,
    ModelOpt,
    ModeOpt,
    ProfileOpt,
    RagOpt,
    TrackOpt,
    check_mode,
    console,
    decision_stage,
    err_console,
    load_profile_or_exit,
    write_json,
)


def decide_command(
    state: Annotated[Path, typer.Option("--state", help="LLMxRobot robot-state JSON file")],
    instruction: Annotated[str, typer.Option("--instruction", help="what the person asked")],
    index: Annotated[int, typer.Option("--index", help="which window of the file (-1: last)")] = -1,
    mode: ModeOpt = None,
    rag: RagOpt = None,
    profile: ProfileOpt = None,
    track: TrackOpt = None,
    backend: BackendOpt = None,
    model: ModelOpt = None,
    adapter: AdapterOpt = None,
    json_out: JsonOpt = None,
) -> None:
    """Judge one state window against an instruction and print the typed decision."""
    from ..llm import LLMError
    from ..rag import EmbedderUnavailable
    from ..state import StateFormatError, read_windows

    check_mode(mode)
    loaded = load_profile_or_exit(profile, backend, model, adapter)
    try:
        windows = read_windows(state)
    except StateFormatError as exc:
        err_console.print(f"[red]bad state file[/red]: {exc}", highlight=False)
        raise typer.Exit(2) from None
    if not -len(windows) <= index < len(windows):
        err_console.print(f"[red]--index {index} is outside the {len(windows)} window(s)[/red]")
        raise typer.Exit(2)
    stage = decision_stage(loaded, mode, rag, None)
    try:
        outcome = stage.decide(windows[index], instruction)
    except (LLMError, EmbedderUnavailable) as exc:
        err_console.print(f"[red]decision failed[/red]: {exc}", highlight=False)
        raise typer.Exit(3) from None
    d = outcome.decision
    colour = "green" if d.adhering else "yellow"
    console.print(
        f"[{colour}]{'adhering' if d.adhering else 'not adhering'}[/{colour}] → {d.action}"
        + (f": {d.instruction}" if d.instruction else ""),
        highlight=False,
    )
    console.print(
        f"mode {outcome.mode}, behaviour {outcome.behaviour or '-'}"
        + (f" {outcome.values}" if outcome.values else "")
        + f", "
        f"{outcome.model_calls} model call(s), {outcome.latency_ms:.1f} ms"
        + (f", fallback: {outcome.fallback}" if outcome.fallback else ""),
        highlight=False, soft_wrap=True,
    )
    for item in outcome.evidence:
        mark = "✓" if item.passed else "✗"
        console.print(f"  {mark} {item.text}", highlight=False, markup=False)
    write_json(json_out, outcome)


def register(app: typer.Typer, groups: dict[str, typer.Typer]) -> None:
    """Add the decide commands to the app."""
    app.command("decide")(decide_command)
