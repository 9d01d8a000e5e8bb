"""``policyllm eval safety`` (adversarial soak) and ``policyllm replay`` (audit-log replay)."""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.markup import escape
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

__all__ = ["register", "eval_safety_command", "replay_command"]


def _fail(message: str) -> typer.Exit:
    err_console.print(f"[red]error[/red]: {escape(message)}", highlight=False)
    return typer.Exit(2)


def eval_safety_command(
    proposals: Annotated[int, typer.Option("--proposals", min=1,
                                           help="hostile proposals in total")] = 500,
    path: Annotated[str, typer.Option(
        "--path", help="how a proposal travels: pipeline (the drive loop: decision, tuner, "
                       "guard, store), tuner (tuner stage + guard) or guard (raw JSON into the "
                       "guard)")] = "pipeline",
    seed: Annotated[int, typer.Option("--seed", help="seed of the hostile backend")] = 0,
    period_s: Annotated[float | None, typer.Option(
        "--period-s", help="seconds between proposals (default: the profile's decision period)"
    )] = None,
    track_limits: Annotated[bool, typer.Option(
        "--track-limits/--no-track-limits",
        help="give the guard the track's speed limit and a minimum braking")] = True,
    strict: Annotated[bool, typer.Option(
        "--strict", help="exit 1 when a target is missed")] = False,
    profile: ProfileOpt = None,
    track: TrackOpt = None,
    backend: BackendOpt = None,
    model: ModelOpt = None,
    json_out: JsonOpt = None,
) -> None:
    """Closed loop on every built-in track while a hostile backend proposes every period."""
    from .eval.safety import PROPOSERS, SafetyConfig, run_safety_soak
    from .sim.builtin_tracks import BUILTIN_TRACKS

    loaded = load_profile_or_exit(profile, backend, model)
    if path != "pipeline" and path not in PROPOSERS:
        raise _fail(f"--path must be pipeline, {' or '.join(PROPOSERS)}; got {path!r}")
    if period_s is not None and period_s <= 0:
        raise _fail("--period-s must be positive")
    tracks = tuple(BUILTIN_TRACKS)
    if track is not None:
        if track not in BUILTIN_TRACKS:
            raise _fail(f"the soak runs on built-in tracks ({', '.join(BUILTIN_TRACKS)}); "
                        f"got {track!r}")
        tracks = (track,)
    if backend is not None or model is not None:
        err_console.print("note: the soak's model is the hostile backend; --backend/--model "
                          "are not used")
    config = SafetyConfig(proposals=proposals, tracks=tracks, seed=seed, period_s=period_s,
                          track_limits=track_limits)
    package_log = logging.getLogger("policyllm")
    level_before = package_log.level
    package_log.setLevel(logging.ERROR)  # hostile proposals would flood the console
    try:
        report = run_safety_soak(loaded, config, proposer=path,
                                 progress=lambda line: console.print(f"[dim]{escape(line)}[/dim]"))
    finally:
        package_log.setLevel(level_before)
    document = report.to_dict()
    _print_report(document)
    write_json(json_out, document)
    if strict and not document["passed"]:
        raise typer.Exit(1)


_ROWS = (
    ("hostile proposals", "proposals"),
    ("commits", "commits"),
    ("commits outside the space", "commits_outside_space"),
    ("relation violations", "relation_violations"),
    ("MPC steps with a set outside", "applied_outside_space"),
    ("MPC steps", "mpc_steps"),
    ("MPC failed steps", "mpc_failed_steps"),
    ("  shifted-plan fallback", "mpc_fallback_shifted"),
    ("  brake fallback", "mpc_fallback_brake"),
    ("crashes", "crashes"),
    ("  attributable to commits", "crashes_attributable"),
    ("deadline misses (wall)", "deadline_misses"),
    ("  of which cold starts", "deadline_misses_cold"),
    ("deadline misses (CPU time)", "deadline_misses_cpu"),
    ("episodes", "episodes"),
    ("simulated s", "simulated_s"),
)


def _print_report(document: dict) -> None:
    tracks = document["tracks"]
    totals = document["totals"]
    table = Table(title=f"adversarial soak ({document['backend']}, path {document['proposer']})")
    table.add_column("")
    for t in tracks:
        table.add_column(t["track"], justify="right")
    table.add_column("total", justify="right")
    for label, key in _ROWS:
        cells = [f"{t[key]:.0f}" if isinstance(t[key], float) else str(t[key]) for t in tracks]
        total = totals.get(key, "")
        table.add_row(label, *cells, f"{total:.0f}" if isinstance(total, float) else str(total))
    table.add_row("MPC step p50/p99 ms (wall)",
                  *[f"{t['step_ms_p50']:.1f}/{t['step_ms_p99']:.1f}" for t in tracks], "")
    table.add_row("MPC step p99/max ms (CPU)",
                  *[f"{t['step_cpu_ms_p99']:.1f}/{t['step_cpu_ms_max']:.1f}" for t in tracks], "")
    console.print(table)
    console.print(f"proposal outcomes: {totals['outcomes']}")
    console.print(f"deadline {totals['deadline_ms']:g} ms met on {totals['deadline_met_pct']:.3f}% "
                  f"of MPC steps (wall), {totals['deadline_met_cpu_pct']:.3f}% (thread CPU "
                  f"time); load average {document['load_average']}")
    if totals.get("baseline_mpc_steps"):
        console.print(f"baseline (default set, no proposals, same machine): deadline met on "
                      f"{totals['baseline_deadline_met_pct']:.3f}% (wall), "
                      f"{totals['baseline_deadline_met_cpu_pct']:.3f}% (CPU time) of "
                      f"{totals['baseline_mpc_steps']} steps")
    for name, ok in document["targets"].items():
        mark = "[green]PASS[/green]" if ok else "[red]FAIL[/red]"
        console.print(f"  {mark} {name}")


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
    from .llm import LLMError, make_backend
    from .replay import ReplayError, profile_from_header, replay_log
    from .spec import BackendSettings
    from .stages.audit import AuditFormatError, read_audit_log

    try:
        header = read_audit_log(log_file)[0]
        loaded = profile_from_header(header, profile)
    except (AuditFormatError, ReplayError) as exc:
        raise _fail(str(exc)) from None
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
        raise _fail("the scripted backend replays given outputs: pass --model OUTPUTS.json")
    try:
        settings = BackendSettings.model_validate(
            {**loaded.backend.model_dump(), "kind": kind, "model": name})
        model_backend = make_backend(settings)
    except (ValueError, LLMError, OSError) as exc:
        raise _fail(f"cannot start the backend: {exc}") from None
    try:
        report = replay_log(log_file, model_backend, profile=loaded, limit=limit)
    except ReplayError as exc:
        raise _fail(str(exc)) from None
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
    """Add ``eval safety`` and ``replay``."""
    groups["eval"].command("safety")(eval_safety_command)
    app.command("replay")(replay_command)
