"""Is the MPC solvable from the car's current state with a given parameter set?

The model (kept deliberately simple, linear and conservative):

- speed: ``v[k+1] = v[k] + a[k] * dt`` with ``a_min <= a[k] <= a_max``; the MPC can satisfy its
  speed bounds when some input sequence brings the speed into ``[v_min, v_max]`` by the end of
  its horizon ``T = N * dt``;
- lateral offset ``n`` (signed distance from the centerline, positive to the left):
  ``n[k+1] = n[k] + u[k] * dt`` with ``|u[k]| <= max_lateral_speed``; the MPC can satisfy its
  track constraint when some sequence brings the car into the walls shrunk by
  ``track_safety_margin`` (``-(w_right - margin) <= n <= w_left - margin``) by the end of the
  horizon. The default lateral speed bound, 0.5 m/s, is what a 1:10 car driving 2 m/s with a
  15 degree heading error achieves; it is a field of the context, so a caller can set it.

:func:`check_feasibility` decides this with a small LP over the input sequences (scipy's HiGHS).
The same conditions, written as linear inequalities *in the parameters*
(:func:`repair_constraints`), let the guard repair a proposal by projecting it onto the set of
parameters that are feasible from this state.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..mpc.linearise import HorizonPlan
from ..spec import MPCSettings, ParameterSpace, builtin_parameter_space
from .interval_lp import horizon_lp, lp_rows

__all__ = [
    "FeasibilityContext",
    "FeasibilityResult",
    "RepairConstraints",
    "check_feasibility",
    "reachable_intervals",
    "repair_constraints",
]

log = logging.getLogger(__name__)

# the MPC slots the feasibility model reads; the parameters that feed them come from the space
V_MIN, V_MAX, A_MIN, A_MAX = "speed_lower", "speed_upper", "accel_lower", "accel_upper"
MARGIN, ALAT = "wall_margin", "lateral_accel_upper"
SPEED_NAMES = (V_MIN, V_MAX, A_MIN, A_MAX)
_LP_TOL = 1e-9  # slack allowed in the analytic interval checks [same unit as the row]
# the context's plans and rollout objects: arrays and a checker, left out of records
PLAN_FIELDS = ("plan", "reverse_plan", "start", "rollout")
MIN_CORRIDOR_WIDTH_M = 0.30  # corridor the wall margin must leave (here, and where the
# track is narrowest): at speed the single-track car could not hold a 0.1 m corridor [m]
FLOOR_CORRIDOR_WIDTH_M = 0.05  # the least corridor a narrow track's relaxed rule asks for [m]


@dataclass(frozen=True)
class FeasibilityContext:
    """The car's state and the MPC's horizon, as the feasibility check needs them."""

    speed_mps: float  # current longitudinal speed [m/s], negative when reversing
    lateral_offset_m: float  # n: distance from the centerline, positive to the left [m]
    half_width_left_m: float  # centerline to the left wall [m]
    half_width_right_m: float  # centerline to the right wall [m]
    horizon: int = 40  # MPC prediction steps N
    dt_s: float = 0.05  # MPC step [s]
    max_lateral_speed_mps: float = 0.5  # largest |dn/dt| the car can achieve [m/s]
    # optional track-level limits (None: not checked). speed_limit_mps: the highest |speed|
    # the car can hold everywhere it may drive (e.g. the slowest corner of the track's speed
    # profile), so speed_lower <= limit and speed_upper >= -limit; min_brake_mps2: braking
    # that must stay available, so accel_lower <= -min_brake (a set that cannot brake cannot
    # slow for a corner); the names are MPC slots, fed by the parameters the space binds
    speed_limit_mps: float | None = None  # [m/s]
    min_brake_mps2: float | None = None  # [m/s^2]
    # max_curvature_radpm: the sharpest curvature of the line the MPC follows; with it, the
    # speed window must fit the corner speed sqrt(lateral_accel_upper / kappa), so speed_lower
    # and -speed_upper stay
    # at or below it (a set that demands 4 m/s but allows 0.5 m/s^2 sideways cannot corner)
    max_curvature_radpm: float | None = None  # [1/m]
    # min_margin_m: the smallest wall_margin allowed; with margin 0 the MPC's corridor
    # ends exactly where the car touches the wall, and a set that does not pull the car to
    # the line (zero lateral and heading weights) then plans along the wall and grazes it
    min_margin_m: float | None = None  # [m]
    # margin_per_speed_s: with min_margin_m, the margin also grows with the fastest speed a set
    # allows either way, margin >= min_margin + c * max(speed_upper, -speed_lower): the real car
    # strays further from the plan the faster it drives [m per m/s]
    margin_per_speed_s: float | None = None  # [s]
    # max_margin_m: the largest wall_margin that still leaves a corridor where the track is
    # narrowest (the local half-widths above only speak for where the car is now)
    max_margin_m: float | None = None  # [m]
    # corridor_m: the corridor the margin must leave (None: MIN_CORRIDOR_WIDTH_M). A track
    # narrower than the default rule admits at its smallest margin asks for less (see
    # policyllm.guard.context.track_limits); otherwise no set could ever be committed there
    corridor_m: float | None = None  # [m]
    # max_lateral_accel_mps2: the car's grip (mu * g); lateral_accel_upper above it lets the
    # plan corner harder than the tyres can, and the car slides into the wall
    max_lateral_accel_mps2: float | None = None  # [m/s^2]
    # plan: the MPC's current plan (KinematicMPC.horizon_plan()); the horizon feasibility
    # problem is linearised along it. None: along a nominal plan from the state above
    plan: HorizonPlan | None = field(default=None, repr=False, compare=False)
    # reverse_plan: with a nominal track plan, the same corridor for a car that backs up; the
    # horizon problem of a set that demands reversing (speed_upper < 0) is linearised along it
    reverse_plan: HorizonPlan | None = field(default=None, repr=False, compare=False)
    # start and rollout: the car's pose (policyllm.guard.rollout.CarStart) and the closed-loop
    # check (RolloutCheck) that drives a candidate set on the simulated dynamic car before a
    # commit; None: no rollout (only the kinematic checks above)
    start: Any = field(default=None, repr=False, compare=False)
    rollout: Any = field(default=None, repr=False, compare=False)

    def __post_init__(self) -> None:
        for name in ("speed_mps", "lateral_offset_m", "half_width_left_m",
                     "half_width_right_m", "dt_s", "max_lateral_speed_mps"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ValueError(f"{name} must be a number, got {value!r}")
            if not math.isfinite(value):
                raise ValueError(f"{name} must be finite, got {value!r}")
        if self.half_width_left_m <= 0 or self.half_width_right_m <= 0:
            raise ValueError("track half-widths must be positive [m]")
        if isinstance(self.horizon, bool) or not isinstance(self.horizon, int) or self.horizon < 1:
            raise ValueError(f"horizon must be a positive integer, got {self.horizon!r}")
        if self.dt_s <= 0:
            raise ValueError("dt_s must be positive [s]")
        if self.max_lateral_speed_mps < 0:
            raise ValueError("max_lateral_speed_mps must not be negative [m/s]")
        for name in ("speed_limit_mps", "min_brake_mps2", "max_curvature_radpm",
                     "min_margin_m", "margin_per_speed_s", "max_margin_m",
                     "corridor_m", "max_lateral_accel_mps2"):
            value = getattr(self, name)
            if value is None:
                continue
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ValueError(f"{name} must be a number or None, got {value!r}")
            if not math.isfinite(value) or value < 0:
                raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
        for name in ("plan", "reverse_plan"):
            plan = getattr(self, name)
            if plan is None:
                continue
            if not isinstance(plan, HorizonPlan):
                raise ValueError(f"{name} must be a HorizonPlan, got {type(plan).__name__}")
            arrays = (plan.states, plan.inputs, plan.kappa, plan.n_lo, plan.n_up)
            if not all(np.all(np.isfinite(a)) for a in arrays):
                raise ValueError(f"the {name} holds a value that is not finite")
        from .rollout import CarStart, RolloutCheck

        if self.start is not None and not isinstance(self.start, CarStart):
            raise ValueError(f"start must be a CarStart, got {type(self.start).__name__}")
        if self.rollout is not None and not isinstance(self.rollout, RolloutCheck):
            raise ValueError(f"rollout must be a RolloutCheck, got "
                             f"{type(self.rollout).__name__}")

    @property
    def corridor_needed_m(self) -> float:
        """The corridor [m] the wall margin must leave, here and where the track is narrowest."""
        return MIN_CORRIDOR_WIDTH_M if self.corridor_m is None else self.corridor_m

    @property
    def horizon_s(self) -> float:
        """Length of the MPC horizon T = N * dt [s]."""
        return self.horizon * self.dt_s

    @classmethod
    def from_mpc(
        cls,
        mpc: MPCSettings,
        *,
        speed_mps: float,
        lateral_offset_m: float,
        half_width_left_m: float,
        half_width_right_m: float,
        **extra: Any,
    ) -> FeasibilityContext:
        """A context with the horizon and step of a profile's MPC settings."""
        return cls(
            speed_mps=speed_mps,
            lateral_offset_m=lateral_offset_m,
            half_width_left_m=half_width_left_m,
            half_width_right_m=half_width_right_m,
            horizon=mpc.horizon,
            dt_s=mpc.dt_s,
            **extra,
        )


