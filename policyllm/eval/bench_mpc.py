"""MPC step-time benchmark: a closed-loop run with the profile's default parameters."""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from ..spec import Profile

__all__ = ["bench_mpc", "ms_percentiles"]


def ms_percentiles(values: np.ndarray) -> dict[str, float]:
    """``p50_ms``, ``p99_ms`` and ``max_ms`` of step times in milliseconds (NaN when empty)."""
    if values.size == 0:
        return {"p50_ms": math.nan, "p99_ms": math.nan, "max_ms": math.nan}
    return {
        "p50_ms": round(float(np.percentile(values, 50)), 4),
        "p99_ms": round(float(np.percentile(values, 99)), 4),
        "max_ms": round(float(values.max()), 4),
    }


def bench_mpc(
    profile: Profile, track: Any, solver: str | None = None, laps: int = 1
) -> dict[str, Any]:
    """Per-step MPC time over a closed-loop run with the default parameters."""
    from ..sim import simulate  # policyllm.sim imports policyllm.mpc: load on use

    cpu_start = time.process_time()
    trajectory = simulate(profile, track, laps=laps, solver=solver)
    cpu = time.process_time() - cpu_start
    step_ms = trajectory.solve_ms
    return {
        "solver": trajectory.solver,
        **ms_percentiles(step_ms),
        "cpu_p50_ms": round(float(np.percentile(trajectory.solve_cpu_ms, 50)), 4),
        "cpu_p99_ms": round(float(np.percentile(trajectory.solve_cpu_ms, 99)), 4),
        "solver_p50_ms": round(float(np.percentile(trajectory.solver_ms, 50)), 4),
        "solver_p99_ms": round(float(np.percentile(trajectory.solver_ms, 99)), 4),
        "mean_ms": round(float(step_ms.mean()), 4),
        "first_step_ms": round(float(step_ms[0]), 4),
        "n_steps": int(step_ms.size),
        "failed_steps": int((~trajectory.success).sum()),
        "laps": trajectory.laps_completed,
        "crashed": trajectory.crashed,
        "sim_seconds": round(trajectory.duration_s, 3),
        "wall_seconds": round(trajectory.wall_time_s, 3),
        "cpu_seconds": round(cpu, 3),
        "sim_seconds_per_wall_second": round(trajectory.realtime_factor, 2),
        "horizon": profile.mpc.horizon,
        "dt_s": profile.mpc.dt_s,
        "track": track.name,
    }
