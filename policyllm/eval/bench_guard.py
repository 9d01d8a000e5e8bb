"""Review-latency benchmark of the guard over random proposals (valid, out of range, junk)."""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from ..guard.feasibility import FeasibilityContext
from ..guard.guard import Guard
from ..guard.projection import DEFAULT_SOLVER
from ..spec import MPCSettings, ParameterSpace

__all__ = ["random_proposal", "bench_guard", "KINDS"]

KINDS = ("valid", "out_of_range", "junk")
_JUNK_VALUES: tuple[Any, ...] = (
    math.nan, math.inf, -math.inf, 1e308, -1e308, "fast", "", "nan", "1e999", True, None,
    [1.0], {"value": 1.0}, "  2.5 ", "high",
)


def _valid_proposal(space: ParameterSpace, current: dict[str, float],
                    rng: np.random.Generator) -> dict[str, Any]:
    names = space.names
    for _ in range(20):
        keys = rng.choice(len(names), size=int(rng.integers(1, len(names) + 1)), replace=False)
        proposal = dict(current)
        for i in keys:
            spec = space.parameters[names[i]]
            lo, hi = spec.min, spec.max
            if spec.max_step is not None:
                lo = max(lo, current[names[i]] - spec.max_step)
                hi = min(hi, current[names[i]] + spec.max_step)
            proposal[names[i]] = float(rng.uniform(lo, hi))
        if space.contains(proposal, tol=0.0):
            return {names[i]: proposal[names[i]] for i in keys}
    return {names[0]: current[names[0]]}


def _out_of_range_proposal(space: ParameterSpace, rng: np.random.Generator) -> dict[str, Any]:
    names = space.names
    keys = rng.choice(len(names), size=int(rng.integers(1, len(names) + 1)), replace=False)
    out: dict[str, Any] = {}
    for i in keys:
        spec = space.parameters[names[i]]
        out[names[i]] = float(rng.uniform(spec.min - 2 * spec.span, spec.max + 2 * spec.span))
    return out


def _junk_proposal(space: ParameterSpace, rng: np.random.Generator) -> dict[str, Any]:
    names = space.names
    out: dict[str, Any] = {}
    for _ in range(int(rng.integers(1, 6))):
        pick = rng.random()
        if pick < 0.2:
            out[f"unknown_{int(rng.integers(100))}"] = float(rng.normal())
        else:
            name = names[int(rng.integers(len(names)))]
            if pick < 0.4:
                spec = space.parameters[name]
                out[name] = str(round(float(rng.uniform(spec.min, spec.max)), 3))
            else:
                out[name] = _JUNK_VALUES[int(rng.integers(len(_JUNK_VALUES)))]
    return out


def random_proposal(space: ParameterSpace, current: dict[str, float], kind: str,
                    rng: np.random.Generator) -> dict[str, Any]:
    """One random proposal of ``kind`` (valid | out_of_range | junk)."""
    if kind == "valid":
        return _valid_proposal(space, current, rng)
    if kind == "out_of_range":
        return _out_of_range_proposal(space, rng)
    if kind == "junk":
        return _junk_proposal(space, rng)
    raise ValueError(f"unknown proposal kind {kind!r}; known: {', '.join(KINDS)}")


def _stats(samples_ms: list[float]) -> dict[str, float]:
    if not samples_ms:
        return {"n": 0}
    arr = np.asarray(samples_ms)
    return {
        "n": int(arr.size),
        "p50_ms": float(np.percentile(arr, 50)),
        "p99_ms": float(np.percentile(arr, 99)),
        "mean_ms": float(arr.mean()),
        "max_ms": float(arr.max()),
    }


def _load_average() -> list[float] | None:
    """1, 5 and 15 minute load averages (None where the OS does not tell)."""
    try:
        return [round(v, 2) for v in os.getloadavg()]
    except OSError:
        return None


def _random_context(rng: np.random.Generator, horizon: int, dt_s: float) -> FeasibilityContext:
    left, right = float(rng.uniform(0.4, 1.5)), float(rng.uniform(0.4, 1.5))
    return FeasibilityContext(
        speed_mps=float(rng.uniform(-2.0, 8.0)),
        lateral_offset_m=float(rng.uniform(-right, left)),
        half_width_left_m=left,
        half_width_right_m=right,
        horizon=horizon,
        dt_s=dt_s,
    )


