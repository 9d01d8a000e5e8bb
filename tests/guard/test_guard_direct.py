"""The direct re-solve of compiled cvxpy problems (guard.direct) against cvxpy's own solve."""

from __future__ import annotations

import logging

import cvxpy as cp
import numpy as np
import pytest
from guard_strategies import default_space
from hypothesis import given, settings
from hypothesis import strategies as st

from policyllm.guard import Guard, Projector
from policyllm.guard.context import context_from_car
from policyllm.guard.direct import DirectProgram, DirectSolution, DirectUnsupported
from policyllm.guard.feasibility import FeasibilityContext
from policyllm.guard.horizon import HorizonFeasibility
from policyllm.sim.registry import get_track
from policyllm.sim.vehicle import StartPose, Vehicle
from policyllm.spec import MPCSettings, default_profile

MPC = MPCSettings()
PROFILE = default_profile()


def _horizon(direct: bool = True) -> HorizonFeasibility:
    return HorizonFeasibility(default_space(), MPC, horizon=MPC.horizon, dt_s=MPC.dt_s,
                              extra_rows=2, direct=direct)


_HORIZON = _horizon()  # compiled once for the module (about 0.2 s)
_PROJECTOR = Projector(default_space())
_REFERENCE = Projector(default_space(), direct=False)  # cvxpy's solve() every time


