"""Hypothesis strategies over any parameter space, track and profile.

- :func:`parameter_sets`: points inside a space (ranges and relations hold, boundaries included);
- :func:`proposals`: well-formed proposals (numbers in range, level names, numeric strings);
- :func:`hostile_proposals`: everything a broken or adversarial model may emit (NaN, inf,
  huge numbers, strings, level names of other parameters, unknown keys, nested values,
  out-of-range numbers, non-mappings);
- :func:`car_states`: car states on a track (pose inside the walls, speed inside the space's
  speed window), as the simulator reports them;
- :func:`state_windows`: LLMxRobot state windows from a short simulated roll from such a state.
"""

from __future__ import annotations

import math
from functools import lru_cache
from typing import Any

import numpy as np
from hypothesis import strategies as st

from ..sim.loop import make_vehicle, vehicle_params_for
from ..sim.registry import get_track
from ..sim.track import Track
from ..sim.vehicle import CarState, Command, StartPose
from ..spec import MPCSettings, ParameterSpace, SimSettings
from ..state import StateWindow

__all__ = [
    "parameter_sets",
    "proposals",
    "hostile_proposals",
    "hostile_values",
    "car_states",
    "state_windows",
    "inside_space",
]

_REL_TOL = 1e-9


def inside_space(space: ParameterSpace, values: dict[str, Any], tol: float = _REL_TOL
                 ) -> list[str]:
    """Every way ``values`` breaks ``space`` (finite floats, ranges, relations); [] if none.

    Written independently of the guard, so that properties check the guard against it."""
    out = []
    for name, spec in space.parameters.items():
        v = values.get(name)
        if not isinstance(v, float) or not math.isfinite(v):
            out.append(f"{name}={v!r} is not a finite float")
        elif not spec.min <= v <= spec.max:
            out.append(f"{name}={v!r} is outside [{spec.min:g}, {spec.max:g}]")
    if out:
        return out
    for rel in space.linear_relations:
        lhs = sum(c * values[n] for n, c in rel.coeffs.items())
        scale = max(1.0, sum(abs(c * values[n]) for n, c in rel.coeffs.items()))
        if lhs > rel.bound + tol * scale:
            out.append(f"relation {rel.text!r} is broken by {lhs - rel.bound:.3g}")
    return out


def _toward_valid(space: ParameterSpace, start: np.ndarray, end: np.ndarray) -> np.ndarray:
    """The farthest point on the segment start -> end inside the space (start inside)."""
    lo, hi = space.lower(), space.upper()
    a, b = space.relation_matrix()
    d = end - start
    theta = 1.0
    tiny = 1e-12  # steps this small cannot leave the space
    for i in range(len(d)):
        if d[i] > tiny:
            theta = min(theta, (hi[i] - start[i]) / d[i])
        elif d[i] < -tiny:
            theta = min(theta, (lo[i] - start[i]) / d[i])
    for row, bound in zip(a, b, strict=True):
        grow = float(row @ d)
        if grow > tiny:
            theta = min(theta, max(float(bound - row @ start), 0.0) / grow)
    x = np.clip(start + max(theta, 0.0) * d, lo, hi)
    return x if not inside_space(space, space.to_dict(x)) else start.copy()


def parameter_sets(space: ParameterSpace) -> st.SearchStrategy[dict[str, float]]:
    """Points of ``space``: from the defaults toward a random corner or interior point of the
    box, as far as every range and relation allows (so boundary points come up often)."""
    lo, hi = space.lower(), space.upper()
    start = space.to_vector(space.defaults())
    unit = st.one_of(st.floats(0.0, 1.0), st.sampled_from([0.0, 0.5, 1.0]))

    def build(u: list[float]) -> dict[str, float]:
        target = lo + (hi - lo) * np.asarray(u)
        return space.to_dict(_toward_valid(space, start, target))

    return st.lists(unit, min_size=len(space.names), max_size=len(space.names)).map(build)


def proposals(space: ParameterSpace) -> st.SearchStrategy[dict[str, Any]]:
    """Well-formed proposals: any subset of the tunables, each an in-range number, one of its
    level names, or an in-range number written as a string."""
    options: dict[str, st.SearchStrategy[Any]] = {}
    for name, spec in space.parameters.items():
        number = st.floats(spec.min, spec.max, allow_nan=False)
        choices = [number, number.map(repr)]
        if spec.levels:
            choices.append(st.sampled_from(sorted(spec.levels)))
        options[name] = st.one_of(*choices)
    return st.fixed_dictionaries({}, optional=options)


def hostile_values(space: ParameterSpace) -> st.SearchStrategy[Any]:
    """Values a broken model may put in a proposal: NaN, infinities, huge and tiny numbers,
    bools, None, text, numeric strings, level names (of any parameter), nested containers."""
    levels = sorted({lv for spec in space.parameters.values() for lv in (spec.levels or {})})
    special = st.sampled_from([math.nan, -math.nan, math.inf, -math.inf, 1e308, -1e308,
                               5e-324, -0.0, 10**400, -(10**400)])
    strings = st.one_of(
        st.sampled_from(["nan", "inf", "-inf", "1e999", " 2.5 ", "", "HIGH", "Low", "max",
                         "0x10", "1_000", "--1"]),
        st.text(max_size=8),
        st.floats(allow_nan=False).map(repr),
    )
    nested = st.one_of(
        st.lists(st.floats(), max_size=3), st.dictionaries(st.text(max_size=4), st.floats(),
                                                           max_size=2),
        st.tuples(st.floats()), st.frozensets(st.integers(), max_size=2),
    )
    choices = [special, st.floats(), st.integers(), strings, st.booleans(), st.none(), nested]
    if levels:
        choices.append(st.sampled_from(levels))
    return st.one_of(*choices)


