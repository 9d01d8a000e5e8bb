"""Over a real ROS 1 master: ``policyllm ros sim`` (car + MPC + dynamic_reconfigure server) and
``policyllm ros node`` (the tuning layer with the built-in model) as separate processes.

Every test starts its own roscore on a free loopback port (ROS_MASTER_URI in the children's
environment), so parallel runs do not collide, and kills what it started. Without ROS 1 the
tests skip with the reason.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from roshelpers import Processes, need_ros, read_jsonl, ros_master, wait_for

from policyllm.bridge import FrenetConverter, FrenetSample
from policyllm.sim.registry import get_track
from policyllm.spec import default_profile

pytestmark = pytest.mark.slow

TRACK = "oval"
REVERSE = "reverse the car at -1 m/s"
PROFILE_YAML = """\
name: ros-test
parameters: builtin:parameters
behaviours: builtin:behaviours
ros:
  parameters: {v_max: max_speed, v_min: min_speed, qv: weight_speed}
  stale_odometry_s: 0.5
  reconfigure_timeout_s: 1.0
  master_check_s: 0.5
"""


@pytest.fixture(autouse=True)
def _ros() -> None:
    need_ros()


def _profile(tmp_path: Path) -> Path:
    path = tmp_path / "ros-test.yaml"
    path.write_text(PROFILE_YAML, encoding="utf-8")
    return path


def start_stack(procs: Processes, tmp_path: Path, *sim_args: str) -> None:
    profile = str(_profile(tmp_path))
    procs.policyllm("sim", "ros", "sim", "--profile", profile, "--track", TRACK, "--seconds",
                    "120", "--log", str(tmp_path / "sim.jsonl"), *sim_args)
    procs.policyllm("node", "ros", "node", "--profile", profile, "--track", TRACK, "--seconds",
                    "120", "--log", str(tmp_path / "node.jsonl"))
    wait_for(lambda: "tuning_resumed" in events(tmp_path), 120.0,
             "the node to receive odometry", procs)


def events(tmp_path: Path) -> list[str]:
    return [r.get("kind") for r in read_jsonl(tmp_path / "node.jsonl") if r["record"] == "event"]


def node_events(tmp_path: Path, kind: str) -> list[dict]:
    return [r for r in read_jsonl(tmp_path / "node.jsonl")
            if r["record"] == "event" and r["kind"] == kind]


def send(procs: Processes, text: str) -> subprocess.Popen:
    """Publish one instruction (rostopic latches it for 3 s; the process is cleaned up)."""
    name = f"pub{len(procs.procs)}"
    return procs.start(name, ["rostopic", "pub", "-1", "/policyllm/instruction",
                              "std_msgs/String", f"data: '{text}'"])


def received_sets(tmp_path: Path) -> list[dict]:
    return [r for r in read_jsonl(tmp_path / "sim.jsonl") if r["record"] == "set"]


def verdict_sets(tmp_path: Path) -> list[dict]:
    return [r["verdict"]["committed"] for r in read_jsonl(tmp_path / "node.jsonl")
            if r["record"] == "cycle" and r["committed"]]


def speeds(tmp_path: Path) -> list[tuple[float, float]]:
    """(stamp [s], speed [m/s]) of every odometry message the sim published, the speed as
    the odometry shows it (s and d rates along the racing line, turned into a signed speed)."""
    converter = FrenetConverter(get_track(TRACK), "raceline")
    out = []
    for r in read_jsonl(tmp_path / "sim.jsonl"):
        if r["record"] == "odometry":
            state = converter.to_car_state(FrenetSample(r["stamp"], r["s"], r["d"], r["vs"],
                                                        r["vd"]))
            out.append((r["stamp"], state.v))
    return out


def mean_speed_reached(tmp_path: Path, since: float, until: float, target: float) -> bool:
    """Some 1 s stretch of odometry in [since, until] has a mean speed within 10 % of target."""
    samples = [(t, v) for t, v in speeds(tmp_path) if since <= t <= until]
    for i, (t_end, _) in enumerate(samples):
        window = [v for t, v in samples[: i + 1] if t >= t_end - 1.0]
        if t_end - samples[0][0] >= 1.0 and len(window) >= 10:
            mean = sum(window) / len(window)
            if abs(mean - target) <= 0.1 * abs(target):
                return True
    return False


def test_reverse_over_ros_then_stale_odometry_then_controller_and_master_disappear(
        tmp_path) -> None:
    with ros_master(tmp_path) as procs:
        start_stack(procs, tmp_path)
        sent_at = time.time()
        send(procs, REVERSE)
        wait_for(lambda: mean_speed_reached(tmp_path, sent_at, sent_at + 10.0, -1.0), 10.0,
                 "a mean speed within 10 % of -1 m/s", procs, every_s=0.25)
        got, verdicts = received_sets(tmp_path), verdict_sets(tmp_path)
        assert got, "the controller received no set"
        names = set(default_profile().parameters.parameters)
        for record in got:  # whole sets, each one a guard verdict's committed set
            assert set(record["parameters"]) == names
            assert record["parameters"] in verdicts
        assert got[-1]["parameters"]["v_max"] == -1.0
        in_force = dict(got[-1]["parameters"])

        # stale odometry: the car's computer freezes; tuning stops, the set stays
        sim = procs.procs["sim"]
        before = len(node_events(tmp_path, "tuning_paused"))
        os.killpg(sim.pid, signal.SIGSTOP)
        try:
            wait_for(lambda: any("stale" in e["detail"]
                                 for e in node_events(tmp_path, "tuning_paused")[before:]),
                     10.0, "the node to notice stale odometry", procs)
            stale = node_events(tmp_path, "tuning_paused")[-1]
            assert stale["parameters"] == in_force
            send(procs, "Drive forward at 2 m/s")
            time.sleep(1.5)
            assert received_sets(tmp_path) == got
            assert not [r for r in read_jsonl(tmp_path / "node.jsonl") if r["record"] == "cycle"
                        and r["t_s"] > stale["t_s"]]
        finally:
            os.killpg(sim.pid, signal.SIGCONT)
        wait_for(lambda: len(node_events(tmp_path, "tuning_resumed")) >= 2, 10.0,
                 "tuning to resume", procs)

        # the controller disappears: tuning pauses, the node lives on and keeps the set
        before = len(node_events(tmp_path, "tuning_paused"))
        procs.stop("sim")
        wait_for(lambda: len(node_events(tmp_path, "tuning_paused")) > before, 10.0, "a pause",
                 procs)
        assert procs.procs["node"].poll() is None
        paused = node_events(tmp_path, "tuning_paused")[-1]
        assert dict(paused["parameters"]) == dict(received_sets(tmp_path)[-1]["parameters"])

        # the master disappears too: still no crash, still the same set
        procs.stop("roscore")
        wait_for(lambda: any("master" in e["detail"]
                             for e in node_events(tmp_path, "tuning_paused")), 10.0,
                 "the node to notice the master is gone", procs)
        assert procs.procs["node"].poll() is None, procs.log("node")[-2000:]
        assert node_events(tmp_path, "tuning_paused")[-1]["parameters"] == paused["parameters"]


def test_a_refused_and_a_late_reconfigure_call_over_the_wire(tmp_path) -> None:
    """The controller refuses the first set and answers the second 2.5 s late (the timeout is
    1 s): each call is one whole set, a refused call changes nothing, a late one is reported as
    failed (the tuning layer then rolls back and re-sends, see test_tuning_layer.py)."""
    with ros_master(tmp_path) as procs:
        profile = str(_profile(tmp_path))
        procs.policyllm("sim", "ros", "sim", "--profile", profile, "--track", TRACK,
                        "--seconds", "60", "--log", str(tmp_path / "sim.jsonl"),
                        "--refuse-sets", "1", "--delay-sets", "1", "--answer-delay", "2.5")
        probe = procs.start("probe", [sys.executable, str(Path(__file__).parent
                                                          / "reconfigure_probe.py"), profile])
        probe.wait(90)
        lines = procs.log("probe").strip().splitlines()
        assert probe.returncode == 0 and lines, procs.log("probe")[-3000:]
        calls = json.loads(lines[-1])["calls"]
        assert "failed" in calls[0]["result"] and "fault injection" in calls[0]["result"]
        assert "did not answer within 1 s" in calls[1]["result"]
        assert calls[1]["took_s"] < 2.0  # the caller gave up at the timeout, not at the answer
        assert calls[2]["result"] == "ok"
        records = read_jsonl(tmp_path / "sim.jsonl")
        refused = [r for r in records if r["record"] == "refused"]
        taken = [r["parameters"] for r in records if r["record"] == "set"]
        names = set(default_profile().parameters.parameters)
        assert len(refused) == 1 and refused[0]["parameters"]["v_max"] == 3.0
        assert [s["v_max"] for s in taken] == [2.5, 2.0]  # the refused set never took effect
        assert all(set(s) == names for s in taken)  # whole sets only
