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
from dataclasses import dataclass

import cvxpy as cp
import numpy as np

from ..spec import ParameterSpace

__all__ = ["Projector", "ProjectionOutcome", "SOLVERS", "DEFAULT_SOLVER"]

log = logging.getLogger(__name__)

# Measured on the default space (11 parameters, 3 relations), cvxpy 1.9, 2-core machine:
# CLARABEL re-solve ~0.85 ms per call (0.34 ms inside the solver); OSQP ~1.1-1.3 ms
# (0.09 ms inside the solver, the rest is cvxpy's data path). CLARABEL is the default.
SOLVERS = ("CLARABEL", "OSQP")
DEFAULT_SOLVER = "CLARABEL"
_SOLVER_OPTIONS: dict[str, dict[str, object]] = {
    "CLARABEL": {},
    "OSQP": {"eps_abs": 1e-9, "eps_rel": 1e-9, "polish": True, "max_iter": 20000},
}
_ACTIVE_TOL = 1e-6  # scaled distance at which the solver's answer counts as on a constraint
TARGET_CLAMP = 10.0  # targets farther than this many range widths outside are clamped first


@dataclass(frozen=True)
class ProjectionOutcome:
    """A solver answer in natural units (``x`` is None when the solve failed)."""

    x: np.ndarray | None
    status: str
    call_ms: float  # whole cvxpy ``solve`` call [ms]
    solver_ms: float  # time the solver itself reports [ms]


def _equality_rows(rows: np.ndarray, bounds: np.ndarray) -> np.ndarray:
    """Mask of rows that have a mirror row (``-a, -b``): together they form an equality."""
    mask = np.zeros(len(rows), dtype=bool)
    for i in range(len(rows)):
        for j in range(i + 1, len(rows)):
            if np.allclose(rows[i], -rows[j]) and np.isclose(bounds[i], -bounds[j]):
                mask[i] = mask[j] = True
    return mask


