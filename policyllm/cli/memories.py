"""``policyllm memories``: its commands, each a thin call into the library."""

from __future__ import annotations

from typing import Annotated

import typer
from rich.table import Table

from ..spec import SpecError
from .common import (
    BackendOpt,
    JsonOpt,
    ModelOpt,
    ProfileOpt,
    TrackOpt,
    console,
    err_console,
    load_profile_or_exit,
    memory_store_or_exit,
    write_json,
)

KindOpt = Annotated[str | None, typer.Option("--kind", help="hints | mpc (default: both)")]


def _check_kind(kind: str | None) -> None:
    if kind not in (None, "hints", "mpc"):
        err_console.print(f"[red]--kind must be hints or mpc[/red], got {kind!r}")
        raise typer.Exit(2)


def memories_search(
    text: Annotated[str, typer.Argument(help="what to look for, in words")],
    kind: KindOpt = None,
    k: Annotated[int, typer.Option("-k", "--top-k", min=1, max=50, help="results")] = 3,
    profile: ProfileOpt = None,
    track: TrackOpt = None,
    backend: BackendOpt = None,
    model: ModelOpt = None,
    json_out: JsonOpt = None,
) -> None:
    """Top-k memories nearest to TEXT, with cosine scores."""
    from ..rag import EmbedderUnavailable

    _check_kind(kind)
    _, store = memory_store_or_exit(profile, backend, model)
    try:
        hits = store.search(text, kind, k)  # type: ignore[arg-type]
    except EmbedderUnavailable as exc:
        err_console.print(f"[red]embedder unavailable[/red]: {exc}", highlight=False)
        raise typer.Exit(3) from None
    table = Table(title=f"memories nearest to {text!r}")
    for column in ("#", "score", "kind", "id", "text"):
        table.add_column(column, overflow="fold")
    for rank, hit in enumerate(hits, 1):
        m = hit.item
        table.add_row(str(rank), f"{hit.score:.3f}", m.kind, m.id, m.render())
    console.print(table)
    write_json(json_out, {
        "query": text,
        "kind": kind,
        "k": k,
        "results": [
            {"rank": r, "score": h.score, "kind": h.item.kind, "id": h.item.id,
             "text": h.item.text, "behaviour": list(h.item.behaviours),
             "moves": dict(h.item.moves), "source": h.item.source}
            for r, h in enumerate(hits, 1)
        ],
    })


def memories_list(
    kind: KindOpt = None,
    profile: ProfileOpt = None,
    track: TrackOpt = None,
    backend: BackendOpt = None,
    model: ModelOpt = None,
    json_out: JsonOpt = None,
) -> None:
    """Every memory the profile uses (built-in and its own files)."""
    from ..rag import load_memories

    _check_kind(kind)
    loaded = load_profile_or_exit(profile, backend, model)
    try:
        memories = load_memories(loaded.memories, loaded.parameters)
    except SpecError as exc:
        err_console.print(f"[red]invalid memory file[/red] {exc.source or ''}")
        for problem in exc.problems:
            err_console.print(f"  - {problem}", markup=False, highlight=False)
        raise typer.Exit(2) from None
    memories = [m for m in memories if kind is None or m.kind == kind]
    table = Table(title=f"{len(memories)} memories")
    for column in ("kind", "id", "text"):
        table.add_column(column, overflow="fold")
    for m in memories:
        table.add_row(m.kind, m.id, m.render())
    console.print(table)
    write_json(json_out, [{"kind": m.kind, "id": m.id, "text": m.text,
                           "behaviour": list(m.behaviours), "moves": dict(m.moves),
                           "source": m.source} for m in memories])


def register(app: typer.Typer, groups: dict[str, typer.Typer]) -> None:
    """Add the memories commands to the app."""
    groups["memories"].command("search")(memories_search)
    groups["memories"].command("list")(memories_list)