def _track_contexts(track: Any, mpc: MPCSettings, rng: np.random.Generator
                    ) -> Callable[[], FeasibilityContext]:
    """Contexts of random car states on ``track`` (offset, heading, speed), each with the
    track's corridor plan, limits and the closed-loop rollout check."""
    from ..guard.context import context_from_car
    from ..sim.loop import make_vehicle, vehicle_params_for
    from ..sim.vehicle import StartPose

    params = vehicle_params_for(mpc)

    def make() -> FeasibilityContext:
        while True:
            s = float(rng.uniform(0.0, track.length))
            half = float(min(track.centerline.width_left(s), track.centerline.width_right(s)))
            pose = StartPose(s_m=s, d_m=float(rng.uniform(-0.5, 0.5)) * max(half - 0.3, 0.0),
                             heading_offset_rad=float(rng.uniform(-0.15, 0.15)),
                             speed_mps=float(rng.uniform(0.5, 4.0)))
            car = make_vehicle(track, params, pose)
            if not car.state.crashed:
                return context_from_car(car.state, mpc, track, rollout=True)

    return make


def bench_guard(
    space: ParameterSpace,
    *,
    n: int = 1000,
    seed: int = 0,
    solver: str = DEFAULT_SOLVER,
    mix: tuple[float, float, float] = (0.4, 0.3, 0.3),
    with_context: bool = True,
    mpc: MPCSettings | None = None,
    clock: Callable[[], float] = time.perf_counter,
    rollout_n: int = 50,
    track: Any = None,
    direct: bool = True,
) -> dict[str, Any]:
    """Review ``n`` random proposals, each against the previous committed set.

    Headline figures (``p50_ms`` ...) are whole ``review`` calls without a feasibility context;
    ``qp_path`` are the reviews that needed the projection QP (the general case);
    ``time_split`` says how the total splits between the solve calls (the data path, direct
    or cvxpy's, plus the solver) and our own code; ``direct=False`` times cvxpy's ``solve``
    on every review (``qp_backend`` says which). ``meets_targets`` holds the targets on the
    plain reviews and, with ``with_context``, on the reviews with a car state. With ``with_context`` a second run adds a random car state to
    every review (interval pre-filter, the horizon problem, and repair when needed);
    ``horizon_check`` times the horizon check alone, ``horizon_lp`` the checks that needed
    its LP (the others were decided by a candidate input sequence). With ``with_context``
    and ``rollout_n`` a third run of that many reviews uses car states on ``track`` (default: the built-in
    ``twisty``) with the track's corridor plan and the closed-loop rollout check
    (:mod:`policyllm.guard.rollout`); ``rollout`` times the rollouts alone.
    """
    mpc = mpc or MPCSettings()
    horizon, dt_s = mpc.horizon, mpc.dt_s
    start = clock()
    guard = Guard(space, solver=solver, mpc=mpc, direct=direct)
    construct_ms = (clock() - start) * 1e3
    rng = np.random.default_rng(seed)
    weights = np.asarray(mix, dtype=float) / float(np.sum(mix))

    def run(count: int, context_of: Callable[[], FeasibilityContext | None]) -> dict[str, Any]:
        current = space.defaults()
        total: list[float] = []
        cpu: list[float] = []  # process CPU time per review: less sensitive to a busy machine
        qp_cpu: list[float] = []
        by_kind: dict[str, list[float]] = {kind: [] for kind in KINDS}
        by_status: dict[str, int] = {}
        qp: list[float] = []
        no_qp: list[float] = []
        solve_call = solver_time = 0.0
        invalid = 0
        horizon_check: list[float] = []
        horizon_lp: list[float] = []
        rollout_ms: list[float] = []
        rollouts = 0
        for _ in range(count):
            kind = KINDS[int(rng.choice(len(KINDS), p=weights))]
            proposal = random_proposal(space, current, kind, rng)
            context = context_of()
            c0 = time.process_time()
            t0 = clock()
            verdict = guard.review(proposal, current, context)
            elapsed = (clock() - t0) * 1e3
            cpu.append((time.process_time() - c0) * 1e3)
            if verdict.timing.solves:
                qp_cpu.append(cpu[-1])
            total.append(elapsed)
            by_kind[kind].append(elapsed)
            by_status[verdict.status] = by_status.get(verdict.status, 0) + 1
            (qp if verdict.timing.solves else no_qp).append(elapsed)
            solve_call += verdict.timing.solve_call_ms
            # Clarabel reports its own clock, which can exceed the call under heavy load
            solver_time += min(verdict.timing.solver_ms, verdict.timing.solve_call_ms)
            if verdict.internal_error or not space.contains(verdict.committed, tol=1e-9):
                invalid += 1
            checked = verdict.feasibility.horizon if verdict.feasibility is not None else None
            if checked is not None:
                horizon_check.append(checked.solve_ms)
                if checked.status != "candidate":
                    horizon_lp.append(checked.solve_ms)
            if verdict.timing.rollout_ms:
                rollout_ms.append(verdict.timing.rollout_ms)
            rollouts += verdict.rollout.rollouts if verdict.rollout is not None else 0
            current = verdict.committed
        spent = float(np.sum(total))
        return {
            **_stats(total),
            "cpu": _stats(cpu),
            "qp_path_cpu": _stats(qp_cpu),
            "by_kind": {kind: _stats(values) for kind, values in by_kind.items()},
            "by_status": by_status,
            "qp_path": _stats(qp),
            "no_qp_path": _stats(no_qp),
            "time_split": {
                "solve_call_share": solve_call / spent if spent else 0.0,
                "solver_reported_share": solver_time / spent if spent else 0.0,
                "data_path_share": (solve_call - solver_time) / spent if spent else 0.0,
                "own_code_share": (spent - solve_call) / spent if spent else 0.0,
            },
            "invalid_commits": invalid,
            "horizon_check": _stats(horizon_check),
            "horizon_lp": _stats(horizon_lp),
            "rollout": {**_stats(rollout_ms), "rollouts_of_committed_sets": rollouts},
        }

    plain = run(n, lambda: None)
    result: dict[str, Any] = {
        "p50_ms": plain["p50_ms"],
        "p99_ms": plain["p99_ms"],
        "mean_ms": plain["mean_ms"],
        "max_ms": plain["max_ms"],
        "compile_ms": guard.compile_ms,
        "compile_plain_ms": guard.compile_plain_ms,
        "compile_repair_ms": guard.compile_repair_ms,
        "compile_horizon_ms": guard.compile_horizon_ms,
        "construct_ms": construct_ms,
        "solver": solver,
        "qp_backend": guard.qp_backend,
        "n": n,
        "seed": seed,
        "mix": dict(zip(KINDS, (float(w) for w in weights), strict=True)),
        "targets": {"p50_ms": 1.0, "p99_ms": 5.0},
        "meets_targets_plain": plain["p50_ms"] <= 1.0 and plain["p99_ms"] <= 5.0,
        "qp_path": plain["qp_path"],
        "cpu": plain["cpu"],
        "qp_path_cpu": plain["qp_path_cpu"],
        "load_average": _load_average(),
        "no_qp_path": plain["no_qp_path"],
        "time_split": plain["time_split"],
        "by_kind": plain["by_kind"],
        "by_status": plain["by_status"],
        "invalid_commits": plain["invalid_commits"],
    }
    result["meets_targets"] = result["meets_targets_plain"]
    if with_context:
        result["with_context"] = context_run = run(n, lambda: _random_context(rng, horizon,
                                                                              dt_s))
        # the target includes the feasibility problem: the reviews with a car state count
        result["meets_targets_with_context"] = (context_run["p50_ms"] <= 1.0
                                                and context_run["p99_ms"] <= 5.0)
        result["meets_targets"] = (result["meets_targets_plain"]
                                   and result["meets_targets_with_context"])
    if with_context and rollout_n > 0:
        if track is None:
            from ..sim.builtin_tracks import make_builtin

            track = make_builtin("twisty")
        result["with_rollout"] = {"track": getattr(track, "name", "?"),
                                  **run(rollout_n, _track_contexts(track, mpc, rng))}
    return result
