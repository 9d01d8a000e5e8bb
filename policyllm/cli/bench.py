"""``policyllm bench``: its commands, each a thin call into the library."""

from __future__ import annotations

from typing import Annotated, Any

import typer
from rich.table import Table

from ..eval.bench_guard import bench_guard
from ..eval.bench_mpc import bench_mpc
from ..guard import SOLVERS
from ..guard.projection import DEFAULT_SOLVER
from ..spec import Profile
from .common import (
    BackendOpt,
    JsonOpt,
    ModelOpt,
    ProfileOpt,
    TrackOpt,
    console,
    err_console,
    fail,
    load_profile_or_exit,
    load_track_or_exit,
    memory_store_or_exit,
    write_json,
)


def bench_guard_command(
    json_out: JsonOpt = None,
    n: Annotated[int, typer.Option("--n", min=1, help="number of random proposals")] = 1000,
    seed: Annotated[int, typer.Option("--seed", help="random seed")] = 0,
    solver: Annotated[
        str, typer.Option("--solver", help=f"QP solver: {' | '.join(SOLVERS)}")
    ] = DEFAULT_SOLVER,
    compare: Annotated[
        bool, typer.Option("--compare/--no-compare",
                           help="also time the other QP solver")
    ] = True,
    context: Annotated[
        bool, typer.Option("--context/--no-context", help="also time reviews with a car state")
    ] = True,
    direct: Annotated[
        bool, typer.Option("--direct/--cvxpy",
                           help="call the solvers on cvxpy's compiled data (default), or time "
                                "cvxpy's own solve() on every review")
    ] = True,
    profile: ProfileOpt = None,
    track: TrackOpt = None,
    backend: BackendOpt = None,
    model: ModelOpt = None,
) -> None:
    """Guard review latency over random proposals (valid / out of range / junk)."""
    if solver not in SOLVERS:
        raise fail(f"--solver must be one of {', '.join(SOLVERS)}")
    loaded = load_profile_or_exit(profile, backend, model)
    space = loaded.parameters
    result = bench_guard(space, n=n, seed=seed, solver=solver, with_context=context,
                         mpc=loaded.mpc, direct=direct)
    if compare:
        result["compared"] = {solver: _summary(result)}
        for other in SOLVERS:
            if other != solver:
                run = bench_guard(space, n=n, seed=seed, solver=other, with_context=False,
                                  mpc=loaded.mpc, direct=direct)
                result["compared"][other] = _summary(run)
    split = result["time_split"]
    qp = result["qp_path"]
    console.print(
        f"guard review ({solver}, n={n}): p50 {result['p50_ms']:.3f} ms, "
        f"p99 {result['p99_ms']:.3f} ms, mean {result['mean_ms']:.3f} ms, "
        f"max {result['max_ms']:.2f} ms; compile {result['compile_ms']:.1f} ms",
        highlight=False,
    )
    if qp.get("n"):
        console.print(
            f"  reviews needing the QP ({result['qp_backend']}): {qp['n']} — "
            f"p50 {qp['p50_ms']:.3f} ms, p99 {qp['p99_ms']:.3f} ms",
            highlight=False,
        )
    cpu = result["cpu"]
    console.print(
        f"  process CPU per review: p50 {cpu['p50_ms']:.3f} ms, p99 {cpu['p99_ms']:.3f} ms "
        f"(load average {result['load_average']})",
        highlight=False,
    )
    console.print(
        f"  time in solve calls ({result['qp_backend']}): "
        f"{100 * split['solve_call_share']:.0f} % "
        f"(solver itself {100 * split['solver_reported_share']:.0f} %, data path "
        f"{100 * split['data_path_share']:.0f} %); our code "
        f"{100 * split['own_code_share']:.0f} %",
        highlight=False,
    )
    if "with_context" in result:
        wc = result["with_context"]
        console.print(
            f"  with a car state (interval pre-filter, horizon problem, repairs): "
            f"p50 {wc['p50_ms']:.3f} ms, p99 {wc['p99_ms']:.3f} ms; statuses {wc['by_status']}",
            highlight=False,
        )
        hc, lp = wc.get("horizon_check", {}), wc.get("horizon_lp", {})
        if hc.get("n"):
            console.print(
                f"  horizon check alone: {hc['n']} checks, p50 {hc['p50_ms']:.3f} ms, "
                f"p99 {hc['p99_ms']:.3f} ms; of them solved by the LP: {lp.get('n', 0)}"
                + (f", p50 {lp['p50_ms']:.3f} ms, p99 {lp['p99_ms']:.3f} ms"
                   if lp.get("n") else ""),
                highlight=False,
            )
    for name, figures in result.get("compared", {}).items():
        qp_fig = figures["qp_path"]
        console.print(
            f"  {name}: p50 {figures['p50_ms']:.3f} ms, p99 {figures['p99_ms']:.3f} ms; "
            f"QP reviews p50 {qp_fig.get('p50_ms', 0.0):.3f} ms, "
            f"p99 {qp_fig.get('p99_ms', 0.0):.3f} ms",
            highlight=False,
        )
    verdict = "[green]meets[/green]" if result["meets_targets"] else "[red]misses[/red]"
    scope = "with and without a car state" if "with_context" in result else "without a car state"
    console.print(f"  {verdict} the target p50 <= 1 ms, p99 <= 5 ms ({scope})", highlight=False)
    write_json(json_out, result)


