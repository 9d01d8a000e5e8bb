"""``policyllm tune`` (one proposal through the guard) and ``policyllm bench guard``."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any

import typer
import yaml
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
    to_jsonable,
    write_json,
)
from .guard import SOLVERS, FeasibilityContext, Guard, Verdict
from .guard.bench import bench_guard
from .guard.projection import BACKENDS, DEFAULT_SOLVER
from .guard.state_context import context_from_json
from .spec import Profile

__all__ = ["tune_command", "bench_guard_command", "TuneRequest", "run_tune", "register"]


@dataclass(frozen=True)
class TuneRequest:
    """What one ``tune`` run works on (the tuner stage will fill ``proposal`` from
    ``instruction`` once it exists)."""

    profile: Profile
    proposal: Any
    current: Any
    context: FeasibilityContext | None = None
    instruction: str | None = None


def run_tune(request: TuneRequest) -> tuple[Verdict, dict[str, Any]]:
    """Review the request's proposal; returns the verdict and the JSON document."""
    guard = Guard(request.profile.parameters)
    verdict = guard.review(request.proposal, request.current, request.context)
    document = {
        "proposal": to_jsonable(request.proposal),
        "verdict": verdict.to_dict(),
        "committed": verdict.committed,
        "instruction": request.instruction,
        "context": to_jsonable(request.context) if request.context is not None else None,
        "profile": request.profile.name,
    }
    return verdict, document


def _fail(message: str) -> typer.Exit:
    err_console.print(f"[red]error[/red]: {message}", highlight=False)
    return typer.Exit(2)


def _read_text_or_file(value: str, what: str) -> str:
    """``value`` itself when it looks like inline JSON, else the file it names."""
    stripped = value.strip()
    if stripped.startswith(("{", "[")):
        return value
    path = Path(value).expanduser()
    if not path.is_file():
        raise _fail(f"{what}: {value!r} is neither inline JSON nor an existing file")
    try:
        return path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise _fail(f"{what}: cannot read {path}: {exc}") from None


def _parse_json(text: str, what: str) -> Any:
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise _fail(f"{what} is not valid JSON (line {exc.lineno}, column {exc.colno}): "
                    f"{exc.msg}") from None


def _read_current(path: Path) -> Any:
    """A parameter set from a JSON or YAML file (the guard judges its contents)."""
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise _fail(f"--current: cannot read {path}: {exc}") from None
    try:
        return yaml.safe_load(text)  # YAML is a superset of JSON
    except yaml.YAMLError as exc:
        raise _fail(f"--current: {path} is neither JSON nor YAML: {exc}") from None


def _read_context(path: Path, profile: Profile) -> FeasibilityContext:
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise _fail(f"--state: cannot read {path}: {exc}") from None
    data = _parse_json(text, "--state")
    try:
        return context_from_json(data, profile.mpc)
    except ValueError as exc:
        raise _fail(f"--state: {exc}") from None


