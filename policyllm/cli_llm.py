"""``policyllm bench llm``, ``policyllm bench rag``, ``policyllm memories search|list``."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer
from rich.table import Table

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

if TYPE_CHECKING:
    from .rag import MemoryStore
    from .spec import Profile

__all__ = ["register", "memories_search", "memories_list", "bench_llm_command",
           "bench_rag_command"]

KindOpt = Annotated[str | None, typer.Option("--kind", help="hints | mpc (default: both)")]


def _store(profile_opt: Path | None, backend: str | None, model: str | None
           ) -> tuple[Profile, MemoryStore]:
    """The profile and its memory store; exits 2 on invalid memory files, 3 without embedder."""
    from .rag import EmbedderUnavailable, MemoryStore
    from .spec import SpecError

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
    from .rag import EmbedderUnavailable

    _check_kind(kind)
    _, store = _store(profile, backend, model)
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
    from .rag import load_memories
    from .spec import SpecError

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


def bench_llm_command(
    calls: Annotated[int, typer.Option("--calls", min=2, help="decision prompts (each run "
                                       "constrained and free)")] = 20,
    tuner_calls: Annotated[int, typer.Option("--tuner-calls", min=0)] = 8,
    max_tokens: Annotated[int, typer.Option("--max-tokens", min=8, max=512,
                                            help="max_tokens of a decision answer")] = 40,
    rag: Annotated[bool, typer.Option("--rag/--no-rag", help="also time retrieval")] = True,
    profile: ProfileOpt = None,
    track: TrackOpt = None,
    backend: BackendOpt = None,
    model: ModelOpt = None,
    json_out: JsonOpt = None,
) -> None:
    """Decode speed constrained vs unconstrained, latency, output tokens, peak memory."""
    from .llm import LLMError
    from .llm.bench import bench_llm

    loaded = load_profile_or_exit(profile, backend, model)
    try:
        with console.status("benchmarking the language model") as status:
            result = bench_llm(loaded.backend, loaded.parameters, calls=calls,
                               decision_max_tokens=max_tokens, tuner_calls=tuner_calls,
                               progress=lambda msg: status.update(f"bench llm: {msg}"))
    except LLMError as exc:
        err_console.print(f"[red]bench llm failed[/red]: {exc}", highlight=False)
        raise typer.Exit(1) from None
    if rag:
        result["retrieval"] = _retrieval(loaded)
    _print_llm(result)
    write_json(json_out, result)


def _retrieval(loaded: Profile) -> dict[str, Any]:
    from .rag import EmbedderUnavailable, MemoryStore
    from .rag.bench import bench_retrieval

    try:
        store = MemoryStore.from_settings(loaded.memories, loaded.parameters)
        return bench_retrieval(store)
    except EmbedderUnavailable as exc:
        err_console.print(f"[yellow]retrieval not timed[/yellow]: {exc}", highlight=False)
        return {"error": str(exc)}


def _print_llm(result: dict[str, Any]) -> None:
    table = Table(title=f"bench llm: {result['backend']} {result['model']}")
    table.add_column("figure")
    table.add_column("value", justify="right")
    tps = result["tokens_per_s"]
    rows = [
        ("tokens/s constrained", f"{tps['constrained']:.1f}"),
        ("tokens/s unconstrained", f"{tps['unconstrained']:.1f}"),
        ("constraint cost", f"{result['constrained_cost_pct']:.1f} %"
         if result["constrained_cost_pct"] is not None else "-"),
        ("time to first token (p50)", f"{result['ttft_s']['constrained']['p50']:.3f} s"),
        ("decision latency mean ± std",
         f"{result['latency_s']['mean']:.3f} ± {result['latency_s']['std']:.3f} s"),
        ("decision output tokens mean / max",
         f"{result['output_tokens']['decision']['mean']:.1f} / "
         f"{result['output_tokens']['decision']['max']:.0f}"),
        ("tuner output tokens mean", f"{result['output_tokens']['tuner'].get('mean', 0):.1f}"),
        ("parse rate decision / tuner",
         f"{result['parse_rate']['decision']:.0%} / {result['parse_rate']['tuner'] or 0:.0%}"),
        ("peak RSS", f"{result['peak_rss_mb']:.0f} MiB"),
    ]
    retrieval = result.get("retrieval") or {}
    if "p50_ms" in retrieval:
        rows.append(("retrieval p50 / p99", f"{retrieval['p50_ms']:.1f} / "
                                            f"{retrieval['p99_ms']:.1f} ms"))
    for row in rows:
        table.add_row(*row)
    console.print(table)


def bench_rag_command(
    queries: Annotated[int, typer.Option("--queries", min=5, help="timed queries")] = 50,
    profile: ProfileOpt = None,
    track: TrackOpt = None,
    backend: BackendOpt = None,
    model: ModelOpt = None,
    json_out: JsonOpt = None,
) -> None:
    """Retrieval latency after the first load (embedder + memories)."""
    from .rag.bench import bench_retrieval

    loaded, store = _store(profile, backend, model)
    from .rag import EmbedderUnavailable

    try:
        result = bench_retrieval(store, queries=queries)
    except EmbedderUnavailable as exc:
        err_console.print(f"[red]embedder unavailable[/red]: {exc}", highlight=False)
        raise typer.Exit(3) from None
    console.print(
        f"retrieval: first load {result['first_load_s']:.2f} s, then per query "
        f"p50 {result['p50_ms']:.2f} ms, p99 {result['p99_ms']:.2f} ms "
        f"(n={result['n']}, memoised repeat {result['repeat_p50_ms']:.3f} ms)",
        highlight=False,
    )
    write_json(json_out, result)


def register(app: typer.Typer, groups: dict[str, typer.Typer]) -> None:
    """Add this module's commands to the app."""
    groups["memories"].command("search")(memories_search)
    groups["memories"].command("list")(memories_list)
    groups["bench"].command("llm")(bench_llm_command)
    groups["bench"].command("rag")(bench_rag_command)
