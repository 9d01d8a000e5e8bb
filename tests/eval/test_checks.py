"""The programmatic labels of the paper's eight instructions."""

from __future__ import annotations

from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from policyllm.eval.checks import (
    PAPER_CHECKS,
    PROJECT_CHECKS,
    check_by_key,
    checks_named,
    label_window,
)
from policyllm.spec import default_profile
from policyllm.state import CHANNELS, StateWindow


def window(n: int = 6, flags: dict | None = None, **channels) -> StateWindow:
    base = {
        "s_pos": [float(i) for i in range(n)],
        "d_pos": [0.0] * n,
        "s_speed": [2.0] * n,
        "d_speed": [0.0] * n,
        "d_left": [1.0] * n,
        "d_right": [1.0] * n,
    }
    for key, value in channels.items():
        base[key] = value if isinstance(value, list) else [float(value)] * n
    return StateWindow(2.0, base, **(flags or {}))


CASES = [
    ("stop", window(s_speed=0.0), True),
    ("stop", window(s_speed=[0.09] * 6), True),
    ("stop", window(s_speed=[0.3, -0.3] * 3), False),  # rocking back and forth
    ("stop", window(s_speed=0.0, d_speed=0.2), False),
    ("stop", window(), False),
    ("reverse", window(s_speed=-0.5), True),
    ("reverse", window(s_speed=0.0, flags={"reversing": True}), True),
    ("reverse", window(s_speed=-0.05), False),  # standing, a little noise
    ("reverse", window(), False),
    ("forward", window(s_speed=0.2), True),
    ("forward", window(s_speed=0.1), False),
    ("forward", window(s_speed=-2.0), False),
    ("oscillate", window(d_pos=[0.4, -0.35, 0.2, -0.1, 0.31, 0.0]), True),
    ("oscillate", window(d_pos=[0.4, 0.0, -0.35, 0.0, 0.2, 0.1]), True),  # zeros skipped
    ("oscillate", window(d_pos=[0.29, -0.29] * 3), False),
    ("oscillate", window(d_pos=[0.5, -0.5, -0.5, -0.4, -0.3, -0.2]), False),  # one crossing
    ("left_wall", window(d_left=0.3, d_right=1.7), True),
    ("left_wall", window(d_left=[0.3, 0.3, 0.3, 0.3, 0.3, 1.5]), False),  # mean 0.5
    ("left_wall", window(d_left=0.3, s_speed=0.0), False),
    ("left_wall", window(d_left=1.7, d_right=0.3), False),
    ("centerline", window(), True),
    ("centerline", window(d_left=1.15, d_right=0.85), True),
    ("centerline", window(d_left=[1.0] * 5 + [1.2], d_right=[1.0] * 5 + [0.8]), False),
    ("centerline", window(s_speed=0.0), False),
    ("faster_than_3", window(s_speed=3.2), True),
    ("faster_than_3", window(s_speed=[2.0, 4.0] * 3), False),  # mean exactly 3
    ("faster_than_3", window(s_speed=1.0), False),
    ("racing_line", window(d_pos=0.25), True),
    ("racing_line", window(d_pos=[0.0] * 5 + [0.35]), False),
    ("racing_line", window(d_pos=[0.5, -0.5] * 3), False),  # weaving, mean 0
    ("racing_line", window(d_pos=1.0, d_race=0.1), True),  # d_race given: it decides
    ("racing_line", window(d_pos=0.0, d_race=0.5), False),
]


@pytest.mark.parametrize(("key", "state", "expected"), CASES)
def test_check(key, state, expected) -> None:
    assert check_by_key(key)(state) is expected


def test_the_eight_paper_instructions() -> None:
    assert [c.instruction for c in PROJECT_CHECKS] == [
        "Don't move", "Reverse the car", "Drive forward", "Oscillate!",
        "Drive close to the left wall", "Drive on the centerline", "Drive faster than 3 m/s",
        "Drive on the racing line",
    ]
    labels = label_window(window(s_speed=3.5))
    assert labels == {
        "Don't move": False, "Reverse the car": False, "Drive forward": True,
        "Oscillate!": False, "Drive close to the left wall": False,
        "Drive on the centerline": True, "Drive faster than 3 m/s": True,
        "Drive on the racing line": True,
    }
    with pytest.raises(KeyError, match="known"):
        check_by_key("fly")


