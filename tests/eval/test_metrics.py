"""Control metrics on hand-made trajectories with known answers, and on a real run."""

from __future__ import annotations

import math

import numpy as np
import pytest

from policyllm.eval.metrics import compute_metrics, rmse
from policyllm.sim import simulate
from policyllm.sim.loop import Event, Trajectory
from policyllm.sim.vehicle import CarState


def _trajectory(v, d, a_long, a_lat, lap_times=(), events=()) -> Trajectory:
    n = len(v)
    states = {name: np.zeros(n) for name in CarState.__dataclass_fields__}
    states["time"] = np.arange(n) * 0.01
    states["v"] = np.asarray(v, float)
    states["d_pos"] = np.asarray(d, float)
    states["a_long"] = np.asarray(a_long, float)
    states["a_lat"] = np.asarray(a_lat, float)
    for flag in ("reversing", "crashed", "facing_wall"):
        states[flag] = np.zeros(n, dtype=bool)
    empty = np.zeros(0)
    return Trajectory(
        track="test", sim_dt_s=0.01, control_dt_s=0.05, states=states,
        progress_m=np.zeros(n), control_time=empty, solve_ms=empty, solve_cpu_ms=empty,
        solver_ms=empty, status=[], success=np.zeros(0, dtype=bool), steer_cmd=empty,
        accel_cmd=empty, v_ref=empty, events=list(events), changes=[],
        lap_times=list(lap_times), laps_completed=len(lap_times), crashed=False,
        wall_time_s=1.0, solver="none", parameters={},
    )


def test_rmse() -> None:
    assert rmse(np.array([3.0, -3.0])) == pytest.approx(3.0)
    assert rmse(np.array([1.0, 3.0]), 2.0) == pytest.approx(1.0)
    assert math.isnan(rmse(np.array([])))


def test_metric_values_on_a_known_trajectory() -> None:
    n = 100
    traj = _trajectory(
        v=np.full(n, 2.25), d=np.where(np.arange(n) % 2, 0.3, -0.3),
        a_long=np.full(n, 3.0), a_lat=np.full(n, 4.0),
    )
    m = compute_metrics(traj, scope="all")
    assert m.E_C == pytest.approx(0.3)
    assert m.E_V == pytest.approx(1.0)  # |2.25 - 1.25|
    assert m.E_R == pytest.approx(3.25)  # |2.25 - (-1)|
    assert m.E_S == pytest.approx(5.0)  # |(3, 4)|
    assert m.E_S_long == pytest.approx(3.0) and m.E_S_lat == pytest.approx(4.0)
    assert m.samples == n and m.laps == 0 and m.lap_time_s is None
    assert compute_metrics(traj, reference_speed_mps=2.25, scope="all").E_V == 0.0


def test_first_lap_scope_and_skip() -> None:
    n = 200
    v = np.concatenate([np.full(100, 1.0), np.full(100, 5.0)])
    traj = _trajectory(v=v, d=np.zeros(n), a_long=np.zeros(n), a_lat=np.zeros(n),
                       lap_times=[0.99], events=[Event(0.5, "crash")])
    lap = compute_metrics(traj, reference_speed_mps=1.0)
    assert lap.E_V == pytest.approx(0.0) and lap.samples == 100
    assert lap.lap_time_s == pytest.approx(0.99) and lap.laps == 1 and lap.crashes == 1
    everything = compute_metrics(traj, reference_speed_mps=1.0, scope="all", skip_s=1.0)
    assert everything.E_V == pytest.approx(4.0)
    with pytest.raises(ValueError, match="scope"):
        compute_metrics(traj, scope="second_lap")


def test_metrics_of_a_real_run() -> None:
    trajectory = simulate(track="oval", laps=None, seconds=3.0)
    m = compute_metrics(trajectory)
    assert m.scope == "first_lap" and m.laps == 0  # no lap: all samples
    assert 0.0 < m.E_C < 1.0
    assert m.E_S > 0.0
    assert m.mean_speed_mps > 0.5
    assert set(m.as_dict()) >= {"E_C", "E_V", "E_R", "E_S", "laps", "crashes", "lap_time_s"}
