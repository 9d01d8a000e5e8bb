"""Options, loaders and printers shared by the command modules."""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer
import yaml
from rich.console import Console
from rich.markup import escape
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

from ..guard import FeasibilityContext, Verdict
from ..guard.context import context_from_json
from ..spec import Profile, SpecError, load_profile

if TYPE_CHECKING:
    from ..rag import MemoryStore

console = Console()


err_console = Console(stderr=True)


ProfileOpt = Annotated[
    Path | None,
    typer.Option("--profile", help="driving profile YAML (default: the built-in default profile)"),
]


TrackOpt = Annotated[
    str | None, typer.Option("--track", help="built-in track name or a track file (CSV/JSON)")
]


BackendOpt = Annotated[
    str | None, typer.Option("--backend", help="llamacpp | openai | scripted (overrides the profile)")
]


ModelOpt = Annotated[
    str | None, typer.Option("--model", help="'builtin', a GGUF path or a served model name")
]


AdapterOpt = Annotated[
    str | None, typer.Option("--adapter", help="llama.cpp LoRA adapter GGUF applied to the model "
                             "(policyllm train writes them; 'none' switches the profile's off)")
]


JsonOpt = Annotated[Path | None, typer.Option("--json", help="write the result as JSON here")]


def load_profile_or_exit(
    profile: Path | None, backend: str | None = None, model: str | None = None,
    adapter: str | None = None,
) -> Profile:
    """Load the profile (and apply --backend/--model/--adapter); on problems print them and
    exit 2."""
    try:
        loaded = load_profile(profile)
    except SpecError as exc:
        err_console.print(f"[red]invalid profile[/red] {exc.source or ''}")
        for problem in exc.problems:
            err_console.print(
                f"  - {problem.describe(exc.source)}", markup=False, highlight=False, soft_wrap=True
            )
        raise typer.Exit(2) from None
    updates: dict[str, Any] = {}
    if backend is not None:
        updates["kind"] = backend
    if model is not None:
        updates["model"] = model
    if adapter is not None:
        updates["adapter"] = None if adapter.lower() == "none" else str(Path(adapter).expanduser())
    if updates:
        try:
            new_backend = type(loaded.backend).model_validate(
                {**loaded.backend.model_dump(), **updates}
            )
        except ValueError as exc:
            err_console.print(f"[red]invalid --backend/--model[/red]: {exc}")
            raise typer.Exit(2) from None
        loaded = loaded.model_copy(update={"backend": new_backend})
    return loaded


def to_jsonable(value: Any) -> Any:
    """Convert pydantic models, dataclasses, numpy values and paths to JSON-ready data."""
    from dataclasses import asdict, is_dataclass

    if hasattr(value, "model_dump"):
        return to_jsonable(value.model_dump(mode="json"))
    if is_dataclass(value) and not isinstance(value, type):
        return to_jsonable(asdict(value))
    if isinstance(value, dict):
        return {str(k): to_jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [to_jsonable(v) for v in value]
    if isinstance(value, Path):
        return str(value)
    if getattr(value, "ndim", 0) and hasattr(value, "tolist"):  # a numpy array (e.g. a plan)
        return to_jsonable(value.tolist())
    if hasattr(value, "item") and callable(value.item):
        return to_jsonable(value.item())
    if isinstance(value, float) and not math.isfinite(value):
        return None if math.isnan(value) else ("inf" if value > 0 else "-inf")
    return value


def write_json(path: Path | None, data: Any) -> None:
    """Write ``data`` as indented JSON to ``path`` (no-op when path is None)."""
    if path is None:
        return
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(to_jsonable(data), indent=2) + "\n", encoding="utf-8")


ModeOpt = Annotated[
    str | None, typer.Option("--mode", help="compiled | llm (default: the profile's)")
]


RagOpt = Annotated[
    bool | None,
    typer.Option("--rag/--no-rag", help="retrieval on/off (default: the profile's)"),
]


