"""The tuning layer on a robot: Frenet odometry and instructions in, guarded sets out.

Everything here except :mod:`~policyllm.bridge.ros_node`, :mod:`~policyllm.bridge.ros_sim`
and :mod:`~policyllm.bridge.reconfigure` works without ROS: the conversion of odometry into
state windows, the pipeline stepper, the tuning layer with its fault handling, and rosbag
reading/writing (``rosbags``). The ROS 1 modules are thin adapters; a ROS 2 adapter would
replace only them.
"""

from .bag import (
    BagError,
    read_odometry_bag,
    windows_from_samples,
    write_bag_dataset,
    write_odometry_bag,
)
from .frenet import FrenetConverter, FrenetSample
from .stepper import PipelineStepper
from .tuning import ControllerError, ControllerLink, ForwardingAuditLog, Health, TuningLayer

__all__ = [
    "BagError",
    "ControllerError",
    "ControllerLink",
    "ForwardingAuditLog",
    "FrenetConverter",
    "FrenetSample",
    "Health",
    "PipelineStepper",
    "TuningLayer",
    "read_odometry_bag",
    "windows_from_samples",
    "write_bag_dataset",
    "write_odometry_bag",
]
