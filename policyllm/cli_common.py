"""Options every command takes, and small helpers shared by the CLI modules."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.console import Console

from .spec import Profile, SpecError, load_profile

__all__ = [
    "ProfileOpt",
    "TrackOpt",
    "BackendOpt",
    "ModelOpt",
    "JsonOpt",
    "console",
    "err_console",
    "load_profile_or_exit",
    "write_json",
    "to_jsonable",
]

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
JsonOpt = Annotated[Path | None, typer.Option("--json", help="write the result as JSON here")]


def load_profile_or_exit(
    profile: Path | None, backend: str | None = None, model: str | None = None
) -> Profile:
    """Load the profile (and apply --backend/--model); on problems print them and exit 2."""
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
