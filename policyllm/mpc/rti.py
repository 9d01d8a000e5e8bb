"""Real-time iteration (RTI): one Gauss-Newton SQP step per control step, QP solved by OSQP.

The cost of the MPC is quadratic in the variables, so its Hessian (which depends only on the
tunables) is exact; constraint curvature is dropped (Gauss-Newton). Per step: one CasADi
function evaluates the QP data at the shifted previous solution, OSQP (warm-started with the
shifted primal and dual solution) solves it, and the QP solution is the new plan.

Without a shifted plan (first step, after a parameter change or a failure) the step is a cold
start: up to three Gauss-Newton iterations with a large QP budget, all of them within one
wall-time budget (35 ms) so the control step keeps its 50 ms deadline. A warm QP that runs
out of iterations gets one time-capped rescue solve; a QP result that still has not converged
is used only when its primal residual is small, otherwise the step counts as failed.

The object mimics the call/stats interface of a CasADi ``nlpsol`` function so the controller
treats every back end the same way.
"""

from __future__ import annotations

import time
from typing import Any

import casadi as ca
import numpy as np
import osqp
from scipy.sparse import csc_matrix

from .nlp import NU, NX, FrenetNLP

__all__ = ["RTISolver"]

_INF = 1e30  # OSQP's infinity
_CONVERGED = (osqp.SolverStatus.OSQP_SOLVED, osqp.SolverStatus.OSQP_SOLVED_INACCURATE)
_MAX_ITER = osqp.SolverStatus.OSQP_MAX_ITER_REACHED
_TIME_LIMIT = osqp.SolverStatus.OSQP_TIME_LIMIT_REACHED
_COLD_ITERATIONS = 3  # Gauss-Newton iterations when there is no previous plan
_COLD_QP_ITER = 4000  # OSQP iteration limit then
_RESCUE_TIME_S = 0.02  # time cap of the rescue solve after a warm solve ran out of iterations
_NO_TIME_LIMIT = 1e10  # OSQP's "no time limit" [s]
_COLD_TIME_S = 0.03  # time cap of each QP of a cold start [s]
_COLD_BUDGET_S = 0.035  # wall time all QPs of one cold start may take together [s]
_MIN_ROUND_S = 0.004  # a further cold round starts only with at least this much budget left [s]
_HESSIAN_REGULARISATION = 1e-6


