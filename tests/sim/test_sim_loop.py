"""Closed loop: default laps on every track, callbacks, fault injection, records."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from policyllm.mpc import KinematicMPC
from policyllm.sim import get_track, list_tracks, run_closed_loop, simulate
from policyllm.spec import default_profile

DATA = Path(__file__).resolve().parents[1] / "data" / "tracks"
TRACKS = [*list_tracks(), str(DATA / "kidney_centerline.csv"),
          str(DATA / "triangle_global_waypoints.json")]


@pytest.mark.slow
@pytest.mark.parametrize("track", TRACKS)
def test_default_parameters_complete_a_lap_without_crash(track: str) -> None:
    trajectory = simulate(track=track, laps=1)
    assert trajectory.laps_completed == 1
    assert not trajectory.crashed
    assert trajectory.success.all()
    st = trajectory.states
    half_width = default_profile().mpc.car_width_m / 2
    assert np.minimum(st["d_left"], st["d_right"]).min() > half_width
    assert 5.0 < trajectory.lap_times[0] < 40.0


def test_trajectory_records_everything() -> None:
    trajectory = simulate(track="oval", laps=None, seconds=2.0)
    n_sim = len(trajectory.states["time"])
    n_ctl = len(trajectory.control_time)
    assert n_sim == 201  # 100 Hz plus the start sample
    assert n_ctl == 40  # 20 Hz
    for name in ("x", "y", "v", "s_pos", "d_pos", "d_left", "d_right", "a_long", "a_lat",
                 "reversing", "crashed", "facing_wall", "d_race"):
        assert len(trajectory.states[name]) == n_sim
    assert trajectory.x is trajectory.states["x"]
    assert len(trajectory.solve_ms) == len(trajectory.solver_ms) == n_ctl
    assert trajectory.duration_s == pytest.approx(2.0)
    assert trajectory.progress_m[-1] > 0.5
    assert trajectory.laps_completed == 0


def test_on_step_callback_swaps_parameters_between_steps() -> None:
    track = get_track("oval")
    profile = default_profile()
    mpc = KinematicMPC(track, profile.mpc, profile.parameters)
    seen = []

    def on_step(t, state, history):
        seen.append((t, len(history.states)))
        if abs(t - 2.0) < 1e-6:
            return {"v_min": 0.5, "v_max": 1.0}
        return None

    trajectory = run_closed_loop(track, mpc, seconds=5.0, on_step=on_step)
    assert len(seen) == len(trajectory.control_time)
    assert [c.values for c in trajectory.changes] == [{"v_min": 0.5, "v_max": 1.0}]
    assert trajectory.changes[0].time == pytest.approx(2.0)
    assert any(e.kind == "parameters" for e in trajectory.events)
    assert trajectory.v_ref[-1] == pytest.approx(1.0)
    assert trajectory.states["v"][-1] == pytest.approx(1.0, abs=0.05)
    assert trajectory.parameters["v_max"] == 1.0


def test_history_window() -> None:
    windows = []

    def on_step(t, state, history):
        if t > 1.0:
            windows.append(history.window(0.5))
        return None

    simulate(track="oval", laps=None, seconds=1.2, on_step=on_step)
    window = windows[-1]
    assert window[-1].time - window[0].time == pytest.approx(0.5, abs=1e-6)


def test_injected_solver_faults_fall_back_and_brake() -> None:
    trajectory = simulate(track="oval", laps=None, seconds=4.0,
                          solver_faults=lambda step, t: t >= 2.0)
    kinds = [e.kind for e in trajectory.events]
    assert "solver_failure" in kinds and "brake" in kinds
    assert "fallback_shifted" in trajectory.status and "fallback_brake" in trajectory.status
    assert not trajectory.crashed
    assert abs(trajectory.states["v"][-1]) < 0.05  # stopped
    assert trajectory.success[:40].all()


def test_fault_injection_by_step_indices() -> None:
    trajectory = simulate(track="oval", laps=None, seconds=2.0, solver_faults={5, 6})
    assert list(np.flatnonzero(~trajectory.success)) == [5, 6]
    assert trajectory.status[5] == "fallback_shifted"


def test_needs_laps_or_seconds() -> None:
    track = get_track("oval")
    profile = default_profile()
    with pytest.raises(ValueError, match="laps, seconds"):
        run_closed_loop(track, KinematicMPC(track, profile.mpc, profile.parameters),
                        laps=None, seconds=None)
