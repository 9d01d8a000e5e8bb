"""Minimal range-scaled change onto boxes and linear relations: a DPP-parametrised cvxpy QP.

In scaled coordinates ``z = (x - min) / (max - min)`` the problem is

    minimise  ||z - t||^2
    s.t.      lo <= z <= hi                  (ranges, intersected with the max_step box)
              R z <= r - tighten             (the space's relations, rows of unit length)
              F z <= g - tighten             (optional extra rows, e.g. feasibility repair)

``t, lo, hi`` (and ``F, g``) are cvxpy Parameters, so the problem is canonicalised once when the
projector is built and each review is a re-solve. Relation rows are tightened by a tiny amount
(``tighten`` in scaled units) so that the solver's accuracy never leaves a committed point on
the wrong side of a relation; rows that form an equality (``a == b``) are not tightened.
"""

from __future__ import annotations

import logging
import time
import warnings
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from ..spec import ParameterSpace
from .activeset import mirror_rows, polish
from .direct import DIRECT_SOLVERS, DirectProgram, assign_parameters, solver_failed

if TYPE_CHECKING:
    import cvxpy as cp

__all__ = [
    "Projector",
    "ProjectionOutcome",
    "SOLVERS",
    "DEFAULT_SOLVER",
]

log = logging.getLogger(__name__)

# Measured on the default space (11 parameters, 3 relations), cvxpy 1.9, 2-core machine:
# CLARABEL re-solve ~0.85 ms per call (0.34 ms inside the solver); OSQP ~1.1-1.3 ms
# (0.09 ms inside the solver, the rest is cvxpy's data path). CLARABEL is the default.
SOLVERS = ("CLARABEL", "OSQP")
DEFAULT_SOLVER = "CLARABEL"
_SOLVER_OPTIONS: dict[str, dict[str, object]] = {
    "CLARABEL": {},
    "OSQP": {"eps_abs": 1e-9, "eps_rel": 1e-9, "max_iter": 20000},
}
TARGET_CLAMP = 10.0  # targets farther than this many range widths outside are clamped first


@dataclass(frozen=True)
class ProjectionOutcome:
    """A solver answer in natural units (``x`` is None when the solve failed)."""

    x: np.ndarray | None
    status: str
    call_ms: float  # whole cvxpy ``solve`` call [ms]
    solver_ms: float  # time the solver itself reports [ms]


@dataclass(frozen=True)
class ScaledRelations:
    """The space's relations in scaled, unit-row form, ready for a solver.

    Relations over one parameter (``a_min <= 0``) are bounds, not rows: they narrow the box
    (``lower``/``upper``, natural units) and are never tightened, so a proposal may sit exactly
    on them. ``rhs`` is tightened by ``tighten`` except on rows that form an equality.
    """

    origin: np.ndarray
    span: np.ndarray
    rows: np.ndarray
    rhs: np.ndarray
    mirror: np.ndarray
    lower: np.ndarray
    upper: np.ndarray


def scaled_relations(space: ParameterSpace, tighten: float) -> ScaledRelations:
    origin = space.lower()
    span = np.array([spec.span for spec in space.parameters.values()])
    lower, upper = space.lower(), space.upper()
    rel, bound = space.relation_matrix()
    keep = np.ones(len(bound), dtype=bool)
    for r in range(len(bound)):
        nonzero = np.flatnonzero(rel[r])
        if len(nonzero) == 1:
            i = int(nonzero[0])
            limit = bound[r] / rel[r, i]
            if rel[r, i] > 0:
                upper[i] = min(upper[i], limit)
            else:
                lower[i] = max(lower[i], limit)
            keep[r] = False
    rel, bound = rel[keep], bound[keep]
    if not len(bound):
        empty = np.zeros((0, len(origin)))
        return ScaledRelations(origin, span, empty, np.zeros(0), np.zeros(0, dtype=int),
                               lower, upper)
    scaled = rel * span
    norms = np.linalg.norm(scaled, axis=1)
    rows = scaled / norms[:, None]
    rhs = (bound - rel @ origin) / norms
    mirror = mirror_rows(rows, rhs)
    return ScaledRelations(origin, span, rows, rhs - np.where(mirror >= 0, 0.0, tighten),
                           mirror, lower, upper)