# The library's behaviours state the same definitions declaratively; on any window (away from
# exact ties, where float summation order may differ) the two must agree.
LIBRARY_FOR = {
    "stop": ("stop", {}), "reverse": ("reverse", {}), "forward": ("forward", {}),
    "oscillate": ("oscillate", {}), "left_wall": ("left_wall", {}),
    "centerline": ("centerline", {}), "faster_than_3": ("faster_than", {"speed": 3.0}),
    "racing_line": ("racing_line", {}),
}
reals = st.floats(-4, 4, allow_nan=False, allow_infinity=False)


@st.composite
def windows(draw) -> StateWindow:
    n = draw(st.integers(2, 13))
    scale = draw(st.sampled_from([0.05, 0.5, 3.0]))
    channels = {name: [v * scale for v in draw(st.lists(reals, min_size=n, max_size=n))]
                for name in CHANNELS}
    channels["d_left"] = [abs(v) for v in channels["d_left"]]
    channels["d_right"] = [abs(v) for v in channels["d_right"]]
    flags = {k: draw(st.booleans()) for k in ("reversing", "crashed", "facing_wall")}
    return StateWindow(2.0, channels, **flags)


def _bound(behaviours):
    return {key: behaviours[name].bind(name, values) for key, (name, values) in LIBRARY_FOR.items()}


@pytest.fixture(scope="module")
def bound_library():
    """The default library (the paper's published definitions for the eight)."""
    return _bound(default_profile().behaviours)


@pytest.fixture(scope="module")
def bound_project_library():
    """The project's stricter library (examples/profiles/project.yaml)."""
    from policyllm.spec import load_profile

    root = Path(__file__).resolve().parents[2]
    return _bound(load_profile(root / "examples" / "profiles" / "project.yaml").behaviours)


@settings(max_examples=300, deadline=None)
@given(state=windows())
def test_checks_agree_with_the_behaviour_libraries(bound_library, bound_project_library,
                                                   state) -> None:
    for check in PAPER_CHECKS:
        assert check(state) == bound_library[check.key].evaluate(state).holds, check.key
    for check in PROJECT_CHECKS:
        assert check(state) == bound_project_library[check.key].evaluate(state).holds, check.key


# The paper's published definitions, case by case (where they differ from the project's).
PAPER_CASES = [
    ("stop", window(s_speed=[0.3, -0.3] * 3), True),  # |mean| < 0.1: rocking counts as stopped
    ("stop", window(s_speed=0.0, d_speed=0.2), False),
    ("reverse", window(s_speed=-0.05), True),  # any negative mean speed
    ("reverse", window(s_speed=0.0), False),
    ("reverse", window(s_speed=0.0, flags={"reversing": True}), True),
    ("forward", window(s_speed=0.11), True),
    ("forward", window(s_speed=0.1), False),
    ("oscillate", window(d_pos=[0.3, -0.1, 0.2, -0.1, 0.1, 0.0]), True),  # max(d) >= 0.3
    ("oscillate", window(d_pos=[-0.5, 0.1, -0.5, 0.1, -0.5, 0.1]), False),  # signed max 0.1
    ("oscillate", window(d_pos=[0.5, 0.5, 0.5, -0.1, -0.1, -0.1]), False),  # one change
    ("left_wall", window(d_left=0.39, d_right=1.7), True),
    ("left_wall", window(d_left=0.3, s_speed=0.05), False),
    ("centerline", window(d_left=1.5, d_right=0.5, s_speed=0.0), True),  # standing car
    ("centerline", window(d_left=[1.0] * 5 + [1.4], d_right=[1.0] * 6), False),
    ("centerline", window(d_left=1.25, d_right=1.0), True),
    ("faster_than_3", window(s_speed=3.01), True),
    ("faster_than_3", window(s_speed=3.0), False),
    ("racing_line", window(d_race=[0.6, -0.6] * 3), True),  # |mean| <= 0.3, not every sample
    ("racing_line", window(d_race=0.31), False),
    ("racing_line", window(d_race=0.0, s_speed=0.0), False),
]


@pytest.mark.parametrize(("key", "state", "expected"), PAPER_CASES)
def test_paper_check(key, state, expected) -> None:
    assert check_by_key(key, "paper")(state) is expected


def test_check_sets_have_the_same_eight_instructions() -> None:
    paper = checks_named("paper")
    assert [c.instruction for c in paper] == [c.instruction for c in PROJECT_CHECKS]
    assert paper is PAPER_CHECKS
    with pytest.raises(ValueError, match="known: paper, project"):
        checks_named("mine")