def _scaled(seed: int, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    lo = rng.uniform(-0.3, 0.5, n)
    return rng.uniform(-2.0, 3.0, n), lo, lo + rng.uniform(0.0, 1.0, n)


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_the_direct_projection_equals_cvxpys(seed):
    projector = _PROJECTOR
    t, lo, hi = _scaled(seed, len(projector.names))
    direct = projector._direct.solve({projector._t: t, projector._lo: lo, projector._hi: hi})
    projector._t.value, projector._lo.value, projector._hi.value = t, lo, hi
    projector.problem.solve(solver="CLARABEL")
    assert direct.status == projector.problem.status
    if direct.solved:
        # two interior-point answers: equal optimal values; the points agree to the solver's
        # accuracy only (seen: 5e-5 of a range), which the projector's polish removes
        assert direct.objective == pytest.approx(projector.problem.value, abs=1e-6)
        assert np.max(np.abs(direct.value(projector._z) - projector._z.value)) < 1e-3
    # the polished projections of both paths agree (natural units, relative to each range)
    space = default_space()
    span = space.upper() - space.lower()
    lower, upper = space.lower() + lo * span, space.lower() + hi * span
    target = space.lower() + t * span
    a = _PROJECTOR.project(target, lower, upper)
    b = _REFERENCE.project(target, lower, upper)
    assert (a.x is None) == (b.x is None)
    if a.x is not None:
        assert np.max(np.abs(a.x - b.x) / span) < 1e-7


def _check_values(hf: HorizonFeasibility, rng: np.random.Generator) -> dict:
    """Perturbed values of every check Parameter (the dynamics, corridor, bounds, margins)."""
    values = {}
    for parameter in hf._check.parameters():
        base = np.asarray(parameter.value, dtype=float)
        values[parameter] = base * rng.uniform(0.3, 1.7, base.shape) + rng.normal(
            0.0, 0.05, base.shape)
    return values


@pytest.mark.parametrize("solver", ["HIGHS", "CLARABEL"])
def test_the_direct_horizon_check_lp_has_cvxpys_optimum(solver):
    hf = _horizon()
    program = DirectProgram(hf._check, solver)
    rng = np.random.default_rng(5)
    solved = 0
    for _ in range(40):
        values = _check_values(hf, rng)
        for parameter, value in values.items():
            parameter.value = value
        hf._check.solve(solver="HIGHS")
        answer = program.solve(values)
        assert answer.solved == (hf._check.status == "optimal")
        if answer.solved:
            solved += 1
            assert answer.objective == pytest.approx(hf._check.value, rel=1e-6, abs=1e-6)
            slack = sum(float(np.sum(answer.value(s))) for s in hf._slacks)
            assert slack == pytest.approx(answer.objective, rel=1e-6, abs=1e-6)
    assert solved >= 15  # the rest: perturbed corridors with no answer, equally refused


def _repair_cases(rng: np.random.Generator, space, count: int):
    """``count`` random car contexts, each with a random target in the space's box."""
    for _ in range(count):
        context = FeasibilityContext(
            speed_mps=float(rng.uniform(0.5, 7.0)), lateral_offset_m=float(rng.uniform(-0.3, 0.3)),
            half_width_left_m=float(rng.uniform(0.4, 1.2)),
            half_width_right_m=float(rng.uniform(0.4, 1.2)), horizon=MPC.horizon, dt_s=MPC.dt_s)
        yield context, rng.uniform(space.lower(), space.upper())


def test_the_direct_horizon_repair_equals_cvxpys():
    fast, reference = _HORIZON, _horizon(direct=False)
    space = default_space()
    rng = np.random.default_rng(2)
    names = space.names
    extra = (np.zeros((2, len(names))), np.ones(2))
    compared = 0
    for context, target in _repair_cases(rng, space, 20):
        a = fast.repair(target, space.lower(), space.upper(), context, extra)
        b = reference.repair(target, space.lower(), space.upper(), context, extra)
        assert (a.x is None) == (b.x is None), (a.status, b.status)
        if a.x is not None:
            compared += 1
            assert np.max(np.abs(a.x - b.x) / (space.upper() - space.lower())) < 1e-3
    assert compared >= 10


def test_a_repaired_set_is_certified_by_the_repairs_own_inputs_and_the_lp_agrees():
    """After a repair the next check from that context tries the QP's inputs first; when they
    decide, the check LP (the reference) also finds the set feasible."""
    hf, reference = _HORIZON, _horizon(direct=False)
    space = default_space()
    rng = np.random.default_rng(5)
    extra = (np.zeros((2, len(space.names))), np.ones(2))
    certified = 0
    for context, target in _repair_cases(rng, space, 20):
        outcome = hf.repair(target, space.lower(), space.upper(), context, extra)
        if outcome.x is None:
            continue
        values = space.to_dict(outcome.x)
        result = hf.check(values, context)
        assert result.feasible
        certified += result.status == "candidate"
        assert reference.check(values, context).slack <= 1e-4
    assert certified >= 10


def test_daqp_on_a_qp_with_equalities_equals_cvxpys():
    x = cp.Variable(4)
    t = cp.Parameter(4)
    problem = cp.Problem(cp.Minimize(cp.sum_squares(x - t)),
                         [cp.sum(x) == 1.0, x[:2] >= 0.1, x[3] <= 0.2])
    program = DirectProgram(problem, "DAQP")
    rng = np.random.default_rng(0)
    for _ in range(10):
        value = rng.normal(size=4)
        answer = program.solve({t: value})
        t.value = value
        problem.solve(solver="CLARABEL")
        assert answer.solved
        assert np.allclose(answer.value(x), x.value, atol=1e-6)
        assert answer.objective == pytest.approx(problem.value, abs=1e-6)
    infeasible = cp.Problem(cp.Minimize(cp.sum_squares(x - t)), [x >= 1.0, cp.sum(x) <= 1.0])
    assert DirectProgram(infeasible, "DAQP").solve({t: np.zeros(4)}).status == "infeasible"


def test_guards_with_and_without_the_direct_path_give_the_same_verdicts():
    space = default_space()
    fast, reference = Guard(space), Guard(space, direct=False)
    assert fast.qp_backend == "direct" and reference.qp_backend == "cvxpy"
    rng = np.random.default_rng(11)
    span = dict(zip(space.names, space.upper() - space.lower(), strict=True))
    track = get_track("twisty")
    current = space.defaults()
    statuses = set()
    for _ in range(60):
        target = space.to_dict(rng.uniform(space.lower() - 0.5 * (space.upper() - space.lower()),
                                           space.upper() + 0.5 * (space.upper() - space.lower())))
        keys = rng.choice(space.names, size=int(rng.integers(1, 5)), replace=False)
        proposal = {key: target[key] for key in keys}
        car = Vehicle(track, start=StartPose(s_m=float(rng.uniform(0, track.length)),
                                             d_m=float(rng.uniform(-0.3, 0.3)),
                                             speed_mps=float(rng.uniform(0.0, 4.0)))).state
        context = context_from_car(car, PROFILE.mpc, track)
        a = fast.review(proposal, current, context)
        b = reference.review(proposal, current, context)
        assert a.status == b.status, (proposal, a.reason, b.reason)
        # the same set; a horizon repair's QP answer is not polished, so two interior-point
        # answers of it may differ by ~1e-4 of a range (seen: 4.5e-4 on qn)
        repaired = "feasibility repair" in (a.reason or "")
        gap = max(abs(a.committed[k] - b.committed[k]) / span[k] for k in a.committed)
        assert gap < (1e-3 if repaired else 1e-6), (proposal, a.reason)
        statuses.add(a.status)
        current = a.committed
    assert len(statuses) >= 3  # the comparison saw accepts, changes and refusals


def test_other_cones_and_qps_for_highs_are_refused():
    x = cp.Variable(3)
    p = cp.Parameter(3, value=np.ones(3))
    socp = cp.Problem(cp.Minimize(cp.norm(x - p, 2)), [x >= 0])
    with pytest.raises(DirectUnsupported):
        DirectProgram(socp, "CLARABEL")
    qp = cp.Problem(cp.Minimize(cp.sum_squares(x - p)), [x >= 0])
    with pytest.raises(DirectUnsupported):
        DirectProgram(qp, "HIGHS")
    with pytest.raises(DirectUnsupported):
        DirectProgram(qp, "OSQP")


def test_bad_parameter_values_are_a_clear_error_or_a_failed_status():
    program = _PROJECTOR._direct
    n = len(_PROJECTOR.names)
    with pytest.raises(ValueError, match="needs"):
        program.solve({_PROJECTOR._t: np.zeros(n + 1)})
    nan = program.solve({_PROJECTOR._t: np.full(n, np.nan), _PROJECTOR._lo: np.zeros(n),
                         _PROJECTOR._hi: np.ones(n)})
    assert not nan.solved and nan.status == "solver_error"
    with pytest.raises(ValueError):
        nan.value(_PROJECTOR._z)


def _failed(*args, **kwargs) -> DirectSolution:
    return DirectSolution("solver_error: injected by the test", None, float("nan"), 0.1, 0.0)


def _context() -> FeasibilityContext:
    return FeasibilityContext(speed_mps=6.0, lateral_offset_m=0.0, half_width_left_m=0.6,
                              half_width_right_m=0.6, horizon=MPC.horizon, dt_s=MPC.dt_s)


def _needs_lp(hf: HorizonFeasibility) -> dict[str, float]:
    """A set the candidate sequences cannot show feasible, so the LP decides."""
    values = dict(default_space().defaults())
    values[hf.names["speed_upper"]] = 1.0
    values[hf.names["accel_lower"]] = -1.0
    return values


def test_a_failing_horizon_lp_solver_hands_over_to_clarabel(monkeypatch, caplog):
    hf = _horizon()
    values, context = _needs_lp(hf), _context()
    expected = hf.check(values, context)
    assert expected.status != "candidate"
    monkeypatch.setattr(hf._check_direct, "solve", _failed)
    with caplog.at_level(logging.WARNING, logger="policyllm.guard.horizon"):
        answer = hf.check(values, context)
    assert hf.fallback_solves == 1 and "solved with CLARABEL instead" in caplog.text
    assert answer.feasible == expected.feasible
    assert answer.slack == pytest.approx(expected.slack, abs=1e-5)
    monkeypatch.setattr(hf._check_fallback, "solve", _failed)
    with caplog.at_level(logging.WARNING, logger="policyllm.guard.horizon"):
        gone = hf.check(values, context)
    assert not gone.feasible and gone.slack == float("inf") and "and with CLARABEL" in caplog.text


def _repair_case():
    hf = _horizon()
    space = default_space()
    target = np.array([space.defaults()[name] for name in space.names])
    target[space.names.index(hf.names["speed_upper"])] = 1.0
    extra = (np.zeros((2, len(target))), np.ones(2))
    return hf, space, target, extra


def test_a_failing_daqp_repair_hands_over_to_clarabel(monkeypatch, caplog):
    hf, space, target, extra = _repair_case()
    expected = hf.repair(target, space.lower(), space.upper(), _context(), extra)
    assert expected.x is not None and hf._repair_direct.solver == "DAQP"
    monkeypatch.setattr(hf._repair_direct, "solve", _failed)
    with caplog.at_level(logging.WARNING, logger="policyllm.guard.horizon"):
        answer = hf.repair(target, space.lower(), space.upper(), _context(), extra)
    assert "solved with CLARABEL instead" in caplog.text and hf.fallback_solves == 1
    assert answer.x is not None
    assert np.max(np.abs((answer.x - expected.x) / (space.upper() - space.lower()))) < 1e-5


def test_a_failing_horizon_repair_solver_hands_over_to_osqp(monkeypatch, caplog):
    hf, space, target, extra = _repair_case()
    expected = hf.repair(target, space.lower(), space.upper(), _context(), extra)
    assert expected.x is not None
    monkeypatch.setattr(DirectProgram, "solve", lambda self, values: _failed(values))
    with caplog.at_level(logging.WARNING, logger="policyllm.guard.horizon"):
        answer = hf.repair(target, space.lower(), space.upper(), _context(), extra)
    assert "solved with OSQP" in caplog.text and hf.fallback_solves == 1
    assert answer.x is not None
    assert np.max(np.abs((answer.x - expected.x) / (space.upper() - space.lower()))) < 1e-3


def test_an_open_row_is_solved_directly_and_equals_cvxpys(caplog):
    """A row with an infinite bound (an extra row that does not bind) is the solver's to
    drop: no hand-over, and the kept solver is rebuilt when the open rows change. (cvxpy's
    own Clarabel path raises when every extra row is open; the reference projector then
    answers through OSQP.)"""
    space = default_space()
    fast = Projector(space, extra_rows=2)
    reference = Projector(space, extra_rows=2, direct=False)
    n = len(space.names)
    rows = np.zeros((2, n))
    rows[0, 0] = rows[1, 1] = 1.0
    target = space.upper() + 0.2 * (space.upper() - space.lower())
    for bounds in ([np.inf, np.inf], [space.defaults()[space.names[0]], np.inf],
                   [np.inf, np.inf]):
        extra = (rows, np.asarray(bounds, dtype=float))
        caplog.clear()
        with caplog.at_level(logging.WARNING, logger="policyllm.guard.projection"):
            a = fast.project(target, space.lower(), space.upper(), extra)
        assert "projection solve failed" not in caplog.text
        b = reference.project(target, space.lower(), space.upper(), extra)
        assert a.x is not None and b.x is not None
        assert np.max(np.abs(a.x - b.x) / (space.upper() - space.lower())) < 1e-7
    assert fast.fallback_solves == 0
