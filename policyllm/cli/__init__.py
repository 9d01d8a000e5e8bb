"""The ``policyllm`` command line: a thin typer app; every command calls into the library.

One module per command group, each with ``register(app, groups)``; shared options and helpers
live in :mod:`policyllm.cli.common`.
"""

from __future__ import annotations

import typer

from . import (
    bag,
    bench,
    check,
    dataset,
    decide,
    drive,
    eval,
    memories,
    quantize,
    replay,
    ros,
    sim,
    sweep,
    train,
    tune,
)

__all__ = ["app", "main"]

app = typer.Typer(
    name="policyllm",
    help="LLM-in-the-loop driving with a guarded kinematic MPC.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
groups: dict[str, typer.Typer] = {
    "bench": typer.Typer(help="compute benchmarks (JSON out)", no_args_is_help=True),
    "eval": typer.Typer(help="accuracy, adaptability and safety evaluations", no_args_is_help=True),
    "memories": typer.Typer(help="inspect and search retrieval memories", no_args_is_help=True),
    "dataset": typer.Typer(help="generate labelled datasets", no_args_is_help=True),
    "ros": typer.Typer(help="ROS 1 nodes: the tuning layer and our simulator (extra: ros)",
                       no_args_is_help=True),
}


@app.callback()
def _root() -> None:
    """LLM-in-the-loop driving with a guarded kinematic MPC."""


for module in (check, tune, sim, bench, memories, decide, dataset, bag, drive, eval, replay,
               ros, train, quantize, sweep):
    module.register(app, groups)

for group_name, group in groups.items():
    if group.registered_commands or group.registered_groups:
        app.add_typer(group, name=group_name)


def main() -> None:
    """Entry point of the ``policyllm`` script."""
    app()
