"""``policyllm tune``: its commands, each a thin call into the library."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any

import typer

from ..guard import FeasibilityContext, Guard, Verdict
from ..spec import Profile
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
    make_backend_or_exit,
    memories_or_none,
    parse_json,
    print_tuner_result,
    print_verdict,
    read_context,
    read_current,
    read_text_or_file,
    to_jsonable,
    write_json,
)


@dataclass(frozen=True)
class TuneRequest:
    """What one ``tune`` run works on (the tuner stage will fill ``proposal`` from
    ``instruction`` once it exists)."""

    profile: Profile
    proposal: Any
    current: Any
    context: FeasibilityContext | None = None
    instruction: str | None = None


def run_tune(request: TuneRequest) -> tuple[Verdict, dict[str, Any]]:
    """Review the request's proposal; returns the verdict and the JSON document."""
    guard = Guard(request.profile.parameters, mpc=request.profile.mpc)
    verdict = guard.review(request.proposal, request.current, request.context)
    document = {
        "proposal": to_jsonable(request.proposal),
        "verdict": verdict.to_dict(),
        "committed": verdict.committed,
        "instruction": request.instruction,
        "context": to_jsonable(request.context) if request.context is not None else None,
        "profile": request.profile.name,
    }
    return verdict, document


def tune_command(
    proposal: Annotated[
        str | None,
        typer.Option("--proposal", help="proposal as inline JSON or a JSON file"),
    ] = None,
    current: Annotated[
        Path | None,
        typer.Option("--current", help="current parameter set (JSON/YAML; default: defaults)"),
    ] = None,
    state: Annotated[
        Path | None,
        typer.Option("--state", help="car state for the feasibility check: LLMxRobot state "
                     "windows (with --track: checked as drive checks them on that track) "
                     "or a JSON object with speed_mps, lateral_offset_m, "
                     "half_width_left_m, half_width_right_m"),
    ] = None,
    instruction: Annotated[
        str | None, typer.Option("--instruction", help="what the person asked for")
    ] = None,
    profile: ProfileOpt = None,
    track: TrackOpt = None,
    backend: BackendOpt = None,
    model: ModelOpt = None,
    adapter: AdapterOpt = None,
    json_out: JsonOpt = None,
) -> None:
    """Run one proposal through the guard; exit 0 when accepted, 1 when rejected."""
    if proposal is None:
        if instruction is not None:  # the model proposes (the tuner stage)
            tune_instruction(instruction, current, state, profile, backend, model, json_out,
                             track)
            return
        raise fail("--proposal JSON_OR_FILE (or --instruction TEXT) is required")
    loaded = load_profile_or_exit(profile, backend, model, adapter)
    raw = parse_json(read_text_or_file(proposal, "--proposal"), "--proposal")
    current_values = read_current(current) if current is not None else (
        loaded.parameters.defaults())
    context = read_context(state, loaded, track) if state is not None else None
    verdict, document = run_tune(
        TuneRequest(profile=loaded, proposal=raw, current=current_values, context=context,
                    instruction=instruction)
    )
    print_verdict(verdict, loaded)
    write_json(json_out, document)
    if not verdict.accepted:
        raise typer.Exit(1)


def tune_instruction(
    instruction: str,
    current: Path | None,
    state: Path | None,
    profile: Path | None,
    backend: str | None,
    model: str | None,
    json_out: Path | None,
    track: str | None = None,
) -> None:
    """``policyllm tune --instruction TEXT``: the tuner stage proposes, the guard reviews.

    Exit 0 when the guard accepts (as proposed or changed), 1 when it rejects or the tuner
    fails; the JSON holds ``proposal``, ``verdict``, ``committed`` and the whole tuner run.
    """
    from ..stages.tuner import TunerStage
    from .common import print_verdict, read_context, read_current

    loaded = load_profile_or_exit(profile, backend, model)
    current_values = read_current(current) if current is not None else (
        loaded.parameters.defaults())
    context = read_context(state, loaded, track) if state is not None else None
    backend_obj = make_backend_or_exit(loaded)
    memories = memories_or_none(loaded) if loaded.tuner.top_k > 0 else None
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


def register(app: typer.Typer, groups: dict[str, typer.Typer]) -> None:
    """Add the tune commands to the app."""
    app.command("tune")(tune_command)
