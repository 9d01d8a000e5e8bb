"""Merge, rate limit, projection (relation-heavy space), the current set, and the projector."""

from __future__ import annotations

import cvxpy as cp
import numpy as np
import pytest
from guard_strategies import default_space, guard_for, heavy_space, violations

from policyllm.guard import Guard, Projector
from policyllm.guard.direct import DirectSolution
from policyllm.spec import ParameterSpace, SpecError


def _reference_projection(space: ParameterSpace, target: np.ndarray, lower: np.ndarray,
                          upper: np.ndarray) -> np.ndarray:
    """An independent, tightly converged solve of the same problem (natural units)."""
    span = space.upper() - space.lower()
    a, b = space.relation_matrix()
    x = cp.Variable(len(target))
    problem = cp.Problem(cp.Minimize(cp.sum_squares(cp.multiply(1 / span, x - target))),
                         [x >= lower, x <= upper, a @ x <= b])
    problem.solve(solver="OSQP", eps_abs=1e-11, eps_rel=1e-11, polishing=True, max_iter=200000)
    return np.asarray(x.value)


def test_omitted_keys_keep_the_current_value_not_the_default():
    space = default_space()
    current = {**space.defaults(), "qn": 50.0, "v_max": 6.0}
    verdict = guard_for("default").review({"qv": 4.0}, current)
    assert verdict.status == "accepted"
    assert verdict.committed == {**current, "qv": 4.0}


def test_out_of_range_values_are_clamped_with_the_bound_named():
    space = default_space()
    verdict = guard_for("default").review({"v_max": 100.0, "qv": -5.0}, space.defaults())
    assert verdict.status == "modified"
    assert verdict.committed["v_max"] == 8.5 and verdict.committed["qv"] == 0.0
    assert "maximum 8.5" in verdict.changes["v_max"].reason
    assert "minimum 0" in verdict.changes["qv"].reason
    others = {k: v for k, v in verdict.committed.items() if k not in ("v_max", "qv")}
    assert others == {k: v for k, v in space.defaults().items() if k not in ("v_max", "qv")}


def test_a_broken_relation_moves_both_sides_minimally():
    space = default_space()
    verdict = guard_for("default").review({"v_min": 3.0, "v_max": 3.1}, space.defaults())
    c = verdict.committed
    assert violations(space, c) == []
    # equal range widths: the 0.4 m/s shortfall is split evenly (up to the tiny tightening)
    assert c["v_min"] == pytest.approx(2.8, abs=1e-6)
    assert c["v_max"] == pytest.approx(3.3, abs=1e-6)
    assert "v_min + 0.5 <= v_max" in verdict.changes["v_min"].reason


def test_max_step_limits_each_update():
    space = heavy_space()
    current = space.defaults()
    verdict = guard_for("heavy").review({"x1": 9.0}, current)
    assert verdict.committed["x1"] == current["x1"] + 3.0
    assert "±3" in verdict.changes["x1"].reason


@pytest.mark.parametrize("seed", range(5))
def test_projection_matches_an_independent_solver(seed):
    rng = np.random.default_rng(seed)
    for space, which in ((default_space(), "default"), (heavy_space(), "heavy")):
        guard = guard_for(which)
        lo, hi = space.lower(), space.upper()
        span = hi - lo
        current = space.defaults()
        c = space.to_vector(current)
        step = np.array([s.max_step or np.inf for s in space.parameters.values()])
        for _ in range(20):
            target = rng.uniform(lo - span, hi + span)
            verdict = guard.review(space.to_dict(target), current)
            got = space.to_vector(verdict.committed)
            limited = np.clip(target, c - step, c + step)
            ref = _reference_projection(space, limited, np.maximum(lo, c - step),
                                        np.minimum(hi, c + step))
            assert violations(space, verdict.committed) == []
            # equal within the inward tightening of relations (~1e-7 in these units)
            assert np.max(np.abs(got - ref) / span) < 1e-6, (target, got, ref)


