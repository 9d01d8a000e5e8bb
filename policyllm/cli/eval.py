"""``policyllm eval``: its commands, each a thin call into the library."""

from __future__ import annotations

import logging
import math
from pathlib import Path
from typing import Annotated

import typer
from rich.markup import escape
from rich.table import Table

from .common import (
    AdapterOpt,
    BackendOpt,
    JsonOpt,
    ModelOpt,
    ModeOpt,
    ProfileOpt,
    RagOpt,
    TrackOpt,
    check_mode,
    console,
    decision_stage,
    err_console,
    fail,
    load_profile_or_exit,
    load_track_or_exit,
    make_backend_or_exit,
    memories_or_none,
    progress_bar,
    write_json,
)
from .sweep import RayOpt, WorkersOpt, run_with_progress


def eval_decision_command(
    dataset: Annotated[Path, typer.Option("--dataset", help="directory of LLMxRobot files")],
    data_format: Annotated[str, typer.Option("--format", help="dataset format")] = "llmxrobot",
    mode: ModeOpt = None,
    rag: RagOpt = None,
    limit: Annotated[int | None, typer.Option("--limit", min=1,
                                              help="use at most N windows")] = None,
    instructions: Annotated[str, typer.Option(
        "--instructions", help="paper: the paper's eight wordings; paraphrased: two other "
        "wordings of each")] = "paper",
    wordings_split: Annotated[str | None, typer.Option(
        "--wordings", help="instead of the fixed wordings: the generated wordings of this split "
        "(train, dev or test) whose target is one of the paper's eight behaviours")] = None,
    checks_name: Annotated[str | None, typer.Option(
        "--checks", help="paper: the paper's published check definitions (default for the "
        "llmxrobot format); project: the project's own definitions")] = None,
    spec_cache: Annotated[Path | None, typer.Option(
        "--spec-cache", help="keep compiled specs in this directory (default: memory only, "
        "so every run compiles afresh)")] = None,
    workers: WorkersOpt = 1,
    ray: RayOpt = None,
    profile: ProfileOpt = None,
    track: TrackOpt = None,
    backend: BackendOpt = None,
    model: ModelOpt = None,
    adapter: AdapterOpt = None,
    json_out: JsonOpt = None,
) -> None:
    """Decision accuracy on the paper's eight instructions, per instruction and overall."""
    from ..eval.dataset import read_dataset
    from ..eval.decision import evaluate_decisions, labelled_windows, markdown_tables
    from ..llm import LLMError
    from ..rag import EmbedderUnavailable
    from ..scale.decision import DecisionSetup, decision_checks
    from ..state import StateFormatError

    check_mode(mode)
    if instructions not in ("paper", "paraphrased"):
        err_console.print(f"[red]--instructions must be paper or paraphrased[/red], "
                          f"got {instructions!r}")
        raise typer.Exit(2)
    if data_format != "llmxrobot":
        err_console.print(f"[red]--format must be llmxrobot[/red], got {data_format!r}")
        raise typer.Exit(2)
    checks_name = checks_name or "paper"  # the paper's definitions for the llmxrobot format
    if checks_name not in ("paper", "project"):
        err_console.print(f"[red]--checks must be paper or project[/red], got {checks_name!r}")
        raise typer.Exit(2)
    if wordings_split is not None and wordings_split not in ("train", "dev", "test"):
        err_console.print(f"[red]--wordings must be train, dev or test[/red], "
                          f"got {wordings_split!r}")
        raise typer.Exit(2)
    checks = decision_checks(instructions, checks_name, wordings_split)
    loaded = load_profile_or_exit(profile, backend, model, adapter)
    try:
        files = read_dataset(dataset)
    except StateFormatError as exc:
        err_console.print(f"[red]bad dataset[/red]: {exc}", highlight=False)
        raise typer.Exit(2) from None
    windows = labelled_windows(files, limit)
    stage = decision_stage(loaded, mode, rag, spec_cache if spec_cache is not None else False)
    try:
        if workers > 1 or ray is not None:  # one instruction per episode (scale.decision)
            report = _parallel_decisions(
                DecisionSetup(loaded, dataset, limit, mode, rag, spec_cache or False,
                              instructions, checks_name, wordings_split), workers, ray)
        else:
            with progress_bar() as bar:
                task = bar.add_task(f"{stage.mode} decisions", total=len(windows) * len(checks))
                report = evaluate_decisions(stage, windows, checks,
                                            progress=lambda k: bar.advance(task, k))
    except EmbedderUnavailable as exc:
        err_console.print(f"[red]embedder unavailable[/red]: {exc}", highlight=False)
        raise typer.Exit(3) from None
    except LLMError as exc:
        err_console.print(f"[red]model failed[/red]: {exc}", highlight=False)
        raise typer.Exit(3) from None
    report.limit = limit
    if wordings_split is None:
        console.print(markdown_tables(report), highlight=False, markup=False, soft_wrap=True)
    data = report.to_json()
    if wordings_split is not None:
        by_key: dict[str, list[int]] = {}
        for case in report.cases:
            tally = by_key.setdefault(case.key.split("_")[0] if case.key.startswith("faster")
                                      else case.key, [0, 0])
            tally[0] += case.correct
            tally[1] += case.n
        data["by_behaviour"] = {k: round(c / n, 4) for k, (c, n) in by_key.items()}
        console.print(f"{wordings_split} wordings: {len(report.cases)} instructions; "
                      + ", ".join(f"{k} {100 * v:.1f}%" for k, v in data["by_behaviour"].items()),
                      highlight=False, soft_wrap=True)
    data["instructions"] = instructions
    data["checks"] = checks_name
    data["wordings"] = wordings_split
    lat = data["latency"]
    console.print(
        f"\n{data['judgements']} judgements on {data['n']} windows, "
        f"{data['model_calls']} model calls, {data['fallbacks']} fallbacks; "
        f"per window p50 {lat['window_ms'].get('p50', 0):.3f} ms"
        + (f", evaluation p50 {lat['window_eval_ms']['p50'] * 1000:.1f} µs"
           if lat["window_eval_ms"].get("count") else "")
        + (f", per model call p50 {lat['model_call_ms']['p50']:.0f} ms"
           if lat["model_call_ms"].get("count") else ""),
        highlight=False, soft_wrap=True,
    )
    write_json(json_out, data)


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
    wordings_split: Annotated[str | None, typer.Option(
        "--wordings", help="instead of the fixed instructions: 20 drawn from the generated "
        "wordings of this split (train, dev or test) for each case's memory")] = None,
    seed: Annotated[int, typer.Option("--seed", help="seed of the --wordings draw")] = 0,
    intent_check: Annotated[bool, typer.Option(
        "--intent-check/--no-intent-check", help="after each proposal, check in the closed-loop "
        "run that the compiled behaviour holds in time, else try the next memory (the "
        "pipeline's post-commit intent check; one process only)")] = True,
    workers: WorkersOpt = 1,
    ray: RayOpt = None,
    profile: ProfileOpt = None,
    track: TrackOpt = None,
    backend: BackendOpt = None,
    model: ModelOpt = None,
    adapter: AdapterOpt = None,
    json_out: JsonOpt = None,
) -> None:
    """Control adaptability vs the default-parameter baseline (the paper's Table III)."""
    from ..eval.control import CASES, ControlProtocol, markdown_table, run_control_eval
    from ..eval.control_wordings import missing_cases, wording_cases

    loaded = load_profile_or_exit(profile, backend, model, adapter)
    cases = CASES
    if wordings_split is not None:
        if workers > 1 or ray is not None:
            raise fail("--wordings runs in one process; leave out --workers / --ray")
        try:
            cases = wording_cases(wordings_split, seed=seed, space=loaded.parameters)
        except ValueError as exc:
            raise fail(f"--wordings: {exc}") from None
        left_out = missing_cases(cases)
        console.print(f"{wordings_split} wordings (seed {seed}): "
                      + ", ".join(f"{c.key} {len(c.instructions)}" for c in cases)
                      + (f"; no wordings for {', '.join(left_out)}" if left_out else ""),
                      highlight=False)
    form_list = [f.strip() for f in (forms or loaded.tuner.form).split(",") if f.strip()]
    bad = [f for f in form_list if f not in ("numeric", "levels")]
    if bad:
        raise fail(f"--forms: unknown form(s) {', '.join(bad)}; use numeric, levels")
    try:
        ks = ([int(k) for k in top_k.split(",")] if top_k
              else list(dict.fromkeys([loaded.tuner.top_k, 0])))
    except ValueError:
        raise fail(f"--top-k: {top_k!r} is not a comma-separated list of integers") from None
    if any(k < 0 for k in ks):
        raise fail("--top-k values must be >= 0")
    track_obj = load_track_or_exit(track)
    backend_obj = make_backend_or_exit(loaded)
    memories = memories_or_none(loaded) if any(k > 0 for k in ks) else None
    configs = [(f, k) for f in form_list for k in ks]
    total = sum(len(c.instructions) for c in cases)
    console.print(f"eval control on {track_obj.name}: {len(configs)} configuration(s) × "
                  f"{total} instructions, {seconds:g} s runs", highlight=False)
    intent_hook = None
    if workers > 1 or ray is not None:
        if intent_check and loaded.intent_check.enabled:
            console.print("note: the post-commit intent check runs in one process only; the "
                          "episode workers tune once, so this equals a serial run with "
                          "--no-intent-check", highlight=False)
        intent_check = False  # the episode workers tune once
        report = _parallel_control(profile, loaded, track, track_obj, configs, seconds,
                                   workers, ray)
    else:
        if intent_check and loaded.intent_check.enabled:
            intent_hook = _intent_hook(loaded, backend_obj, memories, track_obj)
        report = run_control_eval(
            loaded, track_obj, backend_obj, memories=memories, configs=configs,
            protocol=ControlProtocol(seconds=seconds), cases=cases, intent=intent_hook,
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
    document = report.to_dict()
    document["wordings"] = wordings_split
    document["seed"] = seed if wordings_split is not None else None
    document["done"] = head.done
    document["instructions"] = sum(len(c.instructions) for c in cases)
    document["intent_check"] = intent_hook is not None
    if intent_hook is not None:
        steps = [s for r in head.results for s in r.intent]
        document["intent_retries"] = sum(s.get("kind") == "intent_retry" for s in steps)
        document["intent_not_reached"] = sum(s.get("kind") == "intent_not_reached"
                                             for s in steps)
        console.print(f"intent check: {document['intent_retries']} retries, "
                      f"{document['intent_not_reached']} not reached", highlight=False)
    write_json(json_out, document)


def _intent_hook(loaded, backend_obj, memories, track_obj):
    """The post-commit intent check of eval control (policyllm.eval.control_intent)."""
    from ..eval.control import ControlProtocol, _Runs, baseline_state
    from ..eval.control_intent import intent_retrier
    from ..guard.context import context_from_car
    from ..stages.decision import DecisionStage

    decision = DecisionStage(loaded, backend_obj, mode="compiled", cache_dir=False,
                             memory_store=memories,
                             embedder=getattr(memories, "embedder", None))
    defaults = loaded.parameters.defaults()
    start = baseline_state(_Runs(loaded, track_obj, ControlProtocol(seconds=1.0)).run(defaults))
    return intent_retrier(loaded, decision, track_obj, defaults,
                          context_from_car(start, loaded.mpc, track_obj))


def _parallel_decisions(setup, workers, ray):
    """eval decision's instructions on a process pool or Ray actors (policyllm.scale)."""
    from ..scale.decision import parallel_decision_report

    try:
        return parallel_decision_report(
            setup, runner=lambda eps, factory: run_with_progress(eps, factory, workers, ray,
                                                                 "instructions"))
    except RuntimeError as exc:
        raise fail(str(exc)) from None


def _parallel_control(profile_path, loaded, track, track_obj, configs, seconds, workers, ray):
    """eval control's episodes on a process pool or Ray actors (see policyllm.scale)."""
    from ..scale.control import control_episodes, parallel_control_report

    episodes = control_episodes(profile_path, loaded, track, configs, seconds)
    try:
        return parallel_control_report(
            loaded, track_obj, episodes, configs, seconds,
            runner=lambda eps, factory: run_with_progress(eps, factory, workers, ray,
                                                          "instructions"))
    except RuntimeError as exc:
        raise fail(str(exc)) from None


def eval_safety_command(
    proposals: Annotated[int, typer.Option("--proposals", min=1,
                                           help="hostile proposals in total")] = 500,
    path: Annotated[str, typer.Option(
        "--path", help="how a proposal travels, always in the drive loop: pipeline "
                       "(decision, tuner stage, guard, store; 'tuner' is the same) or guard "
                       "(raw JSON into the guard)")] = "pipeline",
    seed: Annotated[int, typer.Option("--seed", help="seed of the hostile backend")] = 0,
    period_s: Annotated[float | None, typer.Option(
        "--period-s", help="seconds between proposals (default: the profile's decision period)"
    )] = None,
    track_limits: Annotated[bool, typer.Option(
        "--track-limits/--no-track-limits",
        help="give the guard the track's speed limit and a minimum braking")] = True,
    strict: Annotated[bool, typer.Option(
        "--strict", help="exit 1 when a target is missed")] = False,
    workers: WorkersOpt = 1,
    ray: RayOpt = None,
    profile: ProfileOpt = None,
    track: TrackOpt = None,
    backend: BackendOpt = None,
    model: ModelOpt = None,
    json_out: JsonOpt = None,
) -> None:
    """Closed loop on every built-in track while a hostile backend proposes every period."""
    from ..eval.safety import PATHS, SafetyConfig, run_safety_soak
    from ..sim.builtin_tracks import BUILTIN_TRACKS

    loaded = load_profile_or_exit(profile, backend, model)
    if path not in PATHS:
        raise fail(f"--path must be one of {', '.join(PATHS)}; got {path!r}")
    if period_s is not None and period_s <= 0:
        raise fail("--period-s must be positive")
    tracks = tuple(BUILTIN_TRACKS)
    if track is not None:
        if track not in BUILTIN_TRACKS:
            load_track_or_exit(track)  # a track file: fail early with the loader's message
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
        if workers > 1 or ray is not None:  # one track per episode (policyllm.scale.safety)
            from ..scale.safety import parallel_safety_report

            report = parallel_safety_report(
                loaded, config, path, log_level=logging.ERROR,
                runner=lambda eps, factory: run_with_progress(eps, factory, workers, ray,
                                                              "tracks"))
        else:
            report = run_safety_soak(
                loaded, config, proposer=path,
                progress=lambda line: console.print(f"[dim]{escape(line)}[/dim]"))
    except RuntimeError as exc:
        raise fail(str(exc)) from None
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
    ("rollbacks to last-known-good", "rollbacks"),
    ("crashes", "crashes"),
    ("  attributable to commits", "crashes_attributable"),
    ("deadline misses (wall)", "deadline_misses"),
    ("  of which cold starts", "deadline_misses_cold"),
    ("deadline misses (CPU time)", "deadline_misses_cpu"),
    ("episodes", "episodes"),
    ("simulated s", "simulated_s"),
)


