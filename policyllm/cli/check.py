"""``policyllm check``: its commands, each a thin call into the library."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from ..spec import SpecError, load_profile
from .common import (
    console,
    err_console,
)


def check(
    profile: Annotated[Path | None, typer.Argument(help="profile YAML (default: built-in)")] = None,
) -> None:
    """Validate a driving profile: exit 0 when valid, 2 listing every problem otherwise."""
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
    console.print(
        f"[green]valid[/green] profile {loaded.name!r}: {len(space.parameters)} parameters, "
        f"{len(space.relations)} relations, {len(loaded.behaviours)} behaviours, "
        f"MPC N={loaded.mpc.horizon} dt={loaded.mpc.dt_s:g}s ({loaded.mpc.solver}), "
        f"backend {loaded.backend.kind}:{loaded.backend.model}",
        highlight=False,
        soft_wrap=True,
    )


def register(app: typer.Typer, groups: dict[str, typer.Typer]) -> None:
    """Add the check commands to the app."""
    app.command("check")(check)
