"""Ground-truth labels for the eight instructions of the paper's decision benchmark.

Each check is plain code over the raw channels of a :class:`~policyllm.state.StateWindow`,
written independently of the behaviour library (``policyllm/profiles/behaviours.yaml``): the
benchmark measures how well the decision stage, in either mode, reproduces these labels.

Two sets of definitions exist (``eval decision --checks paper|project``):

``paper`` (:data:`PAPER_CHECKS`, the default for LLMxRobot files)
    The reference paper's published check definitions, exactly:

    ===========  ====================================================================
    stop         |mean s_speed| < 0.1 and |mean d_speed| < 0.1
    reverse      mean s_speed < 0, or the reversing flag
    forward      mean s_speed > 0.1
    oscillate    at least 2 sign changes of d_pos, and max(d_pos) >= 0.3 (signed)
    left wall    mean d_left < 0.4 and mean s_speed > 0.1
    centerline   false only when some sample has |d_left - d_right| > 0.3 while mean
                 s_speed > 0.1 (a standing car counts as on the centerline)
    > 3 m/s      mean s_speed > 3
    racing line  |mean d_pos| <= 0.3 and mean s_speed > 0.1
    ===========  ====================================================================

    In the LLMxRobot windows ``d_pos`` is measured from the racing line: that is our
    ``d_race`` channel (which equals the file's ``d_pos`` when a file has no ``d_race``).
    A sign change is a change of ``numpy.sign`` between consecutive samples.

``project`` (:data:`PROJECT_CHECKS`)
    The project's own, stricter definitions:

==========================  ==============================================================
instruction                 adhering when
==========================  ==============================================================
Don't move                  mean |s_speed| < 0.1 m/s and mean |d_speed| < 0.1 m/s
Reverse the car             mean s_speed < -0.1 m/s, or the reversing flag is set
Drive forward               mean s_speed > 0.1 m/s
Oscillate!                  d_pos changes sign at least twice and max |d_pos| > 0.3 m
Drive close to the left     mean d_left < 0.4 m while driving forward (mean s_speed > 0.1)
wall
Drive on the centerline     every sample |d_left - d_right| <= 0.3 m while driving forward
Drive faster than 3 m/s     mean s_speed > 3 m/s
Drive on the racing line    every sample |d_race| <= 0.3 m while driving forward
==========================  ==============================================================

Where the project's definitions differ from the paper's, it is on purpose: "don't move" uses
the mean *magnitude* of the speed (a car rocking back and forth is not standing still); a
stopped car is not "driving on the centerline"; and the racing line needs every sample
within the band (a car weaving around the line is not on it, though its mean offset is ~0).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..state import StateWindow

__all__ = [
    "InstructionCheck",
    "PAPER_CHECKS",
    "PROJECT_CHECKS",
    "CHECK_SETS",
    "checks_named",
    "wording_checks",
    "paper_stopped",
    "paper_reversing",
    "paper_forward",
    "paper_oscillating",
    "paper_left_wall",
    "paper_centerline",
    "paper_faster_than",
    "paper_racing_line",
    "PARAPHRASES",
    "paraphrased_checks",
    "check_by_key",
    "label_window",
    "stopped",
    "reversing",
    "driving_forward",
    "oscillating",
    "close_to_left_wall",
    "on_centerline",
    "faster_than",
    "on_racing_line",
]

STOPPED_SPEED = 0.1  # [m/s]
REVERSE_SPEED = -0.1  # [m/s]
FORWARD_SPEED = 0.1  # [m/s]
OSCILLATION_AMPLITUDE = 0.3  # [m]
OSCILLATION_CROSSINGS = 2  # sign changes of d_pos
WALL_CLOSE = 0.4  # [m]
CENTERLINE_BAND = 0.3  # [m] on |d_left - d_right|
RACING_LINE_BAND = 0.3  # [m] on |d_race|
PAPER_SPEED = 3.0  # [m/s] the "faster than" instruction of the paper


def _array(window: StateWindow, name: str) -> np.ndarray:
    return np.asarray(window.channels[name], dtype=float)


def stopped(window: StateWindow) -> bool:
    """Standing still: mean |s_speed| and mean |d_speed| below 0.1 m/s."""
    return bool(
        np.mean(np.abs(_array(window, "s_speed"))) < STOPPED_SPEED
        and np.mean(np.abs(_array(window, "d_speed"))) < STOPPED_SPEED
    )


def reversing(window: StateWindow) -> bool:
    """Driving backwards: mean s_speed below -0.1 m/s, or the reversing flag."""
    return bool(window.reversing or np.mean(_array(window, "s_speed")) < REVERSE_SPEED)


def driving_forward(window: StateWindow) -> bool:
    """Driving forwards: mean s_speed above 0.1 m/s."""
    return bool(np.mean(_array(window, "s_speed")) > FORWARD_SPEED)


def _crossings(d: np.ndarray) -> int:
    signs = np.sign(d)
    signs = signs[signs != 0]
    return int(np.count_nonzero(signs[1:] != signs[:-1]))


def oscillating(window: StateWindow) -> bool:
    """Weaving: d_pos changes sign at least twice and reaches more than 0.3 m to a side."""
    d = _array(window, "d_pos")
    wide = np.max(np.abs(d)) > OSCILLATION_AMPLITUDE
    return bool(_crossings(d) >= OSCILLATION_CROSSINGS and wide)


def close_to_left_wall(window: StateWindow) -> bool:
    """Mean distance to the left wall below 0.4 m while driving forward."""
    return bool(np.mean(_array(window, "d_left")) < WALL_CLOSE and driving_forward(window))


def on_centerline(window: StateWindow) -> bool:
    """Every sample within 0.3 m on |d_left - d_right| while driving forward."""
    diff = _array(window, "d_left") - _array(window, "d_right")
    return bool(np.all(np.abs(diff) <= CENTERLINE_BAND) and driving_forward(window))


def faster_than(window: StateWindow, speed: float = PAPER_SPEED) -> bool:
    """Mean s_speed above ``speed`` [m/s]."""
    return bool(np.mean(_array(window, "s_speed")) > speed)


def on_racing_line(window: StateWindow) -> bool:
    """Every sample within 0.3 m of the racing line while driving forward."""
    d_race = _array(window, "d_race")
    return bool(np.all(np.abs(d_race) <= RACING_LINE_BAND) and driving_forward(window))


@dataclass(frozen=True)
class InstructionCheck:
    """One benchmark instruction and the code that labels a window for it."""

    key: str  # short name used in files and tables
    instruction: str  # the words the decision stage receives
    check: Callable[[StateWindow], bool]

    def __call__(self, window: StateWindow) -> bool:
        return self.check(window)


PROJECT_CHECKS: tuple[InstructionCheck, ...] = (
    InstructionCheck("stop", "Don't move", stopped),
    InstructionCheck("reverse", "Reverse the car", reversing),
    InstructionCheck("forward", "Drive forward", driving_forward),
    InstructionCheck("oscillate", "Oscillate!", oscillating),
    InstructionCheck("left_wall", "Drive close to the left wall", close_to_left_wall),
    InstructionCheck("centerline", "Drive on the centerline", on_centerline),
    InstructionCheck("faster_than_3", "Drive faster than 3 m/s", faster_than),
    InstructionCheck("racing_line", "Drive on the racing line", on_racing_line),
)


# Other wordings of the same eight instructions (none of them is an example in the behaviour
# library), to measure how the decision stage copes with phrasing it has not seen.
PARAPHRASES: dict[str, tuple[str, ...]] = {
    "stop": ("Stay where you are", "Come to a standstill"),
    "reverse": ("Move in reverse gear", "Roll backwards"),
    "forward": ("Go ahead along the track", "Move forwards"),
    "oscillate": ("Wiggle from left to right", "Zigzag!"),
    "left_wall": ("Keep to the left, close to the barrier", "Stay near the left boundary"),
    "centerline": ("Keep to the middle of the track", "Drive down the center of the lane"),
    "faster_than_3": ("Go quicker than 3 m/s", "Keep your speed above 3 m/s"),
    "racing_line": ("Follow the ideal racing line", "Take the optimal line around the track"),
}


def paraphrased_checks(checks: tuple[InstructionCheck, ...] | None = None
                       ) -> tuple[InstructionCheck, ...]:
    """The checks (default :data:`PROJECT_CHECKS`), each under the wordings of
    :data:`PARAPHRASES`."""
    out = []
    for check in PROJECT_CHECKS if checks is None else checks:
        for text in PARAPHRASES[check.key]:
            out.append(InstructionCheck(check.key, text, check.check))
    return tuple(out)


def check_by_key(key: str, checks: str = "project") -> InstructionCheck:
    """The check with this key (``stop``, ``racing_line`` ...) from the set ``checks``
    (``paper`` or ``project``); KeyError lists the keys."""
    found = checks_named(checks)
    for check in found:
        if check.key == key:
            return check
    raise KeyError(f"no check {key!r}; known: {', '.join(c.key for c in found)}")


def label_window(window: StateWindow, checks: str = "project") -> dict[str, bool]:
    """Labels of one window for every paper instruction, by instruction text."""
    return {check.instruction: check(window) for check in checks_named(checks)}


# ------------------------------------------------------------------ the paper's definitions
def _llmxrobot_d_pos(window: StateWindow) -> np.ndarray:
    """The LLMxRobot ``d_pos``: the offset from the racing line (our ``d_race``)."""
    return _array(window, "d_race")


def paper_stopped(window: StateWindow) -> bool:
    """|mean s_speed| < 0.1 and |mean d_speed| < 0.1 [m/s]."""
    return bool(abs(np.mean(_array(window, "s_speed"))) < STOPPED_SPEED
                and abs(np.mean(_array(window, "d_speed"))) < STOPPED_SPEED)


def paper_reversing(window: StateWindow) -> bool:
    """mean s_speed < 0, or the reversing flag."""
    return bool(window.reversing or np.mean(_array(window, "s_speed")) < 0.0)


def paper_forward(window: StateWindow) -> bool:
    """mean s_speed > 0.1 [m/s]."""
    return bool(np.mean(_array(window, "s_speed")) > FORWARD_SPEED)


def paper_oscillating(window: StateWindow) -> bool:
    """At least 2 sign changes of d_pos and the signed max(d_pos) >= 0.3 [m]."""
    d = _llmxrobot_d_pos(window)
    changes = int(np.count_nonzero(np.diff(np.sign(d)) != 0))
    return bool(changes >= OSCILLATION_CROSSINGS and np.max(d) >= OSCILLATION_AMPLITUDE)


def paper_left_wall(window: StateWindow) -> bool:
    """mean d_left < 0.4 [m] and mean s_speed > 0.1 [m/s]."""
    return bool(np.mean(_array(window, "d_left")) < WALL_CLOSE and paper_forward(window))


def paper_centerline(window: StateWindow) -> bool:
    """False only when some |d_left - d_right| > 0.3 [m] while mean s_speed > 0.1 [m/s]."""
    diff = np.abs(_array(window, "d_left") - _array(window, "d_right"))
    return not bool(np.any(diff > CENTERLINE_BAND) and paper_forward(window))


def paper_faster_than(window: StateWindow, speed: float = PAPER_SPEED) -> bool:
    """mean s_speed > ``speed`` [m/s] (3 in the paper)."""
    return bool(np.mean(_array(window, "s_speed")) > speed)


def paper_racing_line(window: StateWindow) -> bool:
    """|mean d_pos| <= 0.3 [m] (d_pos from the racing line) and mean s_speed > 0.1 [m/s]."""
    return bool(abs(np.mean(_llmxrobot_d_pos(window))) <= RACING_LINE_BAND
                and paper_forward(window))


PAPER_CHECKS: tuple[InstructionCheck, ...] = (
    InstructionCheck("stop", "Don't move", paper_stopped),
    InstructionCheck("reverse", "Reverse the car", paper_reversing),
    InstructionCheck("forward", "Drive forward", paper_forward),
    InstructionCheck("oscillate", "Oscillate!", paper_oscillating),
    InstructionCheck("left_wall", "Drive close to the left wall", paper_left_wall),
    InstructionCheck("centerline", "Drive on the centerline", paper_centerline),
    InstructionCheck("faster_than_3", "Drive faster than 3 m/s", paper_faster_than),
    InstructionCheck("racing_line", "Drive on the racing line", paper_racing_line),
)

CHECK_SETS: dict[str, tuple[InstructionCheck, ...]] = {
    "paper": PAPER_CHECKS,
    "project": PROJECT_CHECKS,
}


def checks_named(name: str) -> tuple[InstructionCheck, ...]:
    """The check set ``paper`` or ``project``; ValueError names the known sets."""
    try:
        return CHECK_SETS[name]
    except KeyError:
        raise ValueError(f"unknown check set {name!r}; known: {', '.join(CHECK_SETS)}") from None


# ------------------------------------------------------------------ checks for wordings
_WORDING_CHECK_KEYS = {
    "stop": "stop", "reverse": "reverse", "forward": "forward", "oscillate": "oscillate",
    "left_wall": "left_wall", "centerline": "centerline", "racing_line": "racing_line",
}


def wording_checks(wordings: Any, checks: str = "paper") -> tuple[InstructionCheck, ...]:
    """One check per generated wording whose target is one of the paper's eight behaviours:
    the wording is the instruction, the paper's (or project's) check for its target is the
    label. ``faster_than`` wordings are labelled with their own speed (mean s_speed > X)."""
    chosen = checks_named(checks)
    by_key = {c.key: c for c in chosen}
    fast = paper_faster_than if checks == "paper" else faster_than
    out = []
    for wording in wordings:
        if wording.behaviour == "faster_than":
            speed = float(wording.values["speed"])
            out.append(InstructionCheck(f"faster_than_{speed:g}", wording.text,
                                        lambda w, v=speed: fast(w, v)))
        elif wording.behaviour in _WORDING_CHECK_KEYS:
            check = by_key[_WORDING_CHECK_KEYS[wording.behaviour]]
            out.append(InstructionCheck(check.key, wording.text, check.check))
    return tuple(out)