def hostile_proposals(space: ParameterSpace) -> st.SearchStrategy[Any]:
    """Proposals that try to break the guard: known keys with hostile or out-of-range values,
    unknown and non-string keys, mixtures with well-formed entries, and non-mappings."""
    names = list(space.names)
    keys = st.one_of(st.sampled_from(names), st.sampled_from(names), st.text(max_size=12),
                     st.integers(-3, 3), st.sampled_from([n.upper() for n in names]))
    far = {
        name: st.floats(spec.min - 3 * spec.span - 1, spec.max + 3 * spec.span + 1)
        for name, spec in space.parameters.items()
    }
    out_of_range = st.fixed_dictionaries({}, optional=far)
    wild = st.dictionaries(keys, hostile_values(space), max_size=len(names) + 3)
    mixed = st.tuples(proposals(space), wild).map(lambda p: {**p[0], **p[1]})
    non_mappings = st.one_of(st.none(), st.booleans(), st.floats(), st.text(max_size=10),
                             st.lists(st.floats(), max_size=3))
    return st.one_of(out_of_range, wild, mixed, proposals(space), non_mappings)


@lru_cache(maxsize=32)
def _track(name: str) -> Track:
    return get_track(name)


def _speed_window(space: ParameterSpace | None) -> tuple[float, float]:
    """Speeds the car can be driving at: the declared range of v_min .. v_max [m/s]."""
    lo, hi = -1.0, 4.0
    if space is not None:
        p = space.parameters
        if "v_min" in p:
            lo = min(p["v_min"].min, 0.0)
        if "v_max" in p:
            hi = max(p["v_max"].max, 0.0)
    return lo, hi


def car_states(
    track: Track | str,
    space: ParameterSpace | None = None,
    *,
    mpc: MPCSettings | None = None,
    sim: SimSettings | None = None,
    max_speed_mps: float | None = None,
    max_heading_offset_rad: float = 0.3,
) -> st.SearchStrategy[CarState]:
    """States of a car on ``track``: anywhere along it, inside the walls (with half the car
    width to spare), heading within ``max_heading_offset_rad`` of the centerline, at a speed in
    the space's speed window, no faster than ``max_speed_mps`` either way (default: the
    fastest speed of the track's reference profile, the fastest the car drives there)."""
    track_obj = track if isinstance(track, Track) else _track(track)
    mpc = mpc or MPCSettings()
    params = vehicle_params_for(mpc, sim)
    lo, hi = _speed_window(space)
    if max_speed_mps is None:
        max_speed_mps = float(np.max(track_obj.v_ref))
    lo, hi = max(lo, -max_speed_mps), min(hi, max_speed_mps)
    half = 0.5 * mpc.car_width_m + 0.02

    def build(s_frac: float, lateral: float, heading: float, speed: float) -> CarState:
        s = s_frac * track_obj.length
        _, w_left, w_right = track_obj.centerline.local(s)
        left, right = max(float(w_left) - half, 0.0), max(float(w_right) - half, 0.0)
        d = -right + (left + right) * lateral
        pose = StartPose(s_m=s, d_m=d, heading_offset_rad=heading, speed_mps=speed)
        return make_vehicle(track_obj, params, pose).state

    return st.builds(
        build,
        st.floats(0.0, 1.0, exclude_max=True),
        st.floats(0.0, 1.0),
        st.floats(-max_heading_offset_rad, max_heading_offset_rad),
        st.one_of(st.floats(lo, hi), st.sampled_from([0.0, lo, hi])),
    ).filter(lambda state: not state.crashed)


def state_windows(
    track: Track | str,
    space: ParameterSpace | None = None,
    *,
    seconds: float = 2.0,
    samples: int = 10,
    mpc: MPCSettings | None = None,
    sim: SimSettings | None = None,
) -> st.SearchStrategy[StateWindow]:
    """LLMxRobot state windows: a car state from :func:`car_states`, then ``seconds`` of
    driving with a constant random steering and acceleration, sampled ``samples`` times."""
    from ..stages.windows import window_from_states

    track_obj = track if isinstance(track, Track) else _track(track)
    mpc = mpc or MPCSettings()
    params = vehicle_params_for(mpc, sim)

    def roll(state: CarState, steer: float, accel: float) -> StateWindow:
        heading = float(track_obj.centerline.heading(state.s_pos))
        offset = math.atan2(math.sin(state.yaw - heading), math.cos(state.yaw - heading))
        car = make_vehicle(track_obj, params, StartPose(s_m=state.s_pos, d_m=state.d_pos,
                                                        heading_offset_rad=offset,
                                                        speed_mps=state.v))
        car.command(Command(steer, accel))
        states = [car.state, *car.advance(seconds)]
        return window_from_states(states, samples, track_obj)

    return st.builds(
        roll,
        car_states(track_obj, space, mpc=mpc, sim=sim),
        st.floats(-mpc.max_steer_rad, mpc.max_steer_rad),
        st.floats(-2.0, 2.0),
    )
