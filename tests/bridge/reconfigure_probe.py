"""Child process for the wire test: drives ReconfigureLink against a running ``ros sim``.

Prints one JSON line with what each call did. Run with ROS_MASTER_URI set and ROS 1 on
PYTHONPATH (see roshelpers.ros_env)."""

from __future__ import annotations

import json
import sys
import time

from policyllm.bridge.rosenv import import_ros

import_ros()

import rospy  # noqa: E402

from policyllm.bridge.reconfigure import ReconfigureLink  # noqa: E402
from policyllm.bridge.ros_node import _controller_config  # noqa: E402
from policyllm.bridge.tuning import ControllerError  # noqa: E402
from policyllm.spec import load_profile  # noqa: E402


def main() -> None:
    profile = load_profile(sys.argv[1])
    settings = profile.ros
    rospy.init_node("policyllm_probe")
    link = ReconfigureLink(settings.topics.controller)
    deadline = time.monotonic() + 60
    while not link.present(0.5):
        if time.monotonic() > deadline:
            raise SystemExit("no controller")
    start = settings.to_ours(_controller_config(settings, 30.0) or {},
                             list(profile.parameters.parameters))
    out = {"start": start, "calls": []}
    for v_max in (3.0, 2.5, 2.0):  # refused, then late, then fine
        values = {**start, "v_max": v_max}
        t0 = time.monotonic()
        try:
            link.apply(settings.to_theirs(values), settings.reconfigure_timeout_s)
            result = "ok"
        except ControllerError as exc:
            result = str(exc)
        out["calls"].append({"v_max": v_max, "result": result,
                             "took_s": round(time.monotonic() - t0, 3)})
        if v_max == 2.5:
            time.sleep(2.0)  # the late answer lands meanwhile
    print(json.dumps(out), flush=True)


if __name__ == "__main__":
    main()
