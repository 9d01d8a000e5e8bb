"""Finding ROS 1's Python packages from the project's environment.

ROS 1 comes from the distribution (``apt-get install ros-core python3-rospy ...``) and its
Python packages live in ``/usr/lib/python3/dist-packages``, outside a virtual environment.
:func:`import_ros` appends that folder to ``sys.path`` (appended, so the environment's own
numpy, pydantic ... still win) and imports what the bridge needs.
"""

from __future__ import annotations

import importlib
import os
import subprocess
import sys
from functools import lru_cache
from pathlib import Path
from shutil import which

__all__ = ["RosUnavailable", "ROS_DIST_PACKAGES", "import_ros", "ros_available", "ros_env"]

ROS_DIST_PACKAGES = Path("/usr/lib/python3/dist-packages")
_MODULES = ("rospy", "std_msgs.msg", "nav_msgs.msg", "dynamic_reconfigure.server",
            "dynamic_reconfigure.srv", "dynamic_reconfigure.encoding")


class RosUnavailable(ImportError):
    """ROS 1's Python packages cannot be imported (the message says what to install)."""


def _add_dist_packages() -> None:
    folder = os.environ.get("POLICYLLM_ROS_PYTHONPATH", str(ROS_DIST_PACKAGES))
    for entry in folder.split(os.pathsep):
        if entry and Path(entry).is_dir() and entry not in sys.path:
            sys.path.append(entry)


def import_ros() -> None:
    """Make rospy, std_msgs, nav_msgs and dynamic_reconfigure importable, or raise
    RosUnavailable naming the packages to install."""
    try:
        for name in _MODULES:
            importlib.import_module(name)
        return
    except ImportError:
        _add_dist_packages()
    try:
        for name in _MODULES:
            importlib.import_module(name)
    except ImportError as exc:
        raise RosUnavailable(
            f"ROS 1 is not importable ({exc}); install it with `apt-get install ros-core "
            "python3-rospy python3-nav-msgs python3-std-msgs python3-geometry-msgs "
            "python3-actionlib-msgs python3-dynamic-reconfigure`") from None


@lru_cache(maxsize=1)
def ros_available() -> str | None:
    """None when ROS 1 can be used here, else the reason it cannot. Checked in a child
    process with :func:`ros_env`'s PYTHONPATH, so the caller's ``sys.path`` stays as it is."""
    if which("roscore") is None:
        return "roscore is not on PATH (apt-get install ros-core)"
    probe = "; ".join(f"import {name}" for name in _MODULES)
    try:
        done = subprocess.run([sys.executable, "-c", probe], env=ros_env("http://127.0.0.1:1"),
                              capture_output=True, text=True, timeout=60)
    except (OSError, subprocess.TimeoutExpired) as exc:
        return f"cannot run the ROS import probe: {exc}"
    if done.returncode != 0:
        last = (done.stderr.strip().splitlines() or ["?"])[-1]
        return (f"ROS 1's Python packages do not import ({last}); install ros-core "
                "python3-rospy python3-nav-msgs python3-std-msgs python3-geometry-msgs "
                "python3-actionlib-msgs python3-dynamic-reconfigure")
    return None


def ros_env(master_uri: str, base: dict[str, str] | None = None) -> dict[str, str]:
    """Environment for a child process that talks to the master at ``master_uri``: the ROS
    packages appended to PYTHONPATH and ROS_MASTER_URI set."""
    env = dict(os.environ if base is None else base)
    parts = [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p]
    if str(ROS_DIST_PACKAGES) not in parts:
        parts.append(str(ROS_DIST_PACKAGES))
    env["PYTHONPATH"] = os.pathsep.join(parts)
    env["ROS_MASTER_URI"] = master_uri
    env.setdefault("ROS_HOSTNAME", "127.0.0.1")
    env.setdefault("ROS_HOME", env.get("ROS_HOME", str(Path.home() / ".ros")))
    return env


def wait_for_master(timeout_s: float) -> str:
    """Wait until the master at ROS_MASTER_URI answers; returns its URI, raises RuntimeError
    naming it when it does not answer within ``timeout_s``."""
    import time
    from xmlrpc.client import ServerProxy

    uri = os.environ.get("ROS_MASTER_URI", "http://localhost:11311")
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            ServerProxy(uri).getPid("/policyllm")
            return uri
        except OSError as exc:
            if time.monotonic() >= deadline:
                raise RuntimeError(f"no ROS master answers at ROS_MASTER_URI={uri} after "
                                   f"{timeout_s:g} s ({exc}); start roscore first") from None
            time.sleep(0.2)
