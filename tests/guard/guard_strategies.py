"""Spaces, guards and hypothesis strategies shared by the guard tests.

The helpers that decide "is this point valid / feasible" are written here independently of
the guard's own code, so the tests check the guard against a second implementation. Valid
points come from :func:`policyllm.testing.parameter_sets` (the same construction); the
proposal strategies stay here: they differ from the public ones on purpose (mappings only,
values near the ranges, a few fixed nested values).
"""

from __future__ import annotations

import math
from functools import cache
from typing import Any

import numpy as np
from hypothesis import strategies as st

from policyllm import default_profile
from policyllm.guard import FeasibilityContext, Guard
from policyllm.spec import ParameterSpace
from policyllm.testing import parameter_sets

TOL = 1e-9

# A relation-heavy space: inequalities chained over five parameters, one equality, max_steps.
RELATION_HEAVY = {
    "parameters": {
        "x1": {"unit": "-", "min": 0.0, "max": 10.0, "default": 2.0, "max_step": 3.0},
        "x2": {"unit": "-", "min": 0.0, "max": 10.0, "default": 3.0},
        "x3": {"unit": "m", "min": -5.0, "max": 5.0, "default": 0.0, "max_step": 2.0},
        "x4": {"unit": "-", "min": 0.0, "max": 1.0, "default": 0.5},
        "x5": {"unit": "-", "min": 0.0, "max": 2.0, "default": 1.0},
    },
    "relations": [
        "x1 + x2 <= 12",
        "x1 - x3 >= 1",
        "x2 + 2 * x4 <= 8",
        "x5 == 2 * x4",
        "x3 + x5 <= 4",
        "0.5 * x1 + x3 - x2 <= 1",
    ],
}


@cache
def default_space() -> ParameterSpace:
    return default_profile().parameters


@cache
def heavy_space() -> ParameterSpace:
    return ParameterSpace.model_validate(RELATION_HEAVY)


def space_for(which: str) -> ParameterSpace:
    return default_space() if which == "default" else heavy_space()


@cache
def guard_for(which: str) -> Guard:
    return Guard(space_for(which))


def violations(space: ParameterSpace, values: dict[str, float]) -> list[str]:
    """Independent check: exact ranges, relations within TOL, all finite."""
    out = []
    for name, spec in space.parameters.items():
        v = values.get(name)
        if not isinstance(v, float) or not math.isfinite(v):
            out.append(f"{name}={v!r} not a finite float")
        elif not spec.min <= v <= spec.max:
            out.append(f"{name}={v} outside [{spec.min}, {spec.max}]")
    if out:
        return out
    for rel in space.linear_relations:
        lhs = sum(c * values[n] for n, c in rel.coeffs.items())
        if lhs > rel.bound + TOL:
            out.append(f"{rel.text} violated by {lhs - rel.bound:g}")
    return out


def toward_valid(space: ParameterSpace, start: np.ndarray, end: np.ndarray) -> np.ndarray:
    """Farthest point on start -> end inside the space (start must be valid)."""
    lo, hi = space.lower(), space.upper()
    a, b = space.relation_matrix()
    d = end - start
    theta = 1.0
    if not np.all(np.isfinite(d)):
        return start.copy()
    with np.errstate(over="ignore", divide="ignore"):
        for i in range(len(d)):
            if d[i] > 0:
                theta = min(theta, (hi[i] - start[i]) / d[i])
            elif d[i] < 0:
                theta = min(theta, (lo[i] - start[i]) / d[i])
        for row, bound in zip(a, b, strict=True):
            grow = row @ d
            if grow > 0:
                theta = min(theta, max(bound - row @ start, 0.0) / grow)
    x = np.clip(start + max(theta, 0.0) * d, lo, hi)
    values = space.to_dict(x)
    return x if not violations(space, values) else start.copy()


@cache
def valid_points(which: str) -> st.SearchStrategy[dict[str, float]]:
    """Points inside the space: moved from the defaults toward a random box point as far as
    every relation allows (boundary points included); the public strategy of
    :mod:`policyllm.testing`, cached per space."""
    return parameter_sets(space_for(which))


finite_floats = st.floats(allow_nan=False, allow_infinity=False)
odd_floats = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([math.nan, math.inf, -math.inf, 1e308, -1e308, 5e-324, -0.0]),
)
numeric_strings = st.one_of(
    finite_floats.map(repr), st.integers(-10**6, 10**6).map(str),
    st.sampled_from(["nan", "inf", "-inf", "1e308", "1e999", " 2.5 ", "high", "LOW", ""]),
)
scalar_values = st.one_of(
    odd_floats, st.integers(-(10**400), 10**400), numeric_strings, st.text(max_size=6),
    st.booleans(), st.none(),
)
# the coerce rules look at the container type only, so a few fixed nested values suffice
nested_values = st.sampled_from([[1.0], [], [math.nan, 2], {"value": 1.0}, {}, (2.0,), {3.0}])
any_values = st.one_of(scalar_values, nested_values)


