"""``policyllm ros``: the tuning layer and our simulator as ROS 1 nodes (extra ``[ros]``)."""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Annotated

import typer

from .common import (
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

MapOpt = Annotated[Path | None, typer.Option(
    "--map", help="the map's global_waypoints.json (wall distances, racing line); "
    "overrides --track")]


def _import_ros_or_exit() -> None:
    from ..bridge.rosenv import RosUnavailable, import_ros

    try:
        import_ros()
    except RosUnavailable as exc:
        raise fail(str(exc)) from None


def _track(track: str | None, map_path: Path | None):  # noqa: ANN202 - a Track
    return load_track_or_exit(str(map_path) if map_path is not None else track)


def ros_node_command(
    seconds: Annotated[float | None, typer.Option(
        "--seconds", min=0.1, help="stop after this many seconds (default: until shut down)")
    ] = None,
    log_path: Annotated[Path | None, typer.Option("--log", help="write the JSONL audit log")
                        ] = None,
    map_path: MapOpt = None,
    profile: ProfileOpt = None,
    track: TrackOpt = None,
    backend: BackendOpt = None,
    model: ModelOpt = None,
    json_out: JsonOpt = None,
) -> None:
    """The tuning layer as a ROS node: odometry and instructions in, guarded sets out."""
    _import_ros_or_exit()
    from ..bridge.ros_node import NodeOptions, run_tuning_node

    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    loaded = load_profile_or_exit(profile, backend, model)
    track_obj = _track(track, map_path)
    backend_obj = make_backend_or_exit(loaded, leave_core_for_control=True)
    memories = memories_or_none(loaded)
    topics = loaded.ros.topics
    console.print(f"tuning node on {track_obj.name}: odometry {topics.odometry}, instructions "
                  f"{topics.instruction}, controller {topics.controller}", highlight=False)
    try:
        summary = run_tuning_node(loaded, track_obj, backend_obj,
                                  NodeOptions(seconds=seconds, log_path=log_path),
                                  memories=memories)
    except RuntimeError as exc:
        raise fail(str(exc)) from None
    console.print(json.dumps(summary), highlight=False, soft_wrap=True)
    write_json(json_out, summary)


def ros_sim_command(
    seconds: Annotated[float, typer.Option("--seconds", min=0.1, help="seconds to run")
                       ] = 3600.0,
    log_path: Annotated[Path | None, typer.Option(
        "--log", help="write every received set and odometry sample (JSONL)")] = None,
    map_path: MapOpt = None,
    refuse_sets: Annotated[int, typer.Option(
        "--refuse-sets", min=0, hidden=True, help="fault injection: refuse the first N sets")
    ] = 0,
    delay_sets: Annotated[int, typer.Option(
        "--delay-sets", min=0, hidden=True, help="fault injection: answer the next N sets late")
    ] = 0,
    answer_delay_s: Annotated[float, typer.Option(
        "--answer-delay", min=0.0, hidden=True, help="fault injection: how late [s]")] = 0.0,
    profile: ProfileOpt = None,
    track: TrackOpt = None,
    json_out: JsonOpt = None,
) -> None:
    """Our simulator and MPC as a ROS node: Frenet odometry out, dynamic_reconfigure in."""
    _import_ros_or_exit()
    from ..bridge.ros_sim import SimOptions, run_sim_node

    loaded = load_profile_or_exit(profile)
    track_obj = _track(track, map_path)
    topics = loaded.ros.topics
    console.print(f"simulating {track_obj.name}: odometry on {topics.odometry}, "
                  f"dynamic_reconfigure at {topics.controller}", highlight=False)
    options = SimOptions(seconds=seconds, log_path=log_path, refuse_sets=refuse_sets,
                         delay_sets=delay_sets, delay_s=answer_delay_s)
    try:
        summary = run_sim_node(loaded, track_obj, options)
    except RuntimeError as exc:
        raise fail(str(exc)) from None
    console.print(json.dumps(summary), highlight=False, soft_wrap=True)
    write_json(json_out, summary)


def register(app: typer.Typer, groups: dict[str, typer.Typer]) -> None:
    """Add the ros commands to the app."""
    groups["ros"].command("node")(ros_node_command)
    groups["ros"].command("sim")(ros_sim_command)
