"""``policyllm ros sim``: our simulator and MPC as a ROS 1 node, paced to the wall clock.

It plays the car and its controller of a race stack: it publishes the car's Frenet odometry
on ``ros.topics.odometry`` (``nav_msgs/Odometry``, as the ForzaETH stack does) at the control
rate and hosts a ``dynamic_reconfigure`` server at ``ros.topics.controller`` for the MPC's
tunables (named as in ``ros.parameters``; the server description is built at run time, see
:mod:`policyllm.bridge.reconfigure`). A set the server takes reaches the MPC whole, between
two control steps. Every set received is written to the ``--log`` JSONL file (``record:
"set"``), and every published odometry sample too (``record: "odometry"``).
Import only after :func:`policyllm.bridge.rosenv.import_ros`.
"""

from __future__ import annotations

import json
import logging
import math
import threading
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

import rospy
from dynamic_reconfigure.server import Server
from nav_msgs.msg import Odometry

from ..sim.loop import History, run_closed_loop, vehicle_params_for
from ..sim.track import Track
from ..sim.vehicle import CarState
from ..spec import Profile
from .frenet import FrenetConverter, FrenetSample
from .reconfigure import config_type
from .rosenv import wait_for_master

__all__ = ["SimOptions", "run_sim_node", "odometry_message"]

log = logging.getLogger(__name__)
KEEP_STATES = 2000  # simulator states kept in memory (20 s at 100 Hz)


@dataclass
class SimOptions:
    seconds: float = 3600.0  # simulated (= wall) seconds to run at most
    log_path: Path | None = None
    node_name: str = "policyllm_sim"
    # fault injection (the wire fault tests): refuse the first ``refuse_sets`` sets, then
    # answer the next ``delay_sets`` sets ``delay_s`` late (the set is still taken)
    refuse_sets: int = 0
    delay_sets: int = 0
    delay_s: float = 0.0


class _Stopped(Exception):
    """ROS shut down: leave the closed loop."""


def odometry_message(sample: FrenetSample, frame_id: str = "frenet") -> Odometry:
    """A ForzaETH-style ``odom_frenet`` message for one sample."""
    msg = Odometry()
    msg.header.stamp = rospy.Time.from_sec(sample.time_s)
    msg.header.frame_id = frame_id
    msg.child_frame_id = "base_link"
    msg.pose.pose.position.x = sample.s_m
    msg.pose.pose.position.y = sample.d_m
    msg.pose.pose.orientation.z = math.sin(0.5 * sample.yaw_rad)
    msg.pose.pose.orientation.w = math.cos(0.5 * sample.yaw_rad)
    msg.twist.twist.linear.x = sample.vs_mps
    msg.twist.twist.linear.y = sample.vd_mps
    return msg


class _SetInbox:
    """Sets taken by the reconfigure server, handed to the loop between two steps."""

    def __init__(self, profile: Profile, out: IO[str] | None, options: SimOptions) -> None:
        self.profile = profile
        self.out = out
        self.options = options
        self.lock = threading.Lock()
        self.pending: dict[str, float] | None = None
        self.received = 0
        self.calls = 0
        self.started = False

    def callback(self, config: Mapping[str, Any], level: int) -> Mapping[str, Any]:
        settings = self.profile.ros
        names = list(self.profile.parameters.parameters)
        values = settings.to_ours(dict(config), names)
        if not self.started:  # the server's own first call, with its defaults
            self.started = True
            self._write({"record": "initial", "parameters": values})
            return config
        self.calls += 1
        opts = self.options
        if self.calls <= opts.refuse_sets:
            self._write({"record": "refused", "wall_s": time.time(), "parameters": values})
            raise RuntimeError("fault injection: this controller refuses the set")
        if self.calls <= opts.refuse_sets + opts.delay_sets:
            time.sleep(opts.delay_s)
        with self.lock:
            self.received += 1
            self.pending = values
        self._write({"record": "set", "wall_s": time.time(), "parameters": values})
        return config

    def take(self) -> dict[str, float] | None:
        with self.lock:
            values, self.pending = self.pending, None
        return values

    def _write(self, data: dict[str, Any]) -> None:
        if self.out is not None:
            self.out.write(json.dumps(data, allow_nan=False) + "\n")
            self.out.flush()


def run_sim_node(profile: Profile, track: Track, options: SimOptions) -> dict[str, Any]:
    """Drive the simulated car in real time until ROS shuts down or ``options.seconds``."""
    from ..mpc.controller import KinematicMPC

    settings = profile.ros
    wait_for_master(settings.connect_timeout_s)
    rospy.init_node(options.node_name, anonymous=False)
    odom_pub = rospy.Publisher(settings.topics.odometry, Odometry, queue_size=50)
    out = open(options.log_path, "w", encoding="utf-8", buffering=1) \
        if options.log_path else None  # noqa: SIM115
    inbox = _SetInbox(profile, out, options)
    mpc = KinematicMPC(track, profile.mpc, profile.parameters)
    converter = FrenetConverter(track, settings.frame, car_width_m=profile.mpc.car_width_m)
    Server(config_type(profile.parameters, settings), inbox.callback,
           namespace=settings.topics.controller)
    publish_every = max(1, round(profile.mpc.rate_hz / settings.odometry_hz))
    wall_start = time.monotonic()
    stamp_start = time.time()
    steps = {"n": 0}

    def on_step(t: float, car: CarState, history: History) -> dict[str, float] | None:
        if rospy.is_shutdown():
            raise _Stopped
        lag = wall_start + t - time.monotonic()
        if lag > 0:
            time.sleep(lag)
        if steps["n"] % publish_every == 0:
            sample = converter.to_sample(car)
            stamped = FrenetSample(stamp_start + t, sample.s_m, sample.d_m, sample.vs_mps,
                                   sample.vd_mps, sample.yaw_rad)
            odom_pub.publish(odometry_message(stamped))
            if out is not None:
                out.write(json.dumps({"record": "odometry", "t_s": round(t, 4),
                                      "stamp": stamped.time_s,
                                      "s": sample.s_m, "d": sample.d_m, "vs": sample.vs_mps,
                                      "vd": sample.vd_mps, "v": car.v,
                                      "crashed": car.crashed}) + "\n")
        steps["n"] += 1
        if len(history.states) > 2 * KEEP_STATES:  # a long run: keep the recent past only
            del history.states[:-KEEP_STATES]
        return inbox.take()

    summary: dict[str, Any] = {"received": 0}
    try:
        trajectory = run_closed_loop(track, mpc, vehicle_params=vehicle_params_for(profile.mpc),
                                     seconds=options.seconds, on_step=on_step)
        summary.update(simulated_s=trajectory.duration_s, crashed=trajectory.crashed)
    except _Stopped:
        summary["stopped"] = "ros shutdown"
    finally:
        summary["received"] = inbox.received
        if out is not None:
            out.write(json.dumps({"record": "summary", **summary}) + "\n")
            out.close()
    return summary
