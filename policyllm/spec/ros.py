"""The ``ros:`` section of a profile: topics, rates, timeouts and parameter names on the robot."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator

__all__ = ["RosTopics", "RosSettings"]


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid")


class RosTopics(_Section):
    """Topic and server names the bridge uses (ROS 1 names; relative names resolve in the
    node's namespace)."""

    odometry: str = Field("/car_state/odom_frenet", min_length=1,
                          description="nav_msgs/Odometry: s, d in pose.position.x/y, their "
                          "speeds in twist.linear.x/y")
    instruction: str = Field("/policyllm/instruction", min_length=1,
                             description="std_msgs/String: a person's instruction")
    audit: str = Field("/policyllm/audit", min_length=1,
                       description="std_msgs/String: every audit record as one JSON object")
    parameters: str = Field("/policyllm/parameters", min_length=1,
                            description="std_msgs/String (latched): the set in force, as JSON")
    controller: str = Field("/mpc", min_length=1,
                            description="name of the controller's dynamic_reconfigure server")


class RosSettings(_Section):
    """How the tuning layer meets a ROS race stack."""

    topics: RosTopics = Field(default_factory=RosTopics)
    frame: Literal["raceline", "centerline"] = Field(
        "raceline", description="the line the odometry's s and d are measured along (the "
        "ForzaETH stack uses the racing line of its global waypoints)")
    parameters: dict[str, str] = Field(
        default_factory=dict, description="our parameter name -> the controller's name "
        "(unlisted names are the same on both sides)")
    tick_hz: float = Field(20.0, gt=0, le=1000,
                           description="rate the tuning layer steps the pipeline [Hz]")
    odometry_hz: float = Field(20.0, gt=0, le=1000,
                               description="rate the simulator node publishes odometry [Hz]")
    stale_odometry_s: float = Field(
        0.5, gt=0, le=60, description="no odometry for this long: stop tuning, keep the set [s]")
    reconfigure_timeout_s: float = Field(
        2.0, gt=0, le=60, description="a dynamic_reconfigure call that takes longer fails [s]")
    connect_timeout_s: float = Field(
        10.0, gt=0, le=600, description="waiting for the master and the controller at start [s]")
    master_check_s: float = Field(
        1.0, gt=0, le=60, description="how often the node checks that the master is there [s]")

    @field_validator("parameters")
    @classmethod
    def _distinct(cls, mapping: dict[str, str]) -> dict[str, str]:
        theirs = list(mapping.values())
        doubled = sorted({name for name in theirs if theirs.count(name) > 1})
        if doubled:
            raise ValueError(f"two of our parameters map to the same controller name: {doubled}")
        empty = [ours for ours, name in mapping.items() if not name.strip()]
        if empty:
            raise ValueError(f"empty controller name for {empty}")
        return mapping

    def their_name(self, ours: str) -> str:
        """The controller's name of our parameter ``ours``."""
        return self.parameters.get(ours, ours)

    def to_theirs(self, values: dict[str, float]) -> dict[str, float]:
        """Our names -> the controller's names."""
        return {self.their_name(k): float(v) for k, v in values.items()}

    def to_ours(self, values: dict[str, object], names: list[str]) -> dict[str, float]:
        """The controller's config -> our names (only ``names``; missing ones are left out)."""
        out: dict[str, float] = {}
        for ours in names:
            theirs = self.their_name(ours)
            if theirs in values and isinstance(values[theirs], int | float) \
                    and not isinstance(values[theirs], bool):
                out[ours] = float(values[theirs])  # type: ignore[arg-type]
        return out
