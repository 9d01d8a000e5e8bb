"""``policyllm replay``: its commands, each a thin call into the library."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer
from rich.markup import escape
from rich.table import Table

from .common import (
    BackendOpt,
    JsonOpt,
    ModelOpt,
    ProfileOpt,
    TrackOpt,
    console,
    fail,
    write_json,
)


def replay_command(
    log_file: Annotated[Path, typer.Argument(help="audit log from policyllm drive --log")],
    limit: Annotated[int | None, typer.Option("--limit", min=1,
                                              help="replay at most this many cycles")] = None,
    show: Annotated[int, typer.Option("--show", min=0,
                                      help="print at most this many differences")] = 20,
    profile: ProfileOpt = None,
    track: TrackOpt = None,
    backend: BackendOpt = None,
    model: ModelOpt = None,
    json_out: JsonOpt = None,
) -> None:
    """Re-run a drive log's decision and tuner inputs through a model and compare."""
    from ..llm import LLMError, make_backend
    from ..replay import ReplayError, profile_from_header, replay_log
    from ..spec import BackendSettings
    from ..stages.audit import AuditFormatError, read_audit_log

    try:
        header = read_audit_log(log_file)[0]
        loaded = profile_from_header(header, profile)
    except (AuditFormatError, ReplayError) as exc:
        raise fail(str(exc)) from None
    recorded = header.get("backend") or {}
    kind = backend if backend is not None else str(recorded.get("kind", loaded.backend.kind))
    if model is not None:
        name = model
    elif backend is None:  # the recorded model ("builtin:FILE.gguf" is the built-in one)
        name = str(recorded.get("model") or loaded.backend.model)
        name = "builtin" if name.startswith("builtin:") else name
    else:
        name = loaded.backend.model
    if kind == "scripted" and model is None:
        raise fail("the scripted backend replays given outputs: pass --model OUTPUTS.json")
    try:
        settings = BackendSettings.model_validate(
            {**loaded.backend.model_dump(), "kind": kind, "model": name})
        model_backend = make_backend(settings)
    except (ValueError, LLMError, OSError) as exc:
        raise fail(f"cannot start the backend: {exc}") from None
    try:
        report = replay_log(log_file, model_backend, profile=loaded, limit=limit)
    except ReplayError as exc:
        raise fail(str(exc)) from None
    document = report.to_dict()
    _print_replay(document, show)
    write_json(json_out, document)


def _print_replay(document: dict[str, Any], show: int) -> None:
    summary = document["summary"]
    recorded = document["recorded_backend"]
    console.print(f"replayed {summary['cycles_replayed']} cycle(s) of {document['log']} "
                  f"(recorded with {recorded.get('kind')}:{recorded.get('model')}) through "
                  f"{document['backend']}:{document['model']}", highlight=False)
    table = Table()
    for column in ("", "compared", "same", "different", "agreement %"):
        table.add_column(column, justify="left" if not column else "right")
    for label, key in (("decisions", "decisions"), ("proposals", "proposals"),
                       ("tuner prompts rebuilt", "prompts_rebuilt_identically")):
        rate = summary[key]
        pct = "-" if rate["agreement_pct"] is None else f"{rate['agreement_pct']:.1f}"
        table.add_row(label, str(rate["compared"]), str(rate["same"]), str(rate["different"]),
                      pct)
    console.print(table)
    if summary["cycles_skipped"]:
        console.print(f"not replayed (nothing recorded to replay): {summary['cycles_skipped']}")
    shown = 0
    for cycle in document["cycles"]:
        if shown >= show:
            break
        if cycle["decision_same"] is not False and cycle["proposal_same"] is not False:
            continue
        shown += 1
        console.print(f"cycle {cycle['cycle']} t={cycle['t_s']:.2f}s "
                      f"{escape(cycle['instruction'])!s}", highlight=False)
        if cycle["decision_same"] is False:
            console.print(f"  decision: recorded {_brief(cycle['recorded_decision'])} | "
                          f"replayed {_brief(cycle['replayed_decision'])}", highlight=False)
        if cycle["proposal_same"] is False:
            console.print(f"  proposal: recorded {cycle['recorded_parsed']} | replayed "
                          f"{cycle['replayed_parsed']}", markup=False, highlight=False)
    verdict = "reproduced" if summary["reproduced"] else "differs"
    console.print(f"result: {verdict}")


def _brief(decision: dict[str, Any] | None) -> str:
    if not decision:
        return "-"
    text = f"{decision.get('action')}"
    if decision.get("behaviour"):
        text += f" ({decision['behaviour']})"
    return escape(text)


def register(app: typer.Typer, groups: dict[str, typer.Typer]) -> None:
    """Add the replay commands to the app."""
    app.command("replay")(replay_command)
