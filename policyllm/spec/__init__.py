"""Pydantic models of every YAML file, loading with located, plain-language errors."""

from .errors import Problem, SpecError
from .loader import (
    builtin_parameter_space,
    default_profile,
    default_profile_path,
    load_parameter_space,
    load_profile,
    profile_from_dict,
    resolve_ref,
)
from .parameters import ParameterSpace, ParameterSpec
from .profile import (
    BackendSettings,
    DecisionSettings,
    IntentCheckSettings,
    MemorySettings,
    MPCSettings,
    Profile,
    SimSettings,
    TunerSettings,
)
from .relations import LinearRelation, parse_relation
from .ros import RosSettings, RosTopics

__all__ = [
    "Problem",
    "SpecError",
    "ParameterSpace",
    "ParameterSpec",
    "LinearRelation",
    "parse_relation",
    "Profile",
    "MPCSettings",
    "SimSettings",
    "DecisionSettings",
    "TunerSettings",
    "IntentCheckSettings",
    "MemorySettings",
    "BackendSettings",
    "RosSettings",
    "RosTopics",
    "load_profile",
    "load_parameter_space",
    "builtin_parameter_space",
    "default_profile",
    "default_profile_path",
    "profile_from_dict",
    "resolve_ref",
]
