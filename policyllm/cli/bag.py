"""``policyllm dataset from-bag``: LLMxRobot windows from a recorded drive (extra ``[ros]``)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from .common import (
    JsonOpt,
    ProfileOpt,
    TrackOpt,
    console,
    fail,
    load_profile_or_exit,
    load_track_or_exit,
    write_json,
)


def dataset_from_bag_command(
    bag: Annotated[Path, typer.Argument(help="a ROS 1 .bag file or a ROS 2 bag folder")],
    out: Annotated[Path, typer.Option("--out", help="directory to write the dataset into")],
    topic: Annotated[str | None, typer.Option(
        "--topic", help="the Frenet odometry topic (default: the profile's ros.topics.odometry)")
    ] = None,
    map_path: Annotated[Path | None, typer.Option(
        "--map", help="the map's global_waypoints.json (overrides --track)")] = None,
    frame: Annotated[str | None, typer.Option(
        "--frame", help="raceline | centerline: the line s and d are measured along "
        "(default: the profile's ros.frame)")] = None,
    step_s: Annotated[float | None, typer.Option(
        "--step", min=0.05, help="seconds between windows (default: decision.period_s)")] = None,
    profile: ProfileOpt = None,
    track: TrackOpt = None,
    json_out: JsonOpt = None,
) -> None:
    """Cut LLMxRobot state windows (as `drive` builds them) from a rosbag's odometry."""
    from ..bridge.bag import BagError, write_bag_dataset

    loaded = load_profile_or_exit(profile)
    chosen_frame = frame or loaded.ros.frame
    if chosen_frame not in ("raceline", "centerline"):
        raise fail(f"--frame must be raceline or centerline, got {chosen_frame!r}")
    track_obj = load_track_or_exit(str(map_path) if map_path is not None else track)
    decision = loaded.decision
    try:
        result = write_bag_dataset(
            bag, out, track_obj, topic=topic or loaded.ros.topics.odometry,
            frame=chosen_frame,  # type: ignore[arg-type]
            window_s=decision.window_s, samples_per=decision.samples,
            step_s=step_s or decision.period_s, car_width_m=loaded.mpc.car_width_m)
    except BagError as exc:
        raise fail(str(exc)) from None
    console.print(f"wrote {result.windows} windows from {result.messages} messages to "
                  f"{out / 'bag.json'}"
                  + (f" ({result.skipped_samples} unusable samples skipped)"
                     if result.skipped_samples else ""), highlight=False, soft_wrap=True)
    for instruction, rate in result.positive_rate.items():
        console.print(f"  {instruction}: {100 * rate:.0f}% adhering", highlight=False)
    write_json(json_out, result.to_json())


def register(app: typer.Typer, groups: dict[str, typer.Typer]) -> None:
    """Add ``dataset from-bag`` to the app."""
    groups["dataset"].command("from-bag")(dataset_from_bag_command)