def check_mode(mode: str | None) -> None:
    if mode not in (None, "compiled", "llm"):
        err_console.print(f"[red]--mode must be compiled or llm[/red], got {mode!r}")
        raise typer.Exit(2)


def progress_bar() -> Progress:
    return Progress(
        TextColumn("[progress.description]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        console=err_console,
        transient=False,
    )


def decision_stage(profile, mode, rag, cache_dir):
    from ..stages.decision import DecisionStage

    try:
        return DecisionStage(profile, mode=mode, rag=rag, cache_dir=cache_dir)
    except ValueError as exc:
        err_console.print(f"[red]cannot build the decision stage[/red]: {exc}", highlight=False)
        raise typer.Exit(2) from None


def fail(message: str) -> typer.Exit:
    """Print ``message`` as an error and return the exit (code 2) to raise."""
    err_console.print(f"[red]error[/red]: {escape(message)}", highlight=False)
    return typer.Exit(2)


def read_text_or_file(value: str, what: str) -> str:
    """``value`` itself when it looks like inline JSON, else the file it names."""
    stripped = value.strip()
    if stripped.startswith(("{", "[")):
        return value
    path = Path(value).expanduser()
    if not path.is_file():
        raise fail(f"{what}: {value!r} is neither inline JSON nor an existing file")
    try:
        return path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise fail(f"{what}: cannot read {path}: {exc}") from None


def parse_json(text: str, what: str) -> Any:
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise fail(f"{what} is not valid JSON (line {exc.lineno}, column {exc.colno}): "
                    f"{exc.msg}") from None


def read_current(path: Path) -> Any:
    """A parameter set from a JSON or YAML file (the guard judges its contents)."""
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise fail(f"--current: cannot read {path}: {exc}") from None
    try:
        return yaml.safe_load(text)  # YAML is a superset of JSON
    except yaml.YAMLError as exc:
        raise fail(f"--current: {path} is neither JSON nor YAML: {exc}") from None


def read_context(path: Path, profile: Profile, track: str | None = None) -> FeasibilityContext:
    """The feasibility context of ``--state`` (with ``--track``: the track's narrowest widths
    and limits, as ``drive`` builds it)."""
    track_obj = load_track_or_exit(track) if track is not None else None
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise fail(f"--state: cannot read {path}: {exc}") from None
    data = parse_json(text, "--state")
    try:
        return context_from_json(data, profile.mpc, track_obj)
    except ValueError as exc:
        raise fail(f"--state: {exc}") from None


def fmt_value(value: float | None) -> str:
    return "—" if value is None else f"{value:.6g}"


def print_verdict(verdict: Verdict, profile: Profile) -> None:
    """The rich table: parameter, current, proposed, committed, reason; dropped keys; verdict."""
    space = profile.parameters
    table = Table(title=f"guard review ({profile.name})", show_lines=False)
    table.add_column("parameter", no_wrap=True)
    for column in ("unit", "current", "proposed", "committed", "reason"):
        table.add_column(column, overflow="fold")
    for name, spec in space.parameters.items():
        change = verdict.changes.get(name)
        current = verdict.current[name]
        committed = verdict.committed[name]
        proposed = change.proposed if change is not None else None
        reason = change.reason if change is not None else "unchanged"
        style = None if committed == current else "bold"
        table.add_row(name, spec.unit, fmt_value(current), fmt_value(proposed), fmt_value(committed), reason,
                      style=style)
    console.print(table)
    for key, why in verdict.dropped.items():
        console.print(f"[yellow]dropped[/yellow] {key}: {why}", highlight=False, markup=True)
    for note in verdict.notes:
        console.print(f"[cyan]note[/cyan] {note}", highlight=False)
    if verdict.feasibility is not None:
        feas = verdict.feasibility
        word = "[green]feasible[/green]" if feas.feasible else "[red]infeasible[/red]"
        extra = "" if feas.feasible else ": " + "; ".join(feas.reasons)
        console.print(f"feasibility: {word}{extra}", highlight=False)
    colour = {"accepted": "green", "modified": "yellow", "repaired": "yellow"}.get(
        verdict.status, "red")
    console.print(
        f"verdict: [{colour}]{verdict.status}[/{colour}] — {verdict.reason} "
        f"({verdict.timing.total_ms:.2f} ms)",
        highlight=False,
    )



def load_track_or_exit(track: str | None) -> Any:
    from ..sim.registry import get_track
    from ..sim.track import TrackError

    try:
        return get_track(track)
    except TrackError as exc:
        raise fail(f"--track: {exc}") from None
    except (OSError, ValueError) as exc:
        raise fail(f"--track {track!r}: {exc}") from None


def make_backend_or_exit(profile: Profile, leave_core_for_control: bool = False) -> Any:
    """The profile's backend; with ``leave_core_for_control`` and no ``backend.threads`` set,
    llama.cpp gets one core less than the machine has, so the MPC keeps a core to itself."""
    import os

    from ..llm import LLMError, make_backend

    settings = profile.backend
    if leave_core_for_control and settings.kind == "llamacpp" and settings.threads is None:
        settings = settings.model_copy(update={"threads": max(1, (os.cpu_count() or 2) - 1)})
    try:
        return make_backend(settings)
    except LLMError as exc:
        raise fail(f"backend {profile.backend.kind} ({profile.backend.model}): {exc}") from None


def memories_or_none(profile: Profile, embedder_factory: Callable[[], Any] | None = None) -> Any:
    """The profile's memory store (None, logged, when the embedder cannot load)."""
    from ..rag import EmbedderUnavailable, MemoryStore
    from ..spec import SpecError

    try:
        embedder = embedder_factory() if embedder_factory is not None else None
        store = MemoryStore.from_settings(profile.memories, profile.parameters, embedder)
        store.warm()  # embeds the memories (from the disk cache when it has them) ...
        load = getattr(store.embedder, "load", None)
        if callable(load):
            load()  # ... and loads the model for the queries, before the car moves
    except EmbedderUnavailable as exc:
        err_console.print(f"[yellow]retrieval off[/yellow]: {exc}", highlight=False)
        return None
    except SpecError as exc:
        raise fail(f"memories: {exc}") from None
    return store


def print_tuner_result(result: Any) -> None:
    """Console lines for one tuner run: memories, raw output, proposal, guard explanation."""
    if result.retrieved:
        console.print("memories: " + ", ".join(f"{m.id} ({m.score:.2f})" for m in result.retrieved),
                      highlight=False)
    if result.retrieval_error:
        console.print(f"[yellow]retrieval off[/yellow]: {result.retrieval_error}", highlight=False)
    console.print(f"model output: {result.raw_output!r}", highlight=False, markup=False)
    if result.chosen:
        console.print(f"picked: {', '.join(result.chosen)}", highlight=False)
    for note in result.notes:
        console.print(f"  {note}", highlight=False, markup=False)
    if result.error:
        console.print(f"[red]tuner error[/red] ({result.error_kind}): {result.error}",
                      highlight=False)
    for line in result.explanation():
        console.print(f"[yellow]guard[/yellow] {line}", highlight=False)


def memory_store_or_exit(profile_opt: Path | None, backend: str | None, model: str | None
           ) -> tuple[Profile, MemoryStore]:
    """The profile and its memory store; exits 2 on invalid memory files, 3 without embedder."""
    from ..rag import EmbedderUnavailable, MemoryStore

    profile = load_profile_or_exit(profile_opt, backend, model)
    try:
        store = MemoryStore.from_settings(profile.memories, profile.parameters)
    except SpecError as exc:
        err_console.print(f"[red]invalid memory file[/red] {exc.source or ''}")
        for problem in exc.problems:
            err_console.print(f"  - {problem}", markup=False, highlight=False)
        raise typer.Exit(2) from None
    except EmbedderUnavailable as exc:
        err_console.print(f"[red]embedder unavailable[/red]: {exc}", highlight=False)
        raise typer.Exit(3) from None
    return profile, store
