"""``KinematicMPC``: the kinematic Frenet MPC that drives the car along the racing line.

The MPC works in the Frenet frame of the track's *racing line*: ``n`` is the lateral offset to
the racing line and ``qn`` pulls the car onto it. The walls, shrunk by half the car width and by
``track_safety_margin``, bound ``n`` (soft constraint with a single slack per stage). When the
margin is large the corridor closes around the middle of the track: the slack is smallest
midway between the walls, so a large margin squeezes the car toward the centerline.

The solver's parameter vector holds one entry per MPC slot (cost weight or bound, see
:mod:`policyllm.spec.slots`), each fed by the parameter the space binds to it; the MPC knows no
parameter name of its own. :meth:`set_parameters` takes effect at the next :meth:`step` without
rebuilding anything.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from ..sim.raceline import speed_profile
from ..sim.track import Track
from ..spec import MPCSettings, ParameterSpace, SpecError
from ..spec.parameters import mpc_binding_problems
from .linearise import HorizonPlan
from .nlp import NU, NX, SLOT_NAMES, FrenetNLP, SlackWeights, build_nlp
from .solvers import SOLVERS, SolverSetup, make_solver, solve_succeeded
from .tube import tube_corridor

__all__ = [
    "KinematicMPC",
    "MPCControl",
    "MPCInfo",
    "SlackReport",
    "ProbeResult",
    "VehicleMeasurement",
    "builtin_space",
]

log = logging.getLogger(__name__)

_EMERGENCY_BRAKE_MPS2 = 4.0  # deceleration used to stop after repeated failed solves [m/s^2]
PROBE_BUDGET_S = 0.5  # wall time a probe's cold start may take [s]
# solvers whose first step after a parameter change is warm-started from the shifted plan and
# duals: rti's QP keeps its structure and only its data moves; a cold start there (3 Gauss-
# Newton rounds, up to 35 ms) was the step after every commit, and it set the step's p99
# (CPU p99 7.0-8.1 ms against 4.7-5.0 ms warm, the same failures and crashes, one set change
# per second on twisty, hairpin and JFR_racingv5)
WARM_AFTER_CHANGE = frozenset({"rti"})
_PROFILE_MIN_LIMIT = 0.2  # smallest acceleration limit used to shape v_ref [m/s^2]


class VehicleMeasurement(Protocol):
    """What the MPC reads from the car (``CarState`` of the simulator has these)."""

    x: float  # [m]
    y: float  # [m]
    yaw: float  # [rad]
    v: float  # [m/s]
    steer: float  # [rad]


@dataclass(frozen=True)
class MPCControl:
    """Command for the car: steering angle target [rad] and acceleration [m/s^2]."""

    steer_rad: float
    accel_mps2: float


@dataclass(frozen=True)
class SlackReport:
    """Largest slack of the MPC's soft constraints over a stretch of the plan.

    Zero slack means the plan meets the hard form of every constraint (walls shrunk by the
    margin, speed window, lateral acceleration); a positive value is how far it had to give.
    """

    corridor_m: float  # beyond the walls shrunk by the margin [m]
    speed_mps: float  # outside [speed_lower, speed_upper] [m/s]
    lateral_mps2: float  # beyond the lateral acceleration bound [m/s^2]
    stages: int  # plan stages covered

    @property
    def max(self) -> float:
        """The largest of the three (mixed units; > 0 means some constraint gave way)."""
        return max(self.corridor_m, self.speed_mps, self.lateral_mps2)

    def positive(self, tol: float = 1e-3) -> bool:
        """True when some soft constraint gave way by more than ``tol``."""
        return self.max > tol

    @classmethod
    def of(cls, inputs: np.ndarray, stages: int) -> SlackReport:
        """From the plan's inputs (N, NU): columns 2..4 are the slacks of stage k's path
        constraints; stages 1..``stages`` (stage 0 is the measured state, no input changes it)."""
        part = np.maximum(inputs[1 : max(stages, 1) + 1, 2:5], 0.0)
        if not len(part):
            return cls(0.0, 0.0, 0.0, 0)
        top = part.max(axis=0)
        return cls(float(top[0]), float(top[1]), float(top[2]), int(part.shape[0]))


@dataclass(frozen=True)
class ProbeResult:
    """What :meth:`KinematicMPC.probe` found: one solve from a state with a parameter set."""

    success: bool
    status: str
    slack: SlackReport | None  # over the probed seconds; None when the solve failed
    solve_ms: float

    @property
    def zero_slack(self) -> bool:
        """The solve succeeded and no soft constraint gave way (within 1e-3)."""
        return self.success and self.slack is not None and not self.slack.positive()


@dataclass
class MPCInfo:
    """What happened in one MPC step."""

    solve_ms: float  # wall time of the whole step: projection, packing, solve [ms]
    cpu_ms: float  # CPU time of the calling thread over the whole step [ms]: robust to a busy
    # machine and to the guard worker and model threads of the same process
    solver_ms: float  # the solver call alone [ms]
    status: str  # solver status, or "fallback_shifted" / "fallback_brake"
    success: bool  # the solver returned a usable plan this step
    failures: int  # consecutive failed solves so far
    iterations: int
    cost: float
    plan: np.ndarray = field(repr=False)  # (N+1, 5): s [m, racing line], n, dphi, delta, v
    v_ref: np.ndarray = field(repr=False)  # (N+1,) reference speed used [m/s]
    slack: SlackReport | None = None  # over the whole horizon; None when the solve failed
    slack_1s: SlackReport | None = None  # over the plan's first second


class KinematicMPC:
    """Kinematic Frenet MPC on a track's racing line (CasADi: RTI+OSQP, FATROP, SQP, IPOPT)."""

    def __init__(
        self,
        track: Track,
        settings: MPCSettings | None = None,
        space: ParameterSpace | None = None,
        *,
        solver: str | None = None,
        car_width_m: float | None = None,
        setup: SolverSetup | None = None,
        slack: SlackWeights | None = None,
    ) -> None:
        self.track = track
        self.settings = settings or MPCSettings()
        self.solver_name = solver or self.settings.solver
        if self.solver_name not in SOLVERS:
            raise ValueError(f"unknown MPC solver {self.solver_name!r}; choose from {SOLVERS}")
        self.setup = setup or SolverSetup()
        self.car_width_m = (
            car_width_m if car_width_m is not None else getattr(self.settings, "car_width_m", 0.3)
        )
        space = space if space is not None else builtin_space()
        problems = mpc_binding_problems(space)
        if problems:
            raise SpecError(problems)
        self.space = space
        # slot index of every parameter: the space is the only source of names and defaults
        self._slot_index = {space.slot(slot): i for i, slot in enumerate(SLOT_NAMES)}
        defaults = space.defaults()
        self.problem: FrenetNLP = build_nlp(
            self.settings.horizon,
            self.settings.dt_s,
            self.settings.wheelbase_m,
            self.settings.max_steer_rad,
            self.settings.max_steer_rate_radps,
            slack=slack,
        )
        self._solver = make_solver(self.solver_name, self.problem, self.setup)
        self._theta = np.array([defaults[space.slot(slot)] for slot in SLOT_NAMES], dtype=float)
        race = track.raceline
        half = 0.5 * self.car_width_m
        # per racing-line sample: curvature, corridor (walls less half the car width)
        self._stage_table = np.vstack([race.kappa, -(race.d_right - half), race.d_left - half])
        self._profile_key: tuple[float, ...] | None = None
        self._profile = track.v_ref
        self._update_profile()
        self.offline = False  # outside a control loop (see run_offline)
        self.reset()

    def run_offline(self) -> None:
        """Mark this MPC as one that runs outside the control loop (the guard's rollouts):
        a cold RTI start gets the probe's wall-time budget (:data:`PROBE_BUDGET_S`) instead of
        the control step's, so a busy machine does not fail its solves, and failed solves log
        at debug level (the caller reports them)."""
        self.offline = True
        if hasattr(self._solver, "cold_budget_s"):
            self._solver.cold_budget_s = PROBE_BUDGET_S
            self._solver.cold_time_s = PROBE_BUDGET_S

    # ------------------------------------------------------------------ parameters
    @property
    def parameters(self) -> dict[str, float]:
        """The parameters in force, by the space's names (a copy)."""
        return {name: float(self._theta[i]) for name, i in self._slot_index.items()}

    def set_parameters(self, values: Mapping[str, float]) -> None:
        """Apply (already validated) tunables from the next step on; no rebuild.

        Names are the space's parameter names; a name the space does not declare is rejected
        (a typo should not pass silently). Call it between steps (e.g. from
        the closed loop's ``on_step``), not concurrently with :meth:`step`. With ``rti`` the
        first solve after a change stays warm (the shifted plan and duals: the QP keeps its
        structure and only its data moves); the NLP solvers re-converge (no dual warm start).
        """
        theta = self._theta.copy()
        for name, value in values.items():
            if name not in self._slot_index:
                raise ValueError(
                    f"unknown MPC parameter {name!r}: the space declares "
                    f"{', '.join(self._slot_index)}"
                )
            number = float(value)
            if not math.isfinite(number):
                raise ValueError(f"parameter {name}={value!r} is not a finite number")
            theta[self._slot_index[name]] = number
        if not np.array_equal(theta, self._theta):
            # an NLP solver's next solve re-converges instead of warm-starting (see step)
            self._params_changed = True
            self._tube_elapsed_s = 0.0  # a new margin closes in from where the car is now
        self._theta = theta
        self._update_profile()

    def _tun(self, slot: str) -> float:
        """The value in force for MPC slot ``slot``."""
        return float(self._theta[SLOT_NAMES.index(slot)])

    def _update_profile(self) -> None:
        key = (self._tun("lateral_accel_upper"), self._tun("accel_upper"),
               self._tun("accel_lower"), self._tun("speed_upper"))
        if key == self._profile_key:
            return
        race = self.track.raceline
        own = speed_profile(
            race.kappa,
            race.ds,
            max(key[0], _PROFILE_MIN_LIMIT),
            max(key[1], _PROFILE_MIN_LIMIT),
            max(-key[2], _PROFILE_MIN_LIMIT),
            self.track.limits.v_top_mps,
            v_floor=0.1,
        )
        base = self.track.reference_speed(self.settings.reference_speed, key[3])
        self._profile = np.minimum(base, own)
        self._profile_key = key
        self._table = np.vstack([self._stage_table, self._profile])

    def reference_speed(self, s_race: float | np.ndarray) -> np.ndarray:
        """v_ref [m/s] at racing-line arc length: track profile, limits, clipped to v window."""
        v = self.track.raceline.interp(self._profile, s_race)
        return np.clip(v, self._tun("speed_lower"), self._tun("speed_upper"))

    # ------------------------------------------------------------------ stepping
    def reset(self) -> None:
        """Forget the previous plan and failures (e.g. after teleporting the car)."""
        self._plan: np.ndarray | None = None
        self._inputs: np.ndarray | None = None
        self._track_data: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self._lam_x: np.ndarray | None = None
        self._lam_g: np.ndarray | None = None
        self._plan_age = 0
        self._failures = 0
        self._s_hint: float | None = None
        self._braking_logged = False
        self._params_changed = False
        self._probing = False
        self._tube_elapsed_s = 0.0  # time since the parameters last changed (the tube's clock)

    def measure(self, state: VehicleMeasurement) -> np.ndarray:
        """The Frenet state [s, n, dphi, delta, v] of the car on the racing line."""
        race = self.track.raceline
        s, n = race.to_frenet(float(state.x), float(state.y), self._s_hint)
        dphi = race.heading_error(s, float(state.yaw))
        return np.array([s, n, dphi, float(state.steer), float(state.v)])

    def step(
        self, state: VehicleMeasurement, *, force_failure: bool = False
    ) -> tuple[MPCControl, MPCInfo]:
        """One MPC step from the measured state; ``force_failure`` injects a failed solve."""
        start = time.perf_counter()
        cpu_start = time.thread_time()
        measured = self.measure(state)
        self._s_hint = float(measured[0])
        s_rel = self._predicted_progress(measured)
        s_abs = measured[0] + s_rel
        kappa, n_lo, n_up, v_profile = self.track.raceline.interp_stack(self._table, s_abs)
        v_ref = np.clip(v_profile, self._tun("speed_lower"), self._tun("speed_upper"))
        tube_lo, tube_up = tube_corridor(n_lo, n_up, float(measured[1]),
                                         self._tun("wall_margin"), self.problem.dt_s,
                                         elapsed_s=self._tube_elapsed_s)
        self._tube_elapsed_s += 1.0 / self.settings.rate_hz  # [s] one control period
        params = self.problem.pack_parameters(
            np.array([0.0, *measured[1:]]), self._theta, kappa, v_ref, tube_lo, tube_up
        )
        guess = self._initial_guess(measured, s_rel)
        args = {
            "x0": guess,
            "p": params,
            "lbx": self.problem.lbx,
            "ubx": self.problem.ubx,
            "lbg": self.problem.lbg,
            "ubg": self.problem.ubg,
        }
        cold_after_change = self._params_changed and self.solver_name not in WARM_AFTER_CHANGE
        if self._lam_x is not None and self._plan_age == 1 and not cold_after_change:
            args["lam_x0"] = self._lam_x
            args["lam_g0"] = self._lam_g
        self._params_changed = False
        solver_start = time.perf_counter()
        result = self._solver(**args)
        solver_ms = (time.perf_counter() - solver_start) * 1e3
        stats = self._solver.stats()
        w = np.asarray(result["x"]).reshape(-1)
        raw_status = stats.get("return_status", "unknown")
        if not isinstance(raw_status, str):  # FATROP reports a number; use the unified name
            raw_status = stats.get("unified_return_status", raw_status)
        status = str(raw_status)
        ok = bool(np.all(np.isfinite(w)))
        if ok and not stats.get("success", False):
            violation = self._violation(w, np.asarray(result["g"]).reshape(-1))
            ok = solve_succeeded(stats, violation, self.setup)
        if force_failure:
            ok, status = False, "injected_failure"
        iterations = _iterations(stats)
        cost = float(result["f"]) if ok else float("nan")
        if ok:
            states, inputs = self.problem.unpack(w)
            self._plan, self._inputs = states, inputs
            self._track_data = (kappa, n_lo, n_up)
            self._lam_x = np.asarray(result["lam_x"]).reshape(-1)
            self._lam_g = np.asarray(result["lam_g"]).reshape(-1)
            self._plan_age = 1
            self._failures = 0
            self._braking_logged = False
            control = MPCControl(float(states[1, 3]), float(inputs[0, 1]))
            plan = states.copy()
        else:
            control, plan, status = self._fallback(measured, status)
        plan[:, 0] += measured[0]
        slack = slack_1s = None
        if ok:
            slack = SlackReport.of(inputs, self.problem.horizon)
            slack_1s = SlackReport.of(inputs, self.stages_in(1.0))
        info = MPCInfo(
            solve_ms=(time.perf_counter() - start) * 1e3,
            cpu_ms=(time.thread_time() - cpu_start) * 1e3,
            solver_ms=solver_ms,
            status=status,
            success=ok,
            failures=self._failures,
            iterations=iterations,
            cost=cost,
            plan=plan,
            v_ref=v_ref,
            slack=slack,
            slack_1s=slack_1s,
        )
        return control, info

    def horizon_plan(self) -> HorizonPlan | None:
        """The plan of the last successful solve with the track data it saw (curvature,
        corridor less half the car width), for the guard's horizon feasibility problem
        (``FeasibilityContext(plan=...)``); None before the first success or after a failure."""
        if self._plan is None or self._inputs is None or self._track_data is None:
            return None
        if self._plan_age != 1:
            return None
        kappa, n_lo, n_up = self._track_data
        return HorizonPlan(self._plan.copy(), self._inputs[:, :2].copy(), kappa.copy(),
                           n_lo.copy(), n_up.copy())

    def stages_in(self, seconds: float) -> int:
        """Plan stages that cover ``seconds`` of the horizon (at least 1, at most N)."""
        n = int(math.ceil(seconds / self.problem.dt_s - 1e-9))
        return min(max(n, 1), self.problem.horizon)

    def probe(
        self, state: VehicleMeasurement, values: Mapping[str, float], seconds: float = 1.0
    ) -> ProbeResult:
        """Solve once from ``state`` with the parameter set ``values`` (by the space's names;
        omitted ones keep the set in force) and report the largest slack over the next
        ``seconds``; the controller's own plan, warm start and parameters are left untouched.
        A probe runs outside the control loop, so a cold RTI start gets a larger wall-time
        budget (:data:`PROBE_BUDGET_S`) than a control step.
        """
        saved = dict(self.__dict__)
        solver_state = dict(getattr(self._solver, "__dict__", {}))
        try:
            self.set_parameters(values)
            self.reset()
            self._probing = True
            if hasattr(self._solver, "cold_budget_s"):
                self._solver.cold_budget_s = PROBE_BUDGET_S
                self._solver.cold_time_s = PROBE_BUDGET_S
            _, info = self.step(state)
            slack = SlackReport.of(self._inputs, self.stages_in(seconds)) if info.success else None
            return ProbeResult(info.success, info.status, slack, info.solve_ms)
        finally:
            self.__dict__.clear()
            self.__dict__.update(saved)
            if solver_state:  # RTI: its duals back, and its QP matrices rebuilt next step
                self._solver.__dict__.update(solver_state)
                if "_h_prev" in solver_state:
                    self._solver._h_prev = None

    def _violation(self, w: np.ndarray, g: np.ndarray) -> float:
        p = self.problem
        over_g = np.maximum(np.maximum(p.lbg - g, g - p.ubg), 0.0)
        over_x = np.maximum(np.maximum(p.lbx - w, w - p.ubx), 0.0)
        return float(max(over_g.max(initial=0.0), over_x.max(initial=0.0)))

    def _predicted_progress(self, measured: np.ndarray) -> np.ndarray:
        """Relative arc length s_k - s_0 of each stage, from the previous plan when there is one."""
        n, dt = self.problem.horizon, self.problem.dt_s
        if self._plan is not None and self._plan_age < n:
            s_prev = self._plan[:, 0]
            shifted = s_prev[self._plan_age :] - s_prev[self._plan_age]
            step = shifted[-1] - shifted[-2] if len(shifted) > 1 else 0.0
            extra = shifted[-1] + step * np.arange(1, self._plan_age + 1)
            return np.concatenate([shifted, extra])
        v_k = self._speed_ramp(measured)
        return np.concatenate([[0.0], np.cumsum(0.5 * (v_k[1:] + v_k[:-1]) * dt)])

    def _speed_ramp(self, measured: np.ndarray) -> np.ndarray:
        """Speeds over the horizon moving to v_ref within the acceleration limits (cold start)."""
        v = float(measured[4])
        target = float(self.reference_speed(measured[0]))
        t = np.arange(self.problem.horizon + 1) * self.problem.dt_s
        return v + np.clip(target - v, self._tun("accel_lower") * t, self._tun("accel_upper") * t)

    def _initial_guess(self, measured: np.ndarray, s_rel: np.ndarray) -> np.ndarray:
        n = self.problem.horizon
        if self._plan is not None and self._inputs is not None and self._plan_age < n:
            age = self._plan_age
            states = np.vstack([self._plan[age:], np.repeat(self._plan[-1:], age, axis=0)])
            inputs = np.vstack([self._inputs[age:], np.repeat(self._inputs[-1:], age, axis=0)])
            states = states.copy()
            states[:, 0] = s_rel
        else:
            states = np.zeros((n + 1, NX))
            states[:, 0] = s_rel
            decay = np.exp(-np.arange(n + 1) * self.problem.dt_s / 0.5)
            states[:, 1] = measured[1] * decay
            states[:, 2] = measured[2] * decay
            states[:, 3] = measured[3] * decay
            states[:, 4] = self._speed_ramp(measured)
            inputs = np.zeros((n, NU))
            inputs[:, 1] = np.clip(
                np.diff(states[:, 4]) / self.problem.dt_s,
                self._tun("accel_lower"),
                self._tun("accel_upper"),
            )
        states = states.copy()
        states[0] = [0.0, *measured[1:]]
        return self.problem.pack(states, inputs)

    def _fallback(self, measured: np.ndarray, status: str) -> tuple[MPCControl, np.ndarray, str]:
        """Shifted previous plan; after repeated failures, brake to a stop."""
        self._failures += 1
        limit = self.settings.max_failures_before_brake
        n = self.problem.horizon
        have_plan = self._plan is not None and self._inputs is not None
        if have_plan and self._failures < limit and self._plan_age < n - 1:
            age = self._plan_age
            log.log(logging.DEBUG if self._probing or self.offline else logging.WARNING,
                "MPC solve failed (%s), %d in a row: using the previous plan shifted by %d",
                status,
                self._failures,
                age,
            )
            control = MPCControl(float(self._plan[age + 1, 3]), float(self._inputs[age, 1]))
            plan = np.vstack([self._plan[age:], np.repeat(self._plan[-1:], age, axis=0)])
            plan = plan.copy()
            plan[:, 0] -= plan[0, 0]
            self._plan_age += 1
            return control, plan, "fallback_shifted"
        if not self._braking_logged and not self._probing and not self.offline:
            log.error(
                "MPC solve failed (%s), %d in a row: braking to a stop", status, self._failures
            )
            self._braking_logged = True
        v = float(measured[4])
        dt = self.problem.dt_s
        accel = -math.copysign(min(_EMERGENCY_BRAKE_MPS2, abs(v) / dt), v) if v else 0.0
        steer = float(measured[3])
        t = np.arange(n + 1) * dt
        v_plan = np.sign(v) * np.maximum(abs(v) - _EMERGENCY_BRAKE_MPS2 * t, 0.0)
        plan = np.zeros((n + 1, NX))
        plan[:, 0] = np.concatenate([[0.0], np.cumsum(0.5 * (v_plan[1:] + v_plan[:-1]) * dt)])
        plan[:, 1], plan[:, 2], plan[:, 3], plan[:, 4] = measured[1], measured[2], steer, v_plan
        self._plan_age = n  # the old plan is spent: the next solve starts cold
        return MPCControl(steer, accel), plan, "fallback_brake"


def builtin_space() -> ParameterSpace:
    """The built-in parameter space (``builtin:parameters``), the MPC's default feed."""
    from ..spec import builtin_parameter_space

    return builtin_parameter_space()


def _iterations(stats: dict) -> int:
    """Iteration count from a CasADi solver's stats (-1 when the back end does not say)."""
    count = stats.get("iter_count")
    if isinstance(count, int | float):
        return int(count)
    iterations = stats.get("iterations")
    if isinstance(iterations, dict) and iterations.get("inf_pr"):
        return len(iterations["inf_pr"]) - 1
    return -1
