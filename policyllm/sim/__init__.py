"""Tracks (built-in, TUMFTM CSV, ForzaETH JSON), the simulated car and the closed loop."""

from .geometry import ReferenceLine
from .loop import (
    Event,
    History,
    ParameterChange,
    Trajectory,
    run_closed_loop,
    simulate,
    vehicle_params_for,
)
from .registry import DEFAULT_TRACK, get_track, list_tracks
from .track import SpeedLimits, Track, TrackError, build_track
from .track_fit import WALL_CLIP_FRACTION, CenterlineFit, WallClip, fit_centerline
from .track_io import load_forzaeth_json, load_track_file, load_tumftm_csv
from .vehicle import ROBOT_STATE_FIELDS, CarState, Command, StartPose, Vehicle, VehicleParams

__all__ = [
    "ReferenceLine",
    "Track",
    "TrackError",
    "SpeedLimits",
    "build_track",
    "get_track",
    "list_tracks",
    "DEFAULT_TRACK",
    "load_tumftm_csv",
    "load_forzaeth_json",
    "load_track_file",
    "WALL_CLIP_FRACTION",
    "WallClip",
    "CenterlineFit",
    "fit_centerline",
    "Vehicle",
    "VehicleParams",
    "CarState",
    "Command",
    "StartPose",
    "ROBOT_STATE_FIELDS",
    "run_closed_loop",
    "simulate",
    "vehicle_params_for",
    "Trajectory",
    "History",
    "Event",
    "ParameterChange",
]