def test_equality_relations_hold_exactly():
    space = heavy_space()
    verdict = guard_for("heavy").review({"x4": 0.9, "x5": 0.2}, space.defaults())
    c = verdict.committed
    assert abs(c["x5"] - 2 * c["x4"]) <= 1e-12
    assert violations(space, c) == []


def test_untouched_parameters_keep_their_exact_value_when_others_are_projected():
    space = default_space()
    current = {**space.defaults(), "qac": 0.0123456789}
    verdict = guard_for("default").review({"v_min": 7.0, "v_max": 1.0}, current)
    assert verdict.projection == "qp"
    for name in ("qv", "qn", "qalpha", "qac", "qddelta", "alat_max", "a_min", "a_max",
                 "track_safety_margin"):
        assert verdict.committed[name] == current[name], name


def test_an_incomplete_current_set_is_filled_from_the_defaults_keeping_given_values():
    space = default_space()
    verdict = guard_for("default").review({"qv": 3.0}, {"v_min": 5.0, "qn": 20.0})
    assert any("lacks" in note for note in verdict.notes)
    # v_max default 4 breaks v_min + 0.5 <= v_max with the given v_min 5: v_max moves, v_min stays
    assert verdict.current["v_min"] == 5.0 and verdict.current["qn"] == 20.0
    assert verdict.current["v_max"] == pytest.approx(5.5, abs=1e-6)
    assert violations(space, verdict.committed) == []


def test_an_invalid_current_set_is_projected_with_a_note():
    space = default_space()
    bad = {**space.defaults(), "v_min": 5.0, "v_max": 2.0, "qv": float("nan"), "extra": 1}
    verdict = guard_for("default").review({"qn": 12.0}, bad)
    assert violations(space, verdict.current) == []
    text = " ".join(verdict.notes)
    assert "extra" in text and "qv" in text and "projected" in text


def test_a_current_set_that_is_not_a_mapping_starts_from_the_defaults():
    verdict = guard_for("default").review({"qn": 12.0}, ["not", "a", "mapping"])
    assert verdict.current == default_space().defaults()
    assert "not a mapping" in verdict.notes[0]


def test_an_invalid_space_is_refused_at_construction():
    bad = ParameterSpace.model_validate(
        {"parameters": {"a": {"unit": "-", "min": 0, "max": 1, "default": 2}}}
    )
    with pytest.raises(SpecError):
        Guard(bad)


@pytest.mark.parametrize("solver", ["CLARABEL", "OSQP"])
def test_the_projection_problem_is_dpp_and_compiled_once(solver):
    projector = Projector(default_space(), solver=solver)
    assert projector.problem.is_dpp()
    space = default_space()
    span = space.upper() - space.lower()
    first = projector.project(space.upper() + span, space.lower(), space.upper())
    second = projector.project(space.lower() - span, space.lower(), space.upper())
    assert first.x is not None and second.x is not None
    for answer, corner in ((first.x, space.upper()), (second.x, space.lower())):
        assert violations(space, space.to_dict(answer)) == []
        assert np.max(np.abs(answer - corner)) < 1e-6
    assert projector.compile_ms > 0


@pytest.mark.parametrize("solver", ["CLARABEL", "OSQP"])
def test_both_qp_solvers_agree(solver):
    space = default_space()
    guard = Guard(space, solver=solver)
    rng = np.random.default_rng(3)
    reference = guard_for("default")
    for _ in range(30):
        target = space.to_dict(rng.uniform(space.lower() - 3, space.upper() + 3))
        got = guard.review(target, space.defaults()).committed
        ref = reference.review(target, space.defaults()).committed
        assert max(abs(got[k] - ref[k]) for k in got) < 1e-6


def test_when_every_projection_solver_fails_the_current_set_is_kept(monkeypatch):
    space = default_space()
    guard = Guard(space)

    def broken(*args, **kwargs):
        raise cp.error.SolverError("simulated failure")

    monkeypatch.setattr(guard._projector, "_solve_primary", broken)
    monkeypatch.setattr(guard._projector._fallback_problem, "solve", broken)
    verdict = guard.review({"v_min": 7.0, "v_max": 1.0, "qv": 4.0}, space.defaults())
    assert not verdict.accepted
    assert "projection failed" in verdict.reason
    assert verdict.committed == space.defaults()