class RTISolver:
    """Gauss-Newton real-time iteration with OSQP for a :class:`FrenetNLP`."""

    def __init__(
        self,
        problem: FrenetNLP,
        iterations: int = 1,
        max_qp_iter: int = 200,
        eps: float = 1e-3,
        accept_residual: float = 2e-2,
    ) -> None:
        self.problem = problem
        self.iterations = max(int(iterations), 1)
        w, p, f, g = (problem.nlp[k] for k in ("x", "p", "f", "g"))
        nv = int(w.numel())
        w_bar = ca.SX.sym("w_bar", nv)
        hessian = ca.hessian(f, w)[0] + _HESSIAN_REGULARISATION * ca.SX.eye(nv)
        hessian_upper = ca.triu(ca.substitute(hessian, w, ca.DM.zeros(nv)))
        gradient0 = ca.substitute(ca.gradient(f, w), w, ca.DM.zeros(nv))
        jac = ca.jacobian(g, w)
        jac_bar = ca.substitute(jac, w, w_bar)
        g_bar = ca.substitute(g, w, w_bar)
        shift = ca.mtimes(jac_bar, w_bar) - g_bar
        constraint_matrix = ca.vertcat(jac_bar, ca.SX.eye(nv))
        self._h_sparsity = hessian_upper.sparsity()
        self._a_sparsity = constraint_matrix.sparsity()
        self._data = ca.Function(
            "rti_qp_data",
            [w_bar, p],
            [
                ca.vertcat(*hessian_upper.nonzeros()),
                gradient0,
                ca.vertcat(*constraint_matrix.nonzeros()),
                shift,
            ],
        )
        self._objective = ca.Function("rti_objective", [w, p], [f, g])
        self._nv = nv
        self._ng = int(g.numel())
        self._max_qp_iter = max_qp_iter
        self._eps = eps
        self._accept_residual = accept_residual  # primal residual accepted at max_qp_iter
        # wall-time budgets of a cold start [s]; a probe outside the control loop raises them
        self.cold_budget_s = _COLD_BUDGET_S
        self.cold_time_s = _COLD_TIME_S
        self._qp: osqp.OSQP | None = None
        self._stats: dict[str, Any] = {}
        self._y_prev: np.ndarray | None = None
        self._h_prev: np.ndarray | None = None
        self._dual_shift = np.arange(self._ng + nv)
        for dst, source in _row_blocks(problem):
            self._dual_shift[dst] = np.arange(source.start, source.stop)

    def _matrices(self, h_nz: np.ndarray, a_nz: np.ndarray) -> tuple[csc_matrix, csc_matrix]:
        hs, as_ = self._h_sparsity, self._a_sparsity
        h = csc_matrix(
            (h_nz, np.array(hs.row()), np.array(hs.colind())), shape=(self._nv, self._nv)
        )
        a = csc_matrix(
            (a_nz, np.array(as_.row()), np.array(as_.colind())),
            shape=(self._ng + self._nv, self._nv),
        )
        return h, a

    def __call__(self, **args: Any) -> dict[str, np.ndarray]:
        w = np.asarray(args["x0"], dtype=float).reshape(-1).copy()
        p = np.asarray(args["p"], dtype=float).reshape(-1)
        lbx = np.clip(args["lbx"], -_INF, _INF)
        ubx = np.clip(args["ubx"], -_INF, _INF)
        lbg = np.clip(args["lbg"], -_INF, _INF)
        ubg = np.clip(args["ubg"], -_INF, _INF)
        warm_duals = args.get("lam_g0") is not None
        status, iterations, ok = "not_solved", 0, False
        y = None
        # a cold start (no shifted plan) gets a few full Gauss-Newton iterations
        rounds = self.iterations if warm_duals else max(self.iterations, _COLD_ITERATIONS)
        qp_limit = self._max_qp_iter if warm_duals else _COLD_QP_ITER
        time_cap = _NO_TIME_LIMIT if warm_duals else self.cold_time_s
        if self._qp is not None:
            self._qp.update_settings(max_iter=qp_limit, time_limit=time_cap)
        started = time.perf_counter()
        for round_index in range(rounds):
            if not warm_duals:
                # the rounds of a cold start share one budget, so the whole control step keeps
                # its 50 ms deadline; after a usable round, a plan is there if time runs out
                left = self.cold_budget_s - (time.perf_counter() - started)
                if round_index > 0 and left < _MIN_ROUND_S:
                    break
                time_cap = min(self.cold_time_s, max(left, _MIN_ROUND_S))
                if self._qp is not None:
                    self._qp.update_settings(time_limit=time_cap)
            h_nz, grad, a_nz, shift = (np.asarray(v).reshape(-1) for v in self._data(w, p))
            lower = np.concatenate([lbg + shift, lbx])
            upper = np.concatenate([ubg + shift, ubx])
            if self._qp is None:
                h, a = self._matrices(h_nz, a_nz)
                self._qp = osqp.OSQP()
                self._qp.setup(
                    h, grad, a, lower, upper,
                    eps_abs=self._eps, eps_rel=self._eps, max_iter=qp_limit,
                    polishing=False, warm_starting=True, adaptive_rho=True, verbose=False,
                    check_termination=5, time_limit=time_cap,
                )
            elif self._h_prev is not None and np.array_equal(h_nz, self._h_prev):
                self._qp.update(q=grad, l=lower, u=upper, Ax=a_nz)
            else:
                self._qp.update(q=grad, l=lower, u=upper, Px=h_nz, Ax=a_nz)
            self._h_prev = h_nz
            y_start = self._shifted_duals() if warm_duals else None
            if y_start is not None:
                self._qp.warm_start(x=w, y=y_start)
            else:
                self._qp.warm_start(x=w)
            result = self._qp.solve(raise_error=False)
            iterations += int(result.info.iter)
            if result.info.status_val == _MAX_ITER and qp_limit < _COLD_QP_ITER:
                # rescue: continue from OSQP's own iterate with a larger, time-capped budget
                self._qp.update_settings(max_iter=_COLD_QP_ITER, time_limit=_RESCUE_TIME_S)
                result = self._qp.solve(raise_error=False)
                iterations += int(result.info.iter)
                self._qp.update_settings(max_iter=qp_limit, time_limit=time_cap)
            status = str(result.info.status)
            converged = result.info.status_val in _CONVERGED
            usable = (
                result.info.status_val in (_MAX_ITER, _TIME_LIMIT)
                and result.info.prim_res <= self._accept_residual
            )
            ok = (converged or usable) and result.x is not None
            if not ok or not np.all(np.isfinite(result.x)):
                ok = False
                break
            w = np.asarray(result.x, dtype=float)
            y = np.asarray(result.y, dtype=float)
        if ok:
            f_val, g_val = float(result.info.obj_val), None
        else:
            f_val, g_val = self._objective(w, p)
        if ok and y is not None:
            self._y_prev = y
        self._stats = {
            "success": ok,
            "return_status": status,
            "iter_count": iterations,
        }
        lam_g = -y[: self._ng] if y is not None else np.zeros(self._ng)
        lam_x = -y[self._ng:] if y is not None else np.zeros(self._nv)
        return {
            "x": w,
            "f": float(f_val),
            "g": None if g_val is None else np.asarray(g_val).reshape(-1),
            "lam_g": lam_g,
            "lam_x": lam_x,
        }

    def _shifted_duals(self) -> np.ndarray | None:
        """Previous OSQP duals shifted one stage forward (rows and bound rows)."""
        if self._y_prev is None:
            return None
        return self._y_prev[self._dual_shift]

    def stats(self) -> dict[str, Any]:
        return dict(self._stats)


def _row_blocks(problem: FrenetNLP) -> list[tuple[slice, slice]]:
    """(destination, source) row slices that shift the QP duals by one stage."""
    n = problem.horizon
    first = NX + NX + problem.stage_constraints  # gap, initial state, path of stage 0
    per_stage = NX + problem.stage_constraints
    blocks: list[tuple[slice, slice]] = []
    for k in range(1, n - 1):
        dst = first + (k - 1) * per_stage
        blocks.append((slice(dst, dst + per_stage), slice(dst + per_stage, dst + 2 * per_stage)))
    ng = first + (n - 1) * per_stage
    stride = NX + NU
    for k in range(1, n - 1):
        dst = ng + k * stride
        blocks.append((slice(dst, dst + stride), slice(dst + stride, dst + 2 * stride)))
    return blocks
