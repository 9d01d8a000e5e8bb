"""The feature vocabulary behaviours are written in: the channels of a state window (with
their units), the derived channels, the flags and the one-number-per-window features."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from itertools import pairwise
from typing import Literal

__all__ = [
    "CHANNELS",
    "OPTIONAL_CHANNELS",
    "DERIVED_CHANNELS",
    "FLAGS",
    "SCALAR_FEATURES",
    "REDUCTIONS",
    "Reduction",
    "FeatureInfo",
    "FEATURES",
    "feature_names",
    "sign_changes",
    "sign_steps",
]

# measured channels of the LLMxRobot format and their units
CHANNELS: dict[str, str] = {
    "s_pos": "m",
    "d_pos": "m",
    "s_speed": "m/s",
    "d_speed": "m/s",
    "d_left": "m",
    "d_right": "m",
}
# optional channels: when a window lacks one, it is filled as described in the module docstring
OPTIONAL_CHANNELS: dict[str, str] = {
    "d_race": "m",
}
# channels computed per sample from the measured ones
DERIVED_CHANNELS: dict[str, str] = {
    "wall_diff": "m",  # d_left - d_right: > 0 means closer to the right wall
}
FLAGS: tuple[str, ...] = ("reversing", "crashed", "facing_wall")
# one number per window
SCALAR_FEATURES: dict[str, str] = {
    "d_pos_sign_changes": "count",  # sign changes of d_pos between consecutive non-zero samples
    "d_race_sign_changes": "count",  # changes of sign(d_race) between consecutive samples
    "duration_s": "s",
    "samples": "count",
    "reversing": "flag",
    "crashed": "flag",
    "facing_wall": "flag",
}
Reduction = Literal["mean", "min", "max", "last", "every", "any"]
REDUCTIONS: tuple[str, ...] = ("mean", "min", "max", "last", "every", "any")



@dataclass(frozen=True)
class FeatureInfo:
    """One entry of the feature vocabulary behaviours are written in."""

    name: str
    unit: str
    kind: Literal["channel", "scalar"]
    description: str


def _build_vocabulary() -> dict[str, FeatureInfo]:
    words = {
        "s_pos": "position along the racing line",
        "d_pos": "lateral deviation from the racing line (left positive)",
        "s_speed": "speed along the racing line (negative when reversing)",
        "d_speed": "speed across the racing line",
        "d_left": "distance to the left wall",
        "d_right": "distance to the right wall",
        "d_race": "lateral deviation from the racing line (left positive)",
        "wall_diff": "distance to the left wall minus distance to the right wall",
    }
    vocab: dict[str, FeatureInfo] = {}
    for name, unit in {**CHANNELS, **OPTIONAL_CHANNELS, **DERIVED_CHANNELS}.items():
        vocab[name] = FeatureInfo(name, unit, "channel", words[name])
        vocab["abs_" + name] = FeatureInfo(
            "abs_" + name, unit, "channel", "absolute value of the " + words[name]
        )
    scalar_words = {
        "d_pos_sign_changes": "number of times d_pos changes sign in the window",
        "d_race_sign_changes": "number of times the sign of d_race changes from one sample to "
                               "the next (a step to or from exactly 0 counts)",
        "duration_s": "length of the window",
        "samples": "number of samples in the window",
        "reversing": "1 when the car is reversing, else 0",
        "crashed": "1 when the car has crashed, else 0",
        "facing_wall": "1 when the car faces a wall, else 0",
    }
    for name, unit in SCALAR_FEATURES.items():
        vocab[name] = FeatureInfo(name, unit, "scalar", scalar_words[name])
    return vocab


FEATURES: dict[str, FeatureInfo] = _build_vocabulary()


def feature_names() -> list[str]:
    """Every feature name a behaviour condition may use."""
    return list(FEATURES)


def sign_steps(values: Iterable[float]) -> int:
    """How often the sign (-1, 0, +1) differs between consecutive values (the LLMxRobot
    paper's count, ``numpy.diff(numpy.sign(d)) != 0``; a NaN has no sign and is skipped)."""
    signs = [(v > 0) - (v < 0) for v in values if v == v]
    return sum(1 for a, b in pairwise(signs) if a != b)


def sign_changes(values: Iterable[float]) -> int:
    """How often consecutive non-zero values change sign (zeros are skipped)."""
    count = 0
    previous = 0.0
    for value in values:
        if value == 0 or value != value:  # zero or NaN: no sign
            continue
        if previous != 0 and (value > 0) != (previous > 0):
            count += 1
        previous = value
    return count