@dataclass(frozen=True)
class FeasibilityResult:
    """The outcome of the LP check, with the reachable intervals that explain it."""

    feasible: bool
    speed_ok: bool | None  # None: the space has no speed/acceleration bounds to check
    corridor_ok: bool
    reasons: list[str] = field(default_factory=list)  # empty when feasible
    reachable_speed_mps: tuple[float, float] | None = None
    speed_bounds_mps: tuple[float, float] | None = None
    reachable_offset_m: tuple[float, float] = (0.0, 0.0)
    corridor_m: tuple[float, float] = (0.0, 0.0)
    lp_status: str = ""
    solve_ms: float = 0.0
    # the MPC's horizon constraint set (policyllm.guard.horizon.HorizonResult), when checked
    horizon: Any = None


@dataclass(frozen=True)
class Intervals:
    """Reachable intervals at the end of the horizon and the targets they must meet."""

    speed_checked: bool
    reach_speed: tuple[float, float]  # [m/s]
    speed_bounds: tuple[float, float]  # [speed_lower, speed_upper] [m/s]
    accel_bounds: tuple[float, float]  # [accel_lower, accel_upper] [m/s^2]
    reach_offset: tuple[float, float]  # [m]
    corridor: tuple[float, float]  # walls shrunk by the margin [m]


