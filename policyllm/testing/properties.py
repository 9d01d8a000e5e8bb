"""The guard's safety properties, checked one case at a time.

A *case* is a car state on a track, the parameter set in force and a proposal. The guard
reviews the proposal from the state's feasibility context (the same one the pipeline builds);
:func:`guard_violations` lists every property the verdict breaks:

- the review did not fail internally, and the committed set names exactly the space's tunables;
- **inside the space**: every committed value is a finite float within its range;
- **relations hold** for the committed set;
- **feasibility holds from the context state**: an accepted or repaired set passes the guard's
  feasibility check, and when the set in force was feasible the committed one is too;
- **the profile starts safe**: the declared defaults are feasible from every state whose speed
  lies in the defaults' own speed window (a car driving them can be there).

:func:`mpc_violations` is the expensive check behind them: one MPC solve from the state with
the committed set must succeed with zero slack over the next second (walls shrunk by the
margin, speed window and lateral acceleration all met as hard constraints).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..guard import FeasibilityContext, Guard, Verdict, check_feasibility
from ..guard.context import context_from_car
from ..sim.track import Track
from ..sim.vehicle import CarState
from ..spec import Profile
from .strategies import inside_space

__all__ = ["GuardCheck", "FeasibilityMemo", "MPCProbe", "guard_violations", "mpc_violations", "probe_mpc",
           "state_meets_set", "SLACK_TOL"]

SLACK_TOL = 1e-3  # slack counted as zero (m, m/s, m/s^2), as the MPC's own report does


@dataclass(frozen=True)
class GuardCheck:
    """One reviewed case: the verdict, its context and what it broke ([] if nothing)."""

    verdict: Verdict
    context: FeasibilityContext
    violations: list[str]


def _in_default_window(profile: Profile, speed: float) -> bool:
    space = profile.parameters
    bounds = space.by_slot(space.defaults())
    lo, hi = bounds.get("speed_lower", -math.inf), bounds.get("speed_upper", math.inf)
    return lo - 1e-9 <= speed <= hi + 1e-9


class FeasibilityMemo:
    """check_feasibility results by parameter set, for one context (a chain of reviews from one
    state re-meets the same sets; a rejection commits the set in force again)."""

    def __init__(self, ctx: FeasibilityContext) -> None:
        self.ctx = ctx
        self._seen: dict[tuple[float, ...], Any] = {}

    def __call__(self, values: Mapping[str, float]) -> Any:
        key = tuple(values.values())
        result = self._seen.get(key)
        if result is None:
            result = self._seen[key] = check_feasibility(dict(values), self.ctx)
        return result


def guard_violations(guard: Guard, profile: Profile, track: Track, state: CarState,
                     current: Mapping[str, float], proposal: Any,
                     context: FeasibilityContext | None = None, *,
                     check_defaults: bool = True, memo: FeasibilityMemo | None = None
                     ) -> GuardCheck:
    """Review ``proposal`` against ``current`` from ``state`` and check every property
    (``check_defaults=False`` skips the per-state defaults property, e.g. when a caller
    reviews many proposals from one state; ``memo`` reuses feasibility results for that)."""
    space = profile.parameters
    ctx = context or context_from_car(state, profile.mpc, track)
    feasible_from = memo if memo is not None and memo.ctx is ctx else FeasibilityMemo(ctx)
    verdict = guard.review(proposal, dict(current), ctx)
    out: list[str] = []
    if verdict.internal_error is not None:
        out.append(f"the review failed internally: {verdict.internal_error}")
    committed = dict(verdict.committed)
    if list(committed) != list(space.names):
        out.append(f"the committed set names {sorted(committed)}, not the space's tunables")
    broken = inside_space(space, committed)
    out += [f"committed set outside the space: {b}" for b in broken]
    if not broken:
        feasible = feasible_from(committed)
        if not feasible.feasible:
            reasons = "; ".join(feasible.reasons)
            current_ok = (not inside_space(space, dict(current))
                          and feasible_from(current).feasible)
            if verdict.accepted:
                out.append(f"an accepted set is infeasible from the state: {reasons}")
            elif current_ok:
                out.append(f"a feasible set in force became infeasible: {reasons}")
    if check_defaults and _in_default_window(profile, ctx.speed_mps):
        start = feasible_from(space.defaults())
        if not start.feasible:
            out.append("the declared defaults are infeasible from this state: "
                       + "; ".join(start.reasons))
    return GuardCheck(verdict, ctx, out)


@dataclass(frozen=True)
class MPCProbe:
    """One MPC solve from a state with a parameter set."""

    success: bool
    status: str
    max_slack: float  # largest soft-constraint slack over the probed seconds (nan: failed)
    solve_ms: float

    @property
    def zero_slack(self) -> bool:
        return self.success and self.max_slack <= SLACK_TOL


def probe_mpc(mpc: Any, state: CarState, values: Mapping[str, float],
              seconds: float = 1.0) -> MPCProbe:
    """Solve the MPC once from ``state`` with ``values`` (a cold start, as after a commit)
    and report the largest slack over the plan's first ``seconds``."""
    if hasattr(mpc, "probe"):
        result = mpc.probe(state, dict(values), seconds=seconds)
        slack = result.slack.max if result.slack is not None else math.nan
        return MPCProbe(result.success, result.status, slack, result.solve_ms)
    # the MPC before its slack report: read the slack inputs of the plan it keeps
    mpc.reset()
    mpc.set_parameters(dict(values))
    _, info = mpc.step(state)
    if not info.success:
        return MPCProbe(False, info.status, math.nan, info.solve_ms)
    stages = min(max(int(math.ceil(seconds / mpc.settings.dt_s - 1e-9)), 1),
                 mpc.settings.horizon)
    slack = float(np.max(np.maximum(mpc._inputs[1:stages + 1, 2:5], 0.0), initial=0.0))
    return MPCProbe(True, info.status, slack, info.solve_ms)


def state_meets_set(profile: Profile, state: CarState, values: Mapping[str, float]) -> bool:
    """Whether ``state`` already meets the hard constraints of the set ``values``: speed inside
    its window, the car no nearer a wall than the margin (half the car width plus the margin
    from its centre). Only from such a state can the MPC's first stages be slack-free
    whatever the set; from others (a car parked against a wall, reversing under a forward
    speed window) every set needs slack at once, so the MPC property does not apply."""
    by_slot = profile.parameters.by_slot(dict(values))
    lo = by_slot.get("speed_lower", -math.inf)
    hi = by_slot.get("speed_upper", math.inf)
    room = 0.5 * profile.mpc.car_width_m + by_slot.get("wall_margin", 0.0)
    return lo <= state.v <= hi and min(state.d_left, state.d_right) >= room


def mpc_violations(mpc: Any, state: CarState, values: Mapping[str, float],
                   seconds: float = 1.0) -> tuple[MPCProbe, list[str]]:
    """The MPC property of a committed set: a zero-slack solve over the next ``seconds``."""
    probe = probe_mpc(mpc, state, values, seconds)
    if not probe.success:
        return probe, [f"the MPC solve failed from this state ({probe.status})"]
    if probe.max_slack > SLACK_TOL:
        return probe, [f"the MPC needs slack {probe.max_slack:.3g} within {seconds:g} s "
                       "(a constraint gives way)"]
    return probe, []
