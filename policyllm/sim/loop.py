"""Closed loop: the MPC at its control rate over the vehicle simulation, fully recorded.

Hooks for the pipeline and for tests:

- ``on_step(t, state, history) -> dict | None`` runs before every control step; a returned
  parameter dict (already validated, e.g. a guard commit) is applied to the MPC before that
  step's solve, and recorded as a :class:`ParameterChange`.
- ``solver_faults`` (a set of control-step indices or a predicate ``(step, t) -> bool``)
  injects failed solves, to exercise the MPC's fallback.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Collection, Mapping
from dataclasses import dataclass, field, fields
from typing import TYPE_CHECKING

import numpy as np

from ..spec import MPCSettings, Profile, SimSettings
from .single_track import SingleTrackParams, SingleTrackVehicle
from .track import Track
from .vehicle import CarState, Command, StartPose, Vehicle, VehicleParams

if TYPE_CHECKING:  # the MPC imports sim modules; import it lazily to keep imports acyclic
    from ..mpc.controller import KinematicMPC

__all__ = [
    "Trajectory",
    "History",
    "Event",
    "ParameterChange",
    "StepCallback",
    "run_closed_loop",
    "simulate",
    "vehicle_params_for",
    "make_vehicle",
]

StepCallback = Callable[[float, CarState, "History"], Mapping[str, float] | None]
FaultSpec = Collection[int] | Callable[[int, float], bool] | None

_STATE_FIELDS = tuple(f.name for f in fields(CarState))


@dataclass(frozen=True)
class Event:
    """Something worth noting during a run (lap, crash, solver fallback, parameter change)."""

    time: float  # [s]
    kind: str  # "lap" | "crash" | "solver_failure" | "brake" | "parameters"
    detail: str = ""


@dataclass(frozen=True)
class ParameterChange:
    """A parameter set applied at a control step (for plots: 'committed here')."""

    time: float  # [s]
    s_pos: float  # centerline arc length [m]
    x: float  # [m]
    y: float  # [m]
    values: dict[str, float]


@dataclass
class History:
    """What a run has recorded so far; passed to ``on_step`` callbacks."""

    states: list[CarState] = field(default_factory=list)  # every sim step
    control_times: list[float] = field(default_factory=list)
    solve_ms: list[float] = field(default_factory=list)
    solve_cpu_ms: list[float] = field(default_factory=list)
    solver_ms: list[float] = field(default_factory=list)
    statuses: list[str] = field(default_factory=list)
    successes: list[bool] = field(default_factory=list)
    steer_cmd: list[float] = field(default_factory=list)
    accel_cmd: list[float] = field(default_factory=list)
    v_ref: list[float] = field(default_factory=list)
    events: list[Event] = field(default_factory=list)
    changes: list[ParameterChange] = field(default_factory=list)
    progress_m: float = 0.0  # signed centerline distance travelled [m]

    @property
    def latest(self) -> CarState:
        return self.states[-1]

    def window(self, seconds: float) -> list[CarState]:
        """States of the last ``seconds`` (oldest first)."""
        if not self.states:
            return []
        since = self.states[-1].time - seconds
        out = []
        for state in reversed(self.states):
            if state.time < since - 1e-9:
                break
            out.append(state)
        return out[::-1]


@dataclass
class Trajectory:
    """A finished run: per-sim-step state arrays, per-control-step solver data, events."""

    track: str
    sim_dt_s: float
    control_dt_s: float
    states: dict[str, np.ndarray]  # field name -> array over sim steps (see CarState)
    progress_m: np.ndarray  # signed centerline distance travelled at each sim step [m]
    control_time: np.ndarray
    solve_ms: np.ndarray  # whole MPC step per control step, wall time [ms]
    solve_cpu_ms: np.ndarray  # the same in process CPU time [ms]
    solver_ms: np.ndarray  # solver call alone [ms]
    status: list[str]
    success: np.ndarray
    steer_cmd: np.ndarray
    accel_cmd: np.ndarray
    v_ref: np.ndarray  # reference speed of stage 0 per control step [m/s]
    events: list[Event]
    changes: list[ParameterChange]
    lap_times: list[float]  # duration of each completed lap [s]
    laps_completed: int
    crashed: bool
    wall_time_s: float
    solver: str
    parameters: dict[str, float]  # in force at the end

    def __getattr__(self, name: str) -> np.ndarray:
        states = self.__dict__.get("states")
        if states is not None and name in states:
            return states[name]
        raise AttributeError(name)

    @property
    def duration_s(self) -> float:
        return float(self.states["time"][-1]) if len(self.states["time"]) else 0.0

    @property
    def realtime_factor(self) -> float:
        """Simulated seconds per wall-clock second."""
        return self.duration_s / self.wall_time_s if self.wall_time_s > 0 else math.inf

    def first_lap_mask(self) -> np.ndarray:
        """Samples of the first completed lap (all samples when no lap was completed)."""
        total = self.states["time"]
        if not self.lap_times:
            return np.ones(len(total), dtype=bool)
        return total <= self.lap_times[0] + 1e-9


def run_closed_loop(
    track: Track,
    mpc: KinematicMPC,
    *,
    vehicle: Vehicle | None = None,
    vehicle_params: VehicleParams | None = None,
    laps: int | None = None,
    seconds: float | None = None,
    start: StartPose | None = None,
    on_step: StepCallback | None = None,
    solver_faults: FaultSpec = None,
    stop_on_crash: bool = True,
    max_seconds: float | None = None,
) -> Trajectory:
    """Drive ``laps`` laps or ``seconds`` seconds (whichever comes first) and record it all.

    Without ``vehicle`` or ``vehicle_params`` the car is the default simulated car for the
    MPC's settings (:func:`vehicle_params_for`: the dynamic single-track model).

    ``max_seconds`` caps a lap run (default: 120 s per requested lap).
    """
    if laps is None and seconds is None:
        raise ValueError("give laps, seconds or both")
    control_dt = 1.0 / mpc.settings.rate_hz
    car = vehicle or make_vehicle(track, vehicle_params or vehicle_params_for(mpc.settings), start)
    if vehicle is not None and start is not None:
        car.reset(start)
    mpc.reset()
    limit = seconds if seconds is not None else math.inf
    if laps is not None:
        limit = min(limit, max_seconds if max_seconds is not None else 120.0 * max(laps, 1))
    elif max_seconds is not None:
        limit = min(limit, max_seconds)
    history = History(states=[car.state])
    is_fault = _fault_predicate(solver_faults)
    lap_marks: list[float] = []
    last_lap_start = car.state.time
    wall_start = time.perf_counter()
    step_index = 0
    was_braking = False
    while car.time < limit - 1e-9:
        state = car.state
        if on_step is not None:
            update = on_step(state.time, state, history)
            if update:
                values = {k: float(v) for k, v in update.items()}
                mpc.set_parameters(values)
                history.changes.append(
                    ParameterChange(state.time, state.s_pos, state.x, state.y, values)
                )
                history.events.append(Event(state.time, "parameters", _short(values)))
        control, info = mpc.step(state, force_failure=is_fault(step_index, state.time))
        if not info.success:
            kind = "brake" if info.status == "fallback_brake" else "solver_failure"
            if kind == "solver_failure" or not was_braking:
                history.events.append(Event(state.time, kind, f"failures={info.failures}"))
        was_braking = info.status == "fallback_brake"
        history.control_times.append(state.time)
        history.solve_ms.append(info.solve_ms)
        history.solve_cpu_ms.append(info.cpu_ms)
        history.solver_ms.append(info.solver_ms)
        history.statuses.append(info.status)
        history.successes.append(info.success)
        history.steer_cmd.append(control.steer_rad)
        history.accel_cmd.append(control.accel_mps2)
        history.v_ref.append(float(info.v_ref[0]))
        car.command(Command(control.steer_rad, control.accel_mps2))
        crashed_now = False
        for new in car.advance(control_dt):
            history.progress_m += track.centerline.progress(history.states[-1].s_pos, new.s_pos)
            history.states.append(new)
            if new.crashed and not history.states[-2].crashed:
                crashed_now = True
                history.events.append(
                    Event(new.time, "crash", f"s={new.s_pos:.2f} m d={new.d_pos:.2f} m")
                )
            if abs(history.progress_m) >= (len(lap_marks) + 1) * track.length:
                lap_marks.append(new.time - last_lap_start)
                last_lap_start = new.time
                history.events.append(Event(new.time, "lap", f"{lap_marks[-1]:.2f} s"))
        step_index += 1
        if crashed_now and stop_on_crash:
            break
        if laps is not None and len(lap_marks) >= laps:
            break
    wall = time.perf_counter() - wall_start
    return _finish(track, car, mpc, history, lap_marks, control_dt, wall)


def _fault_predicate(spec: FaultSpec) -> Callable[[int, float], bool]:
    if spec is None:
        return lambda _step, _t: False
    if callable(spec):
        return spec
    steps = frozenset(int(i) for i in spec)
    return lambda step, _t: step in steps


def _short(values: Mapping[str, float]) -> str:
    return ", ".join(f"{k}={v:g}" for k, v in values.items())


def _finish(
    track: Track,
    car: Vehicle,
    mpc: KinematicMPC,
    history: History,
    lap_marks: list[float],
    control_dt: float,
    wall: float,
) -> Trajectory:
    states = {
        name: np.array([getattr(s, name) for s in history.states]) for name in _STATE_FIELDS
    }
    progress = np.concatenate(
        [[0.0], np.cumsum([track.centerline.progress(a.s_pos, b.s_pos)
                           for a, b in zip(history.states[:-1], history.states[1:], strict=True)])]
    )
    return Trajectory(
        track=track.name,
        sim_dt_s=car.params.sim_dt_s,
        control_dt_s=control_dt,
        states=states,
        progress_m=progress,
        control_time=np.array(history.control_times),
        solve_ms=np.array(history.solve_ms),
        solve_cpu_ms=np.array(history.solve_cpu_ms),
        solver_ms=np.array(history.solver_ms),
        status=list(history.statuses),
        success=np.array(history.successes, dtype=bool),
        steer_cmd=np.array(history.steer_cmd),
        accel_cmd=np.array(history.accel_cmd),
        v_ref=np.array(history.v_ref),
        events=list(history.events),
        changes=list(history.changes),
        lap_times=list(lap_marks),
        laps_completed=len(lap_marks),
        crashed=bool(states["crashed"].any()),
        wall_time_s=wall,
        solver=mpc.solver_name,
        parameters=mpc.parameters,
    )


def simulate(
    profile: Profile | None = None,
    track: Track | str | None = None,
    params: Mapping[str, float] | None = None,
    *,
    laps: int | None = 1,
    seconds: float | None = None,
    start: StartPose | None = None,
    solver: str | None = None,
    vehicle_params: VehicleParams | None = None,
    on_step: StepCallback | None = None,
    solver_faults: FaultSpec = None,
    stop_on_crash: bool = True,
) -> Trajectory:
    """Build the MPC and car from a profile and drive: the one-call closed loop.

    ``params`` must already be validated (e.g. committed by the guard); missing tunables
    keep the profile's defaults.
    """
    from ..mpc.controller import KinematicMPC
    from ..spec import default_profile
    from .registry import get_track

    profile = profile or default_profile()
    track_obj = track if isinstance(track, Track) else get_track(track)
    mpc = KinematicMPC(track_obj, profile.mpc, profile.parameters, solver=solver)
    if params:
        mpc.set_parameters(dict(params))
    return run_closed_loop(
        track_obj,
        mpc,
        vehicle_params=vehicle_params or vehicle_params_for(profile.mpc, profile.sim),
        laps=laps,
        seconds=seconds,
        start=start,
        on_step=on_step,
        solver_faults=solver_faults,
        stop_on_crash=stop_on_crash,
    )


def vehicle_params_for(
    settings: MPCSettings, sim: SimSettings | None = None, **changes: float
) -> VehicleParams:
    """The simulated car of a profile: its ``sim`` model (default: the dynamic single-track
    car with the F1TENTH-gym parameters) with the MPC's body width. The kinematic car also
    takes the MPC's wheelbase and steering limits (it *is* the MPC's model)."""
    sim = sim or SimSettings()
    if sim.model == "single_track":
        extra: dict[str, float | str] = {"tyre_model": sim.tyres}
        if sim.friction_mu is not None:
            extra["friction_mu"] = sim.friction_mu
        return SingleTrackParams(
            width_m=settings.car_width_m, delay_s=sim.delay_s, **{**extra, **changes}
        )
    return VehicleParams(
        wheelbase_m=settings.wheelbase_m,
        width_m=settings.car_width_m,
        max_steer_rad=settings.max_steer_rad,
        max_steer_rate_radps=settings.max_steer_rate_radps,
        **{"delay_s": sim.delay_s, **changes},
    )


def make_vehicle(
    track: Track, params: VehicleParams | None = None, start: StartPose | None = None
) -> Vehicle:
    """The car for ``params``: :class:`SingleTrackVehicle` for :class:`SingleTrackParams`,
    the kinematic :class:`Vehicle` otherwise (also for ``None``)."""
    if isinstance(params, SingleTrackParams):
        return SingleTrackVehicle(track, params, start)
    return Vehicle(track, params, start)
