"""How well the guard's rollout predicts the car: its drive against what the loop then does.

The rollout gate (:mod:`policyllm.guard.rollout`) drives a candidate set from the car's state
with its own MPC and car, rebuilt from what the context carries (a reading and the MPC's
plan). Each trial here drives the car under one random set for a few seconds, then commits a
second random set and compares, over the next ``seconds``:

- ``rollout``: the guard's own prediction (its reconstruction of the car, a fresh MPC, the
  rollout's integration step);
- ``exact_car``: a copy of the car itself with a fresh MPC (what is left is the MPC's warm
  start);
- ``twin``: an identical second loop driven alongside (0 unless the run is not deterministic,
  e.g. a solver hit its wall-time cap);

each against the loop's actual drive: the largest difference of the lateral offset ``d``
[m], and whether the prediction agrees on a crash. ``with_command=False`` drops the command
in flight from the rollout's start (the rollout as it was before it carried one).
"""

from __future__ import annotations

import copy
from dataclasses import replace
from typing import Any

import numpy as np

from ..guard import Guard
from ..guard.context import car_start
from ..guard.rollout import RolloutCheck
from ..spec import Profile

__all__ = ["rollout_fidelity"]

_KINDS = ("rollout", "exact_car", "twin")


def _drive(car: Any, mpc: Any, seconds: float, control_dt: float) -> tuple[np.ndarray, bool]:
    """Closed loop for ``seconds``: the lateral offset after each control period, crashed."""
    from ..sim.vehicle import Command

    offsets: list[float] = []
    for _ in range(int(round(seconds / control_dt))):
        control, _ = mpc.step(car.state)
        car.command(Command(control.steer_rad, control.accel_mps2))
        crashed = any(state.crashed for state in car.advance(control_dt))
        offsets.append(float(car.state.d_pos))
        if crashed:
            return np.asarray(offsets), True
    return np.asarray(offsets), False


def _error(predicted: np.ndarray, actual: np.ndarray) -> float:
    m = min(len(predicted), len(actual))
    return float(np.max(np.abs(predicted[:m] - actual[:m]))) if m else 0.0


def rollout_fidelity(profile: Profile, track: Any, *, trials: int = 60, seconds: float = 1.5,
                     seed: int = 1, with_command: bool = True) -> dict[str, Any]:
    """Run ``trials`` commits on ``track`` and summarise the prediction errors (see module)."""
    from ..mpc.controller import KinematicMPC
    from ..sim.loop import make_vehicle, vehicle_params_for
    from ..sim.vehicle import StartPose

    space, settings = profile.parameters, profile.mpc
    rng = np.random.default_rng(seed)
    guard = Guard(space, mpc=settings)
    params = vehicle_params_for(settings, profile.sim)
    check = RolloutCheck(track, settings, profile.sim)  # its car: the rollout's step
    control_dt = 1.0 / settings.rate_hz
    fresh_mpc = KinematicMPC(track, settings, space)
    fresh_mpc.run_offline()

    def random_set() -> dict[str, float]:
        lo, hi = space.lower(), space.upper()
        x = lo + (hi - lo) * rng.uniform(size=len(lo)) ** rng.choice([0.3, 1.0, 3.0])
        return guard.review(space.to_dict(x), space.defaults()).committed

    def fresh(values: dict[str, float]) -> Any:
        fresh_mpc.set_parameters(values)
        fresh_mpc.reset()
        return fresh_mpc

    errors: dict[str, list[float]] = {kind: [] for kind in _KINDS}
    agree = dict.fromkeys(_KINDS, 0)
    done = crashes = 0
    for _ in range(trials):
        pose = StartPose(s_m=float(rng.uniform(0.0, track.length)), d_m=None, speed_mps=1.0)
        first, new, lead_s = random_set(), random_set(), float(rng.uniform(2.0, 6.0))
        loops = []
        for _twin in range(2):
            car = make_vehicle(track, params, pose)
            mpc = KinematicMPC(track, settings, space)
            mpc.run_offline()
            mpc.set_parameters(first)
            _, crashed = _drive(car, mpc, lead_s, control_dt)
            loops.append((car, mpc, crashed))
        (car, mpc, crashed), (twin_car, twin_mpc, _) = loops
        if crashed:
            continue  # the first set crashed before the commit
        state = car.state
        start = car_start(track, s_pos=state.s_pos, d_pos=state.d_pos, s_speed=state.s_speed,
                          d_speed=state.d_speed, plan=mpc.horizon_plan())
        if not with_command:
            start = replace(start, command=None)
        predicted = {
            "rollout": _drive(make_vehicle(track, check.vehicle_params, check._pose(start)),
                              fresh(new), seconds, control_dt),
            "exact_car": _drive(copy.deepcopy(car), fresh(new), seconds, control_dt),
        }
        twin_mpc.set_parameters(new)
        predicted["twin"] = _drive(twin_car, twin_mpc, seconds, control_dt)
        mpc.set_parameters(new)
        actual, actual_crash = _drive(car, mpc, seconds, control_dt)
        done += 1
        crashes += actual_crash
        for kind, (offsets, crash) in predicted.items():
            errors[kind].append(_error(offsets, actual))
            agree[kind] += crash == actual_crash
    out: dict[str, Any] = {"track": getattr(track, "name", ""), "trials": done,
                           "actual_crashes": crashes, "seconds": seconds,
                           "with_command": with_command}
    for kind in _KINDS:
        e = np.asarray(errors[kind]) if errors[kind] else np.zeros(1)
        out[kind] = {"d_error_p50_m": float(np.median(e)),
                     "d_error_p90_m": float(np.percentile(e, 90)),
                     "d_error_max_m": float(e.max()), "crash_agreement": agree[kind]}
    return out
