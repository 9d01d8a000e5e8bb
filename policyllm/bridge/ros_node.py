"""``policyllm ros node``: the tuning layer as a ROS 1 node (a thin layer over TuningLayer).

Subscribes to the Frenet odometry (``nav_msgs/Odometry``) and the instruction topic
(``std_msgs/String``); publishes every audit record (``std_msgs/String``, one JSON object each)
and the set in force (latched ``std_msgs/String``); sends committed sets to the controller's
``dynamic_reconfigure`` server, one whole set per call. A health thread checks every
``ros.master_check_s`` that the master answers and the controller's service is registered.
Import only after :func:`policyllm.bridge.rosenv.import_ros`.
"""

from __future__ import annotations

import json
import logging
import threading
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import rospy
from dynamic_reconfigure.msg import Config
from nav_msgs.msg import Odometry
from std_msgs.msg import String

from ..llm import Backend
from ..sim.track import Track
from ..spec import Profile
from ..stages.pipeline import Pipeline
from .frenet import FrenetSample
from .reconfigure import ReconfigureLink, config_values
from .rosenv import wait_for_master
from .tuning import ForwardingAuditLog, RemoteController, TuningLayer

__all__ = ["NodeOptions", "run_tuning_node", "sample_from_odometry"]

log = logging.getLogger(__name__)


@dataclass
class NodeOptions:
    seconds: float | None = None  # stop after this many wall seconds (None: until shutdown)
    log_path: Path | None = None  # the JSONL audit log
    node_name: str = "policyllm_tuner"


def sample_from_odometry(msg: Odometry) -> FrenetSample:
    """A Frenet sample from a ForzaETH-style ``odom_frenet`` message."""
    stamp = msg.header.stamp.to_sec() if msg.header.stamp else 0.0
    if stamp <= 0.0:
        stamp = time.time()
    p, v = msg.pose.pose.position, msg.twist.twist.linear
    return FrenetSample(stamp, float(p.x), float(p.y), float(v.x), float(v.y))


def _publish_json(publisher: rospy.Publisher, data: Mapping[str, Any]) -> None:
    publisher.publish(String(data=json.dumps(data, separators=(",", ":"), allow_nan=False)))


def _controller_config(settings: Any, timeout_s: float) -> dict[str, float] | None:
    """The controller's current config from its latched ``parameter_updates`` topic."""
    topic = f"{settings.topics.controller.rstrip('/')}/parameter_updates"
    try:
        msg = rospy.wait_for_message(topic, Config, timeout=timeout_s)
    except (rospy.ROSException, rospy.ROSInterruptException):
        return None
    return config_values(msg)


def run_tuning_node(profile: Profile, track: Track, backend: Backend, options: NodeOptions,
                    memories: Any = None) -> dict[str, Any]:
    """Run the node until ROS shuts down (or ``options.seconds``); returns a summary."""
    settings = profile.ros
    wait_for_master(settings.connect_timeout_s)
    rospy.init_node(options.node_name, anonymous=False, disable_signals=False)
    audit_pub = rospy.Publisher(settings.topics.audit, String, queue_size=100)
    set_pub = rospy.Publisher(settings.topics.parameters, String, queue_size=1, latch=True)
    audit = ForwardingAuditLog(options.log_path, lambda data: _publish_json(audit_pub, data))
    link = ReconfigureLink(settings.topics.controller)
    deadline = time.monotonic() + settings.connect_timeout_s
    while not link.present(0.5):
        if time.monotonic() > deadline or rospy.is_shutdown():
            raise RuntimeError(f"no dynamic_reconfigure server at {settings.topics.controller} "
                               f"after {settings.connect_timeout_s:g} s")
    theirs = _controller_config(settings, settings.connect_timeout_s)
    names = list(profile.parameters.parameters)
    if theirs is None:
        raise RuntimeError(f"the controller at {settings.topics.controller} published no "
                           f"configuration within {settings.connect_timeout_s:g} s")
    missing = sorted(settings.their_name(n) for n in names if settings.their_name(n) not in theirs)
    if missing:
        raise RuntimeError(f"the controller at {settings.topics.controller} has no parameter(s) "
                           f"{missing}; map our names to its names in the profile's "
                           "ros.parameters")
    initial = settings.to_ours(theirs, names)
    pipeline = Pipeline(profile, track, backend, mpc=RemoteController(profile.mpc),  # type: ignore[arg-type]
                        memories=memories, audit=audit, latency="realtime",
                        decision_cache_dir=None)
    layer = TuningLayer(pipeline, settings, link,
                        publish_set=lambda data: _publish_json(set_pub, data))
    if initial:
        layer.adopt(initial)
    audit.write("header", command="ros node",
                profile={"name": profile.name, "source": profile.source}, track=track.name,
                backend={"kind": getattr(backend, "kind", "?"),
                         "model": pipeline.tuner.model_name},
                latency="realtime", ros=settings.model_dump(mode="json"),
                decision=profile.decision.model_dump(mode="json"),
                space=profile.parameters.model_dump(mode="json"),
                controller_config=theirs, initial=dict(pipeline.store.values))
    _publish_json(set_pub, layer.current_set())
    rospy.Subscriber(settings.topics.odometry, Odometry,
                     lambda msg: layer.on_odometry(sample_from_odometry(msg)), queue_size=50)
    rospy.Subscriber(settings.topics.instruction, String,
                     lambda msg: layer.on_instruction(msg.data), queue_size=10)
    stop = threading.Event()
    watcher = threading.Thread(target=_watch_health, args=(layer, link, settings, stop),
                               name="policyllm-health", daemon=True)
    watcher.start()
    period = 1.0 / settings.tick_hz
    started = time.monotonic()
    statuses: dict[str, int] = {}
    next_tick = started
    try:
        while not rospy.is_shutdown():
            if options.seconds is not None and time.monotonic() - started >= options.seconds:
                break
            status = layer.tick()
            statuses[status] = statuses.get(status, 0) + 1
            next_tick = max(next_tick + period, time.monotonic() - period)  # no catch-up bursts
            time.sleep(max(0.0, next_tick - time.monotonic()))
    finally:
        stop.set()
        summary = {"ticks": statuses, "sent": len(layer.sent), "failures": layer.failures,
                   "cycles": len(pipeline.cycles),
                   "commits": sum(1 for c in pipeline.cycles if c.committed),
                   "parameters": dict(layer.values)}
        audit.write("summary", **summary)
        audit.close()
    return summary


def _watch_health(layer: TuningLayer, link: ReconfigureLink, settings: Any,
                  stop: threading.Event) -> None:
    """Check the master and the controller every ``master_check_s``."""
    master = rospy.get_master()
    while not stop.wait(settings.master_check_s):
        try:
            master.getPid()
            reachable = True
        except OSError:
            reachable = False
        layer.set_master(reachable)
        layer.set_controller(reachable and link.present(min(0.5, settings.master_check_s)))
