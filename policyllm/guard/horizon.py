"""The MPC's own constraint set over the horizon, in cvxpy: does an input sequence exist?

Posed on the MPC's prediction model linearised along a plan (:mod:`policyllm.mpc.linearise`:
the MPC's current plan when the context carries one, else a nominal plan from the car's state):

    y[0] = y0,  y[k+1] = A_k y[k] + B_k u[k] + c_k                  (y = [n, dphi, delta, v])
    |ddelta_k| <= steer rate,  |delta_k| <= max steer               (the car; MPC settings)
    accel_lower <= a_k <= accel_upper                               (hard in the MPC too)
    n_lo_k + m_lo_k <= n_k <= n_up_k - m_up_k                       stages 1..N
        (m_k: the wall margin closing in from the car's clearance, :mod:`policyllm.mpc.tube`)
    |lat0_k + lat_delta_k delta_k + lat_v_k v_k| <= lateral_accel_upper   stages 1..N
    speed_lower <= v_N <= speed_upper                               (reached by the horizon end)

The bounds are the slots of the space, so the parameters that feed them are read through the
space's bindings only. Two DPP problems are compiled once per (space, horizon, step):

- ``check``: the bounds are cvxpy Parameters; the L1 sum of the slacks of the corridor,
  lateral and speed rows is minimised, so a zero optimum means feasible and a positive one is
  the predicted slack of the MPC (its soft constraints use the same exact L1 penalty);
- ``repair``: the parameters are variables (scaled like the projection) and the slacks are
  zero: the minimal range-scaled change of the proposal that makes the horizon feasible, within
  the box, the space's relations and extra rows (the interval pre-filter's conditions).
"""

from __future__ import annotations

import logging
import time
import warnings
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from ..mpc.linearise import NY, HorizonPlan, Linearisation, linearise, nominal_plan
from ..mpc.tube import tube_clearances, tube_margins, tube_weights
from ..spec import MPCSettings, ParameterSpace
from .direct import DirectProgram, DirectSolution, assign_parameters, solver_failed
from .interval_lp import quiet_stdout
from .projection import ProjectionOutcome, scaled_relations

__all__ = ["HorizonFeasibility", "HorizonResult", "BOUND_SLOTS", "SLACK_TOLERANCE"]

log = logging.getLogger(__name__)

BOUND_SLOTS = ("accel_lower", "accel_upper", "speed_lower", "speed_upper", "wall_margin",
               "lateral_accel_upper")
BLOCK_STAGES = 4  # stages an input is held over (move blocking: fewer variables, conservative)
SLACK_TOLERANCE = 1e-4  # total L1 slack below this counts as zero [mixed units]
HARD_ROW_TOLERANCE = 1e-7  # a hard row's violation an input sequence may have (HiGHS's own)
CHECK_SOLVER = "HIGHS"  # the LP, called directly (guard.direct), presolve off: ~0.25 ms
CHECK_FALLBACK_SOLVER = "CLARABEL"  # the same LP when HiGHS fails (~5 ms)
# the QP (31 variables, ~320 rows), called directly on Clarabel's compiled data: DAQP's dual
# active set takes ~0.12 ms on it where Clarabel's interior point takes ~5 ms (same answers)
REPAIR_SOLVER = "DAQP"
REPAIR_SECOND_SOLVER = "CLARABEL"  # the same QP when DAQP fails; the cvxpy path's solver
REPAIR_FALLBACK_SOLVER = "OSQP"  # the same QP through cvxpy when both fail
# HiGHS's presolve costs ~1.3 ms per solve on this LP (150 columns, 330 rows) and saves nothing
_CHECK_OPTIONS = {"presolve": "off"}