def _fmt(value: float | None) -> str:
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
        table.add_row(name, spec.unit, _fmt(current), _fmt(proposed), _fmt(committed), reason,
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


def tune_command(
    proposal: Annotated[
        str | None,
        typer.Option("--proposal", help="proposal as inline JSON or a JSON file"),
    ] = None,
    current: Annotated[
        Path | None,
        typer.Option("--current", help="current parameter set (JSON/YAML; default: defaults)"),
    ] = None,
    state: Annotated[
        Path | None,
        typer.Option("--state", help="car state for the feasibility check: LLMxRobot state "
                     "windows or a JSON object with speed_mps, lateral_offset_m, "
                     "half_width_left_m, half_width_right_m"),
    ] = None,
    instruction: Annotated[
        str | None, typer.Option("--instruction", help="what the person asked for")
    ] = None,
    profile: ProfileOpt = None,
    track: TrackOpt = None,
    backend: BackendOpt = None,
    model: ModelOpt = None,
    json_out: JsonOpt = None,
) -> None:
    """Run one proposal through the guard; exit 0 when accepted, 1 when rejected."""
    if proposal is None:
        if instruction is not None:  # the model proposes (the tuner stage, in cli_loop)
            from .cli_loop import tune_instruction

            tune_instruction(instruction, current, state, profile, backend, model, json_out)
            return
        raise _fail("--proposal JSON_OR_FILE (or --instruction TEXT) is required")
    loaded = load_profile_or_exit(profile, backend, model)
    raw = _parse_json(_read_text_or_file(proposal, "--proposal"), "--proposal")
    current_values = _read_current(current) if current is not None else (
        loaded.parameters.defaults())
    context = _read_context(state, loaded) if state is not None else None
    verdict, document = run_tune(
        TuneRequest(profile=loaded, proposal=raw, current=current_values, context=context,
                    instruction=instruction)
    )
    print_verdict(verdict, loaded)
    write_json(json_out, document)
    if not verdict.accepted:
        raise typer.Exit(1)


def bench_guard_command(
    json_out: JsonOpt = None,
    n: Annotated[int, typer.Option("--n", min=1, help="number of random proposals")] = 1000,
    seed: Annotated[int, typer.Option("--seed", help="random seed")] = 0,
    solver: Annotated[
        str, typer.Option("--solver", help=f"QP solver: {' | '.join(SOLVERS)}")
    ] = DEFAULT_SOLVER,
    qp_backend: Annotated[
        str, typer.Option("--qp-backend", help=f"projection backend: {' | '.join(BACKENDS)}")
    ] = "cvxpy",
    compare: Annotated[
        bool, typer.Option("--compare/--no-compare",
                           help="also time the other QP solver and the other backend")
    ] = True,
    context: Annotated[
        bool, typer.Option("--context/--no-context", help="also time reviews with a car state")
    ] = True,
    profile: ProfileOpt = None,
    track: TrackOpt = None,
    backend: BackendOpt = None,
    model: ModelOpt = None,
) -> None:
    """Guard review latency over random proposals (valid / out of range / junk)."""
    if solver not in SOLVERS:
        raise _fail(f"--solver must be one of {', '.join(SOLVERS)}")
    if qp_backend not in BACKENDS:
        raise _fail(f"--qp-backend must be one of {', '.join(BACKENDS)}")
    loaded = load_profile_or_exit(profile, backend, model)
    space = loaded.parameters
    result = bench_guard(space, n=n, seed=seed, solver=solver, qp_backend=qp_backend,
                         with_context=context, horizon=loaded.mpc.horizon, dt_s=loaded.mpc.dt_s)
    if compare:
        label = solver if qp_backend == "cvxpy" else qp_backend
        result["compared"] = {label: _summary(result)}
        variants = [(other, "cvxpy") for other in SOLVERS if other != solver]
        variants += [(solver, other) for other in BACKENDS if other != qp_backend]
        for other_solver, other_backend in variants:
            run = bench_guard(space, n=n, seed=seed, solver=other_solver,
                              qp_backend=other_backend, with_context=False)
            label = other_solver if other_backend == "cvxpy" else other_backend
            result["compared"][label] = _summary(run)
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
        f"  time in cvxpy solve(): {100 * split['cvxpy_solve_share']:.0f} % "
        f"(solver itself {100 * split['solver_reported_share']:.0f} %, cvxpy data path "
        f"{100 * split['cvxpy_overhead_share']:.0f} %); our code "
        f"{100 * split['own_code_share']:.0f} %",
        highlight=False,
    )
    if "with_context" in result:
        wc = result["with_context"]
        console.print(
            f"  with a car state (feasibility LP, repairs): p50 {wc['p50_ms']:.3f} ms, "
            f"p99 {wc['p99_ms']:.3f} ms; statuses {wc['by_status']}",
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
    console.print(f"  {verdict} the target p50 <= 1 ms, p99 <= 3 ms", highlight=False)
    write_json(json_out, result)


def _summary(run: dict[str, Any]) -> dict[str, Any]:
    return {
        **{k: run[k] for k in ("p50_ms", "p99_ms", "mean_ms", "max_ms", "compile_ms")},
        "qp_path": run["qp_path"],
        "time_split": run["time_split"],
    }


def register(app: typer.Typer, groups: dict[str, typer.Typer]) -> None:
    """Add ``tune`` and ``bench guard``."""
    app.command("tune")(tune_command)
    groups["bench"].command("guard")(bench_guard_command)