class Projector:
    """One compiled projection problem for a parameter space (optionally with extra rows)."""

    def __init__(
        self,
        space: ParameterSpace,
        *,
        solver: str = DEFAULT_SOLVER,
        extra_rows: int = 0,
        tighten: float = 1e-9,
    ) -> None:
        if solver not in SOLVERS:
            raise ValueError(f"unknown solver {solver!r}; choose one of {', '.join(SOLVERS)}")
        self.solver = solver
        self.tighten = tighten
        self.names = space.names
        n = len(self.names)
        self.origin = space.lower()
        self.span = np.array([spec.span for spec in space.parameters.values()])
        rel, rel_bound = space.relation_matrix()
        rel_scaled = rel * self.span
        norms = np.linalg.norm(rel_scaled, axis=1) if len(rel_scaled) else np.zeros(0)
        norms[norms == 0] = 1.0
        self.rel_rows = rel_scaled / norms[:, None] if len(rel_scaled) else rel_scaled
        self.rel_bounds = (rel_bound - rel @ self.origin) / norms if len(rel_bound) else rel_bound
        equal = _equality_rows(self.rel_rows, self.rel_bounds)
        self.rel_rhs = self.rel_bounds - np.where(equal, 0.0, tighten)
        self.extra_rows = extra_rows

        start = time.perf_counter()
        self._z = cp.Variable(n, name="z")
        self._t = cp.Parameter(n, name="target")
        self._lo = cp.Parameter(n, name="lower")
        self._hi = cp.Parameter(n, name="upper")
        constraints = [self._z >= self._lo, self._z <= self._hi]
        if len(self.rel_rows):
            constraints.append(self.rel_rows @ self._z <= self.rel_rhs)
        self._f: cp.Parameter | None = None
        self._g: cp.Parameter | None = None
        if extra_rows:
            self._f = cp.Parameter((extra_rows, n), name="extra_rows")
            self._g = cp.Parameter(extra_rows, name="extra_bounds")
            constraints.append(self._f @ self._z <= self._g)
        # ||z - t||^2 without its constant: sum_squares(z) - 2 t.z keeps the QP free of
        # auxiliary variables and is DPP (t enters affinely)
        objective = cp.Minimize(cp.sum_squares(self._z) - 2 * (self._t @ self._z))
        self.problem = cp.Problem(objective, constraints)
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
        self.compile_ms = (time.perf_counter() - start) * 1e3

    def to_scaled(self, x: np.ndarray) -> np.ndarray:
        return (x - self.origin) / self.span

    def from_scaled(self, z: np.ndarray) -> np.ndarray:
        return self.origin + self.span * z

    def scale_rows(
        self, rows: np.ndarray, bounds: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Natural-unit rows ``rows @ x <= bounds`` in scaled, unit-length, tightened form."""
        scaled = rows * self.span
        rhs = bounds - rows @ self.origin
        norms = np.linalg.norm(scaled, axis=1)
        norms[norms == 0] = 1.0
        return scaled / norms[:, None], rhs / norms - self.tighten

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
        lo = self.to_scaled(lower)
        hi = self.to_scaled(upper)
        if np.any(lo > hi):
            return ProjectionOutcome(None, "empty box", 0.0, 0.0)
        self._t.value = t
        self._lo.value = lo
        self._hi.value = hi
        if self._f is not None and self._g is not None:
            if extra is None:
                raise ValueError("this projector needs extra rows")
            f_rows, g = self.scale_rows(*extra)
            self._f.value = f_rows
            self._g.value = g
        start = time.perf_counter()
        try:
            self.problem.solve(solver=self.solver, **_SOLVER_OPTIONS[self.solver])
        except (cp.error.SolverError, ArithmeticError, ValueError) as exc:
            log.warning("projection solve failed: %s", exc)
            return ProjectionOutcome(None, f"solver error: {exc}", _ms(start), 0.0)
        call_ms = _ms(start)
        stats = self.problem.solver_stats
        solver_ms = float(stats.solve_time or 0.0) * 1e3 if stats is not None else 0.0
        status = str(self.problem.status)
        z = self._z.value
        if status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) or z is None:
            return ProjectionOutcome(None, status, call_ms, solver_ms)
        z = np.asarray(z, dtype=float)
        rows, rhs = self.rel_rows, self.rel_rhs
        if self._f is not None and self._g is not None:
            rows = np.vstack([rows, self._f.value]) if len(rows) else self._f.value
            rhs = np.concatenate([rhs, self._g.value])
        x = _polish(z, t, lo, hi, rows, rhs, target, lower, upper, self.origin, self.span)
        return ProjectionOutcome(x, status, call_ms, solver_ms)


def _polish(z: np.ndarray, t: np.ndarray, lo: np.ndarray, hi: np.ndarray, rows: np.ndarray,
            rhs: np.ndarray, target: np.ndarray, lower: np.ndarray, upper: np.ndarray,
            origin: np.ndarray, span: np.ndarray) -> np.ndarray:
    """Exact answer on the solver's active set (natural units).

    An interior-point answer is only accurate to ~1e-6; here the constraints the solver found
    active are solved as equalities in closed form: coordinates at a bound sit exactly on it,
    coordinates touched by no active constraint keep their target exactly, the rest follow
    from the active rows. The polished point is used when it is feasible and no worse than the
    solver's; otherwise the solver's point (clipped to the box) is returned.
    """
    raw = np.clip(origin + span * z, lower, upper)
    at_lo = z - lo <= _ACTIVE_TOL
    at_hi = (hi - z <= _ACTIVE_TOL) & ~at_lo
    fixed = at_lo | at_hi
    zp = t.copy()
    zp[at_lo] = lo[at_lo]
    zp[at_hi] = hi[at_hi]
    touched = np.zeros(len(z), dtype=bool)
    if len(rhs):
        active = rhs - rows @ z <= _ACTIVE_TOL
        if active.any():
            free = ~fixed
            r_free = rows[active][:, free]
            need = rhs[active] - rows[active][:, fixed] @ zp[fixed] - r_free @ t[free]
            gram = r_free @ r_free.T
            mu = np.linalg.lstsq(gram, need, rcond=None)[0]
            zp[free] = t[free] + r_free.T @ mu
            touched[free] = np.any(r_free != 0, axis=0)
    feasible = np.all(zp >= lo - 1e-12) and np.all(zp <= hi + 1e-12)
    if feasible and len(rhs):
        feasible = bool(np.all(rows @ zp <= rhs + 1e-12))
    best = float(np.sum((z - t) ** 2))
    if not feasible or float(np.sum((zp - t) ** 2)) > best + 1e-7 * (1.0 + best):
        return raw
    x = origin + span * zp
    exact = ~fixed & ~touched & (t == (target - origin) / span)  # unclamped, untouched targets
    x[exact] = target[exact]
    x[at_lo] = lower[at_lo]
    x[at_hi] = upper[at_hi]
    return np.clip(x, lower, upper)


def _ms(start: float) -> float:
    return (time.perf_counter() - start) * 1e3
