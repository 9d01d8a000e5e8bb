"""Guard-level soak (issue 14): hostile proposals from many car states on every built-in track.

Under ``HYPOTHESIS_PROFILE=ci``: 10,000 car states x 10 proposals = 100,000 reviewed proposals,
split over two processes; every committed set is checked (inside the space, relations hold,
feasible from the state's context). A deterministic sample of the committed sets (the last set
of every 100th state) must also give the MPC a zero-slack solve over the next second.
Other profiles run 150 states; ``POLICYLLM_SOAK_STATES`` overrides the count of states.

The soak starts in the background as soon as collection ends (``tests/conftest.py`` calls
:func:`start_soak_in_background`), in worker processes at nice 19, so it takes only the CPU the
other tests leave (the suite runs them one at a time, on one core of two); its tests run last
and wait for it. Run alone, the module starts and waits for it in its fixture.
"""

from __future__ import annotations

import os

import pytest

from policyllm.mpc import KinematicMPC
from policyllm.sim import get_track
from policyllm.spec import default_profile
from policyllm.testing.properties import mpc_violations
from policyllm.testing.soak import RunningSoak, start_guard_soak

CI = os.environ.get("HYPOTHESIS_PROFILE") == "ci"
CASES = int(os.environ.get("POLICYLLM_SOAK_STATES", 10_000 if CI else 150))
PER_STATE = 10
MPC_EVERY = 100 if CI else 10


_running: list[RunningSoak] = []


def start_soak_in_background() -> None:
    """Start the soak once, in niced worker processes (see the module docstring)."""
    if not _running:
        _running.append(start_guard_soak(None, n_cases=CASES, per_state=PER_STATE,
                                         workers=2 if CI else 1, mpc_every=MPC_EVERY,
                                         niceness=19))


def stop_soak_in_background() -> None:
    """End the soak's workers if they still run (at the end of the session)."""
    while _running:
        _running.pop().stop()


@pytest.fixture(scope="module")
def soak():
    start_soak_in_background()
    return _running[0].result()


@pytest.mark.slow
def test_every_committed_set_of_the_soak_is_valid_and_feasible(soak, capsys) -> None:
    with capsys.disabled():  # the count and outcome belong in the CI log
        print(f"\nguard soak: {soak.proposals} proposals from {soak.cases} car states in "
              f"{soak.elapsed_s:.0f} s; verdicts {dict(soak.statuses)}; "
              f"first failure: {soak.failure}")
    assert soak.failure is None, soak.failure
    assert soak.cases == CASES
    assert soak.proposals == CASES * PER_STATE
    assert set(soak.statuses) >= {"accepted", "rejected", "repaired"}


def _inside_now(sample, car_width_m: float) -> bool:
    """The state already meets the committed set's hard constraints (speed inside its window,
    car outside the margin band): only then can the very next stages be slack-free."""
    values, state = sample.committed, sample.state
    room = 0.5 * car_width_m + values["track_safety_margin"]
    return (values["v_min"] <= state.v <= values["v_max"]
            and min(state.d_left, state.d_right) >= room)


@pytest.mark.slow
@pytest.mark.xfail(strict=False, raises=AssertionError, reason=(
    "issue 14, open: from states inside a committed set's constraints the guard still commits "
    "sets that need MPC slack within a second (4 of 23 in the CI soak before the corridor "
    "tube; not yet measured with it); the guard reviews from a context without the MPC's "
    "plan. Not strict while the tube's effect on the CI soak is unmeasured: an XPASS is "
    "reported, and then this mark goes."))
def test_sampled_committed_sets_give_a_zero_slack_mpc_solve(soak, capsys) -> None:
    """From a state inside the committed set's constraints the MPC must keep every constraint
    hard for the next second. States outside them (reversing when the set asks for forward
    speed, the car nearer a wall than the margin) need slack in the first stages whatever the
    set; they are counted and printed, not asserted."""
    if not hasattr(KinematicMPC, "probe"):
        pytest.skip("the MPC has no slack report yet (issue 14 part 2)")
    profile = default_profile()
    mpcs: dict[str, KinematicMPC] = {}
    failures, outside = [], []
    for sample in soak.samples:
        mpc = mpcs.get(sample.track)
        if mpc is None:
            mpc = mpcs[sample.track] = KinematicMPC(get_track(sample.track), profile.mpc,
                                                    profile.parameters)
        probe, broken = mpc_violations(mpc, sample.state, sample.committed)
        if not _inside_now(sample, profile.mpc.car_width_m):
            outside.append((sample.track, round(probe.max_slack, 3)))
        elif broken:
            failures.append((sample.track, sample.state.s_pos, sample.state.v, broken))
    checked = len(soak.samples) - len(outside)
    with capsys.disabled():  # the figures belong in the CI log, xfail or not
        print(f"\nMPC zero-slack check: {checked - len(failures)}/{checked} sampled committed "
              f"sets from states inside their constraints; {len(outside)} from states outside "
              f"them (slack {outside}); failing: {failures[:5]}")
    assert len(soak.samples) == CASES // MPC_EVERY
    assert checked >= len(soak.samples) // 5, "too few samples inside their constraints"
    assert failures == []
