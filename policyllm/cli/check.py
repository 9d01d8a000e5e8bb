"""``policyllm check``: its commands, each a thin call into the library."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from ..spec import SpecError, load_profile
from .common import (
    JsonOpt,
    TrackOpt,
    console,
    err_console,
    load_track_or_exit,
    write_json,
)


def check(
    profile: Annotated[Path | None, typer.Argument(help="profile YAML (default: built-in)")] = None,
    fuzz: Annotated[int, typer.Option(
        "--fuzz", min=0, help="also run the guard's safety properties on N hypothesis cases "
        "(hostile proposals from car states on the tracks); exit 1 with the counterexample "
        "as YAML on stdout when one breaks")] = 0,
    track: TrackOpt = None,
    seed: Annotated[int, typer.Option("--seed", help="hypothesis seed for --fuzz")] = 0,
    mpc_every: Annotated[int, typer.Option(
        "--mpc-every", min=0, help="--fuzz: about one case in K also gets a zero-slack MPC "
        "solve with the committed set (0: none)")] = 0,
    json_out: JsonOpt = None,
) -> None:
    """Validate a driving profile: exit 0 when valid, 2 listing every problem otherwise.

    With ``--fuzz N`` also check the guard's properties on N cases (committed set inside the
    space, relations hold, feasibility from the car's state): exit 1 printing the shrunk
    counterexample as YAML on stdout (the other lines go to stderr) when one breaks."""
    try:
        loaded = load_profile(profile)
    except SpecError as exc:
        err_console.print(
            f"[red]invalid[/red] {exc.source or profile}: {len(exc.problems)} problem(s)",
            soft_wrap=True,
        )
        for problem in exc.problems:
            err_console.print(
                f"  - {problem.describe(exc.source)}", markup=False, highlight=False, soft_wrap=True
            )
        raise typer.Exit(2) from None
    space = loaded.parameters
    # with --fuzz the human-readable lines go to stderr, so stdout is the YAML counterexample
    out = err_console if fuzz else console
    out.print(
        f"[green]valid[/green] profile {loaded.name!r}: {len(space.parameters)} parameters, "
        f"{len(space.relations)} relations, {len(loaded.behaviours)} behaviours, "
        f"MPC N={loaded.mpc.horizon} dt={loaded.mpc.dt_s:g}s ({loaded.mpc.solver}), "
        f"backend {loaded.backend.kind}:{loaded.backend.model}",
        highlight=False,
        soft_wrap=True,
    )
    if fuzz:
        _fuzz(loaded, fuzz, track, seed, mpc_every, json_out)


def register(app: typer.Typer, groups: dict[str, typer.Typer]) -> None:
    """Add the check commands to the app."""
    app.command("check")(check)


def _fuzz(loaded, n: int, track: str | None, seed: int, mpc_every: int, json_out) -> None:
    from ..testing import fuzz_profile

    tracks = [load_track_or_exit(track)] if track else None
    err_console.print(f"fuzzing the guard of {loaded.name!r}: {n} cases (seed {seed})",
                      highlight=False)
    report = fuzz_profile(loaded, n, tracks=tracks, seed_value=seed, mpc_every=mpc_every)
    if json_out is not None:
        write_json(json_out, {"profile": report.profile, "examples": report.examples,
                              "mpc_probes": report.mpc_probes, "tracks": report.tracks,
                              "seed": report.seed, "passed": report.passed,
                              "elapsed_s": report.elapsed_s, "violations": report.violations,
                              "counterexample": report.counterexample})
    if report.passed:
        err_console.print(f"[green]fuzz passed[/green]: {report.examples} cases on "
                          f"{', '.join(report.tracks)}, {report.mpc_probes} MPC solves, "
                          f"{report.elapsed_s:.1f} s", highlight=False)
        return
    err_console.print(f"[red]fuzz found a counterexample[/red] after {report.examples} cases:",
                      highlight=False)
    print(report.to_yaml(), end="")
    raise typer.Exit(1)
