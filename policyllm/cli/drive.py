"""``policyllm drive``: its commands, each a thin call into the library."""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.live import Live
from rich.markup import escape
from rich.table import Table

from .common import (
    AdapterOpt,
    BackendOpt,
    JsonOpt,
    ModelOpt,
    ProfileOpt,
    TrackOpt,
    console,
    fail,
    load_profile_or_exit,
    load_track_or_exit,
    make_backend_or_exit,
    memories_or_none,
    write_json,
)

log = logging.getLogger(__name__)


DEFAULT_DRIVE_SECONDS = 30.0  # [s] simulated


def _fmt_diff(diff: dict[str, tuple[float, float]]) -> str:
    return ", ".join(f"{k} {a:g}→{b:g}" for k, (a, b) in diff.items()) or "—"


def _live_table(snapshot: Any, seconds: float) -> Table:
    table = Table.grid(padding=(0, 2))
    table.add_column(style="bold")
    table.add_column()
    table.add_row("time", f"{snapshot.t_s:5.1f} / {seconds:g} s"
                  + ("   [cyan]model working…[/cyan]" if snapshot.in_flight else ""))
    table.add_row("speed", f"{snapshot.speed_mps:+.2f} m/s")
    table.add_row("lateral offset", f"{snapshot.lateral_offset_m:+.2f} m (from the centerline)")
    table.add_row("instruction", snapshot.instruction or "—")
    table.add_row("last decision", snapshot.last_decision)
    table.add_row("last commit", snapshot.last_commit)
    table.add_row("cycles / commits", f"{snapshot.cycles} / {snapshot.commits}")
    return table


def _cycle_line(record: Any) -> str | None:
    """One printed line per cycle that did something worth seeing."""
    head = f"t={record.t_s:5.1f}s cycle {record.cycle}:"
    tuner = record.tuner
    decision = getattr(record, "decision", None)
    unmatched = (decision is not None and decision.fallback is not None
                 and decision.fallback.startswith("no behaviour matches"))
    if unmatched and record.status == "continue":
        return f"{head} [yellow]unmatched[/yellow] no behaviour fits; the model judged the window"
    if record.status == "continue":
        return None
    if record.status in ("skipped", "timeout", "error", "stale", "unfinished"):
        return f"{head} [yellow]{record.status}[/yellow] {record.error or ''}"
    picked = f" picked {', '.join(tuner.chosen)}" if tuner is not None and tuner.chosen else ""
    status = record.status
    colour = {"committed": "green", "unchanged": "white", "rejected": "red"}.get(status, "white")
    text = f"{head} [{colour}]{status}[/{colour}]{picked}"
    if record.diff:
        text += f" {_fmt_diff(record.diff)}"
    if tuner is not None and status in ("committed", "rejected"):
        for line in tuner.explanation():
            text += f"\n      [yellow]guard[/yellow] {line}"
    return text


