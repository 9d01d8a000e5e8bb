"""``policyllm drive`` (the closed loop with the stages) and ``policyllm eval control``."""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.live import Live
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
from .spec import Profile

__all__ = ["register", "drive_command", "eval_control_command", "make_backend_or_exit",
           "load_track_or_exit", "print_tuner_result", "DEFAULT_DRIVE_SECONDS"]

log = logging.getLogger(__name__)

DEFAULT_DRIVE_SECONDS = 30.0  # [s] simulated


def _fail(message: str) -> typer.Exit:
    err_console.print(f"[red]error[/red]: {message}", highlight=False)
    return typer.Exit(2)


def load_track_or_exit(track: str | None) -> Any:
    from .sim.registry import get_track
    from .sim.track import TrackError

    try:
        return get_track(track)
    except TrackError as exc:
        raise _fail(f"--track: {exc}") from None
    except (OSError, ValueError) as exc:
        raise _fail(f"--track {track!r}: {exc}") from None


def make_backend_or_exit(profile: Profile, leave_core_for_control: bool = False) -> Any:
    """The profile's backend; with ``leave_core_for_control`` and no ``backend.threads`` set,
    llama.cpp gets one core less than the machine has, so the MPC keeps a core to itself."""
    import os

    from .llm import LLMError, make_backend

    settings = profile.backend
    if leave_core_for_control and settings.kind == "llamacpp" and settings.threads is None:
        settings = settings.model_copy(update={"threads": max(1, (os.cpu_count() or 2) - 1)})
    try:
        return make_backend(settings)
    except LLMError as exc:
        raise _fail(f"backend {profile.backend.kind} ({profile.backend.model}): {exc}") from None


def _memories(profile: Profile, embedder_factory: Callable[[], Any] | None = None) -> Any:
    """The profile's memory store (None, logged, when the embedder cannot load)."""
    from .rag import EmbedderUnavailable, MemoryStore
    from .spec import SpecError

    try:
        embedder = embedder_factory() if embedder_factory is not None else None
        store = MemoryStore.from_settings(profile.memories, profile.parameters, embedder)
        store.warm()  # embeds the memories (from the disk cache when it has them) ...
        load = getattr(store.embedder, "load", None)
        if callable(load):
            load()  # ... and loads the model for the queries, before the car moves
    except EmbedderUnavailable as exc:
        err_console.print(f"[yellow]retrieval off[/yellow]: {exc}", highlight=False)
        return None
    except SpecError as exc:
        raise _fail(f"memories: {exc}") from None
    return store


# ----------------------------------------------------------------------------- drive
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
    table.add_row("decisions", str(summary["decisions"]))
    table.add_row("commits", f"{summary['commits']} ({summary['modified_commits']} changed by "
                             "the guard)")
    table.add_row("rejected proposals", str(summary["rejected_proposals"]))
    table.add_row("cycles", ", ".join(f"{k} {v}" for k, v in summary["cycle_status"].items())
                  or "0")
    if latency["n"]:
        table.add_row("model latency", f"p50 {latency['p50'] / 1e3:.2f} s, max "
                                       f"{latency['max'] / 1e3:.2f} s ({latency['n']} calls)")
    else:
        table.add_row("model latency", "no model call")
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
    json_out: JsonOpt = None,
) -> None:
    """Drive the car in closed loop: sim + MPC + decision + tuner + guard."""
    from .stages.audit import AuditLog
    from .stages.pipeline import (
        DEFAULT_INSTRUCTIONS,
        PipelineHooks,
        ProfileReload,
        parse_instruction,
        pipeline_from_parts,
    )

    if latency not in ("realtime", "instant"):
        raise _fail("--latency must be realtime or instant")
    try:
        schedule = [parse_instruction(i) for i in (instruction or DEFAULT_INSTRUCTIONS)]
    except ValueError as exc:
        raise _fail(f"--instruction: {exc}") from None
    from .faults import FAULT_KINDS, PipelineParts, apply_fault
    from .mpc.controller import KinematicMPC

    if fault is not None and fault not in FAULT_KINDS:
        raise _fail(f"--fault: unknown kind {fault!r}; choose from {', '.join(FAULT_KINDS)}")
    loaded = load_profile_or_exit(profile, backend, model)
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
    memories = _memories(loaded, parts.embedder_factory)
    audit = AuditLog(log_path)
    lines: list[str] = []

    def on_cycle(record: Any) -> None:
        line = _cycle_line(record)
        if line is not None:
            lines.append(line)
            if view is not None:
                view.console.print(line, highlight=False)
            else:
                console.print(line, highlight=False)

    hooks.on_cycle = on_cycle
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
        from .eval.plots import Marker, plot_run

        marks = [Marker(xy=(float(c.x), float(c.y)), label=f"t={c.time:.1f}s")
                 for c in result.trajectory.changes]
        plot_run(track_obj, result.trajectory, plot, markers=marks,
                 title=f"{track_obj.name}: {summary['commits']} commit(s), "
                       f"{summary['laps']} lap(s), {summary['crashes']} crash(es)")
        console.print(f"plot: {plot}")
    if log_path is not None:
        console.print(f"audit log: {log_path} ({sum(audit.counts.values())} records)")
    write_json(json_out, summary)