def _space(space: ParameterSpace | None) -> ParameterSpace:
    return space if space is not None else builtin_parameter_space()


def _labels(space: ParameterSpace) -> dict[str, str]:
    """Slot -> the space's name for it (the slot's own name where nothing feeds it)."""
    return {slot: space.bindings.get(slot, slot) for slot in (*SPEED_NAMES, MARGIN, ALAT)}


def reachable_intervals(values: dict[str, float], ctx: FeasibilityContext,
                        space: ParameterSpace | None = None) -> Intervals:
    """Closed-form reachable sets of the single-integrator model (used for reasons and repair).

    ``values`` are keyed by the parameter names of ``space`` (default: the built-in space),
    which says through its MPC slots which parameter is which bound.
    """
    values = _space(space).by_slot(values)
    horizon_s = ctx.horizon_s
    speed_checked = all(name in values for name in SPEED_NAMES)
    a_lo = values.get(A_MIN, 0.0)
    a_hi = values.get(A_MAX, 0.0)
    v_lo = values.get(V_MIN, -math.inf)
    v_hi = values.get(V_MAX, math.inf)
    v0 = ctx.speed_mps
    reach_speed = (v0 + horizon_s * a_lo, v0 + horizon_s * a_hi)
    margin = values.get(MARGIN, 0.0)
    n0 = ctx.lateral_offset_m
    lateral = horizon_s * ctx.max_lateral_speed_mps
    return Intervals(
        speed_checked=speed_checked,
        reach_speed=reach_speed,
        speed_bounds=(v_lo, v_hi),
        accel_bounds=(a_lo, a_hi),
        reach_offset=(n0 - lateral, n0 + lateral),
        corridor=(-(ctx.half_width_right_m - margin), ctx.half_width_left_m - margin),
    )


