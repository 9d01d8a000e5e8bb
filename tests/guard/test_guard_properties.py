"""Property tests of the guard.

Each review solves cvxpy problems (projection, horizon check and repair), about 10 ms of CPU,
so under ``HYPOTHESIS_PROFILE=ci`` these tests run 3,000 examples each rather than the
profile's 10,000: at 10,000 they took 9.4 minutes of a CI run. Two of their properties (the
committed set is valid; it is feasible from the car's state) also run at volume in the guard
soak (``test_guard_soak.py``: 100,000 proposals from 10,000 car states, the check of
``policyllm check --fuzz N``); the other three (idempotence, a valid proposal passes unchanged,
omitted keys and max_step) run only here.
"""

from __future__ import annotations

import os

import numpy as np
from guard_strategies import (
    contexts,
    default_space,
    feasible_by_formula,
    guard_for,
    heavy_space,
    non_mappings,
    proposals,
    some_feasible_set_exists,
    toward_valid,
    valid_points,
    violations,
)
from hypothesis import assume, given, settings
from hypothesis import strategies as st

SPACES = {"default": default_space, "heavy": heavy_space}
which_space = st.sampled_from(sorted(SPACES))
any_currents = {w: st.one_of(valid_points(w), proposals(w)) for w in SPACES}
any_proposals = {w: st.one_of(proposals(w), non_mappings) for w in SPACES}
# the CI count of these tests (see the module docstring); other profiles keep their own
guard_examples = (settings(max_examples=3_000) if os.environ.get("HYPOTHESIS_PROFILE") == "ci"
                  else settings())


def _check_verdict_shape(space, verdict) -> None:
    assert verdict.internal_error is None, verdict.internal_error
    assert list(verdict.committed) == list(space.names)
    assert violations(space, verdict.committed) == [], verdict
    assert violations(space, verdict.current) == [], verdict
    if not verdict.accepted:
        assert verdict.status == "rejected"
        assert verdict.committed == verdict.current


@guard_examples
@given(which=which_space, data=st.data())
def test_committed_set_is_always_valid(which, data):
    """Arbitrary proposals (non-mappings too) against valid or arbitrary current sets: the
    committed set keeps every range and relation; a rejection keeps the current set."""
    space = SPACES[which]()
    proposal = data.draw(any_proposals[which], label="proposal")
    current = data.draw(any_currents[which], label="current")
    verdict = guard_for(which).review(proposal, current)
    _check_verdict_shape(space, verdict)
    if not isinstance(proposal, dict):
        assert verdict.status == "rejected"
    if isinstance(current, dict) and violations(space, current) == []:
        # a valid current set is used as it is (unknown extra keys are ignored)
        assert verdict.current == {name: current[name] for name in space.names}


@guard_examples
@given(which=which_space, data=st.data())
def test_reviewing_a_committed_set_changes_nothing(which, data):
    guard = guard_for(which)
    current = data.draw(valid_points(which), label="current")
    first = guard.review(data.draw(proposals(which), label="proposal"), current)
    again = guard.review(first.committed, first.committed)
    assert again.status == "accepted", again
    assert again.committed == first.committed
    # also against the set the first review started from (the committed set is within max_step)
    if first.accepted:
        replay = guard.review(first.committed, current)
        assert replay.status == "accepted", replay
        assert replay.committed == first.committed


def _within_step(space, start: np.ndarray, u: list[float]) -> np.ndarray:
    """A random point of the space within every max_step of ``start``."""
    lo, hi = space.lower().copy(), space.upper().copy()
    for i, spec in enumerate(space.parameters.values()):
        if spec.max_step is not None:
            lo[i] = max(lo[i], start[i] - spec.max_step)
            hi[i] = min(hi[i], start[i] + spec.max_step)
    target = lo + (hi - lo) * np.asarray(u)
    return toward_valid(space, start, target)


@guard_examples
@given(which=which_space, data=st.data())
def test_valid_proposal_passes_unchanged(which, data):
    space = SPACES[which]()
    n = len(space.names)
    current = data.draw(valid_points(which), label="current")
    u = data.draw(st.lists(st.floats(0.0, 1.0), min_size=n, max_size=n), label="u")
    point = space.to_dict(_within_step(space, space.to_vector(current), u))
    keys = data.draw(st.sets(st.sampled_from(space.names), min_size=1), label="keys")
    merged = {**current, **{k: point[k] for k in keys}}
    assume(violations(space, merged) == [])
    proposal = {k: point[k] for k in keys}
    verdict = guard_for(which).review(proposal, current)
    assert verdict.status == "accepted", verdict
    assert verdict.committed == merged
    assert all(c.reason == "as proposed" for c in verdict.changes.values())


@guard_examples
@given(which=which_space, data=st.data())
def test_omitted_keys_keep_their_value_and_max_step_holds(which, data):
    space = SPACES[which]()
    current = data.draw(valid_points(which), label="current")
    proposal = data.draw(proposals(which), label="proposal")
    verdict = guard_for(which).review(proposal, current)
    assert verdict.current == current
    if verdict.projection == "none":  # nothing needed projecting: omitted keys are untouched
        for name in space.names:
            if name not in proposal or name in verdict.dropped:
                assert verdict.committed[name] == current[name], name
    for name, spec in space.parameters.items():
        if spec.max_step is not None:
            assert abs(verdict.committed[name] - current[name]) <= spec.max_step + 1e-12, name


def horizon_permits(space, context) -> bool:
    """The horizon problem with the widest bounds the space allows (feasibility only grows
    with wider speed, acceleration and lateral windows and a smaller margin)."""
    widest = {space.slot("wall_margin"): space.parameters[space.slot("wall_margin")].min}
    for slot in ("accel_lower", "speed_lower"):
        widest[space.slot(slot)] = space.parameters[space.slot(slot)].min
    for slot in ("accel_upper", "speed_upper", "lateral_accel_upper"):
        widest[space.slot(slot)] = space.parameters[space.slot(slot)].max
    guard = guard_for("default")
    hz = guard._horizon_for(context.horizon, context.dt_s)
    return hz.check({**space.defaults(), **widest}, context).feasible


@guard_examples
@given(current=valid_points("default"), proposal=proposals("default"), context=contexts)
def test_feasibility_repair_never_leaves_the_state_infeasible(current, proposal, context):
    space = default_space()
    verdict = guard_for("default").review(proposal, current, context)
    _check_verdict_shape(space, verdict)
    if verdict.accepted:
        assert verdict.feasibility is not None and verdict.feasibility.feasible, verdict
        assert feasible_by_formula(verdict.committed, context), verdict
        if verdict.status != "repaired":
            assert verdict.projection in ("none", "qp"), verdict
    elif verdict.feasibility is not None:
        # rejected for infeasibility: the guard may only give up when no parameter set of the
        # space (shrunk by 1e-6, i.e. not a measure-zero corner) is feasible from this state
        # (interval model), or when even the widest bounds of the space leave the MPC's
        # horizon problem infeasible (a car the dynamics cannot bring back in time)
        assert (not some_feasible_set_exists(space, context, shrink=1e-6)
                or not horizon_permits(space, context)), verdict
