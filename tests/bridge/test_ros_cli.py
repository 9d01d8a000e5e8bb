"""``policyllm ros`` without ROS: a clear error naming what to install (no traceback)."""

from __future__ import annotations

import importlib.util
import sys

import pytest
from typer.testing import CliRunner

from policyllm.cli import app


@pytest.mark.parametrize("command", ["node", "sim"])
def test_ros_commands_say_what_to_install_when_ros_is_missing(monkeypatch, tmp_path, command):
    if "rospy" in sys.modules or importlib.util.find_spec("rospy") is not None:
        pytest.skip("rospy is importable in this process; the missing-ROS path cannot be shown")
    monkeypatch.setenv("POLICYLLM_ROS_PYTHONPATH", str(tmp_path / "no-ros-here"))
    result = CliRunner().invoke(app, ["ros", command, "--track", "oval"])
    assert result.exit_code == 2
    assert "python3-rospy" in result.output and "Traceback" not in result.output