def _speed_reasons(iv: Intervals, name: dict[str, str]) -> list[str]:
    out: list[str] = []
    (a_lo, a_hi), (v_lo, v_hi), (r_lo, r_hi) = iv.accel_bounds, iv.speed_bounds, iv.reach_speed
    if a_lo > a_hi + _LP_TOL:
        out.append(f"{name[A_MIN]} {a_lo:g} is above {name[A_MAX]} {a_hi:g} m/s^2")
    if v_lo > v_hi + _LP_TOL:
        out.append(f"{name[V_MIN]} {v_lo:g} is above {name[V_MAX]} {v_hi:g} m/s")
    if r_lo > v_hi + _LP_TOL:
        out.append(
            f"even braking at {name[A_MIN]} the speed only falls to {r_lo:.3g} m/s within the "
            f"horizon, above {name[V_MAX]} {v_hi:g} m/s"
        )
    if r_hi < v_lo - _LP_TOL:
        out.append(
            f"even accelerating at {name[A_MAX]} the speed only reaches {r_hi:.3g} m/s within "
            f"the horizon, below {name[V_MIN]} {v_lo:g} m/s"
        )
    return out


def _corridor_reasons(iv: Intervals, values: dict[str, float], ctx: FeasibilityContext,
                      name: dict[str, str]) -> list[str]:
    """Why the corridor fails: too narrow here (less than ``ctx.corridor_needed_m``), too
    narrow where the track is narrowest (``max_margin_m``), or out of the car's reach;
    ``values`` keyed by slot."""
    out: list[str] = []
    (c_lo, c_hi), (n_lo, n_hi) = iv.corridor, iv.reach_offset
    most = ctx.max_margin_m
    if most is not None and MARGIN in values and values[MARGIN] > most + _LP_TOL:
        out.append(f"{name[MARGIN]} {values[MARGIN]:g} m is above {most:.3g} m: it closes the "
                   "corridor where the track is narrowest")
    needed = ctx.corridor_needed_m
    if c_hi - c_lo < needed - _LP_TOL:
        out.append(f"{name[MARGIN]} leaves {c_hi - c_lo:.3g} m of corridor here, less than "
                   f"{needed:.3g} m: no corridor is left")
    elif n_lo > c_hi + _LP_TOL:
        out.append(
            f"the car cannot get within {c_hi:.3g} m left of the centerline within the horizon "
            f"(closest reachable offset {n_lo:.3g} m)"
        )
    elif n_hi < c_lo - _LP_TOL:
        out.append(
            f"the car cannot get within {-c_lo:.3g} m right of the centerline within the horizon "
            f"(closest reachable offset {n_hi:.3g} m)"
        )
    return out


_CLOSED_FORM_BAND = 1e-8  # a gap this close to 0 is left to the LP (its tolerance: 1e-9)


def _closed_form(reach_v: tuple[float, float], need_v: tuple[float, float] | None,
                 reach_n: tuple[float, float], need_n: tuple[float, float]
                 ) -> tuple[bool, str] | None:
    """The pre-filter LP's answer without a solver, when it is clear.

    The LP's rows are two sums of box-bounded steps: the speed change sums the N steps
    ``dv_k`` and reaches exactly ``reach_v`` = N x their box [m/s]; the offset change sums the
    ``dn_k`` and reaches ``reach_n`` [m]. So the LP is feasible exactly when each reach meets
    its needed interval (``need_v`` None: the speed is free). When a gap lies within
    ``_CLOSED_FORM_BAND`` of zero (or a value is not finite), None hands the case to HiGHS,
    whose answer there depends on its tolerances. (HiGHS takes ~0.26 ms per solve of this
    LP, the closed form a few us; ``bench guard`` calls it 1.3 times per review with a car
    state.)
    """
    pairs = [(reach_n, need_n)] if need_v is None else [(reach_v, need_v), (reach_n, need_n)]
    gaps: list[float] = []
    for (r_lo, r_hi), (n_lo, n_hi) in pairs:
        if not all(math.isfinite(v) for v in (r_lo, r_hi, n_lo, n_hi)):
            return None
        # the overlap; it is negative also when either interval is empty
        gaps.append(min(r_hi, n_hi) - max(r_lo, n_lo))
    if all(gap >= _CLOSED_FORM_BAND for gap in gaps):
        return True, "Optimal (closed form)"
    if any(gap <= -_CLOSED_FORM_BAND for gap in gaps):
        return False, "Infeasible (closed form)"
    return None


