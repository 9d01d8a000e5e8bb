"""Frenet odometry in rosbags (ROS 1 ``.bag`` and ROS 2 folders), read and written with
``rosbags`` (no ROS needed), and LLMxRobot state windows cut from a recorded drive.

Windows are built exactly as ``policyllm drive`` builds them
(:func:`~policyllm.stages.windows.window_from_states` over car states from
:class:`~policyllm.bridge.frenet.FrenetConverter`): every ``step_s`` seconds of the recording,
the last ``window_s`` seconds in ``samples`` evenly spaced samples.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from ..sim.track import Track
from ..sim.vehicle import CarState
from ..state import StateWindow, write_windows
from .frenet import Frame, FrenetConverter, FrenetSample

__all__ = ["BagError", "write_odometry_bag", "read_odometry_bag", "windows_from_samples",
           "BagDataset", "write_bag_dataset"]

ODOMETRY_TYPE = "nav_msgs/msg/Odometry"
BagVersion = Literal["ros1", "ros2"]


class BagError(ValueError):
    """A bag cannot be read or has no usable odometry (the message says which and why)."""


def _typestore(version: BagVersion):  # noqa: ANN202 - a rosbags Typestore
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS1_NOETIC if version == "ros1" else Stores.ROS2_HUMBLE)


def _odometry(typestore, sample: FrenetSample, seq: int, frame_id: str):  # noqa: ANN001, ANN202
    """A typed nav_msgs/Odometry of the rosbags type store."""
    import math

    t = typestore.types
    sec = int(sample.time_s)
    nanosec = int(round((sample.time_s - sec) * 1e9))
    if nanosec >= 1_000_000_000:
        sec, nanosec = sec + 1, nanosec - 1_000_000_000
    stamp = t["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec)
    header_fields = {"stamp": stamp, "frame_id": frame_id}
    if "seq" in t["std_msgs/msg/Header"].__dataclass_fields__:
        header_fields["seq"] = seq
    vec = t["geometry_msgs/msg/Vector3"]
    point = t["geometry_msgs/msg/Point"](x=sample.s_m, y=sample.d_m, z=0.0)
    quat = t["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=math.sin(0.5 * sample.yaw_rad),
                                             w=math.cos(0.5 * sample.yaw_rad))
    import numpy as np

    cov = np.zeros(36, dtype=np.float64)
    pose = t["geometry_msgs/msg/PoseWithCovariance"](
        pose=t["geometry_msgs/msg/Pose"](position=point, orientation=quat), covariance=cov)
    twist = t["geometry_msgs/msg/TwistWithCovariance"](
        twist=t["geometry_msgs/msg/Twist"](linear=vec(x=sample.vs_mps, y=sample.vd_mps, z=0.0),
                                           angular=vec(x=0.0, y=0.0, z=0.0)),
        covariance=cov.copy())
    return t[ODOMETRY_TYPE](header=t["std_msgs/msg/Header"](**header_fields),
                            child_frame_id="base_link", pose=pose, twist=twist)


def write_odometry_bag(path: str | Path, samples: Iterable[FrenetSample],
                       topic: str = "/car_state/odom_frenet", version: BagVersion = "ros1",
                       frame_id: str = "frenet") -> int:
    """Write Frenet odometry samples to a ROS 1 bag file or a ROS 2 bag folder; returns the
    number of messages."""
    target = Path(path)
    typestore = _typestore(version)
    count = 0
    if version == "ros1":
        from rosbags.rosbag1 import Writer

        writer_cm = Writer(target)
    else:
        from rosbags.rosbag2 import Writer

        writer_cm = Writer(target, version=9)
    with writer_cm as writer:
        conn = writer.add_connection(topic, ODOMETRY_TYPE, typestore=typestore)
        for sample in samples:
            msg = _odometry(typestore, sample, count, frame_id)
            raw = (typestore.serialize_ros1(msg, ODOMETRY_TYPE) if version == "ros1"
                   else typestore.serialize_cdr(msg, ODOMETRY_TYPE))
            writer.write(conn, int(round(sample.time_s * 1e9)), raw)
            count += 1
    return count


def read_odometry_bag(path: str | Path, topic: str = "/car_state/odom_frenet"
                      ) -> list[FrenetSample]:
    """The Frenet odometry on ``topic`` of a ROS 1 or ROS 2 bag, oldest first (header stamps;
    the recording time where a stamp is zero)."""
    from rosbags.highlevel import AnyReader, AnyReaderError
    from rosbags.rosbag1 import ReaderError as Ros1ReaderError
    from rosbags.rosbag2 import ReaderError as Ros2ReaderError
    from rosbags.serde import SerdeError

    reader_errors = (AnyReaderError, Ros1ReaderError, Ros2ReaderError, SerdeError, OSError,
                     KeyError, ValueError)

    source = Path(path)
    if not source.exists():
        raise BagError(f"{source}: no such bag")
    samples: list[FrenetSample] = []
    try:
        with AnyReader([source], default_typestore=_typestore("ros1")) as reader:
            connections = [c for c in reader.connections if c.topic == topic]
            if not connections:
                topics = sorted({f"{c.topic} ({c.msgtype})" for c in reader.connections})
                raise BagError(f"{source}: no topic {topic!r}; the bag has: "
                               + (", ".join(topics) or "nothing"))
            wrong = [c.msgtype for c in connections if c.msgtype != ODOMETRY_TYPE]
            if wrong:
                raise BagError(f"{source}: {topic} carries {wrong[0]}, not {ODOMETRY_TYPE}")
            for conn, timestamp, raw in reader.messages(connections=connections):
                msg = reader.deserialize(raw, conn.msgtype)
                stamp = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
                p, v = msg.pose.pose.position, msg.twist.twist.linear
                samples.append(FrenetSample(stamp if stamp > 0 else timestamp * 1e-9,
                                            float(p.x), float(p.y), float(v.x), float(v.y)))
    except BagError:
        raise
    except reader_errors as exc:  # name the file and what rosbags found
        raise BagError(f"{source}: cannot read the bag: {type(exc).__name__}: {exc}") from None
    samples.sort(key=lambda s: s.time_s)
    return samples


def windows_from_samples(samples: Sequence[FrenetSample], track: Track, *,
                         frame: Frame = "raceline", window_s: float = 2.0, samples_per: int = 10,
                         step_s: float = 2.0, car_width_m: float = 0.30
                         ) -> tuple[list[StateWindow], int]:
    """State windows as ``drive`` builds them, one every ``step_s`` seconds of recording;
    also returns how many samples were skipped as unusable (non-finite values)."""
    from ..stages.windows import window_from_states

    converter = FrenetConverter(track, frame, car_width_m=car_width_m)
    states: list[CarState] = []
    skipped = 0
    for sample in samples:
        try:
            states.append(converter.to_car_state(sample))
        except ValueError:
            skipped += 1
    windows: list[StateWindow] = []
    if not states:
        return windows, skipped
    start = states[0].time
    next_end = start + window_s
    lo = 0
    for hi, state in enumerate(states):
        if state.time + 1e-9 < next_end:
            continue
        while states[lo].time < state.time - window_s - 1e-9:
            lo += 1
        chunk = states[lo:hi + 1]
        if len(chunk) >= 2:
            window = window_from_states(chunk, samples_per, track)
            window.extras["t_s"] = round(state.time - start, 3)
            windows.append(window)
        next_end = state.time + step_s
    return windows, skipped


@dataclass
class BagDataset:
    """What :func:`write_bag_dataset` wrote."""

    directory: Path
    bag: Path
    topic: str
    messages: int
    windows: int
    skipped_samples: int
    positive_rate: dict[str, float] = field(default_factory=dict)

    def to_json(self) -> dict:
        return {"format": "llmxrobot", "source": "rosbag", "bag": str(self.bag),
                "topic": self.topic, "messages": self.messages, "windows": self.windows,
                "skipped_samples": self.skipped_samples, "files": {"bag.json": self.windows},
                "positive_rate": self.positive_rate}


def write_bag_dataset(bag: str | Path, out_dir: str | Path, track: Track, *,
                      topic: str = "/car_state/odom_frenet", frame: Frame = "raceline",
                      window_s: float = 2.0, samples_per: int = 10, step_s: float = 2.0,
                      car_width_m: float = 0.30) -> BagDataset:
    """LLMxRobot windows from a bag into ``out_dir/bag.json`` plus a manifest with how often
    each of the paper's checks holds (``eval decision --dataset`` labels them the same way)."""
    from ..eval.checks import PAPER_CHECKS
    from ..eval.dataset import MANIFEST_NAME

    samples = read_odometry_bag(bag, topic)
    windows, skipped = windows_from_samples(samples, track, frame=frame, window_s=window_s,
                                            samples_per=samples_per, step_s=step_s,
                                            car_width_m=car_width_m)
    if not windows:
        raise BagError(f"{bag}: {len(samples)} odometry messages on {topic} give no "
                       f"{window_s:g} s window")
    directory = Path(out_dir)
    directory.mkdir(parents=True, exist_ok=True)
    for window in windows:
        window.extras.update({"situation": "rosbag", "track": track.name})
    write_windows(directory / "bag.json", windows)
    result = BagDataset(directory, Path(bag), topic, len(samples), len(windows), skipped)
    for check in PAPER_CHECKS:
        result.positive_rate[check.instruction] = round(
            sum(check(w) for w in windows) / len(windows), 4)
    (directory / MANIFEST_NAME).write_text(json.dumps(result.to_json(), indent=2) + "\n",
                                           encoding="utf-8")
    return result
