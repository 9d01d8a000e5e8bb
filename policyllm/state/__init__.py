"""The robot-state window the decision stage judges (LLMxRobot format), its features and
its files: :mod:`.window` (the window, validation, sanitising), :mod:`.features` (the feature
vocabulary and units), :mod:`.files` (reading and writing state files)."""

from .features import (
    CHANNELS,
    DERIVED_CHANNELS,
    FEATURES,
    FLAGS,
    OPTIONAL_CHANNELS,
    REDUCTIONS,
    SCALAR_FEATURES,
    FeatureInfo,
    feature_names,
    sign_changes,
)
from .files import read_windows, windows_from_json, write_windows
from .window import SanitizeResult, StateFormatError, StateWindow

__all__ = [
    "CHANNELS",
    "OPTIONAL_CHANNELS",
    "DERIVED_CHANNELS",
    "FLAGS",
    "SCALAR_FEATURES",
    "REDUCTIONS",
    "FeatureInfo",
    "FEATURES",
    "feature_names",
    "sign_changes",
    "StateFormatError",
    "SanitizeResult",
    "StateWindow",
    "read_windows",
    "write_windows",
    "windows_from_json",
]