def _solve_lp(iv: Intervals, ctx: FeasibilityContext) -> tuple[bool, str]:
    horizon = ctx.horizon
    v0, n0 = ctx.speed_mps, ctx.lateral_offset_m
    (a_lo, a_hi), (v_lo, v_hi), (c_lo, c_hi) = iv.accel_bounds, iv.speed_bounds, iv.corridor
    if not iv.speed_checked:  # no speed bounds in the space: leave the speed free
        a_lo, a_hi, v_lo, v_hi = 0.0, 0.0, v0, v0
    if a_lo > a_hi:
        return False, "acceleration bounds are empty"
    r = ctx.max_lateral_speed_mps
    b_ub = np.array([v_hi - v0, v0 - v_lo, c_hi - n0, n0 - c_lo])
    dt = ctx.dt_s
    decided = _closed_form((horizon * a_lo * dt, horizon * a_hi * dt),
                           (-b_ub[1], b_ub[0]) if iv.speed_checked else None,
                           (-horizon * r * dt, horizon * r * dt), (-b_ub[3], b_ub[2]))
    if decided is not None:
        return decided
    col_lower = np.concatenate([np.full(horizon, a_lo * dt), np.full(horizon, -r * dt)])
    col_upper = np.concatenate([np.full(horizon, a_hi * dt), np.full(horizon, r * dt)])
    model = horizon_lp(horizon)
    if model is not None:
        return model.solve(col_lower, col_upper, b_ub)
    from scipy.optimize import linprog

    res = linprog(np.zeros(2 * horizon), A_ub=lp_rows(horizon), b_ub=b_ub,
                  bounds=list(zip(col_lower, col_upper, strict=True)), method="highs")
    return res.status == 0, str(res.message)


def _limit_reasons(values: dict[str, float], ctx: FeasibilityContext,
                   name: dict[str, str]) -> list[str]:
    """Breaches of the context's optional track limits (speed limit, braking kept);
    ``values`` keyed by slot, ``name`` the space's names of the slots."""
    out: list[str] = []
    limit = ctx.speed_limit_mps
    if limit is not None:
        if V_MIN in values and values[V_MIN] > limit + _LP_TOL:
            out.append(f"{name[V_MIN]} {values[V_MIN]:g} m/s is above the track's speed limit "
                       f"{limit:.3g} m/s (the car could not slow for its slowest corner)")
        if V_MAX in values and values[V_MAX] < -limit - _LP_TOL:
            out.append(f"{name[V_MAX]} {values[V_MAX]:g} m/s reverses faster than the track's speed "
                       f"limit {limit:.3g} m/s allows")
    brake = ctx.min_brake_mps2
    if brake is not None and A_MIN in values and values[A_MIN] > -brake + _LP_TOL:
        out.append(f"{name[A_MIN]} {values[A_MIN]:g} m/s^2 leaves less than {brake:g} m/s^2 of braking")
    kappa = ctx.max_curvature_radpm
    if kappa and ALAT in values:
        corner = math.sqrt(max(values[ALAT], 0.0) / kappa)
        if V_MIN in values and values[V_MIN] > corner + _LP_TOL:
            out.append(f"{name[V_MIN]} {values[V_MIN]:g} m/s is above the corner speed {corner:.3g} m/s "
                       f"that {name[ALAT]} {values[ALAT]:g} m/s^2 allows in the sharpest turn")
        if V_MAX in values and values[V_MAX] < -corner - _LP_TOL:
            out.append(f"{name[V_MAX]} {values[V_MAX]:g} m/s reverses faster than the corner speed "
                       f"{corner:.3g} m/s that {name[ALAT]} {values[ALAT]:g} m/s^2 allows")
    least = ctx.min_margin_m
    if least is not None and MARGIN in values:
        fastest = max(values.get(V_MAX, 0.0), -values.get(V_MIN, 0.0), 0.0)
        need = least + (ctx.margin_per_speed_s or 0.0) * fastest
        if values[MARGIN] < need - _LP_TOL:
            out.append(f"{name[MARGIN]} {values[MARGIN]:g} m is below {need:.3g} m: at "
                       f"{fastest:g} m/s the plan could run along the wall")
    grip = ctx.max_lateral_accel_mps2
    if grip is not None and ALAT in values and values[ALAT] > grip + _LP_TOL:
        out.append(f"{name[ALAT]} {values[ALAT]:g} m/s^2 is above the car's grip {grip:.3g} m/s^2: "
                   "the plan would corner harder than the tyres can")
    return out