@dataclass(frozen=True)
class HorizonResult:
    """The horizon check: feasible when the summed slack is (numerically) zero."""

    feasible: bool
    slack: float  # optimal L1 sum of the slacks [m, m/s^2, m/s mixed]
    corridor_m: float  # largest corridor slack over the stages [m]
    lateral_mps2: float  # largest lateral acceleration slack [m/s^2]
    speed_mps: float  # terminal speed slack [m/s]
    status: str
    solve_ms: float  # whole cvxpy solve call [ms]
    planned: bool  # linearised along the MPC's plan (False: a nominal plan, e.g. along the track)

    def reasons(self, names: dict[str, str]) -> list[str]:
        """Plain sentences for the slack that remains (``names``: slot -> parameter)."""
        out: list[str] = []
        if self.corridor_m > SLACK_TOLERANCE:
            out.append(f"over the horizon the car leaves the walls shrunk by "
                       f"{names['wall_margin']} by {self.corridor_m:.3g} m")
        if self.lateral_mps2 > SLACK_TOLERANCE:
            out.append(f"the plan needs {self.lateral_mps2:.3g} m/s^2 more lateral acceleration "
                       f"than {names['lateral_accel_upper']} allows")
        if self.speed_mps > SLACK_TOLERANCE:
            out.append(f"the speed misses [{names['speed_lower']}, {names['speed_upper']}] by "
                       f"{self.speed_mps:.3g} m/s at the end of the horizon")
        if not out and not self.feasible:
            out.append(f"the horizon feasibility problem was not solved ({self.status})")
        return out


