"""policyllm: declarative behaviour policies for LLM-in-the-loop driving, with a guard."""

from .spec import (
    ParameterSpace,
    ParameterSpec,
    Problem,
    Profile,
    SpecError,
    default_profile,
    load_parameter_space,
    load_profile,
)
from .guard import FeasibilityContext, Guard, ParameterStore, Verdict

__all__ = [
    "ParameterSpace",
    "ParameterSpec",
    "Problem",
    "Profile",
    "SpecError",
    "default_profile",
    "load_parameter_space",
    "load_profile",
    "Guard",
    "Verdict",
    "ParameterStore",
    "FeasibilityContext",
]

__version__ = "0.1.0"
