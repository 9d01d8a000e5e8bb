"""Kinematic Frenet MPC in CasADi; the tunables are solver parameters (no rebuild)."""

from .controller import FALLBACK_DEFAULTS, KinematicMPC, MPCControl, MPCInfo
from .nlp import TUNABLES, SlackWeights
from .solvers import SOLVERS, SolverSetup

__all__ = [
    "KinematicMPC",
    "MPCControl",
    "MPCInfo",
    "FALLBACK_DEFAULTS",
    "TUNABLES",
    "SlackWeights",
    "SOLVERS",
    "SolverSetup",
]
