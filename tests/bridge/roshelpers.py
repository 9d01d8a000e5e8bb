"""Helpers for the ROS tests: a private master on a free loopback port, child processes that
see ROS 1's Python packages, and cleanup that always kills what it started."""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import pytest

from policyllm.bridge.rosenv import ros_available, ros_env

REPO = Path(__file__).resolve().parents[2]


def need_ros() -> None:
    """Skip (with the reason) when ROS 1 is not installed here."""
    reason = ros_available()
    if reason is None and shutil.which("rostopic") is None:
        reason = "rostopic is not on PATH (apt-get install ros-core)"
    if reason is not None:
        pytest.skip(f"ROS 1 is not available: {reason}")


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


class Processes:
    """Child processes in their own process groups; :meth:`stop_all` ends every one."""

    def __init__(self, env: dict[str, str], logs: Path) -> None:
        self.env = env
        self.logs = logs
        self.procs: dict[str, subprocess.Popen] = {}

    def start(self, name: str, args: list[str]) -> subprocess.Popen:
        out = open(self.logs / f"{name}.log", "w", encoding="utf-8")  # noqa: SIM115
        proc = subprocess.Popen(args, env=self.env, stdout=out, stderr=subprocess.STDOUT,
                                cwd=REPO, start_new_session=True)
        self.procs[name] = proc
        return proc

    def policyllm(self, name: str, *args: str) -> subprocess.Popen:
        return self.start(name, [sys.executable, "-c", "from policyllm.cli import main; main()",
                                 *args])

    def stop(self, name: str, timeout_s: float = 5.0) -> None:
        proc = self.procs.get(name)
        if proc is None or proc.poll() is not None:
            return
        os.killpg(proc.pid, signal.SIGINT)
        try:
            proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(5.0)

    def stop_all(self) -> None:
        for name in reversed(list(self.procs)):
            try:
                self.stop(name)
            except ProcessLookupError:
                continue

    def log(self, name: str) -> str:
        path = self.logs / f"{name}.log"
        return path.read_text(encoding="utf-8", errors="replace") if path.exists() else ""


def wait_for(predicate: Any, timeout_s: float, what: str, procs: Processes | None = None,
             every_s: float = 0.1) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return
        time.sleep(every_s)
    logs = "" if procs is None else "\n".join(
        f"--- {n} ---\n{procs.log(n)[-3000:]}" for n in procs.procs)
    raise AssertionError(f"timed out after {timeout_s:g} s waiting for {what}\n{logs}")


def master_up(uri: str) -> bool:
    from xmlrpc.client import ServerProxy

    try:
        ServerProxy(uri).getPid("/policyllm_test")
    except OSError:
        return False
    return True


@contextmanager
def ros_master(tmp_path: Path) -> Iterator[Processes]:
    """A roscore of our own on a free port (ROS_MASTER_URI in the children's environment)."""
    port = free_port()
    uri = f"http://127.0.0.1:{port}"
    env = ros_env(uri)
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), env["PYTHONPATH"]])
    env["ROS_HOME"] = str(tmp_path / "ros_home")
    env["ROS_LOG_DIR"] = str(tmp_path / "ros_log")
    env["HF_HUB_OFFLINE"] = "1"
    env["PYTHONUNBUFFERED"] = "1"
    procs = Processes(env, tmp_path)
    procs.uri = uri  # type: ignore[attr-defined]
    procs.port = port  # type: ignore[attr-defined]
    try:
        start_master(procs)
        yield procs
    finally:
        procs.stop_all()


def start_master(procs: Processes) -> None:
    procs.start("roscore", ["roscore", "-p", str(procs.port)])  # type: ignore[attr-defined]
    wait_for(lambda: master_up(procs.uri), 20.0, "roscore", procs)  # type: ignore[attr-defined]


def read_jsonl(path: Path) -> list[dict[str, Any]]:
    if not path.exists():
        return []
    out = []
    for line in path.read_text(encoding="utf-8").splitlines():
        if line.strip():
            try:
                out.append(json.loads(line))
            except json.JSONDecodeError:
                continue  # a line being written right now
    return out
