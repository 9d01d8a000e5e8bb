"""Exact polish of an approximate projection: a small primal-dual active-set iteration.

Problem (scaled coordinates): minimise ``||z - t||^2`` s.t. ``lo <= z <= hi``,
``rows @ z <= rhs``, where some rows come as mirror pairs (``a, b`` and ``-a, -b``: together an
equality). A QP solver's answer ``z0`` gives a guess of the active set; this module solves the
KKT system of that guess in closed form, checks primal feasibility and the multipliers' signs,
and adds or drops one constraint at a time until the KKT conditions hold (a few iterations in
practice). An interior-point answer is only accurate to ~1e-6 (weakly active bounds sit
``mu / lambda`` away from them); the polished point is exact up to rounding. When the working
set is degenerate (more active constraints than the free coordinates can meet) a bound is
released; if the iteration revisits a working set or runs too long it gives up (None).
"""

from __future__ import annotations

import numpy as np

__all__ = ["polish", "mirror_rows"]

_GUESS = 1e-5  # a constraint this close at the solver's answer starts in the active set
_PRIMAL = 1e-11  # allowed violation in scaled units
_DUAL = 1e-10  # allowed negative multiplier
_CONSISTENT = 1e-10  # residual of a working row that counts as met


def mirror_rows(rows: np.ndarray, bounds: np.ndarray) -> np.ndarray:
    """For each row the index of its mirror (``-a, -b``), or -1."""
    mirror = np.full(len(rows), -1)
    for i in range(len(rows)):
        for j in range(i + 1, len(rows)):
            if (mirror[i] < 0 and mirror[j] < 0 and np.allclose(rows[i], -rows[j])
                    and np.isclose(bounds[i], -bounds[j])):
                mirror[i], mirror[j] = j, i
    return mirror


class _Working:
    """The working set (bounds held, rows held as equalities) and its closed-form solution."""

    def __init__(self, t: np.ndarray, lo: np.ndarray, hi: np.ndarray, rows: np.ndarray,
                 rhs: np.ndarray, equality: np.ndarray) -> None:
        self.t, self.lo, self.hi, self.rows, self.rhs = t, lo, hi, rows, rhs
        self.equality = equality

    def solve(self, at_lo: np.ndarray, at_hi: np.ndarray, active: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(z, mu, used): the minimiser with the working set held as equalities."""
        t, rows = self.t, self.rows
        fixed = at_lo | at_hi
        free = ~fixed
        z = t.copy()
        z[at_lo] = self.lo[at_lo]
        z[at_hi] = self.hi[at_hi]
        used = self.equality | active
        mu = np.zeros(len(self.rhs))
        if used.any():
            r_used = rows[used]
            r_free = r_used[:, free]
            need = self.rhs[used] - r_used[:, fixed] @ z[fixed]
            gram = r_free @ r_free.T
            mu_used = 2.0 * np.linalg.lstsq(gram, r_free @ t[free] - need, rcond=None)[0]
            z[free] = t[free] - 0.5 * (r_free.T @ mu_used)
            mu[used] = mu_used
        return z, mu, used

    def unmet(self, z: np.ndarray, used: np.ndarray) -> np.ndarray:
        """Working rows the solution does not meet (a degenerate working set)."""
        if not used.any():
            return np.zeros(0, dtype=int)
        residual = np.abs(self.rows[used] @ z - self.rhs[used])
        return np.flatnonzero(used)[residual > _CONSISTENT]


def polish(
    z0: np.ndarray,
    t: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    rows: np.ndarray,
    rhs: np.ndarray,
    mirror: np.ndarray,
    max_iter: int | None = None,
) -> tuple[np.ndarray, np.ndarray] | None:
    """The exact minimiser near ``z0`` and the mask of free coordinates that an active row
    touches, or None when the iteration does not settle (use the solver's answer then)."""
    n, m = len(t), len(rhs)
    if m == 0:
        rows = np.zeros((0, n))
    index = np.arange(m)
    equality = (mirror >= 0) & (mirror > index)  # first row of each pair
    inequality = mirror < 0
    work = _Working(t, lo, hi, rows, rhs, equality)
    at_lo = z0 - lo <= _GUESS
    at_hi = (hi - z0 <= _GUESS) & ~at_lo
    active = inequality & (rhs - rows @ z0 <= _GUESS)
    seen: set[bytes] = set()
    limit = max_iter if max_iter is not None else 4 * (n + m) + 8
    for _ in range(limit):
        key = at_lo.tobytes() + at_hi.tobytes() + active.tobytes()
        if key in seen:
            return None
        seen.add(key)
        z, mu, used = work.solve(at_lo, at_hi, active)
        unmet = work.unmet(z, used)
        if unmet.size:  # degenerate: release a bound whose coordinate can then meet the rows
            if not _release(work, z, unmet, at_lo, at_hi, active):
                return None
            continue
        free = ~(at_lo | at_hi)
        # primal feasibility: add the most violated constraint
        below = np.where(free, lo - z, -np.inf)
        above = np.where(free, z - hi, -np.inf)
        excess = np.where(inequality & ~active, rows @ z - rhs, -np.inf) if m else below[:0]
        worst = max(below.max(), above.max(), excess.max() if m else -np.inf)
        if worst > _PRIMAL:
            if below.max() == worst:
                at_lo[int(below.argmax())] = True
            elif above.max() == worst:
                at_hi[int(above.argmax())] = True
            else:
                active[int(excess.argmax())] = True
            continue
        # dual feasibility: drop the most negative multiplier
        grad = 2.0 * (z - t) + (rows.T @ mu if m else 0.0)
        nu = np.where(at_lo, grad, np.where(at_hi, -grad, np.inf))
        mu_ineq = np.where(active, mu, np.inf) if m else nu[:0]
        lowest = min(nu.min(), mu_ineq.min() if m else np.inf)
        if lowest < -_DUAL:
            if nu.min() == lowest:
                i = int(nu.argmin())
                at_lo[i] = at_hi[i] = False
            else:
                active[int(mu_ineq.argmin())] = False
            continue
        touched = free & np.any(rows[used] != 0, axis=0) if m else np.zeros(n, dtype=bool)
        return np.clip(z, lo, hi), touched
    return None


def _release(work: _Working, z: np.ndarray, unmet: np.ndarray, at_lo: np.ndarray,
             at_hi: np.ndarray, active: np.ndarray) -> bool:
    """Free one fixed coordinate of the unmet rows such that fewer rows stay unmet and the
    coordinate stays within its bounds, else stop holding one unmet row; False when neither
    helps."""
    candidates = np.flatnonzero(np.any(work.rows[unmet] != 0, axis=0) & (at_lo | at_hi))
    for c in candidates:
        was_lo, was_hi = bool(at_lo[c]), bool(at_hi[c])
        at_lo[c] = at_hi[c] = False
        trial, _, used = work.solve(at_lo, at_hi, active)
        inside = work.lo[c] - _PRIMAL <= trial[c] <= work.hi[c] + _PRIMAL
        if inside and work.unmet(trial, used).size < unmet.size:
            return True
        at_lo[c], at_hi[c] = was_lo, was_hi
    for r in unmet:  # duplicate rows: stop holding one of them
        if not active[r]:
            continue
        active[r] = False
        trial, _, used = work.solve(at_lo, at_hi, active)
        if work.unmet(trial, used).size < unmet.size:
            return True
        active[r] = True
    return False