def _summary_table(summary: dict[str, Any], result: Any) -> Table:
    metrics = summary["metrics"]
    latency = summary["model_latency_ms"]
    step = summary["mpc_step_ms"]
    table = Table(title="drive summary", show_header=False)
    table.add_column(style="bold")
    table.add_column()
    table.add_row("track", f"{summary['track']}, {summary['simulated_s']:.1f} s simulated in "
                           f"{summary['wall_s']:.1f} s")
    table.add_row("laps", str(summary["laps"]))
    table.add_row("crashes", str(summary["crashes"]))
    table.add_row("metrics", f"E_C {metrics['E_C']:.3f} m, E_V {metrics['E_V']:.3f} m/s "
                             f"(vs 1.25), E_R {metrics['E_R']:.3f} m/s, E_S {metrics['E_S']:.3f} "
                             f"m/s², mean speed {metrics['mean_speed_mps']:.2f} m/s")
    unmatched = sum(1 for c in result.cycles if c.decision is not None
                    and (c.decision.fallback or "").startswith("no behaviour matches"))
    table.add_row("decisions", f"{summary['decisions']} ({unmatched} on unmatched instructions,"
                               " judged by the model)")
    table.add_row("commits", f"{summary['commits']} ({summary['modified_commits']} changed by "
                             "the guard)")
    table.add_row("rejected proposals", str(summary["rejected_proposals"]))
    table.add_row("cycles", ", ".join(f"{k} {v}" for k, v in summary["cycle_status"].items())
                  or "0")
    tokens = summary["model_tokens"]
    table.add_row("model calls", f"{summary['model_calls']} ({tokens['prompt']} prompt + "
                                 f"{tokens['completion']} completion tokens)")
    if latency["n"]:
        table.add_row("model latency", f"p50 {latency['p50'] / 1e3:.2f} s, max "
                                       f"{latency['max'] / 1e3:.2f} s ({latency['n']} cycles "
                                       "with model calls)")
    else:
        table.add_row("model latency", "no model call")
    intent = summary["intent"]
    if intent:
        outcome = {e["kind"]: e for e in intent}
        reached = sum(e["kind"] == "intent_reached" for e in intent)
        missed = sum(e["kind"] == "intent_not_reached" for e in intent)
        retries = sum(e["kind"] == "intent_retry" for e in intent)
        table.add_row("intent check", f"{reached} reached, {retries} retries, {missed} not "
                                      f"reached" + ("" if "intent_unchecked" not in outcome
                                                    else ", some commits unchecked"))
    table.add_row("MPC step", f"p50 {step['p50']:.1f} ms, p99 {step['p99']:.1f} ms; "
                              f"{summary['mpc_deadline_misses']} of {summary['mpc_steps']} past "
                              f"{summary['mpc_deadline_ms']:g} ms; "
                              f"{summary['solver_failures']} failed solves")
    final = result.parameters
    table.add_row("parameters", ", ".join(f"{k} {v:g}" for k, v in final.items()))
    return table