def blocks_for(horizon: int) -> int:
    """Input blocks of the horizon problem: inputs are held over ~``BLOCK_STAGES`` stages."""
    return max(1, -(-horizon // BLOCK_STAGES))


def condense(lin: Linearisation, plan: HorizonPlan) -> tuple[np.ndarray, np.ndarray]:
    """The constrained quantities as affine functions ``G u + h`` of the blocked inputs
    ``u = [ddelta_0, a_0, ddelta_1, a_1, ...]`` (one pair per block of stages): rows
    ``n_1..n_N``, ``delta_1..delta_N``, the lateral accelerations of stages 1..N and ``v_N``
    (states eliminated by the dynamics)."""
    n = plan.horizon
    m = blocks_for(n)
    # one augmented recursion [d y_k / d u | y_k(u = 0)]: y_{k+1} = A_k y_k + B_k u_blk + c_k
    cols = 2 * m + 1
    step = np.zeros((n, NY, cols))
    stage, block = np.arange(n), np.arange(n) // BLOCK_STAGES
    b = np.asarray(lin.b, dtype=float)
    step[stage, :, 2 * block] = b[:, :, 0]
    step[stage, :, 2 * block + 1] = b[:, :, 1]
    step[:, :, -1] = lin.c
    stages = np.empty((n, NY, cols))
    state = np.zeros((NY, cols))
    state[:, -1] = lin.y0
    a = np.asarray(lin.a, dtype=float)
    for k in range(n):
        state = a[k] @ state + step[k]
        stages[k] = state
    rows_n, rows_d, rows_v = stages[:, 0, :-1], stages[:, 2, :-1], stages[:, 3, :-1]
    h_n, h_d, h_v = stages[:, 0, -1], stages[:, 2, -1], stages[:, 3, -1]
    ld, lv = lin.lat_delta[1:, None], lin.lat_v[1:, None]
    rows_lat = ld * rows_d + lv * rows_v
    h_lat = lin.lat0[1:] + lin.lat_delta[1:] * h_d + lin.lat_v[1:] * h_v
    g = np.vstack([rows_n, rows_d, rows_lat, rows_v[-1:]])
    h = np.concatenate([h_n, h_d, h_lat, h_v[-1:]])
    return g, h


class _Model:
    """The cvxpy Parameters of one condensed linearisation (shared shape for both problems)."""

    def __init__(self, cp: Any, n: int) -> None:
        self.n = n
        self.g = cp.Parameter((3 * n + 1, 2 * blocks_for(n)), name="g")
        self.h = cp.Parameter(3 * n + 1, name="h")
        self.n_lo = cp.Parameter(n, name="n_lo")
        self.n_up = cp.Parameter(n, name="n_up")
        self.u = cp.Variable(2 * blocks_for(n), name="u")  # blocked [ddelta, a] per block

    def load(self, lin: Linearisation, plan: HorizonPlan) -> None:
        assign_parameters(self.values(*condense(lin, plan), plan))

    def values(self, g: np.ndarray, h: np.ndarray, plan: HorizonPlan) -> dict[Any, np.ndarray]:
        """The Parameters' values for a condensed model ``g, h`` of ``plan``."""
        return {self.g: g, self.h: h, self.n_lo: np.asarray(plan.n_lo[1:], dtype=float),
                self.n_up: np.asarray(plan.n_up[1:], dtype=float)}


def clearances(plan: HorizonPlan, weights: np.ndarray) -> tuple[float, float]:
    """The car's clearance to the corridor's right and left edges (before the margin) while
    the tube is open (``weights``: stages 0..N), as the MPC computes it
    (:func:`~policyllm.mpc.tube.tube_clearances`)."""
    return tube_clearances(plan.n_lo, plan.n_up, float(plan.states[0, 1]), weights)


def stage_margins(margin: float, plan: HorizonPlan, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """The tube's margins on the right and left at stages 1..N (exact, for a fixed margin)."""
    weights = tube_weights(plan.horizon + 1, dt_s)
    right, left = clearances(plan, weights)
    return tube_margins(margin, right, weights[1:]), tube_margins(margin, left, weights[1:])


def _constraints(cp: Any, m: _Model, mpc: MPCSettings, bound: dict[str, Any],
                 slack_n: Any, slack_lat: Any, slack_v: Any, margin_lo: Any,
                 margin_up: Any) -> list[Any]:
    """The MPC's horizon constraints; ``bound`` maps each bound slot to a cvxpy expression,
    ``margin_lo``/``margin_up`` are the margins per stage on the right and left."""
    n, u = m.n, m.u
    q = m.g @ u + m.h
    offset, steer, lat, v_end = q[:n], q[n : 2 * n], q[2 * n : 3 * n], q[3 * n]
    # the symmetric limits as two linear rows each: cp.abs would add an epigraph variable per
    # entry (2.6x the repair QP's variables, which doubled Clarabel's time)
    return [
        u[0::2] <= mpc.max_steer_rate_radps,
        u[0::2] >= -mpc.max_steer_rate_radps,
        steer <= mpc.max_steer_rad,
        steer >= -mpc.max_steer_rad,
        u[1::2] >= bound["accel_lower"],
        u[1::2] <= bound["accel_upper"],
        offset <= m.n_up - margin_up + slack_n,
        offset >= m.n_lo + margin_lo - slack_n,
        lat <= bound["lateral_accel_upper"] + slack_lat,
        lat >= -bound["lateral_accel_upper"] - slack_lat,
        v_end <= bound["speed_upper"] + slack_v,
        v_end >= bound["speed_lower"] - slack_v,
    ]


@dataclass(frozen=True)
class _Condensed:
    """One context's plan, its linearisation and condensed model ``G u + h``, and its tube:
    the weights ``a_k`` of stages 1..N and the car's clearances to the corridor's edges."""

    plan: HorizonPlan
    planned: bool  # the MPC's own plan (False: a nominal one)
    lin: Linearisation
    g: np.ndarray
    h: np.ndarray
    weights: np.ndarray  # a_1..a_N
    right_m: float  # clearance to the right edge before the margin [m]
    left_m: float  # clearance to the left edge [m]

    def margins(self, margin: float) -> tuple[np.ndarray, np.ndarray]:
        """The tube's margins on the right and left at stages 1..N for a fixed ``margin``."""
        return (tube_margins(margin, self.right_m, self.weights),
                tube_margins(margin, self.left_m, self.weights))


@dataclass(frozen=True)
class _RepairAnswer:
    """One repair solve: status, the scaled parameters and the blocked inputs that make the
    horizon feasible (None unless solved), and the time of the solve calls [ms]."""

    status: str
    z: np.ndarray | None
    u: np.ndarray | None
    ms: float


class HorizonFeasibility:
    """The horizon check and repair for one parameter space, horizon and step (compiled once)."""

    def __init__(self, space: ParameterSpace, mpc: MPCSettings, *, horizon: int, dt_s: float,
                 tighten: float = 1e-8, extra_rows: int = 0, direct: bool = True) -> None:
        """``direct``: re-solve by calling HiGHS, DAQP and Clarabel on cvxpy's compiled data
        (:mod:`policyllm.guard.direct`); False: cvxpy's ``solve`` every time."""
        import cvxpy as cp

        start = time.perf_counter()
        self._cp = cp
        self.direct = direct
        self.space = space
        self.mpc = mpc
        self.horizon = int(horizon)
        self.dt_s = float(dt_s)
        self.names = {slot: space.slot(slot) for slot in BOUND_SLOTS}
        self._columns = {slot: space.names.index(name) for slot, name in self.names.items()}
        n = self.horizon
        # ---- check: bounds are parameters, minimise the L1 slack
        self._check_model = _Model(cp, n)
        # the wall margin enters the check through the tube's per-stage margins below
        self._theta = {slot: cp.Parameter(name=slot) for slot in BOUND_SLOTS
                       if slot != "wall_margin"}
        s_n = cp.Variable(n, nonneg=True)
        s_lat = cp.Variable(n, nonneg=True)
        s_v = cp.Variable(nonneg=True)
        self._m_lo = cp.Parameter(n, name="margin_lo")  # the tube's margins per stage [m]
        self._m_up = cp.Parameter(n, name="margin_up")
        cons = _constraints(cp, self._check_model, mpc, self._theta, s_n, s_lat, s_v,
                            self._m_lo, self._m_up)
        self._slacks = (s_n, s_lat, s_v)
        self._check = cp.Problem(cp.Minimize(cp.sum(s_n) + cp.sum(s_lat) + s_v), cons)
        # ---- repair: bounds are (scaled) variables, slacks zero
        rel = scaled_relations(space, tighten)
        self.origin, self.span = rel.origin, rel.span
        self.bound_lower, self.bound_upper = rel.lower, rel.upper
        self.tighten = tighten
        count = len(space.names)
        self._repair_model = _Model(cp, n)
        self._z = cp.Variable(count, name="z")
        self._t = cp.Parameter(count, name="target")
        self._lo = cp.Parameter(count, name="lower")
        self._hi = cp.Parameter(count, name="upper")
        natural = {slot: self.origin[i] + self.span[i] * self._z[i]
                   for slot, i in self._columns.items()}
        # the tube in its affine form (never looser than the exact one, see mpc.tube)
        self._keep = cp.Parameter(n, name="tube_keep", nonneg=True)  # 1 - a_k
        self._start_lo = cp.Parameter(n, name="tube_start_right")  # a_k * clearance [m]
        self._start_up = cp.Parameter(n, name="tube_start_left")
        margin = natural["wall_margin"]
        tube_lo = cp.multiply(self._keep, margin) + self._start_lo
        tube_up = cp.multiply(self._keep, margin) + self._start_up
        cons = _constraints(cp, self._repair_model, mpc, natural, 0.0, 0.0, 0.0, tube_lo,
                            tube_up)
        cons += [self._z >= self._lo, self._z <= self._hi]
        if len(rel.rows):
            cons.append(rel.rows @ self._z <= rel.rhs)
        self._rel_rows, self._rel_rhs = rel.rows, rel.rhs
        self.extra_rows = extra_rows
        self._f = self._g = None
        if extra_rows:
            self._f = cp.Parameter((extra_rows, count), name="extra_rows")
            self._g = cp.Parameter(extra_rows, name="extra_bounds")
            cons.append(self._f @ self._z <= self._g)
        objective = cp.Minimize(cp.sum_squares(self._z) - 2 * (self._t @ self._z))
        self._repair = cp.Problem(objective, cons)
        if not (self._check.is_dpp() and self._repair.is_dpp()):
            raise RuntimeError("the horizon problems are not DPP; re-solves would recompile")
        self._cache: list[tuple[tuple[int, bool], Any, Any]] = []
        self._hint: tuple[Any, bool, np.ndarray | None] | None = None  # the last repair's inputs
        self._warm_up()
        self.compile_ms = (time.perf_counter() - start) * 1e3

    # ---------------------------------------------------------------- plans
    def plan_for(self, ctx: Any, reversing: bool = False) -> tuple[HorizonPlan, bool]:
        """The context's plan when it has one of this horizon (the MPC's, or a nominal plan
        along the track's corridor ahead), else a nominal plan between straight walls. The flag
        says whether the plan is the MPC's own."""
        plan = getattr(ctx, "plan", None)
        backing = getattr(ctx, "reverse_plan", None)
        if reversing and isinstance(backing, HorizonPlan) and backing.horizon == self.horizon:
            plan = backing  # a set that demands reversing: the nominal plan that backs up
        if isinstance(plan, HorizonPlan) and plan.horizon == self.horizon:
            return plan, plan.source == "mpc"
        nominal = nominal_plan(
            ctx.lateral_offset_m, ctx.speed_mps, ctx.half_width_left_m, ctx.half_width_right_m,
            self.horizon, self.dt_s, car_width_m=0.0,
        )
        return nominal, False

    def _linearise(self, plan: HorizonPlan) -> Linearisation:
        return linearise(plan, self.dt_s, self.mpc.wheelbase_m)

    def _warm_up(self) -> None:
        plan = nominal_plan(0.0, 1.0, 1.0, 1.0, self.horizon, self.dt_s)
        lin = self._linearise(plan)
        defaults = self.space.defaults()
        self._check_model.load(lin, plan)
        for slot, parameter in self._theta.items():
            parameter.value = float(defaults[self.names[slot]])
        self._m_lo.value, self._m_up.value = stage_margins(
            float(defaults[self.names["wall_margin"]]), plan, self.dt_s)
        with quiet_stdout():  # HiGHS greets on fd 1 once per process
            self._solve(self._check, CHECK_SOLVER)
        self._repair_model.load(lin, plan)
        self._load_tube(plan)
        count = len(self.space.names)
        self._t.value = np.full(count, 0.5)
        self._lo.value = np.zeros(count)
        self._hi.value = np.ones(count)
        if self._f is not None and self._g is not None:
            self._f.value = np.zeros((self.extra_rows, count))
            self._g.value = np.ones(self.extra_rows)
        self._solve(self._repair, REPAIR_SECOND_SOLVER)
        self.fallback_solves = 0  # horizon solves the second solver answered
        self._check_fallback: DirectProgram | None = None  # compiled on first use
        self._check_direct: DirectProgram | None = None
        self._repair_direct: DirectProgram | None = None
        self._repair_second: DirectProgram | None = None  # compiled on first use
        if self.direct:
            self._check_direct = DirectProgram(self._check, CHECK_SOLVER, _CHECK_OPTIONS)
            self._repair_direct = DirectProgram(self._repair, REPAIR_SOLVER)

    def _load_tube(self, plan: HorizonPlan) -> None:
        all_weights = tube_weights(plan.horizon + 1, self.dt_s)
        right, left = clearances(plan, all_weights)
        assign_parameters(self._tube_values(all_weights[1:], right, left))

    def _tube_values(self, weights: np.ndarray, right_m: float, left_m: float
                     ) -> dict[Any, np.ndarray]:
        """The repair's affine tube (``weights``: a_1..a_N, the car's clearances [m])."""
        return {self._keep: 1.0 - weights, self._start_lo: weights * right_m,
                self._start_up: weights * left_m}

    def _solve_check(self, values: dict[Any, Any]) -> DirectSolution:
        """The check LP with HiGHS, handed to Clarabel when HiGHS fails (not when infeasible)."""
        if self._check_direct is None:
            return self._cvxpy_check(values)
        solution = self._check_direct.solve(values)
        if solution.solved or not solver_failed(solution.status):
            return solution
        if self._check_fallback is None:
            self._check_fallback = DirectProgram(self._check, CHECK_FALLBACK_SOLVER)
        again = self._check_fallback.solve(values)
        if again.solved:
            self.fallback_solves += 1
            log.warning("horizon check failed with %s (%s); solved with %s instead",
                        CHECK_SOLVER, solution.status, CHECK_FALLBACK_SOLVER)
        else:
            log.warning("horizon check failed with %s (%s) and with %s (%s)", CHECK_SOLVER,
                        solution.status, CHECK_FALLBACK_SOLVER, again.status)
        return again

    def _cvxpy_check(self, values: dict[Any, Any]) -> DirectSolution:
        """The check LP through cvxpy's ``solve`` (the reference path), as a DirectSolution."""
        assign_parameters(values)
        status, ms = self._solve(self._check, CHECK_SOLVER)
        if status not in (self._cp.OPTIMAL, self._cp.OPTIMAL_INACCURATE):
            return DirectSolution(status, None, float("nan"), ms, 0.0)
        slacks = {s.id: np.asarray(s.value, dtype=float) for s in self._slacks}
        return DirectSolution(status, slacks, float(self._check.value), ms, 0.0)

    def _solve_repair(self, values: dict[Any, Any]) -> _RepairAnswer:
        """The repair QP with DAQP, handed to Clarabel when DAQP fails (not when infeasible),
        then to OSQP through cvxpy."""
        if self._repair_direct is None:
            return self._cvxpy_repair(values, REPAIR_SECOND_SOLVER)
        solution = self._repair_direct.solve(values)
        if solution.solved or not solver_failed(solution.status):
            return self._answer(solution, solution.call_ms)
        if self._repair_second is None:
            self._repair_second = DirectProgram(self._repair, REPAIR_SECOND_SOLVER)
        second = self._repair_second.solve(values)
        spent = solution.call_ms + second.call_ms
        if second.solved or not solver_failed(second.status):
            if second.solved:
                self.fallback_solves += 1
                log.warning("horizon repair failed with %s (%s); solved with %s instead",
                            REPAIR_SOLVER, solution.status, REPAIR_SECOND_SOLVER)
            return self._answer(second, spent)
        answer = self._cvxpy_repair(values, REPAIR_FALLBACK_SOLVER)
        if answer.z is not None:
            self.fallback_solves += 1
            log.warning("horizon repair failed with %s (%s) and %s (%s); solved with %s",
                        REPAIR_SOLVER, solution.status, REPAIR_SECOND_SOLVER, second.status,
                        REPAIR_FALLBACK_SOLVER)
        return replace(answer, ms=spent + answer.ms)

    def _answer(self, solution: DirectSolution, ms: float) -> _RepairAnswer:
        if not solution.solved:
            return _RepairAnswer(solution.status, None, None, ms)
        return _RepairAnswer(solution.status, solution.value(self._z),
                             solution.value(self._repair_model.u), ms)

    def _cvxpy_repair(self, values: dict[Any, Any], solver: str) -> _RepairAnswer:
        """The repair QP through cvxpy's ``solve`` (answers None unless solved)."""
        assign_parameters(values)
        status, ms = self._solve(self._repair, solver)
        z, u = self._z.value, self._repair_model.u.value
        if status not in (self._cp.OPTIMAL, self._cp.OPTIMAL_INACCURATE) or z is None:
            return _RepairAnswer(status, None, None, ms)
        return _RepairAnswer(status, np.asarray(z, dtype=float),
                             None if u is None else np.asarray(u, dtype=float), ms)

    def _solve(self, problem: Any, solver: str) -> tuple[str, float]:
        start = time.perf_counter()
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", UserWarning)
                problem.solve(solver=solver)
        except (self._cp.error.SolverError, ArithmeticError, ValueError) as exc:
            log.warning("horizon feasibility solve failed: %s", exc)
            return f"solver error: {exc}", (time.perf_counter() - start) * 1e3
        return str(problem.status), (time.perf_counter() - start) * 1e3

    # ---------------------------------------------------------------- public
    def _condensed(self, ctx: Any, reversing: bool = False) -> _Condensed:
        """Plan, linearisation, condensed model and tube for ``ctx`` (``reversing``: for a set
        whose speed_upper is negative; the last two are cached: a review checks several sets
        from one context)."""
        key = (id(ctx), reversing)
        for cached in self._cache:
            if cached[0] == key and cached[1] is ctx:
                return cached[2]
        plan, planned = self.plan_for(ctx, reversing)
        lin = self._linearise(plan)
        g, h = condense(lin, plan)
        weights = tube_weights(plan.horizon + 1, self.dt_s)
        right, left = clearances(plan, weights)
        value = _Condensed(plan, planned, lin, g, h, weights[1:], right, left)
        self._cache = [*self._cache[-1:], (key, ctx, value)]
        return value

    def _candidate_meets(self, bounds: dict[str, float], model: _Condensed,
                         margins: tuple[np.ndarray, np.ndarray],
                         hint: np.ndarray | None = None) -> float | None:
        """Cheap sufficient test: the least summed slack of a few input sequences (the
        repair's own inputs ``hint`` when given, the plan's own inputs with the acceleration
        clipped or set to reach the speed window) when one of them meets the hard rows and
        leaves at most ``SLACK_TOLERANCE`` of slack, the check LP's own acceptance; else None.
        """
        plan = model.plan
        n, m = plan.horizon, blocks_for(plan.horizon)
        a_lo, a_hi = bounds["accel_lower"], bounds["accel_upper"]
        v_lo, v_hi = bounds["speed_lower"], bounds["speed_upper"]
        if a_lo > a_hi or v_lo > v_hi:
            return None
        inputs = np.asarray(plan.inputs, dtype=float)
        pad = np.vstack([inputs, np.repeat(inputs[-1:], m * BLOCK_STAGES - n, axis=0)])
        blocked = pad.reshape(m, BLOCK_STAGES, 2).mean(axis=1)
        v0 = float(plan.states[0, 4])
        reach = float(np.clip((np.clip(v0, v_lo, v_hi) - v0) / (n * self.dt_s), a_lo, a_hi))
        rate = self.mpc.max_steer_rate_radps
        steer = [blocked[:, 0], blocked[:, 0], np.zeros(m)]
        accel = [np.clip(blocked[:, 1], a_lo, a_hi), np.full(m, reach), np.full(m, reach)]
        if hint is not None and hint.shape == (2 * m,):
            # the QP's answer meets its rows to the solver's tolerance: put it on the box rows
            steer.insert(0, np.clip(hint[0::2], -rate, rate))
            accel.insert(0, np.clip(hint[1::2], a_lo, a_hi))
        u = np.empty((2 * m, len(steer)))  # one candidate per column
        u[0::2], u[1::2] = np.column_stack(steer), np.column_stack(accel)
        q = model.g @ u + model.h[:, None]
        offset, delta, lat, v_end = q[:n], q[n : 2 * n], q[2 * n : 3 * n], q[3 * n]
        m_lo, m_up = margins[0][:, None], margins[1][:, None]
        n_lo, n_up = np.asarray(plan.n_lo[1:])[:, None], np.asarray(plan.n_up[1:])[:, None]
        slack = (np.maximum(offset - (n_up - m_up), 0.0).sum(axis=0)
                 + np.maximum(n_lo + m_lo - offset, 0.0).sum(axis=0)
                 + np.maximum(np.abs(lat) - bounds["lateral_accel_upper"], 0.0).sum(axis=0)
                 + np.maximum(np.maximum(v_end - v_hi, v_lo - v_end), 0.0))
        hard = ((np.abs(u[0::2]) <= rate).all(axis=0)
                & (np.abs(delta) <= self.mpc.max_steer_rad + HARD_ROW_TOLERANCE).all(axis=0))
        for i in range(u.shape[1]):  # in order: the first candidate that meets the rows
            if hard[i] and slack[i] <= SLACK_TOLERANCE:
                return float(slack[i])
        return None

    def check(self, values: dict[str, float], ctx: Any) -> HorizonResult:
        """Least L1 slack of the MPC's horizon constraints for ``values`` from ``ctx``.

        A few candidate input sequences are tried first (numpy, no solver); only when none
        meets every constraint is the LP solved, which then decides and measures the slack.
        """
        start = time.perf_counter()
        bounds = {slot: float(values[name]) for slot, name in self.names.items()}
        reversing = bounds["speed_upper"] < 0.0
        model = self._condensed(ctx, reversing)
        plan, planned = model.plan, model.planned
        margins = model.margins(bounds["wall_margin"])
        slack = self._candidate_meets(bounds, model, margins, self._hint_for(ctx, reversing))
        if slack is not None:
            ms = (time.perf_counter() - start) * 1e3
            return HorizonResult(True, slack, 0.0, 0.0, 0.0, "candidate", ms, planned)
        values = self._check_model.values(model.g, model.h, plan)
        for slot, parameter in self._theta.items():
            values[parameter] = np.asarray(bounds[slot])
        values[self._m_lo], values[self._m_up] = margins
        solution = self._solve_check(values)
        ms = (time.perf_counter() - start) * 1e3
        if not solution.solved:
            return HorizonResult(False, float("inf"), float("inf"), float("inf"), float("inf"),
                                 solution.status, ms, planned)
        s_n, s_lat, s_v = (np.maximum(np.asarray(solution.value(s), dtype=float), 0.0)
                           for s in self._slacks)
        total = float(s_n.sum() + s_lat.sum() + s_v)
        return HorizonResult(total <= SLACK_TOLERANCE, total, float(s_n.max(initial=0.0)),
                             float(s_lat.max(initial=0.0)), float(s_v), solution.status, ms,
                             planned)

    def repair(self, target: np.ndarray, lower: np.ndarray, upper: np.ndarray, ctx: Any,
               extra: tuple[np.ndarray, np.ndarray] | None = None) -> ProjectionOutcome:
        """The nearest point (range-scaled) to ``target`` in the box, the relations, the
        ``extra`` rows and the horizon-feasible set from ``ctx`` (``x`` None when empty)."""
        lower = np.maximum(lower, self.bound_lower)
        upper = np.minimum(upper, self.bound_upper)
        lo, hi = (lower - self.origin) / self.span, (upper - self.origin) / self.span
        if np.any(lo > hi):
            return ProjectionOutcome(None, "empty box", 0.0, 0.0)
        reversing = bool(target[self._columns["speed_upper"]] < 0.0)
        model = self._condensed(ctx, reversing)
        plan = model.plan
        values = self._repair_model.values(model.g, model.h, plan)
        values.update(self._tube_values(model.weights, model.right_m, model.left_m))
        values[self._t] = np.clip((target - self.origin) / self.span, -10.0, 11.0)
        values[self._lo], values[self._hi] = lo, hi
        if self._f is not None and self._g is not None:
            if extra is None:
                raise ValueError("this repair problem needs its extra rows")
            rows, bounds = extra
            scaled = rows * self.span
            norms = np.linalg.norm(scaled, axis=1)
            norms[norms == 0] = 1.0
            values[self._f] = scaled / norms[:, None]
            values[self._g] = (bounds - rows @ self.origin) / norms - self.tighten
        answer = self._solve_repair(values)
        if (answer.status not in (self._cp.OPTIMAL, self._cp.OPTIMAL_INACCURATE)
                or answer.z is None):
            return ProjectionOutcome(None, answer.status, answer.ms, 0.0)
        # the inputs that make the repaired set feasible: the next check from this context
        # tries them first, and decides without the LP when they still meet every row
        self._hint = (ctx, reversing, answer.u)
        x = np.clip(self.origin + self.span * np.asarray(answer.z, dtype=float), lower, upper)
        return ProjectionOutcome(x, answer.status, answer.ms, 0.0)

    def _hint_for(self, ctx: Any, reversing: bool) -> np.ndarray | None:
        """The last repair's inputs when it was made from ``ctx`` in the same direction."""
        if self._hint is None:
            return None
        hint_ctx, hint_reversing, u = self._hint
        return u if hint_ctx is ctx and hint_reversing == reversing else None