class Projector:
    """One compiled projection problem for a parameter space (optionally with extra rows)."""

    def __init__(
        self,
        space: ParameterSpace,
        *,
        solver: str = DEFAULT_SOLVER,
        extra_rows: int = 0,
        tighten: float = 1e-8,
        direct: bool = True,
    ) -> None:
        """``direct``: re-solve by calling the solver on cvxpy's compiled data (Clarabel
        only; OSQP always goes through cvxpy's ``solve``)."""
        if solver not in SOLVERS:
            raise ValueError(f"unknown solver {solver!r}; choose one of {', '.join(SOLVERS)}")
        self.solver = solver
        self.tighten = tighten
        self.names = space.names
        n = len(self.names)
        rel = scaled_relations(space, tighten)
        self.origin, self.span = rel.origin, rel.span
        self.rel_rows, self.rel_rhs, self.mirror = rel.rows, rel.rhs, rel.mirror
        self.bound_lower, self.bound_upper = rel.lower, rel.upper
        self.extra_rows = extra_rows

        import cvxpy as cp  # imported here: loading cvxpy takes ~1 s, only guards need it

        start = time.perf_counter()  # compile time: canonicalisation and the first solve
        self._cp: Any = cp
        self._z = cp.Variable(n, name="z")
        self._t = cp.Parameter(n, name="target")
        self._lo = cp.Parameter(n, name="lower")
        self._hi = cp.Parameter(n, name="upper")
        constraints = [self._z >= self._lo, self._z <= self._hi]
        if len(self.rel_rows):
            constraints.append(self.rel_rows @ self._z <= self.rel_rhs)
        self._f: cp.Parameter | None = None  # only for projectors with extra rows
        self._g: cp.Parameter | None = None
        if extra_rows:
            self._f = cp.Parameter((extra_rows, n), name="extra_rows")
            self._g = cp.Parameter(extra_rows, name="extra_bounds")
            constraints.append(self._f @ self._z <= self._g)
        # ||z - t||^2 without its constant: sum_squares(z) - 2 t.z keeps the QP free of
        # auxiliary variables and is DPP (t enters affinely)
        objective = cp.Minimize(cp.sum_squares(self._z) - 2 * (self._t @ self._z))
        self.problem = cp.Problem(objective, constraints)
        # the same problem (shared variables and parameters) for the other solver, compiled on
        # first use: when the chosen solver raises, the projection is solved once more there
        self.fallback_solver = next(name for name in SOLVERS if name != solver)
        self._fallback_problem = cp.Problem(objective, constraints)
        self.fallback_solves = 0  # reviews the fallback solver answered
        if not self.problem.is_dpp():
            raise RuntimeError("the projection problem is not DPP; re-solves would recompile")
        # first solve compiles (canonicalises) the problem; later solves only re-apply values
        self._t.value = np.full(n, 0.5)
        self._lo.value = np.zeros(n)
        self._hi.value = np.ones(n)
        if self._f is not None and self._g is not None:
            self._f.value = np.zeros((extra_rows, n))
            self._g.value = np.ones(extra_rows)
        self.problem.solve(solver=self.solver, **_SOLVER_OPTIONS[self.solver])
        # re-solves call the solver on cvxpy's compiled data (see guard.direct); OSQP and
        # problems with other cones keep cvxpy's own path
        self._direct: DirectProgram | None = None
        if direct and self.solver in DIRECT_SOLVERS:
            self._direct = DirectProgram(self.problem, self.solver, _SOLVER_OPTIONS[self.solver])
        self.qp_backend = "direct" if self._direct is not None else "cvxpy"
        self.compile_ms = (time.perf_counter() - start) * 1e3

    def to_scaled(self, x: np.ndarray) -> np.ndarray:
        return (x - self.origin) / self.span

    def scale_rows(
        self, rows: np.ndarray, bounds: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Natural-unit rows ``rows @ x <= bounds`` in scaled, unit-length, tightened form."""
        scaled = rows * self.span
        rhs = bounds - rows @ self.origin
        norms = np.linalg.norm(scaled, axis=1)
        norms[norms == 0] = 1.0
        return scaled / norms[:, None], rhs / norms - self.tighten

    def _solve_primary(self, values: dict[Any, np.ndarray]
                       ) -> tuple[str, np.ndarray | None, float]:
        """Status, scaled answer (None unless solved) and solver time [ms] of the chosen
        solver: called directly on cvxpy's compiled data where possible."""
        if self._direct is not None:
            solution = self._direct.solve(values)
            z = solution.value(self._z) if solution.solved else None
            return solution.status, z, solution.solver_ms
        return self._solve_cvxpy(self.problem, self.solver, values)

    def _solve_fallback(self, values: dict[Any, np.ndarray]
                        ) -> tuple[str, np.ndarray | None, float]:
        """The same projection through cvxpy with the other solver (raises on failure)."""
        return self._solve_cvxpy(self._fallback_problem, self.fallback_solver, values)

    def _solve_cvxpy(self, problem: Any, solver: str, values: dict[Any, np.ndarray]
                     ) -> tuple[str, np.ndarray | None, float]:
        assign_parameters(values)
        with warnings.catch_warnings():
            # an inaccurate answer is verified by the guard before any commit
            warnings.simplefilter("ignore", UserWarning)
            problem.solve(solver=solver, **_SOLVER_OPTIONS[solver])
        stats = problem.solver_stats
        solver_ms = float(stats.solve_time or 0.0) * 1e3 if stats is not None else 0.0
        z = self._z.value
        status = str(problem.status)
        if z is None or status not in (self._cp.OPTIMAL, self._cp.OPTIMAL_INACCURATE):
            return status, None, solver_ms
        return status, np.asarray(z, dtype=float), solver_ms

    def project(
        self,
        target: np.ndarray,
        lower: np.ndarray,
        upper: np.ndarray,
        extra: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> ProjectionOutcome:
        """Project ``target`` onto ``lower <= x <= upper`` and the relations (natural units).

        ``extra`` = (rows, bounds) in natural units, only for a projector built with
        ``extra_rows`` equal to the number of rows.
        """
        t = np.clip(self.to_scaled(target), -TARGET_CLAMP, 1.0 + TARGET_CLAMP)
        lower = np.maximum(lower, self.bound_lower)
        upper = np.minimum(upper, self.bound_upper)
        lo = self.to_scaled(lower)
        hi = self.to_scaled(upper)
        if np.any(lo > hi):
            return ProjectionOutcome(None, "empty box", 0.0, 0.0)
        values: dict[Any, np.ndarray] = {self._t: t, self._lo: lo, self._hi: hi}
        f_rows = g = None
        if self._f is not None and self._g is not None:
            if extra is None:
                raise ValueError("this projector needs extra rows")
            f_rows, g = self.scale_rows(*extra)
            values[self._f], values[self._g] = f_rows, g
        start = time.perf_counter()
        try:
            status, z, solver_ms = self._solve_primary(values)
        except (self._cp.error.SolverError, ArithmeticError, ValueError) as exc:
            status, z, solver_ms = str(exc), None, 0.0
        if z is None and solver_failed(status):
            failed = status  # the chosen solver's failure, said in the log and the outcome
            try:
                status, z, solver_ms = self._solve_fallback(values)
            except (self._cp.error.SolverError, ArithmeticError, ValueError) as again:
                status, z = f"solver error: {failed}; {again}", None
            if z is None:
                log.warning("projection solve failed with %s (%s) and with %s (%s)",
                            self.solver, failed, self.fallback_solver, status)
                if not status.startswith("solver error"):
                    status = f"{status} (after {self.solver}: {failed})"
                return ProjectionOutcome(None, status, _ms(start), solver_ms)
            self.fallback_solves += 1
            log.warning("projection solve failed with %s (%s); solved with %s instead",
                        self.solver, failed, self.fallback_solver)
        call_ms = _ms(start)
        if status not in ("optimal", "optimal_inaccurate") or z is None:
            return ProjectionOutcome(None, status, call_ms, solver_ms)
        rows, rhs, mirror = self.rel_rows, self.rel_rhs, self.mirror
        if f_rows is not None and g is not None:
            rows = np.vstack([rows, f_rows])
            rhs = np.concatenate([rhs, g])
            mirror = np.concatenate([mirror, np.full(len(g), -1)])
        x = _finish(np.asarray(z, dtype=float), t, lo, hi, rows, rhs, mirror, target, lower,
                    upper, self.origin, self.span)
        return ProjectionOutcome(x, status, call_ms, solver_ms)


def _finish(z: np.ndarray, t: np.ndarray, lo: np.ndarray, hi: np.ndarray, rows: np.ndarray,
            rhs: np.ndarray, mirror: np.ndarray, target: np.ndarray, lower: np.ndarray,
            upper: np.ndarray, origin: np.ndarray, span: np.ndarray) -> np.ndarray:
    """The solver's answer, polished to the exact minimiser when possible (natural units).

    Coordinates that end on a bound are set to it exactly, and coordinates touched by no
    active constraint keep their target value exactly (no round trip through scaling). The
    interior-point answer alone is off by up to ~2e-5 of a range on weakly active bounds.
    """
    polished = polish(z, t, lo, hi, rows, rhs, mirror)
    if polished is None:
        log.debug("active-set polish did not settle; using the solver's answer")
        return np.clip(origin + span * z, lower, upper)
    zp, touched = polished
    x = origin + span * zp
    on_lo, on_hi = zp <= lo, zp >= hi
    exact = ~on_lo & ~on_hi & ~touched & (zp == t)
    x[exact] = target[exact]
    x[on_lo] = lower[on_lo]
    x[on_hi] = upper[on_hi]
    return np.clip(x, lower, upper)


def _ms(start: float) -> float:
    return (time.perf_counter() - start) * 1e3
