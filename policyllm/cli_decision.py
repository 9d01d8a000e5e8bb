"""``policyllm decide``, ``policyllm dataset decision`` and ``policyllm eval decision``."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from .cli_common import (
    BackendOpt,
    JsonOpt,
    ModelOpt,
    ProfileOpt,
    TrackOpt,
    console,
    err_console,
    load_profile_or_exit,
    write_json,
)

__all__ = ["register", "decide_command", "dataset_decision_command", "eval_decision_command"]

ModeOpt = Annotated[
    str | None, typer.Option("--mode", help="compiled | llm (default: the profile's)")
]
RagOpt = Annotated[
    bool | None,
    typer.Option("--rag/--no-rag", help="retrieval on/off (default: the profile's)"),
]


def _check_mode(mode: str | None) -> None:
    if mode not in (None, "compiled", "llm"):
        err_console.print(f"[red]--mode must be compiled or llm[/red], got {mode!r}")
        raise typer.Exit(2)


def _progress() -> Progress:
    return Progress(
        TextColumn("[progress.description]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        console=err_console,
        transient=False,
    )


def _stage(profile, mode, rag, cache_dir):
    from .stages.decision import DecisionStage

    try:
        return DecisionStage(profile, mode=mode, rag=rag, cache_dir=cache_dir)
    except ValueError as exc:
        err_console.print(f"[red]cannot build the decision stage[/red]: {exc}", highlight=False)
        raise typer.Exit(2) from None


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
    json_out: JsonOpt = None,
) -> None:
    """Judge one state window against an instruction and print the typed decision."""
    from .llm import LLMError
    from .rag import EmbedderUnavailable
    from .state import StateFormatError, read_windows

    _check_mode(mode)
    loaded = load_profile_or_exit(profile, backend, model)
    try:
        windows = read_windows(state)
    except StateFormatError as exc:
        err_console.print(f"[red]bad state file[/red]: {exc}", highlight=False)
        raise typer.Exit(2) from None
    if not -len(windows) <= index < len(windows):
        err_console.print(f"[red]--index {index} is outside the {len(windows)} window(s)[/red]")
        raise typer.Exit(2)
    stage = _stage(loaded, mode, rag, None)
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
    from .eval.dataset import write_dataset
    from .sim.builtin_tracks import BUILTIN_TRACKS

    load_profile_or_exit(profile, backend, model)
    if track is not None and track not in BUILTIN_TRACKS:
        err_console.print(f"[red]--track must be a built-in track[/red] "
                          f"({', '.join(BUILTIN_TRACKS)}), got {track!r}")
        raise typer.Exit(2)
    tracks = (track,) if track else tuple(BUILTIN_TRACKS)
    with _progress() as bar:
        task = bar.add_task("simulating", total=n)
        summary = write_dataset(out, n=n, seed=seed, tracks=tracks,
                                progress=lambda k: bar.advance(task, k))
    console.print(f"wrote {summary.windows} windows to {out} "
                  f"({', '.join(f'{k}: {v}' for k, v in summary.files.items())})",
                  highlight=False, soft_wrap=True)
    for instruction, rate in summary.positive_rate.items():
        console.print(f"  {instruction}: {100 * rate:.0f}% adhering", highlight=False)
    write_json(json_out, summary.to_json())


def eval_decision_command(
    dataset: Annotated[Path, typer.Option("--dataset", help="directory of LLMxRobot files")],
    data_format: Annotated[str, typer.Option("--format", help="dataset format")] = "llmxrobot",
    mode: ModeOpt = None,
    rag: RagOpt = None,
    limit: Annotated[int | None, typer.Option("--limit", min=1,
                                              help="use at most N windows")] = None,
    instructions: Annotated[str, typer.Option(
        "--instructions", help="paper: the paper's eight wordings; paraphrased: two other "
        "wordings of each")] = "paper",
    spec_cache: Annotated[Path | None, typer.Option(
        "--spec-cache", help="keep compiled specs in this directory (default: memory only, "
        "so every run compiles afresh)")] = None,
    profile: ProfileOpt = None,
    track: TrackOpt = None,
    backend: BackendOpt = None,
    model: ModelOpt = None,
    json_out: JsonOpt = None,
) -> None:
    """Decision accuracy on the paper's eight instructions, per instruction and overall."""
    from .eval.checks import PAPER_CHECKS, paraphrased_checks
    from .eval.dataset import read_dataset
    from .eval.decision import evaluate_decisions, labelled_windows, markdown_tables
    from .llm import LLMError
    from .rag import EmbedderUnavailable
    from .state import StateFormatError

    _check_mode(mode)
    if instructions not in ("paper", "paraphrased"):
        err_console.print(f"[red]--instructions must be paper or paraphrased[/red], "
                          f"got {instructions!r}")
        raise typer.Exit(2)
    checks = PAPER_CHECKS if instructions == "paper" else paraphrased_checks()
    if data_format != "llmxrobot":
        err_console.print(f"[red]--format must be llmxrobot[/red], got {data_format!r}")
        raise typer.Exit(2)
    loaded = load_profile_or_exit(profile, backend, model)
    try:
        files = read_dataset(dataset)
    except StateFormatError as exc:
        err_console.print(f"[red]bad dataset[/red]: {exc}", highlight=False)
        raise typer.Exit(2) from None
    windows = labelled_windows(files, limit)
    stage = _stage(loaded, mode, rag, spec_cache if spec_cache is not None else False)
    try:
        with _progress() as bar:
            task = bar.add_task(f"{stage.mode} decisions", total=len(windows) * len(checks))
            report = evaluate_decisions(stage, windows, checks,
                                        progress=lambda k: bar.advance(task, k))
    except EmbedderUnavailable as exc:
        err_console.print(f"[red]embedder unavailable[/red]: {exc}", highlight=False)
        raise typer.Exit(3) from None
    except LLMError as exc:
        err_console.print(f"[red]model failed[/red]: {exc}", highlight=False)
        raise typer.Exit(3) from None
    report.limit = limit
    console.print(markdown_tables(report), highlight=False, markup=False, soft_wrap=True)
    data = report.to_json()
    data["instructions"] = instructions
    lat = data["latency"]
    console.print(
        f"\n{data['judgements']} judgements on {data['n']} windows, "
        f"{data['model_calls']} model calls, {data['fallbacks']} fallbacks; "
        f"per window p50 {lat['window_ms'].get('p50', 0):.3f} ms"
        + (f", evaluation p50 {lat['window_eval_ms']['p50'] * 1000:.1f} µs"
           if lat["window_eval_ms"].get("count") else "")
        + (f", per model call p50 {lat['model_call_ms']['p50']:.0f} ms"
           if lat["model_call_ms"].get("count") else ""),
        highlight=False, soft_wrap=True,
    )
    write_json(json_out, data)


def register(app: typer.Typer, groups: dict[str, typer.Typer]) -> None:
    """Add ``decide``, ``dataset decision`` and ``eval decision``."""
    app.command("decide")(decide_command)
    groups["dataset"].command("decision")(dataset_decision_command)
    groups["eval"].command("decision")(eval_decision_command)