def drive_command(
    seconds: Annotated[float, typer.Option("--seconds", min=0.1,
                                           help="simulated seconds to drive")] =
        DEFAULT_DRIVE_SECONDS,
    instruction: Annotated[
        list[str] | None,
        typer.Option("--instruction", help="'t=SECONDS:TEXT' (repeatable; plain TEXT: t=0). "
                     "Default: normal driving, the middle of the track at t=10, reverse at -1 m/s at t=20"),
    ] = None,
    plot: Annotated[Path | None, typer.Option("--plot", help="write a PNG of the run")] = None,
    log_path: Annotated[Path | None, typer.Option("--log", help="write the JSONL audit log")
                        ] = None,
    latency: Annotated[str, typer.Option(
        "--latency", help="realtime: model latency is charged in simulated time; instant: "
        "simulated time waits for the model")] = "realtime",
    fault: Annotated[str | None, typer.Option(
        "--fault", help="inject a fault (see policyllm.faults.FAULT_KINDS)")] = None,
    fault_start: Annotated[float, typer.Option(
        "--fault-start", help="simulated second the MPC fault / profile reload fault begins")
    ] = 4.0,
    live: Annotated[bool, typer.Option("--live/--no-live", help="show the live view")] = True,
    profile: ProfileOpt = None,
    track: TrackOpt = None,
    backend: BackendOpt = None,
    model: ModelOpt = None,
    adapter: AdapterOpt = None,
    json_out: JsonOpt = None,
) -> None:
    """Drive the car in closed loop: sim + MPC + decision + tuner + guard."""
    from ..stages.audit import AuditLog
    from ..stages.pipeline import (
        DEFAULT_INSTRUCTIONS,
        PipelineHooks,
        ProfileReload,
        parse_instruction,
        pipeline_from_parts,
    )

    if latency not in ("realtime", "instant"):
        raise fail("--latency must be realtime or instant")
    try:
        schedule = [parse_instruction(i) for i in (instruction or DEFAULT_INSTRUCTIONS)]
    except ValueError as exc:
        raise fail(f"--instruction: {exc}") from None
    from ..faults import FAULT_KINDS, PipelineParts, apply_fault
    from ..mpc.controller import KinematicMPC

    if fault is not None and fault not in FAULT_KINDS:
        raise fail(f"--fault: unknown kind {fault!r}; choose from {', '.join(FAULT_KINDS)}")
    loaded = load_profile_or_exit(profile, backend, model, adapter)
    track_obj = load_track_or_exit(track)
    backend_obj = make_backend_or_exit(loaded, leave_core_for_control=True)
    parts = PipelineParts(backend=backend_obj,
                          mpc=KinematicMPC(track_obj, loaded.mpc, loaded.parameters))
    hooks = PipelineHooks()
    tuner_options: dict[str, Any] = {}
    if fault is not None:
        hang_s = 2.0 * max(loaded.decision.timeout_s, loaded.tuner.timeout_s)  # past any timeout
        parts = apply_fault(fault, parts, start_s=fault_start, space=loaded.parameters,
                            control_dt_s=1.0 / loaded.mpc.rate_hz, hang_s=hang_s)
        if fault.startswith("model_"):
            tuner_options["choice_margin"] = 2.0  # always ask the model, so the fault can fire
        console.print(f"[yellow]fault[/yellow] {fault}: {FAULT_KINDS[fault].description}; "
                      f"expected: {FAULT_KINDS[fault].expected}", highlight=False)
        if fault == "profile_reload_error":
            parts.profile_loader(profile)  # the first load is the good one
            hooks.reloads = [ProfileReload(fault_start, profile)]
    memories = memories_or_none(loaded, parts.embedder_factory)
    audit = AuditLog(log_path)
    lines: list[str] = []

    def on_cycle(record: Any) -> None:
        line = _cycle_line(record)
        if line is not None:
            on_line(line)

    def on_event(event: dict[str, Any]) -> None:
        if str(event["kind"]).startswith("intent_"):
            colour = {"intent_reached": "green", "intent_retry": "yellow",
                      "intent_not_reached": "red"}.get(event["kind"], "cyan")
            on_line(f"t={event['t_s']:5.1f}s [{colour}]{event['kind']}[/{colour}] "
                    f"{escape(event['detail'])}")

    def on_line(line: str) -> None:
        lines.append(line)
        if view is not None:
            view.console.print(line, highlight=False)
        else:
            console.print(line, highlight=False)

    hooks.on_cycle = on_cycle
    hooks.on_event = on_event
    pipeline = pipeline_from_parts(
        loaded, track_obj, parts, memories=memories, audit=audit, hooks=hooks,
        latency=latency,  # type: ignore[arg-type]
        decision_cache_dir=None, tuner_options=tuner_options,
    )
    view: Live | None = None
    if live and console.is_terminal:
        view = Live(console=console, refresh_per_second=8, transient=True)
        hooks.on_progress = lambda snap: view.update(_live_table(snap, seconds))  # type: ignore[union-attr]
    console.print(f"driving {track_obj.name} for {seconds:g} s with {pipeline.tuner.model_name} "
                  f"({loaded.tuner.form} proposals, top-k {loaded.tuner.top_k}); "
                  + "; ".join(f"t={s.t_s:g}s: {s.text}" for s in schedule), highlight=False)
    try:
        if view is not None:
            with view:
                result = pipeline.run(seconds, schedule, header={"command": "drive",
                                                                   "fault": fault})
        else:
            result = pipeline.run(seconds, schedule, header={"command": "drive", "fault": fault})
    finally:
        audit.close()
    summary = result.summary()
    if fault is not None and parts.fault is not None:
        summary["fault"] = {"kind": fault, "injected": parts.fault.injected,
                            "expected": parts.fault.expected}
    console.print(_summary_table(summary, result))
    if plot is not None:
        from ..eval.plots import Marker, plot_run

        marks = [Marker(xy=(float(c.x), float(c.y)), label=f"t={c.time:.1f}s")
                 for c in result.trajectory.changes]
        plot_run(track_obj, result.trajectory, plot, markers=marks,
                 title=f"{track_obj.name}: {summary['commits']} commit(s), "
                       f"{summary['laps']} lap(s), {summary['crashes']} crash(es)")
        console.print(f"plot: {plot}")
    if log_path is not None:
        console.print(f"audit log: {log_path} ({sum(audit.counts.values())} records)")
    write_json(json_out, summary)


def register(app: typer.Typer, groups: dict[str, typer.Typer]) -> None:
    """Add the drive commands to the app."""
    app.command("drive")(drive_command)
