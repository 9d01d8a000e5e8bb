"""CLI commands of this area (filled in by the work on it)."""

from __future__ import annotations

import typer


def register(app: typer.Typer, groups: dict[str, typer.Typer]) -> None:
    """Add this module's commands to the app (none yet)."""