def _summary(run: dict[str, Any]) -> dict[str, Any]:
    return {
        **{k: run[k] for k in ("p50_ms", "p99_ms", "mean_ms", "max_ms", "compile_ms")},
        "qp_path": run["qp_path"],
        "time_split": run["time_split"],
    }


def bench_llm_command(
    calls: Annotated[int, typer.Option("--calls", min=2, help="decision prompts (each run "
                                       "constrained and free)")] = 20,
    tuner_calls: Annotated[int, typer.Option("--tuner-calls", min=0)] = 8,
    max_tokens: Annotated[int, typer.Option("--max-tokens", min=8, max=512,
                                            help="max_tokens of a decision answer")] = 40,
    rag: Annotated[bool, typer.Option("--rag/--no-rag", help="also time retrieval")] = True,
    engine: Annotated[str, typer.Option(
        "--engine", help="constraint engine(s) of a llamacpp backend: llamacpp | outlines | all "
                         "(side by side)")] = "all",
    profile: ProfileOpt = None,
    track: TrackOpt = None,
    backend: BackendOpt = None,
    model: ModelOpt = None,
    json_out: JsonOpt = None,
) -> None:
    """Decode speed constrained vs unconstrained, latency, output tokens, peak memory; each
    constraint engine side by side with its self-check outcome."""
    from ..eval.bench_llm import ENGINES, bench_llm
    from ..llm import LLMError

    if engine != "all" and engine not in ENGINES:
        raise fail(f"--engine must be all or one of {', '.join(ENGINES)}")
    loaded = load_profile_or_exit(profile, backend, model)
    try:
        with console.status("benchmarking the language model") as status:
            result = bench_llm(loaded.backend, loaded.parameters, calls=calls,
                               decision_max_tokens=max_tokens, tuner_calls=tuner_calls,
                               progress=lambda msg: status.update(f"bench llm: {msg}"),
                               engines=None if engine == "all" else [engine])
    except LLMError as exc:
        err_console.print(f"[red]bench llm failed[/red]: {exc}", highlight=False)
        raise typer.Exit(1) from None
    if rag:
        result["retrieval"] = _retrieval(loaded)
    _print_llm(result)
    write_json(json_out, result)


