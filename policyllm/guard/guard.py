"""The guard: the only road from a proposal to a committed parameter set.

``Guard(space).review(proposal, current, context)`` runs, in order:

1. coerce: numbers only (see :mod:`policyllm.guard.coerce`), everything else dropped with a reason;
2. merge: keys the proposal omits keep their *current* value; a current set that is itself
   incomplete or invalid is first completed from the defaults and projected (with a note);
3. rate-limit: a parameter with ``max_step`` moves at most that far from its current value;
4. project: when the merged point breaks a range or relation, the minimal range-scaled change
   onto the ranges (intersected with the max_step box) and the relations (cvxpy DPP QP,
   compiled once per guard); the result is clipped to the box and verified, and if the solver
   was inaccurate the guard moves from the current set toward the answer only as far as every
   constraint allows (never committing an invalid set);
5. feasibility (with a :class:`FeasibilityContext`): first the cheap interval pre-filter (an LP
   on a one-dimensional reachability model); then the MPC's own constraint set over the
   horizon (:mod:`policyllm.guard.horizon`, linearised along the MPC's plan): a set whose
   predicted slack is positive is re-projected onto the parameters that are feasible from
   here (within max_step, or without it when that is the only way); when no such set exists
   the proposal is rejected and the current set kept;
6. rollout (when the context carries a :class:`~policyllm.guard.rollout.RolloutCheck` and the
   set changes): the set is driven in closed loop on the simulated dynamic car, from the car's
   state and into the track's sharpest corners. An unsafe set is repaired along the segment
   to a safe anchor (the current set, else the space's defaults when they pass every check):
   the point nearest the proposal whose rollout is safe and which passes every check above;
   when none is found the proposal is rejected and the current set kept.

The review never raises for a bad proposal or current set: the verdict says what happened.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Mapping
from dataclasses import replace
from typing import Any

import numpy as np

from ..spec import MPCSettings, ParameterSpace, SpecError
from ..spec.parameters import semantic_problems
from .clock import ReviewClock as _Clock
from .clock import as_mapping as _as_mapping
from .coerce import CoercedProposal, coerce_proposal, describe_value
from .feasibility import (
    N_REPAIR_ROWS,
    FeasibilityContext,
    FeasibilityResult,
    check_feasibility,
    repair_constraints,
)
from .horizon import BOUND_SLOTS, HorizonFeasibility, HorizonResult
from .projection import DEFAULT_SOLVER, Projector
from .rollout import RolloutResult
from .verdict import ParameterChange, Status, Verdict

__all__ = ["Guard", "DEFAULT_TOLERANCE"]

FEASIBILITY_INSET = 5e-7  # share of a range a repair bound is kept inside its limit
ROLLOUT_BISECTIONS = 3  # halvings of the segment to the safe anchor a rollout repair tries

log = logging.getLogger(__name__)

DEFAULT_TOLERANCE = 1e-9  # slack allowed on relations of a committed set [parameter units]
_ACTIVE = 1e-6  # a scaled constraint this close to its bound is reported as the reason


def _current_key(mapping: Any) -> tuple[Any, ...] | None:
    """A key that identifies a current set's content (types included: ``True == 1.0``, but
    the two are read differently), or None when it cannot be hashed."""
    if mapping is None:
        return None
    try:
        key = tuple((k, type(v), v) for k, v in mapping.items())
        hash(key)
    except TypeError:
        return None
    return key


class Guard:
    """Reviews proposals against one parameter space; thread-safe, reusable."""

    def __init__(
        self,
        space: ParameterSpace,
        *,
        solver: str = DEFAULT_SOLVER,
        tighten: float = 1e-8,
        tolerance: float = DEFAULT_TOLERANCE,
        mpc: MPCSettings | None = None,
        direct: bool = True,
    ) -> None:
        """``mpc``: the settings of the MPC the guard feeds (horizon, step, steering limits of
        the horizon feasibility problem); the defaults when None. The horizon problem is
        compiled when the space binds every bound slot of the MPC (otherwise only the interval
        pre-filter runs). ``direct``: re-solve the compiled problems by calling the solvers on
        cvxpy's compiled data (:mod:`policyllm.guard.direct`); False keeps cvxpy's ``solve``
        for every review (the reference path, 3-5 times slower)."""
        problems = semantic_problems(space)
        if problems:
            raise SpecError(problems)
        self.space = space
        self.names = space.names
        self.index = {name: i for i, name in enumerate(self.names)}
        self.lower = space.lower()
        self.upper = space.upper()
        self.span = np.array([spec.span for spec in space.parameters.values()])
        self.max_step = np.array(
            [np.inf if spec.max_step is None else spec.max_step
             for spec in space.parameters.values()]
        )
        self.units = [spec.unit for spec in space.parameters.values()]
        self.rel_a, self.rel_b = space.relation_matrix()
        self.relations = space.linear_relations
        self.tolerance = tolerance
        self.solver = solver
        self.defaults = np.array([spec.default for spec in space.parameters.values()])
        self._lock = threading.Lock()
        self._seal = object()
        self._last_current: tuple[tuple[Any, ...], np.ndarray, list[str]] | None = None
        self.mpc = mpc or MPCSettings()
        self._tighten = tighten
        self.direct = direct
        self._projector = Projector(space, solver=solver, tighten=tighten, direct=direct)
        self._repairer = Projector(
            space, solver=solver, extra_rows=N_REPAIR_ROWS, tighten=tighten, direct=direct
        )
        self.qp_backend = self._projector.qp_backend
        self._horizons: dict[tuple[int, float], HorizonFeasibility] = {}
        self.has_horizon = all(space.has_slot(slot) for slot in BOUND_SLOTS)
        if self.has_horizon:
            self._horizon_for(self.mpc.horizon, self.mpc.dt_s)
        # [ms] canonicalising the problems (plain projection, interval repair, horizon check
        # and repair) + first solves
        self.compile_plain_ms = self._projector.compile_ms
        self.compile_repair_ms = self._repairer.compile_ms
        self.compile_horizon_ms = sum(h.compile_ms for h in self._horizons.values())
        self.compile_ms = self.compile_plain_ms + self.compile_repair_ms + self.compile_horizon_ms

    def _horizon_for(self, horizon: int, dt_s: float) -> HorizonFeasibility:
        """The horizon problems for one (N, dt), compiled on first use."""
        key = (int(horizon), float(dt_s))
        if key not in self._horizons:
            self._horizons[key] = HorizonFeasibility(
                self.space, self.mpc, horizon=key[0], dt_s=key[1], tighten=self._tighten,
                extra_rows=N_REPAIR_ROWS, direct=self.direct,
            )
        return self._horizons[key]

    # ---------------------------------------------------------------- checks
    def is_valid(self, x: np.ndarray) -> bool:
        """Every range exactly, every relation within ``tolerance`` (and all finite)."""
        if not np.all(np.isfinite(x)):
            return False
        if np.any(x < self.lower) or np.any(x > self.upper):
            return False
        if len(self.rel_b) and np.any(self.rel_a @ x > self.rel_b + self.tolerance):
            return False
        return True

    def _in_box(self, x: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> bool:
        return bool(np.all(x >= lo) and np.all(x <= hi))

    def to_dict(self, x: np.ndarray) -> dict[str, float]:
        return {name: float(v) for name, v in zip(self.names, x, strict=True)}

    def issued(self, verdict: Verdict) -> bool:
        """True when ``verdict`` was made by this guard (stores only commit those)."""
        return getattr(verdict, "_seal", None) is self._seal

    # ---------------------------------------------------------------- public
    def review(
        self,
        proposal: Mapping[str, Any] | Any,
        current: Mapping[str, float] | Any,
        context: FeasibilityContext | None = None,
    ) -> Verdict:
        """Review one proposal against ``current`` (and the car's state, when given)."""
        clock = _Clock()
        with self._lock:
            try:
                verdict = self._review(proposal, current, context, clock)
            except Exception as exc:  # noqa: BLE001 - last-resort net: a review must not raise
                log.exception("guard review failed; keeping the current set")
                verdict = self._internal_error(current, exc, clock)
        object.__setattr__(verdict, "_seal", self._seal)
        return verdict

    def safe_current(
        self, current: Mapping[str, float] | Any
    ) -> tuple[dict[str, float], list[str]]:
        """The set a review starts from: ``current`` completed/projected when needed, plus notes."""
        with self._lock:
            x, notes = self._safe_current(current, _Clock())
        return self.to_dict(x), notes

    # ---------------------------------------------------------------- steps
    def _safe_current(self, current: Any, clock: _Clock) -> tuple[np.ndarray, list[str]]:
        """The current set as a valid vector, with notes; the last answer is kept, since a
        worker reviews many proposals against one current set."""
        mapping = _as_mapping(current)
        key = _current_key(mapping)
        if key is not None and self._last_current is not None and self._last_current[0] == key:
            _, x, notes = self._last_current
            return x.copy(), list(notes)
        x, notes = self._make_current(current, mapping, clock)
        if key is not None:
            self._last_current = (key, x.copy(), list(notes))
        return x, notes

    def _make_current(self, current: Any, mapping: Any, clock: _Clock
                      ) -> tuple[np.ndarray, list[str]]:
        notes: list[str] = []
        if mapping is None:
            notes.append(
                f"the current set is not a mapping ({type(current).__name__}); "
                "starting from the defaults"
            )
            return self.defaults.copy(), notes
        coerced = coerce_proposal(mapping, self.space)
        for key, reason in coerced.dropped.items():
            notes.append(f"current set: {key!s} ignored ({reason})")
        x = self.defaults.copy()
        given = np.zeros(len(self.names), dtype=bool)
        for name, value in coerced.values.items():
            x[self.index[name]] = value
            given[self.index[name]] = True
        missing = [name for name, g in zip(self.names, given, strict=True) if not g]
        if missing:
            notes.append(f"current set lacks {', '.join(missing)}: taken from the defaults")
        if self.is_valid(x):
            return x, notes
        broken = self.space.violations(self.to_dict(x), tol=self.tolerance)
        # first try to move only the filled-in values, keeping what the caller gave
        keep = given & (x >= self.lower) & (x <= self.upper)
        if missing and keep.any():
            lo = np.where(keep, x, self.lower)
            hi = np.where(keep, x, self.upper)
            outcome = self._projector.project(x, lo, hi)
            clock.solved(outcome)
            if outcome.x is not None and self.is_valid(outcome.x):
                notes.append(
                    f"the current set is invalid ({'; '.join(broken)}): "
                    "the filled-in values were moved to fit the given ones"
                )
                return outcome.x, notes
        outcome = self._projector.project(x, self.lower, self.upper)
        clock.solved(outcome)
        if outcome.x is not None and self.is_valid(outcome.x):
            notes.append(f"the current set is invalid ({'; '.join(broken)}): projected onto "
                         "the space")
            return outcome.x, notes
        notes.append(f"the current set is invalid ({'; '.join(broken)}): starting from the "
                     "defaults")
        return self.defaults.copy(), notes

    def _project(self, target: np.ndarray, cur: np.ndarray, lo: np.ndarray, hi: np.ndarray,
                 clock: _Clock) -> tuple[np.ndarray, str]:
        """Project onto box ∩ relations; returns (point, path)."""
        if self._in_box(target, lo, hi) and self.is_valid(target):
            return target.copy(), "none"
        outcome = self._projector.project(target, lo, hi)
        clock.solved(outcome)
        if outcome.x is not None and self.is_valid(outcome.x) and self._in_box(outcome.x, lo, hi):
            return outcome.x, "qp"
        log.warning("projection answer unusable (%s); keeping the current set", outcome.status)
        return cur.copy(), f"unusable ({outcome.status}): kept the current set"

    @staticmethod
    def _attempts(prefix: str, cur: np.ndarray, pinned: np.ndarray, lo: np.ndarray,
                  step_hi: np.ndarray, lower: np.ndarray, free_hi: np.ndarray
                  ) -> list[tuple[str, np.ndarray, np.ndarray]]:
        """The boxes a repair tries in turn: first with the parameters the proposal did not
        name held at their current values (a repair should move what was proposed), then all
        within max_step, then all without it."""
        held_lo, held_hi = lo.copy(), step_hi.copy()
        held_lo[pinned] = cur[pinned]
        held_hi[pinned] = cur[pinned]
        attempts = [(f"{prefix}-proposed-only", held_lo, held_hi)] if pinned.any() else []
        return [*attempts, (prefix, lo, step_hi), (f"{prefix}-without-max-step", lower, free_hi)]

    def _repair(self, target: np.ndarray, cur: np.ndarray, lo: np.ndarray, hi: np.ndarray,
                context: FeasibilityContext, clock: _Clock, pinned: np.ndarray
                ) -> tuple[np.ndarray, str, FeasibilityResult] | None:
        """Re-project onto the parameters feasible from ``context``; None when impossible.
        ``pinned``: parameters the proposal did not name (tried held first)."""
        rc = repair_constraints(self.space, context)
        step_hi = hi.copy()
        free_hi = self.upper.copy()
        for name, bound in rc.upper.items():
            i = self.index[name]
            # like the rows, a feasibility bound is kept inside, so the LP that re-checks
            # the repaired set never sits on its boundary; the inset is well above the LP's
            # own feasibility tolerance (1e-7), or a set on the edge may re-check infeasible
            inside = bound - max(self._repairer.tighten, FEASIBILITY_INSET) * self.span[i]
            step_hi[i] = min(step_hi[i], inside)
            free_hi[i] = min(free_hi[i], inside)
        attempts = self._attempts("repair", cur, pinned, lo, step_hi, self.lower, free_hi)
        for path, a_lo, a_hi in attempts:
            if np.any(a_lo > a_hi):
                continue
            outcome = self._repairer.project(target, a_lo, a_hi, extra=(rc.rows, rc.bounds))
            clock.solved(outcome)
            if outcome.x is None or not self.is_valid(outcome.x):
                continue
            x = outcome.x
            result = check_feasibility(self.to_dict(x), context, self.space)
            if result.feasible:
                return x, path, result
        return None

    def _feasible(self, x: np.ndarray, context: FeasibilityContext,
                  hz: HorizonFeasibility | None) -> tuple[FeasibilityResult, HorizonResult | None]:
        """The interval pre-filter, then (when it passes) the horizon problem."""
        values = self.to_dict(x)
        result = check_feasibility(values, context, self.space)
        if not result.feasible or hz is None:
            return result, None
        horizon = hz.check(values, context)
        if horizon.feasible:
            return replace(result, horizon=horizon), horizon
        names = {slot: self.space.slot(slot) for slot in BOUND_SLOTS}
        return replace(result, feasible=False, reasons=horizon.reasons(names),
                       horizon=horizon), horizon

    def _horizon_repair(self, target: np.ndarray, cur: np.ndarray, lo: np.ndarray,
                        hi: np.ndarray, context: FeasibilityContext, hz: HorizonFeasibility,
                        clock: _Clock, pinned: np.ndarray
                        ) -> tuple[np.ndarray, str, FeasibilityResult] | None:
        """Project onto the parameters whose horizon problem is feasible from ``context``
        (and that pass the interval conditions); None when no such set exists."""
        rc = repair_constraints(self.space, context)
        step_hi, free_hi = hi.copy(), self.upper.copy()
        for name, bound in rc.upper.items():
            i = self.index[name]
            inside = bound - max(self._tighten, FEASIBILITY_INSET) * self.span[i]
            step_hi[i] = min(step_hi[i], inside)
            free_hi[i] = min(free_hi[i], inside)
        attempts = self._attempts("horizon-repair", cur, pinned, lo, step_hi, self.lower,
                                  free_hi)
        for path, a_lo, a_hi in attempts:
            if np.any(a_lo > a_hi):
                continue
            outcome = hz.repair(target, a_lo, a_hi, context, extra=(rc.rows, rc.bounds))
            clock.solved(outcome)
            if outcome.x is None or not self.is_valid(outcome.x):
                continue
            result, _ = self._feasible(outcome.x, context, hz)
            if result.feasible:
                return outcome.x, path, result
        return None

    def _hz(self, context: FeasibilityContext) -> HorizonFeasibility | None:
        return self._horizon_for(context.horizon, context.dt_s) if self.has_horizon else None

    def _passes(self, x: np.ndarray, context: FeasibilityContext) -> bool:
        """Every range and relation, the interval pre-filter and the horizon problem."""
        if not self.is_valid(x):
            return False
        result, _ = self._feasible(x, context, self._hz(context))
        return result.feasible

    def _rollout_gate(self, x: np.ndarray, cur: np.ndarray, context: FeasibilityContext,
                      notes: list[str]) -> tuple[np.ndarray, RolloutResult, bool] | None:
        """Drive ``x`` in closed loop; when unsafe, the safe point nearest ``x`` on the
        segment to a safe anchor (the current set, else the defaults), found by bisection;
        every point tried passes the other checks first. None (with the reason as the last
        note) when nothing on the segment is safe. Returns (set, its rollout, moved)."""
        check, start = context.rollout, context.start
        first = check.check(self.space, self.to_dict(x), start)
        if first.safe:
            return x, first, False
        notes.append("rollout: " + first.reason)
        anchor = None
        for candidate, label in ((cur, "the current set"), (self.defaults, "the defaults")):
            if label == "the defaults" and not self._passes(candidate, context):
                continue
            result = check.check(self.space, self.to_dict(candidate), start)
            if result.safe:
                anchor = (candidate, result, label)
                break
        if anchor is None:
            notes.append("rollout: neither the current set nor the defaults drive safely "
                         "either; " + first.reason)
            return None
        base, base_result, label = anchor
        best, best_result, best_t = base, base_result, 0.0
        lo_t, hi_t = 0.0, 1.0
        for _ in range(ROLLOUT_BISECTIONS):
            mid = 0.5 * (lo_t + hi_t)
            point = base + mid * (x - base)
            result = (check.check(self.space, self.to_dict(point), start)
                      if self._passes(point, context) else None)
            if result is not None and result.safe:
                best, best_result, best_t, lo_t = point, result, mid, mid
            else:
                hi_t = mid
        if best_t == 0.0 and label == "the current set":
            notes.append("rollout: no set between the proposal and the current set drives "
                         "safely; " + first.reason)
            return None
        notes.append(f"rollout repair: moved {best_t:.3g} of the way from {label} to the "
                     "proposal (the rest drives unsafely)")
        return best, best_result, True

    def _review(self, proposal: Any, current: Any, context: FeasibilityContext | None,
                clock: _Clock) -> Verdict:
        t = clock.start
        mapping = _as_mapping(proposal)
        coerced = coerce_proposal(mapping, self.space) if mapping is not None else None
        t = clock.add("coerce", t)

        cur, notes = self._safe_current(current, clock)
        t = clock.add("merge", t)
        if mapping is None:
            return self._rejected(
                cur, notes, clock, CoercedProposal(),
                f"the proposal must be a mapping of parameter names to numbers, "
                f"got {type(proposal).__name__} {describe_value(proposal)}",
            )
        assert coerced is not None
        if not coerced.values:
            reason = ("the proposal names no parameter" if not coerced.dropped
                      else "the proposal has no usable value: every key was dropped")
            return self._rejected(cur, notes, clock, coerced, reason)
        target = cur.copy()
        for name, value in coerced.values.items():
            target[self.index[name]] = value
        t = clock.add("merge", t)

        step_lo = cur - self.max_step
        step_hi = cur + self.max_step
        limited = np.clip(target, step_lo, step_hi)
        lo = np.maximum(self.lower, step_lo)
        hi = np.minimum(self.upper, step_hi)
        t = clock.add("rate_limit", t)

        x, path = self._project(limited, cur, lo, hi, clock)
        t = clock.add("project", t)
        if path.startswith("unusable"):
            return self._rejected(cur, notes, clock, coerced,
                                  f"the projection failed ({path}): keeping the current set")

        feasibility: FeasibilityResult | None = None
        repaired = False
        if context is not None:
            hz = (self._horizon_for(context.horizon, context.dt_s) if self.has_horizon
                  else None)
            feasibility, _ = self._feasible(x, context, hz)
            if not feasibility.feasible:
                found = None
                pinned = np.array([name not in coerced.values for name in self.space.names])
                if feasibility.horizon is None:  # the interval pre-filter failed
                    found = self._repair(limited, cur, lo, hi, context, clock, pinned)
                    if found is not None and hz is not None:
                        checked, _ = self._feasible(found[0], context, hz)
                        found = (found[0], found[1], checked) if checked.feasible else None
                if found is None and hz is not None:
                    found = self._horizon_repair(limited, cur, lo, hi, context, hz, clock,
                                                 pinned)
                if found is None:
                    current_result, _ = self._feasible(cur, context, hz)
                    clock.add("feasibility", t)
                    why = "; ".join(feasibility.reasons)
                    return self._rejected(
                        cur, notes, clock, coerced,
                        f"infeasible from the car's state ({why}) and no parameter set in the "
                        "space repairs it: keeping the current set",
                        feasibility=current_result,
                    )
                x, path, repaired_result = found
                notes.append("feasibility repair: " + "; ".join(feasibility.reasons))
                if path.endswith("without-max-step"):
                    notes.append("max_step was lifted: no feasible set lies within it")
                feasibility = repaired_result
                repaired = True
            t = clock.add("feasibility", t)

        rollout: RolloutResult | None = None
        if context is not None and context.rollout is not None and not np.array_equal(x, cur):
            gated = self._rollout_gate(x, cur, context, notes)
            clock.add("rollout", t)
            if gated is None:
                return self._rejected(
                    cur, notes, clock, coerced,
                    "the MPC cannot drive the set safely on the car (" + notes[-1] + ") and no "
                    "set between it and a safe one can: keeping the current set")
            x, rollout, moved = gated
            if moved:
                repaired, path = True, path + "+rollout"
                if context is not None:
                    feasibility, _ = self._feasible(x, context, self._hz(context))

        broken = self.space.violations(self.to_dict(x), tol=self.tolerance)
        if broken:  # defence in depth: never reached when the steps above are right
            log.error("guard produced an invalid set (%s); keeping the current set", broken)
            return self._rejected(cur, notes, clock, coerced,
                                  "internal check failed: " + "; ".join(broken))
        verdict = self._verdict(cur, target, limited, x, coerced, notes, path, repaired,
                                feasibility, clock, lo, hi)
        return replace(verdict, rollout=rollout) if rollout is not None else verdict

    # ---------------------------------------------------------------- verdicts
    def _explain(self, i: int, target: float, limited: float, value: float,
                 lo: np.ndarray, hi: np.ndarray, x: np.ndarray, repaired: bool) -> list[str]:
        """Why parameter ``i`` ended at ``value`` instead of ``target``."""
        unit = self.units[i]
        parts: list[str] = []
        if limited != target:
            parts.append(f"limited to ±{self.max_step[i]:g} {unit} per update")
        if value == limited:
            return parts
        if value <= self.lower[i] and limited < value:
            parts.append(f"raised to the minimum {self.lower[i]:g} {unit}")
        elif value >= self.upper[i] and limited > value:
            parts.append(f"lowered to the maximum {self.upper[i]:g} {unit}")
        elif value <= lo[i] and limited < value and np.isfinite(self.max_step[i]):
            parts.append(f"held within max_step {self.max_step[i]:g} {unit}")
        elif value >= hi[i] and limited > value and np.isfinite(self.max_step[i]):
            parts.append(f"held within max_step {self.max_step[i]:g} {unit}")
        held = []
        for row, bound, rel in zip(self.rel_a, self.rel_b, self.relations, strict=True):
            if row[i] != 0 and bound - row @ x <= _ACTIVE * float(np.abs(row) @ self.span):
                held.append(rel.text)
        if held:
            parts.append("moved to satisfy " + ", ".join(repr(h) for h in dict.fromkeys(held)))
        if repaired:
            parts.append("feasibility repair")
        if not parts:
            parts.append("moved by the projection")
        return parts

    def _verdict(self, cur: np.ndarray, target: np.ndarray, limited: np.ndarray, x: np.ndarray,
                 coerced: CoercedProposal, notes: list[str], path: str, repaired: bool,
                 feasibility: FeasibilityResult | None, clock: _Clock,
                 lo: np.ndarray, hi: np.ndarray) -> Verdict:
        changes: dict[str, ParameterChange] = {}
        modified = bool(coerced.dropped)
        for i, name in enumerate(self.names):
            proposed = coerced.values.get(name)
            value = float(x[i])
            if proposed is None and value == cur[i]:
                continue
            prefix = f"{coerced.notes[name]}; " if name in coerced.notes else ""
            if proposed is not None and value == proposed:
                reason = prefix + "as proposed"
            else:
                modified = True
                parts = self._explain(i, float(target[i]), float(limited[i]), value,
                                      lo, hi, x, repaired)
                head = "" if proposed is not None else "not proposed; "
                reason = prefix + head + "; ".join(parts)
            changes[name] = ParameterChange(
                current=float(cur[i]), proposed=proposed, committed=value, reason=reason
            )
        status: Status = "repaired" if repaired else ("modified" if modified else "accepted")
        n_changed = sum(1 for c in changes.values() if c.committed != c.current)
        adjusted = sum(1 for c in changes.values() if c.proposed != c.committed)
        summary = {
            "accepted": f"accepted as proposed ({n_changed} parameter(s) change)",
            "modified": (f"accepted with changes: {len(coerced.dropped)} key(s) dropped, "
                         f"{adjusted} value(s) adjusted"),
            "repaired": "accepted after a feasibility repair: " + "; ".join(
                n for n in notes if n.startswith("feasibility repair")),
        }[status]
        return Verdict(
            accepted=True,
            status=status,
            reason=summary,
            committed=self.to_dict(x),
            current=self.to_dict(cur),
            changes=changes,
            dropped=dict(coerced.dropped),
            notes=notes,
            feasibility=feasibility,
            projection=path,
            timing=clock.timing(),
        )

    def _rejected(self, cur: np.ndarray, notes: list[str], clock: _Clock,
                  coerced: CoercedProposal, reason: str,
                  feasibility: FeasibilityResult | None = None) -> Verdict:
        changes = {
            name: ParameterChange(
                current=float(cur[self.index[name]]), proposed=value,
                committed=float(cur[self.index[name]]), reason="rejected: kept the current value",
            )
            for name, value in coerced.values.items()
        }
        return Verdict(
            accepted=False,
            status="rejected",
            reason=reason,
            committed=self.to_dict(cur),
            current=self.to_dict(cur),
            changes=changes,
            dropped=dict(coerced.dropped),
            notes=notes,
            feasibility=feasibility,
            projection="none",
            timing=clock.timing(),
        )

    def _internal_error(self, current: Any, exc: Exception, clock: _Clock) -> Verdict:
        notes: list[str] = []
        try:
            cur, notes = self._safe_current(current, clock)
        except Exception:  # noqa: BLE001 - the defaults are the only safe answer left
            log.exception("could not read the current set either; using the defaults")
            cur = self.defaults.copy()
        verdict = self._rejected(cur, notes, clock, CoercedProposal(),
                                 f"internal error: {type(exc).__name__}: {exc}")
        return replace(verdict, internal_error=f"{type(exc).__name__}: {exc}")
