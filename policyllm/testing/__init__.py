"""Property-based safety tests for your own profiles (hypothesis strategies and checks).

Strategies work over any parameter space and track; :func:`fuzz_profile` runs the guard's
properties on a profile (``policyllm check --fuzz N PROFILE``); the pytest plugin adds the
``policyllm_fuzz`` fixture. See the README for a test to copy.
"""

from .fuzz import FuzzReport, fuzz_profile
from .properties import (
    GuardCheck,
    MPCProbe,
    guard_violations,
    mpc_violations,
    probe_mpc,
    state_meets_set,
)
from .strategies import (
    car_states,
    hostile_proposals,
    hostile_values,
    inside_space,
    parameter_sets,
    proposals,
    state_windows,
)

__all__ = [
    "FuzzReport",
    "fuzz_profile",
    "GuardCheck",
    "MPCProbe",
    "guard_violations",
    "mpc_violations",
    "probe_mpc",
    "state_meets_set",
    "car_states",
    "hostile_proposals",
    "hostile_values",
    "inside_space",
    "parameter_sets",
    "proposals",
    "state_windows",
]