def test_an_internal_error_keeps_the_current_set(monkeypatch):
    space = default_space()
    guard = Guard(space)

    def boom(*args, **kwargs):
        raise RuntimeError("simulated bug")

    monkeypatch.setattr(guard, "_project", boom)
    verdict = guard.review({"v_min": 7.0}, space.defaults())
    assert verdict.status == "rejected"
    assert verdict.internal_error is not None and "simulated bug" in verdict.internal_error
    assert verdict.committed == space.defaults()


def test_timing_is_reported_per_step():
    verdict = guard_for("default").review({"v_min": 7.0, "v_max": 1.0}, default_space().defaults())
    t = verdict.timing
    assert t.total_ms > 0 and t.solves == 1 and t.solve_call_ms > 0
    assert t.total_ms >= t.project_ms >= 0


def _failing_solve(*args, **kwargs):
    raise cp.error.SolverError("solver failed (injected by the test)")


def _failed_direct_solve(*args, **kwargs):
    return DirectSolution("solver_error: injected by the test", None, float("nan"), 0.1, 0.0)


@pytest.mark.parametrize("solver", ["CLARABEL", "OSQP"])
def test_a_failing_projection_solver_hands_over_to_the_other(solver, monkeypatch, caplog):
    space = default_space()
    projector = Projector(space, solver=solver)
    span = space.upper() - space.lower()
    target = space.upper() + 0.3 * span
    expected = projector.project(target, space.lower(), space.upper()).x
    assert projector.qp_backend == ("direct" if solver == "CLARABEL" else "cvxpy")
    # the primary solver fails: through the direct path it reports a status, through cvxpy
    # it raises; both hand over
    if projector._direct is not None:
        monkeypatch.setattr(projector._direct, "solve", _failed_direct_solve)
    else:
        monkeypatch.setattr(projector.problem, "solve", _failing_solve)
    with caplog.at_level("WARNING", logger="policyllm.guard.projection"):
        answer = projector.project(target, space.lower(), space.upper())
    assert projector.fallback_solver != solver
    assert projector.fallback_solves == 1
    assert answer.x is not None and np.max(np.abs(answer.x - expected)) < 1e-6
    assert violations(space, space.to_dict(answer.x)) == []
    assert f"solved with {projector.fallback_solver} instead" in caplog.text
    # both solvers failing: no answer (the guard then rejects), said in the status and the log
    monkeypatch.setattr(projector._fallback_problem, "solve", _failing_solve)
    with caplog.at_level("WARNING", logger="policyllm.guard.projection"):
        gone = projector.project(target, space.lower(), space.upper())
    assert gone.x is None and gone.status.startswith("solver error")
    assert "and with" in caplog.text


def test_the_kept_current_set_follows_the_current_sets_content():
    """The guard keeps its reading of the last current set; a changed set (in place, or a
    value of another type that compares equal) is read anew."""
    space = default_space()
    guard = Guard(space)
    current = space.defaults()
    name = space.names[0]
    first, _ = guard.safe_current(current)
    assert first == current
    spec = space.parameters[name]
    current[name] = spec.min + 0.25 * spec.span  # the same dict, changed in place
    second, notes = guard.safe_current(current)
    assert second[name] == current[name] and not notes
    current[name] = float("nan")
    third, notes = guard.safe_current(current)
    assert third[name] == space.defaults()[name] and any(name in note for note in notes)
    _, notes = guard.safe_current({**space.defaults(), name: 1.0})
    assert not any("ignored" in note for note in notes)
    # True == 1.0 (and hashes alike), but a flag is no number: it is read anew and dropped
    _, notes = guard.safe_current({**space.defaults(), name: True})
    assert any(name in note and "ignored" in note for note in notes)
