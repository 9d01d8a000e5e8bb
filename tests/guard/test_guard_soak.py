"""Guard-level soak (issue 14): hostile proposals from many car states on every built-in track.

Under ``HYPOTHESIS_PROFILE=ci``: 10,000 car states x 10 proposals = 100,000 reviewed proposals,
split over two processes; every committed set is checked (inside the space, relations hold,
feasible from the state's context). A deterministic sample of the committed sets (the last set
of every 100th state) must also give the MPC a zero-slack solve over the next second.
Other profiles run 150 states; ``POLICYLLM_SOAK_STATES`` overrides the count of states.
"""

from __future__ import annotations

import os

import pytest

from policyllm.mpc import KinematicMPC
from policyllm.sim import get_track
from policyllm.spec import default_profile
from policyllm.testing.properties import mpc_violations
from policyllm.testing.soak import guard_soak

CI = os.environ.get("HYPOTHESIS_PROFILE") == "ci"
CASES = int(os.environ.get("POLICYLLM_SOAK_STATES", 10_000 if CI else 150))
PER_STATE = 10
MPC_EVERY = 100 if CI else 10


@pytest.fixture(scope="module")
def soak():
    return guard_soak(None, n_cases=CASES, per_state=PER_STATE, workers=2 if CI else 1,
                      mpc_every=MPC_EVERY)


@pytest.mark.slow
def test_every_committed_set_of_the_soak_is_valid_and_feasible(soak) -> None:
    print(f"guard soak: {soak.proposals} proposals from {soak.cases} car states in "
          f"{soak.elapsed_s:.0f} s; verdicts {dict(soak.statuses)}")
    assert soak.failure is None, soak.failure
    assert soak.cases == CASES
    assert soak.proposals == CASES * PER_STATE
    assert set(soak.statuses) >= {"accepted", "rejected", "repaired"}


@pytest.mark.slow
def test_sampled_committed_sets_give_a_zero_slack_mpc_solve(soak) -> None:
    if not hasattr(KinematicMPC, "probe"):
        pytest.skip("the MPC has no slack report yet (issue 14 part 2)")
    profile = default_profile()
    mpcs: dict[str, KinematicMPC] = {}
    failures = []
    for sample in soak.samples:
        mpc = mpcs.get(sample.track)
        if mpc is None:
            mpc = mpcs[sample.track] = KinematicMPC(get_track(sample.track), profile.mpc,
                                                    profile.parameters)
        probe, broken = mpc_violations(mpc, sample.state, sample.committed)
        if broken:
            failures.append((sample.track, sample.state.s_pos, sample.state.v, broken))
    print(f"MPC zero-slack check: {len(soak.samples) - len(failures)}/{len(soak.samples)} "
          "sampled committed sets")
    assert len(soak.samples) == CASES // MPC_EVERY
    assert failures == []
