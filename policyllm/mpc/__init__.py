"""Kinematic Frenet MPC in CasADi; the tunables are solver parameters (no rebuild)."""

from .controller import (
    KinematicMPC,
    MPCControl,
    MPCInfo,
    ProbeResult,
    SlackReport,
    builtin_space,
)
from .nlp import SLOT_NAMES, SlackWeights
from .solvers import SOLVERS, SolverSetup

__all__ = [
    "KinematicMPC",
    "MPCControl",
    "MPCInfo",
    "SlackReport",
    "ProbeResult",
    "builtin_space",
    "SLOT_NAMES",
    "SlackWeights",
    "SOLVERS",
    "SolverSetup",
]