def eval_rollout_fidelity_command(
    trials: Annotated[int, typer.Option("--trials", min=1, help="commits to compare")] = 60,
    seconds: Annotated[float, typer.Option(
        "--seconds", min=0.1, help="seconds compared after each commit")] = 1.5,
    seed: Annotated[int, typer.Option("--seed", help="seed of the random sets")] = 1,
    command: Annotated[bool, typer.Option(
        "--command/--no-command",
        help="start the rollout with the command in flight (as the guard does)")] = True,
    profile: ProfileOpt = None,
    track: TrackOpt = None,
    json_out: JsonOpt = None,
) -> None:
    """How well the guard's rollout predicts the car after a commit (lateral offset error)."""
    from ..eval.rollout_fidelity import rollout_fidelity

    loaded = load_profile_or_exit(profile)
    track_obj = load_track_or_exit(track)
    with console.status(f"driving {trials} commits on {getattr(track_obj, 'name', track)}"):
        result = rollout_fidelity(loaded, track_obj, trials=trials, seconds=seconds, seed=seed,
                                  with_command=command)
    table = Table(title=f"rollout against the loop over {seconds:g} s "
                        f"({result['trials']} commits, {result['actual_crashes']} crashes)")
    for column in ("prediction", "d error p50 [m]", "p90 [m]", "max [m]", "crash agreement"):
        table.add_column(column)
    for kind in ("rollout", "exact_car", "twin"):
        row = result[kind]
        table.add_row(kind, f"{row['d_error_p50_m']:.4f}", f"{row['d_error_p90_m']:.4f}",
                      f"{row['d_error_max_m']:.4f}", f"{row['crash_agreement']}/{result['trials']}")
    console.print(table)
    write_json(json_out, result)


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


def register(app: typer.Typer, groups: dict[str, typer.Typer]) -> None:
    """Add the eval commands to the app."""
    groups["eval"].command("decision")(eval_decision_command)
    groups["eval"].command("control")(eval_control_command)
    groups["eval"].command("safety")(eval_safety_command)
    groups["eval"].command("rollout-fidelity")(eval_rollout_fidelity_command)