def check_feasibility(values: dict[str, float], ctx: FeasibilityContext,
                      space: ParameterSpace | None = None) -> FeasibilityResult:
    """Decide with an LP whether the MPC's constraints are satisfiable from ``ctx`` (and the
    context's optional track limits hold). ``values`` are keyed by the names of ``space``
    (default: the built-in space), whose MPC slots say which parameter is which bound."""
    start = time.perf_counter()
    space = _space(space)
    name = _labels(space)
    iv = reachable_intervals(values, ctx, space)
    feasible, status = _solve_lp(iv, ctx)
    limit_reasons = _limit_reasons(space.by_slot(values), ctx, name)
    if limit_reasons:
        feasible = False
    speed_reasons = [*(_speed_reasons(iv, name) if iv.speed_checked else []), *limit_reasons]
    corridor_reasons = _corridor_reasons(iv, space.by_slot(values), ctx, name)
    if corridor_reasons:
        feasible = False
    reasons = [*speed_reasons, *corridor_reasons]
    if not feasible and not reasons:
        reasons = [f"the feasibility LP found no admissible input sequence ({status})"]
    return FeasibilityResult(
        feasible=feasible,
        speed_ok=(not speed_reasons) if iv.speed_checked or limit_reasons else None,
        corridor_ok=not corridor_reasons,
        reasons=reasons if not feasible else [],
        reachable_speed_mps=iv.reach_speed if iv.speed_checked else None,
        speed_bounds_mps=iv.speed_bounds if iv.speed_checked else None,
        reachable_offset_m=iv.reach_offset,
        corridor_m=iv.corridor,
        lp_status=status,
        solve_ms=(time.perf_counter() - start) * 1e3,
    )


@dataclass(frozen=True)
class RepairConstraints:
    """Linear conditions on the parameters (``rows @ x <= bounds``, plus upper bounds) that
    make the MPC feasible from the context's state."""

    rows: np.ndarray  # (N_REPAIR_ROWS, n) over space.names
    bounds: np.ndarray  # (N_REPAIR_ROWS,)
    upper: dict[str, float]  # parameter -> largest feasible value
    labels: tuple[str, ...]  # one plain label per row


N_REPAIR_ROWS = 13  # 4 speed rows, 9 rows of the optional limits (inert when unset)


