"""``policyllm sim`` (closed loop with given parameters) and ``policyllm bench mpc``."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Any

import numpy as np
import typer
import yaml
from rich.markup import escape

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
from .spec import Profile

__all__ = ["sim_command", "bench_mpc_command", "parse_parameter_args", "validate_parameters",
           "bench_mpc", "register"]


def _fail(message: str) -> typer.Exit:
    err_console.print(f"[red]error[/red]: {escape(message)}", highlight=False)
    return typer.Exit(2)


# ---------------------------------------------------------------------- parameters
def parse_parameter_args(items: list[str]) -> dict[str, float]:
    """``key=value`` pairs (comma-separated allowed) and YAML/JSON files of name: number.

    Raises ``ValueError`` naming the bad item.
    """
    values: dict[str, float] = {}
    for item in items:
        text = item.strip()
        if not text:
            continue
        if "=" not in text:
            values.update(_parameter_file(Path(text).expanduser()))
            continue
        for pair in text.split(","):
            if not pair.strip():
                continue
            key, sep, raw = pair.partition("=")
            if not sep or not key.strip():
                raise ValueError(f"{pair!r} is not key=value")
            try:
                number = float(raw)
            except ValueError:
                raise ValueError(f"{key.strip()}={raw!r} is not a number") from None
            values[key.strip()] = number
    return values


def _parameter_file(path: Path) -> dict[str, float]:
    if not path.is_file():
        raise ValueError(f"{str(path)!r} is neither key=value nor an existing file")
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
        raise ValueError(f"cannot read parameters from {path}: {exc}") from None
    if isinstance(data, dict) and isinstance(data.get("parameters"), dict):
        data = data["parameters"]
    if not isinstance(data, dict):
        raise ValueError(f"{path}: expected a mapping of parameter name to number")
    out: dict[str, float] = {}
    for key, value in data.items():
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ValueError(f"{path}: {key}={value!r} is not a number")
        out[str(key)] = float(value)
    return out


def validate_parameters(
    profile: Profile, values: dict[str, float], context: Any = None, strict: bool = False
) -> tuple[dict[str, float], dict[str, Any]]:
    """Run given parameters through the guard (or the space's checks without a guard).

    Returns (parameter set to drive with, report). Raises ``ValueError`` with every reason
    when the set cannot be used.
    """
    space = profile.parameters
    unknown = sorted(set(values) - set(space.names))
    if unknown:
        raise ValueError(
            f"unknown parameter(s): {', '.join(unknown)} (known: {', '.join(space.names)})"
        )
    try:
        from .guard import Guard
    except ImportError:
        Guard = None  # noqa: N806 - the guard is optional in a stripped-down install
    if Guard is None:
        merged = {**space.defaults(), **values}
        problems = space.violations(merged)
        if problems:
            raise ValueError("; ".join(problems))
        return merged, {"validated_by": "parameter space", "status": "accepted"}
    verdict = Guard(space).review(values, space.defaults(), context)
    report = {
        "validated_by": "guard",
        "status": verdict.status,
        "reason": verdict.reason,
        "changes": {
            name: {"proposed": c.proposed, "committed": c.committed, "reason": c.reason}
            for name, c in verdict.changes.items()
            if c.proposed is not None and c.proposed != c.committed
        },
    }
    if not verdict.accepted:
        raise ValueError(f"the guard rejected the parameters: {verdict.reason}")
    if strict and verdict.status != "accepted":
        raise ValueError(f"the guard changed the parameters ({verdict.status}): {verdict.reason}")
    return dict(verdict.committed), report


def _start_context(profile: Profile, track: Any) -> Any:
    """Feasibility context of the default start pose (standing on the racing line at s=0)."""
    try:
        from .guard import FeasibilityContext
    except ImportError:
        return None
    s_race, _ = track.raceline.to_frenet(*map(float, track.centerline.position(0.0)))
    x, y = track.raceline.position(s_race)
    s, d = track.to_frenet(float(x), float(y), 0.0)
    return FeasibilityContext.from_mpc(
        profile.mpc,
        speed_mps=0.0,
        lateral_offset_m=d,
        half_width_left_m=float(track.centerline.width_left(s)),
        half_width_right_m=float(track.centerline.width_right(s)),
    )


def _load_track(track: str | None) -> Any:
    from .sim import TrackError, get_track

    try:
        return get_track(track)
    except TrackError as exc:
        raise _fail(f"track: {exc}") from None


def _percentiles(values: np.ndarray) -> dict[str, float]:
    if values.size == 0:
        return {"p50_ms": math.nan, "p99_ms": math.nan, "max_ms": math.nan}
    return {
        "p50_ms": round(float(np.percentile(values, 50)), 4),
        "p99_ms": round(float(np.percentile(values, 99)), 4),
        "max_ms": round(float(values.max()), 4),
    }


# ---------------------------------------------------------------------- policyllm sim
def sim_command(
    assignments: Annotated[
        list[str] | None, typer.Argument(help="parameters as key=value (or a YAML/JSON file)")
    ] = None,
    params: Annotated[
        list[str] | None,
        typer.Option("--params", help="a parameter FILE or key=value[,key=value]; repeatable"),
    ] = None,
    laps: Annotated[int | None, typer.Option("--laps", min=1, help="laps to drive")] = None,
    seconds: Annotated[
        float | None, typer.Option("--seconds", min=0.1, help="seconds to drive")
    ] = None,
    plot: Annotated[Path | None, typer.Option("--plot", help="write a PNG plot here")] = None,
    solver: Annotated[
        str | None, typer.Option("--solver", help="override the profile's MPC solver")
    ] = None,
    reference_speed: Annotated[
        float, typer.Option("--reference-speed", help="reference speed of E_V [m/s]")
    ] = 1.25,
    strict: Annotated[
        bool, typer.Option("--strict", help="exit 2 when the guard would change the parameters")
    ] = False,
    json_out: JsonOpt = None,
    profile: ProfileOpt = None,
    track: TrackOpt = None,
    backend: BackendOpt = None,
    model: ModelOpt = None,
) -> None:
    """Drive the closed loop (MPC + simulated car) with the given parameters."""
    from .eval.metrics import compute_metrics
    from .mpc import SOLVERS
    from .sim import simulate

    loaded = load_profile_or_exit(profile, backend, model)
    if solver is not None and solver not in SOLVERS:
        raise _fail(f"unknown solver {solver!r}; choose one of {', '.join(SOLVERS)}")
    try:
        given = parse_parameter_args([*(params or []), *(assignments or [])])
    except ValueError as exc:
        raise _fail(f"parameters: {exc}") from None
    track_obj = _load_track(track)
    try:
        values, report = validate_parameters(
            loaded, given, _start_context(loaded, track_obj), strict
        )
    except ValueError as exc:
        raise _fail(str(exc)) from None
    for name, change in report.get("changes", {}).items():
        console.print(
            f"[yellow]guard[/yellow] {name}: {change['proposed']:g} -> "
            f"{change['committed']:g} ({change['reason']})",
            highlight=False,
        )
    if laps is None and seconds is None:
        laps = 1
    trajectory = simulate(
        loaded, track_obj, values, laps=laps, seconds=seconds, solver=solver
    )
    scope = "first_lap" if trajectory.laps_completed else "all"
    metrics = compute_metrics(trajectory, reference_speed_mps=reference_speed, scope=scope)
    timing = _percentiles(trajectory.solve_ms)
    console.print(
        f"{track_obj.name}: {trajectory.laps_completed} lap(s)"
        + (f", first {trajectory.lap_times[0]:.2f} s" if trajectory.lap_times else "")
        + f", {'CRASH' if trajectory.crashed else 'no crash'}, "
        f"{trajectory.duration_s:.1f} s simulated at {trajectory.realtime_factor:.1f}x real time",
        highlight=False,
    )
    console.print(
        f"E_C {metrics.E_C:.3f} m  E_V {metrics.E_V:.3f} m/s (ref {reference_speed:g})  "
        f"E_R {metrics.E_R:.3f} m/s  E_S {metrics.E_S:.3f} m/s^2  "
        f"mean speed {metrics.mean_speed_mps:.2f} m/s",
        highlight=False,
    )
    console.print(
        f"MPC ({trajectory.solver}) step p50 {timing['p50_ms']:.2f} ms, p99 "
        f"{timing['p99_ms']:.2f} ms, max {timing['max_ms']:.2f} ms; "
        f"{int((~trajectory.success).sum())} failed solve(s)",
        highlight=False,
    )
    if plot is not None:
        from .eval.plots import plot_run

        plot_run(track_obj, trajectory, plot)
        console.print(f"plot written to {plot}", highlight=False)
    write_json(
        json_out,
        {
            "track": track_obj.summary(),
            "solver": trajectory.solver,
            "parameters": values,
            "validation": report,
            "laps": trajectory.laps_completed,
            "lap_times_s": trajectory.lap_times,
            "crashes": metrics.crashes,
            "crashed": trajectory.crashed,
            "metrics": metrics.as_dict(),
            "duration_s": trajectory.duration_s,
            "realtime_factor": trajectory.realtime_factor,
            "solve": {**timing, "n_steps": int(trajectory.solve_ms.size),
                      "failed": int((~trajectory.success).sum())},
            "events": [
                {"time": e.time, "kind": e.kind, "detail": e.detail} for e in trajectory.events
            ],
        },
    )


# ---------------------------------------------------------------------- bench mpc
def bench_mpc(
    profile: Profile, track: Any, solver: str | None = None, laps: int = 1
) -> dict[str, Any]:
    """Per-step MPC time over a closed-loop run with the default parameters."""
    import time

    from .sim import simulate

    cpu_start = time.process_time()
    trajectory = simulate(profile, track, laps=laps, solver=solver)
    cpu = time.process_time() - cpu_start
    step_ms = trajectory.solve_ms
    return {
        "solver": trajectory.solver,
        **_percentiles(step_ms),
        "cpu_p50_ms": round(float(np.percentile(trajectory.solve_cpu_ms, 50)), 4),
        "cpu_p99_ms": round(float(np.percentile(trajectory.solve_cpu_ms, 99)), 4),
        "solver_p50_ms": round(float(np.percentile(trajectory.solver_ms, 50)), 4),
        "solver_p99_ms": round(float(np.percentile(trajectory.solver_ms, 99)), 4),
        "mean_ms": round(float(step_ms.mean()), 4),
        "first_step_ms": round(float(step_ms[0]), 4),
        "n_steps": int(step_ms.size),
        "failed_steps": int((~trajectory.success).sum()),
        "laps": trajectory.laps_completed,
        "crashed": trajectory.crashed,
        "sim_seconds": round(trajectory.duration_s, 3),
        "wall_seconds": round(trajectory.wall_time_s, 3),
        "cpu_seconds": round(cpu, 3),
        "sim_seconds_per_wall_second": round(trajectory.realtime_factor, 2),
        "horizon": profile.mpc.horizon,
        "dt_s": profile.mpc.dt_s,
        "track": track.name,
    }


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
    from .mpc import SOLVERS

    loaded = load_profile_or_exit(profile, backend, model)
    track_obj = _load_track(track)
    if solver not in (None, "all") and solver not in SOLVERS:
        raise _fail(f"unknown solver {solver!r}; choose one of {', '.join(SOLVERS)} or 'all'")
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
    """Add ``sim`` and ``bench mpc``."""
    app.command("sim")(sim_command)
    groups["bench"].command("mpc")(bench_mpc_command)
