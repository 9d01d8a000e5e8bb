"""``policyllm sim``: its commands, each a thin call into the library."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer
import yaml

from ..eval.bench_mpc import ms_percentiles
from ..spec import Profile
from .common import (
    BackendOpt,
    JsonOpt,
    ModelOpt,
    ProfileOpt,
    TrackOpt,
    console,
    fail,
    load_profile_or_exit,
    load_track_or_exit,
    write_json,
)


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
    if not values:  # nothing given: drive the profile's defaults (validated with the space)
        defaults = space.defaults()
        problems = space.violations(defaults)
        if problems:
            raise ValueError("the profile's defaults are invalid: " + "; ".join(problems))
        return defaults, {"validated_by": "parameter space", "status": "defaults"}
    unknown = sorted(set(values) - set(space.names))
    if unknown:
        raise ValueError(
            f"unknown parameter(s): {', '.join(unknown)} (known: {', '.join(space.names)})"
        )
    try:
        from ..guard import Guard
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
        from ..guard import FeasibilityContext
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
    from ..eval.metrics import compute_metrics
    from ..mpc import SOLVERS
    from ..sim import simulate

    loaded = load_profile_or_exit(profile, backend, model)
    if solver is not None and solver not in SOLVERS:
        raise fail(f"unknown solver {solver!r}; choose one of {', '.join(SOLVERS)}")
    try:
        given = parse_parameter_args([*(params or []), *(assignments or [])])
    except ValueError as exc:
        raise fail(f"parameters: {exc}") from None
    track_obj = load_track_or_exit(track)
    try:
        values, report = validate_parameters(
            loaded, given, _start_context(loaded, track_obj), strict
        )
    except ValueError as exc:
        raise fail(str(exc)) from None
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
    timing = ms_percentiles(trajectory.solve_ms)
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
        from ..eval.plots import plot_run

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


def register(app: typer.Typer, groups: dict[str, typer.Typer]) -> None:
    """Add the sim commands to the app."""
    app.command("sim")(sim_command)
