"""Fuzz a profile's guard: hypothesis draws car states, sets in force and hostile proposals,
the guard reviews each, and :mod:`.properties` checks the verdict (``policyllm check --fuzz``).

The first failure is shrunk by hypothesis to a small counterexample, which
:meth:`FuzzReport.to_yaml` prints as YAML.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import yaml
from hypothesis import HealthCheck, Phase, given, seed, settings
from hypothesis import strategies as st
from hypothesis.errors import HypothesisException

from ..guard import Guard
from ..guard.feasibility import PLAN_FIELDS
from ..sim.registry import get_track, list_tracks
from ..sim.track import Track
from ..sim.vehicle import CarState
from ..spec import Profile
from .properties import guard_violations, mpc_violations, state_meets_set
from .strategies import car_states, hostile_proposals, parameter_sets, proposals

__all__ = ["FuzzReport", "fuzz_profile", "case_to_plain"]

_STATE_KEYS = ("time", "x", "y", "yaw", "v", "steer", "s_pos", "d_pos", "d_left", "d_right")


class _Counterexample(AssertionError):
    """Raised inside the hypothesis test so that hypothesis shrinks the case."""


@dataclass
class FuzzReport:
    """Outcome of :func:`fuzz_profile`."""

    profile: str
    examples: int  # cases reviewed (including hypothesis' shrinking replays)
    mpc_probes: int  # of them, cases whose committed set was also solved by the MPC
    tracks: list[str]
    seed: int
    elapsed_s: float
    counterexample: dict[str, Any] | None = None
    violations: list[str] = field(default_factory=list)

    @property
    def passed(self) -> bool:
        return self.counterexample is None

    def to_yaml(self) -> str:
        """The counterexample (or the clean summary) as a YAML document."""
        body: dict[str, Any] = {
            "profile": self.profile, "examples": self.examples, "mpc_probes": self.mpc_probes,
            "tracks": self.tracks, "seed": self.seed, "passed": self.passed,
        }
        if self.counterexample is not None:
            body["violations"] = list(self.violations)
            body["counterexample"] = self.counterexample
        return yaml.safe_dump(body, sort_keys=False, allow_unicode=True, width=100)


def _plain(value: Any) -> Any:
    """YAML-safe copy of a proposal (keys and values of any type)."""
    if isinstance(value, bool | int | float | str) or value is None:
        if isinstance(value, int) and not isinstance(value, bool) and abs(value) > 2**63:
            return f"<int of {len(str(abs(value)))} digits>"
        return value
    if isinstance(value, dict):
        return {(k if isinstance(k, str | int | float) else repr(k)): _plain(v)
                for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    return repr(value)


def case_to_plain(track: str, state: CarState, current: dict[str, float], proposal: Any,
                  check: Any) -> dict[str, Any]:
    """A failing case as plain data: where the car was, what was in force and proposed, what
    the guard committed and why."""
    ctx = check.context
    return {
        "track": track,
        "state": {k: round(float(getattr(state, k)), 6) for k in _STATE_KEYS},
        "context": {k: v for k, v in vars(ctx).items()
                    if v is not None and k not in PLAN_FIELDS},
        "current": dict(current),
        "proposal": _plain(proposal),
        "verdict": {"status": check.verdict.status, "reason": check.verdict.reason,
                    "committed": dict(check.verdict.committed),
                    "dropped": _plain(dict(check.verdict.dropped)),
                    "notes": [str(n) for n in check.verdict.notes]},
    }


def fuzz_profile(
    profile: Profile,
    n: int = 2000,
    *,
    tracks: Sequence[str | Track] | None = None,
    seed_value: int = 0,
    mpc_every: int = 0,
    profile_name: str | None = None,
) -> FuzzReport:
    """Check the guard's properties on ``n`` hypothesis cases from ``profile``.

    Cases: a track (default: every built-in one), a car state on it, a set in force (the
    defaults or any point of the space) and a proposal (well-formed or hostile). About one
    case in ``mpc_every`` (0: none; drawn by hypothesis, so it replays) whose guard
    properties hold also gets the MPC check (a zero-slack solve over the next second with the
    committed set), when the guard committed a new set from this state (not a rejection,
    which keeps the set in force) and the state already meets that set's hard constraints
    (:func:`~.properties.state_meets_set`; from other states no set can be slack-free).
    """
    from ..mpc import KinematicMPC

    track_objs = [t if isinstance(t, Track) else get_track(t) for t in (tracks or list_tracks())]
    by_name = {t.name: t for t in track_objs}
    space = profile.parameters
    guard = Guard(space)
    mpcs: dict[str, Any] = {}
    defaults = space.defaults()
    states = {name: car_states(t, space, mpc=profile.mpc, sim=profile.sim)
              for name, t in by_name.items()}
    in_force = st.one_of(st.just(defaults), parameter_sets(space))
    offered = st.one_of(hostile_proposals(space), proposals(space))
    counts = {"examples": 0, "mpc": 0}
    found: dict[str, Any] = {}

    @seed(seed_value)
    @settings(max_examples=n, database=None, deadline=None, print_blob=False,
              phases=(Phase.explicit, Phase.generate, Phase.shrink),
              suppress_health_check=list(HealthCheck))
    @given(data=st.data())
    def run(data: st.DataObject) -> None:
        name = data.draw(st.sampled_from(sorted(by_name)), label="track")
        track = by_name[name]
        state = data.draw(states[name], label="state")
        current = data.draw(in_force, label="current")
        proposal = data.draw(offered, label="proposal")
        probe = bool(mpc_every) and data.draw(st.integers(0, max(mpc_every - 1, 0)),
                                              label="mpc probe (0: yes)") == 0
        counts["examples"] += 1
        check = guard_violations(guard, profile, track, state, current, proposal)
        violations = list(check.violations)
        # the MPC property is about sets the guard commits from this state: a rejection keeps
        # the set in force, which the guard did not review from here
        if (not violations and probe and check.verdict.accepted
                and state_meets_set(profile, state, check.verdict.committed)):
            mpc = mpcs.get(name)
            if mpc is None:
                mpc = mpcs[name] = KinematicMPC(track, profile.mpc, space)
            counts["mpc"] += 1
            _, violations = mpc_violations(mpc, state, check.verdict.committed)
        if violations:
            found.clear()
            found.update(case=case_to_plain(name, state, current, proposal, check),
                         violations=violations)
            raise _Counterexample("; ".join(violations))

    start = time.perf_counter()
    failed = False
    try:
        run()
    except _Counterexample:
        failed = True  # hypothesis re-raises the shrunk case last; ``found`` holds it
    except HypothesisException as exc:  # e.g. the state strategy could not be satisfied
        raise RuntimeError(f"fuzzing {profile.name!r} could not run: {exc}") from exc
    report = FuzzReport(
        profile=profile_name or profile.name, examples=counts["examples"],
        mpc_probes=counts["mpc"], tracks=sorted(by_name), seed=seed_value,
        elapsed_s=time.perf_counter() - start,
    )
    if failed and found:
        report.counterexample = found["case"]
        report.violations = found["violations"]
    return report