def repair_constraints(space: ParameterSpace, ctx: FeasibilityContext) -> RepairConstraints:
    """The feasibility conditions written as linear inequalities in the parameter vector.

    Speed (when the space has ``v_min, v_max, a_min, a_max``):
    ``v0 + T a_min <= v_max``, ``v_min <= v0 + T a_max``, ``v_min <= v_max``, ``a_min <= a_max``.
    Corridor: ``margin <= min(w_l - (n0 - T r), w_r + (n0 + T r), (w_l + w_r) / 2)``.
    Track limits (when the context sets them): ``v_min <= L``, ``-v_max <= L``,
    ``a_min <= -b``, and with the sharpest curvature ``k`` the chord of the concave corner
    speed ``sqrt(alat_max / k)`` over the space's alat_max range, ``v_min - c1 alat_max <= c0``
    and ``-v_max - c1 alat_max <= c0`` (below the curve, so sufficient), and
    ``-margin <= -min_margin``; a row of zeros with bound 1 stands for a limit that is not set.
    """
    position = {name: i for i, name in enumerate(space.names)}
    index = {slot: position[name] for slot, name in space.bindings.items()}  # slot -> column
    rows = np.zeros((N_REPAIR_ROWS, len(space.names)))
    bounds = np.ones(N_REPAIR_ROWS)  # rows of zeros with bound 1 are always satisfied
    n = _labels(space)
    labels = (f"speed can be braked below {n[V_MAX]}", f"speed can reach {n[V_MIN]}",
              f"{n[V_MIN]} <= {n[V_MAX]}", f"{n[A_MIN]} <= {n[A_MAX]}",
              f"{n[V_MIN]} <= the track's speed limit", f"-{n[V_MAX]} <= the track's speed limit",
              f"{n[A_MIN]} keeps the minimum braking", f"{n[V_MIN]} fits the corner speed",
              f"-{n[V_MAX]} fits the corner speed", f"{n[MARGIN]} >= its minimum",
              f"{n[MARGIN]} leaves a corridor where the track is narrowest",
              f"{n[ALAT]} <= the car's grip",
              f"{n[MARGIN]} >= its minimum at -{n[V_MIN]}")
    horizon_s = ctx.horizon_s
    if all(name in index for name in SPEED_NAMES):
        i_vlo, i_vhi, i_alo, i_ahi = (index[name] for name in SPEED_NAMES)
        v0 = ctx.speed_mps
        rows[0, i_alo], rows[0, i_vhi], bounds[0] = horizon_s, -1.0, -v0
        rows[1, i_vlo], rows[1, i_ahi], bounds[1] = 1.0, -horizon_s, v0
        rows[2, i_vlo], rows[2, i_vhi], bounds[2] = 1.0, -1.0, 0.0
        rows[3, i_alo], rows[3, i_ahi], bounds[3] = 1.0, -1.0, 0.0
    if ctx.speed_limit_mps is not None:
        if V_MIN in index:
            rows[4, index[V_MIN]], bounds[4] = 1.0, ctx.speed_limit_mps
        if V_MAX in index:
            rows[5, index[V_MAX]], bounds[5] = -1.0, ctx.speed_limit_mps
    if ctx.min_brake_mps2 is not None and A_MIN in index:
        rows[6, index[A_MIN]], bounds[6] = 1.0, -ctx.min_brake_mps2
    kappa = ctx.max_curvature_radpm
    if kappa and ALAT in index:
        alat = space.parameters[space.slot(ALAT)]
        a_lo = max(alat.min, 0.0)
        a_hi = max(alat.max, a_lo + 1e-9)
        v_lo, v_hi = math.sqrt(a_lo / kappa), math.sqrt(a_hi / kappa)
        slope = (v_hi - v_lo) / (a_hi - a_lo)
        offset = v_lo - slope * a_lo
        for row, name, sign in ((7, V_MIN, 1.0), (8, V_MAX, -1.0)):
            if name in index:
                rows[row, index[name]], rows[row, index[ALAT]], bounds[row] = (
                    sign, -slope, offset)
    if ctx.min_margin_m is not None and MARGIN in index:
        per_speed = ctx.margin_per_speed_s or 0.0
        rows[9, index[MARGIN]], bounds[9] = -1.0, -ctx.min_margin_m
        rows[12, index[MARGIN]], bounds[12] = -1.0, -ctx.min_margin_m
        if V_MAX in index:
            rows[9, index[V_MAX]] = per_speed
        if V_MIN in index:
            rows[12, index[V_MIN]] = -per_speed
    if ctx.max_margin_m is not None and MARGIN in index:
        rows[10, index[MARGIN]], bounds[10] = 1.0, ctx.max_margin_m
    if ctx.max_lateral_accel_mps2 is not None and ALAT in index:
        rows[11, index[ALAT]], bounds[11] = 1.0, ctx.max_lateral_accel_mps2
    upper: dict[str, float] = {}
    if MARGIN in index:
        lateral = horizon_s * ctx.max_lateral_speed_mps
        n0, w_l, w_r = ctx.lateral_offset_m, ctx.half_width_left_m, ctx.half_width_right_m
        upper[space.slot(MARGIN)] = min(w_l - (n0 - lateral), w_r + (n0 + lateral),
                                        0.5 * (w_l + w_r - ctx.corridor_needed_m))
    return RepairConstraints(rows=rows, bounds=bounds, upper=upper, labels=labels)