def _retrieval(loaded: Profile) -> dict[str, Any]:
    from ..eval.bench_rag import bench_retrieval
    from ..rag import EmbedderUnavailable, MemoryStore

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
    cached = result.get("prefix_cached") or {"latency_s": {}, "prompt_eval_tokens": {}}
    rows = [
        ("tokens/s constrained", f"{tps['constrained']:.1f}"),
        ("tokens/s unconstrained", f"{tps['unconstrained']:.1f}"),
        ("constraint cost", f"{result['constrained_cost_pct']:.1f} %"
         if result["constrained_cost_pct"] is not None else "-"),
        ("time to first token (p50)", f"{result['ttft_s']['constrained']['p50']:.3f} s"),
        ("decision latency mean ± std",
         f"{result['latency_s']['mean']:.3f} ± {result['latency_s']['std']:.3f} s"),
        ("decision latency, prefix cached p50 / p90",
         f"{cached['latency_s'].get('p50', 0):.3f} / {cached['latency_s'].get('p90', 0):.3f} s"),
        ("prompt tokens / evaluated when cached (p50)",
         f"{result['prompt_tokens'].get('p50', 0):.0f} / "
         f"{cached['prompt_eval_tokens'].get('p50', 0):.0f}"),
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
    _print_engines(result)


def _print_engines(result: dict[str, Any]) -> None:
    engines = result.get("engines") or {}
    table = Table(title="constraint engines side by side")
    for column in ("engine", "self-check", "parse decision / tuner", "tok/s constrained",
                   "tok/s free", "latency mean", "tuner p50"):
        table.add_column(column, justify="left" if column == "engine" else "right")
    for name, f in engines.items():
        if "error" in f:
            table.add_row(name, f["error"][:60], "-", "-", "-", "-", "-")
            continue
        checks = f["self_check"]
        passed = all(v == "passed" for v in checks.values())
        rate = f["parse_rate"]
        table.add_row(
            name, "passed" if passed else "; ".join(f"{k}: {v[:40]}" for k, v in checks.items()
                                                    if v != "passed"),
            f"{rate['decision']:.0%} / {rate['tuner'] or 0:.0%}",
            f"{f['tokens_per_s']['constrained']:.1f}", f"{f['tokens_per_s']['unconstrained']:.1f}",
            f"{f['latency_s']['mean']:.3f} s", f"{f['tuner_latency_p50_s'] or 0:.3f} s")
    console.print(table)
    console.print(f"fastest correct engine: {result.get('fastest_correct_engine')}",
                  highlight=False)


def bench_rag_command(
    queries: Annotated[int, typer.Option("--queries", min=5, help="timed queries")] = 50,
    profile: ProfileOpt = None,
    track: TrackOpt = None,
    backend: BackendOpt = None,
    model: ModelOpt = None,
    json_out: JsonOpt = None,
) -> None:
    """Retrieval latency after the first load (embedder + memories)."""
    from ..eval.bench_rag import bench_retrieval

    loaded, store = memory_store_or_exit(profile, backend, model)
    from ..rag import EmbedderUnavailable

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


def bench_mpc_command(
    solver: Annotated[
        str | None, typer.Option("--solver", help="a solver name, or 'all' to compare them")
    ] = None,
    laps: Annotated[int, typer.Option("--laps", min=1, help="laps to time")] = 1,
    json_out: JsonOpt = None,
    profile: ProfileOpt = None,
    track: TrackOpt = None,
    backend: BackendOpt = None,
    model: ModelOpt = None,
) -> None:
    """Time the MPC step over a closed-loop lap (p50/p99/max ms, real-time factor)."""
    from ..mpc import SOLVERS

    loaded = load_profile_or_exit(profile, backend, model)
    track_obj = load_track_or_exit(track)
    if solver not in (None, "all") and solver not in SOLVERS:
        raise fail(f"unknown solver {solver!r}; choose one of {', '.join(SOLVERS)} or 'all'")
    names = list(SOLVERS) if solver == "all" else [solver or loaded.mpc.solver]
    results = {}
    for name in names:
        results[name] = bench_mpc(loaded, track_obj, name, laps)
        r = results[name]
        console.print(
            f"{name:10s} p50 {r['p50_ms']:.2f} ms  p99 {r['p99_ms']:.2f} ms  max "
            f"{r['max_ms']:.2f} ms  ({r['n_steps']} steps, {r['failed_steps']} failed, "
            f"{r['sim_seconds_per_wall_second']:.1f}x real time)",
            highlight=False,
        )
    # top-level keys describe the profile's solver; a comparison adds every solver's figures
    main = results.get(loaded.mpc.solver, results[names[0]])
    document = dict(main)
    if len(names) > 1:
        document["solvers"] = results
    write_json(json_out, document)
    if json_out is not None:
        console.print(f"written to {json_out}", highlight=False)


def register(app: typer.Typer, groups: dict[str, typer.Typer]) -> None:
    """Add the bench commands to the app."""
    groups["bench"].command("guard")(bench_guard_command)
    groups["bench"].command("mpc")(bench_mpc_command)
    groups["bench"].command("llm")(bench_llm_command)
    groups["bench"].command("rag")(bench_rag_command)