@cache
def proposals(which: str) -> st.SearchStrategy[dict[Any, Any]]:
    """Arbitrary proposals: known and unknown keys, any values, any subset."""
    space = space_for(which)
    keys = st.one_of(
        st.sampled_from(space.names), st.sampled_from(space.names), st.text(max_size=10),
        st.integers(-3, 3),
    )
    near = {
        name: st.floats(spec.min - spec.span, spec.max + spec.span)
        for name, spec in space.parameters.items()
    }
    plausible = st.fixed_dictionaries({}, optional=near)
    wild = st.dictionaries(keys, any_values, max_size=len(space.names) + 3)
    return st.one_of(plausible, wild, st.tuples(plausible, wild).map(lambda p: {**p[0], **p[1]}))


non_mappings = st.one_of(
    st.none(), st.booleans(), finite_floats, st.text(max_size=10),
    st.lists(finite_floats, max_size=3), st.tuples(st.integers()),
)


contexts = st.builds(
    FeasibilityContext,
    speed_mps=st.floats(-6.0, 12.0),
    lateral_offset_m=st.floats(-2.5, 2.5),
    half_width_left_m=st.floats(0.1, 2.0),
    half_width_right_m=st.floats(0.1, 2.0),
    horizon=st.integers(1, 60),
    dt_s=st.floats(0.01, 0.2),
    max_lateral_speed_mps=st.floats(0.0, 2.0),
)


def feasible_by_formula(values: dict[str, float], ctx: FeasibilityContext) -> bool:
    """Independent closed-form check of the guard's feasibility model (tolerance 1e-7)."""
    tol = 1e-7
    t = ctx.horizon * ctx.dt_s
    v0, n0 = ctx.speed_mps, ctx.lateral_offset_m
    speed_ok = (
        values["a_min"] <= values["a_max"] + tol
        and values["v_min"] <= values["v_max"] + tol
        and v0 + t * values["a_min"] <= values["v_max"] + tol
        and v0 + t * values["a_max"] >= values["v_min"] - tol
    )
    m = values["track_safety_margin"]
    lat = t * ctx.max_lateral_speed_mps
    c_lo, c_hi = -(ctx.half_width_right_m - m), ctx.half_width_left_m - m
    min_width = 0.30  # the corridor a margin must leave where the car is [m]
    corridor_ok = (c_hi - c_lo >= min_width - tol and n0 - lat <= c_hi + tol
                   and n0 + lat >= c_lo - tol)
    return speed_ok and corridor_ok


def some_feasible_set_exists(space: ParameterSpace, ctx: FeasibilityContext,
                             shrink: float = 0.0) -> bool:
    """Independent LP over the parameters: is any set in the space feasible from ``ctx``
    (with the feasibility conditions tightened by ``shrink``)?"""
    from scipy.optimize import linprog

    names = list(space.names)
    idx = {n: i for i, n in enumerate(names)}
    a, b = space.relation_matrix()
    rows, bounds = [list(r) for r in a], list(b)
    t = ctx.horizon * ctx.dt_s
    v0 = ctx.speed_mps

    def row(**coeffs: float) -> list[float]:
        r = [0.0] * len(names)
        for name, c in coeffs.items():
            r[idx[name]] = c
        return r

    rows += [row(a_min=t, v_max=-1.0), row(v_min=1.0, a_max=-t), row(v_min=1.0, v_max=-1.0),
             row(a_min=1.0, a_max=-1.0)]
    bounds += [-v0 - shrink, v0 - shrink, -shrink, -shrink]
    lat = t * ctx.max_lateral_speed_mps
    n0, wl, wr = ctx.lateral_offset_m, ctx.half_width_left_m, ctx.half_width_right_m
    m_max = min(wl - n0 + lat, wr + n0 + lat, 0.5 * (wl + wr - 0.30)) - shrink  # 0.3 m corridor
    box = list(zip(space.lower(), space.upper(), strict=True))
    lo_m, hi_m = box[idx["track_safety_margin"]]
    if m_max < lo_m:
        return False
    box[idx["track_safety_margin"]] = (lo_m, min(hi_m, m_max))
    res = linprog(np.zeros(len(names)), A_ub=np.array(rows), b_ub=np.array(bounds),
                  bounds=box, method="highs")
    return res.status == 0