# ----------------------------------------------------------------------------- eval control
def eval_control_command(
    forms: Annotated[str | None, typer.Option(
        "--forms", help="comma-separated proposal forms to measure (default: the profile's)")
    ] = None,
    top_k: Annotated[str | None, typer.Option(
        "--top-k", help="comma-separated top-k values (default: the profile's and 0, the RAG "
        "ablation)")] = None,
    seconds: Annotated[float, typer.Option("--seconds", min=1.0,
                                           help="simulated seconds per run")] = 15.0,
    verbose: Annotated[bool, typer.Option("--verbose/--quiet",
                                          help="print every instruction's result")] = True,
    profile: ProfileOpt = None,
    track: TrackOpt = None,
    backend: BackendOpt = None,
    model: ModelOpt = None,
    json_out: JsonOpt = None,
) -> None:
    """Control adaptability vs the default-parameter baseline (the paper's Table III)."""
    from .eval.control import ControlProtocol, markdown_table, run_control_eval

    loaded = load_profile_or_exit(profile, backend, model)
    form_list = [f.strip() for f in (forms or loaded.tuner.form).split(",") if f.strip()]
    bad = [f for f in form_list if f not in ("numeric", "levels")]
    if bad:
        raise _fail(f"--forms: unknown form(s) {', '.join(bad)}; use numeric, levels")
    try:
        ks = ([int(k) for k in top_k.split(",")] if top_k
              else list(dict.fromkeys([loaded.tuner.top_k, 0])))
    except ValueError:
        raise _fail(f"--top-k: {top_k!r} is not a comma-separated list of integers") from None
    if any(k < 0 for k in ks):
        raise _fail("--top-k values must be >= 0")
    track_obj = load_track_or_exit(track)
    backend_obj = make_backend_or_exit(loaded)
    memories = _memories(loaded) if any(k > 0 for k in ks) else None
    configs = [(f, k) for f in form_list for k in ks]
    console.print(f"eval control on {track_obj.name}: {len(configs)} configuration(s) × 20 "
                  f"instructions, {seconds:g} s runs", highlight=False)
    report = run_control_eval(
        loaded, track_obj, backend_obj, memories=memories, configs=configs,
        protocol=ControlProtocol(seconds=seconds),
        progress=(lambda line: console.print(line, highlight=False, markup=False))
        if verbose else None,
    )
    console.print()
    console.print(markdown_table(report), markup=False, highlight=False)
    head = report.headline
    console.print(
        f"\nheadline ({head.label}): average improvement {head.average_improvement_pct():+.1f} %, "
        f"unsafe commits {head.unsafe_commits}, crashes {head.crashes}; "
        f"{report.runs} closed-loop runs in {report.wall_s:.0f} s",
        highlight=False,
    )
    improved = [c for c, v in head.improvement_pct().items() if math.isfinite(v) and v > 0]
    missed = [c for c in head.cases() if c not in improved]
    if missed:
        console.print(f"[yellow]not improved[/yellow]: {', '.join(missed)}", highlight=False)
    write_json(json_out, report.to_dict())


def print_tuner_result(result: Any) -> None:
    """Console lines for one tuner run: memories, raw output, proposal, guard explanation."""
    if result.retrieved:
        console.print("memories: " + ", ".join(f"{m.id} ({m.score:.2f})" for m in result.retrieved),
                      highlight=False)
    if result.retrieval_error:
        console.print(f"[yellow]retrieval off[/yellow]: {result.retrieval_error}", highlight=False)
    console.print(f"model output: {result.raw_output!r}", highlight=False, markup=False)
    if result.chosen:
        console.print(f"picked: {', '.join(result.chosen)}", highlight=False)
    for note in result.notes:
        console.print(f"  {note}", highlight=False, markup=False)
    if result.error:
        console.print(f"[red]tuner error[/red] ({result.error_kind}): {result.error}",
                      highlight=False)
    for line in result.explanation():
        console.print(f"[yellow]guard[/yellow] {line}", highlight=False)


def register(app: typer.Typer, groups: dict[str, typer.Typer]) -> None:
    """Add ``drive`` and ``eval control``."""
    app.command("drive")(drive_command)
    groups["eval"].command("control")(eval_control_command)


def tune_instruction(
    instruction: str,
    current: Path | None,
    state: Path | None,
    profile: Path | None,
    backend: str | None,
    model: str | None,
    json_out: Path | None,
) -> None:
    """``policyllm tune --instruction TEXT``: the tuner stage proposes, the guard reviews.

    Exit 0 when the guard accepts (as proposed or changed), 1 when it rejects or the tuner
    fails; the JSON holds ``proposal``, ``verdict``, ``committed`` and the whole tuner run.
    """
    from .cli_guard import _read_context, _read_current, print_verdict
    from .stages.tuner import TunerStage

    loaded = load_profile_or_exit(profile, backend, model)
    current_values = _read_current(current) if current is not None else (
        loaded.parameters.defaults())
    context = _read_context(state, loaded) if state is not None else None
    backend_obj = make_backend_or_exit(loaded)
    memories = _memories(loaded) if loaded.tuner.top_k > 0 else None
    tuner = TunerStage(loaded.parameters, backend_obj, settings=loaded.tuner, memories=memories)
    safe_current, notes = tuner.guard.safe_current(current_values)
    for note in notes:
        console.print(f"[cyan]note[/cyan] {note}", highlight=False)
    result = tuner.run(instruction, safe_current, context)
    print_tuner_result(result)
    if result.verdict is not None:
        print_verdict(result.verdict, loaded)
    document = {
        "instruction": instruction,
        "proposal": result.proposal,
        "verdict": result.verdict.to_dict() if result.verdict is not None else None,
        "committed": result.verdict.committed if result.verdict is not None else None,
        "tuner": result.to_dict(),
        "profile": loaded.name,
    }
    write_json(json_out, document)
    if result.verdict is None or not result.verdict.accepted:
        raise typer.Exit(1)
