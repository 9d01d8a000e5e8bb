"""Solver back ends for the MPC's NLP.

- ``rti``: real-time iteration, one Gauss-Newton SQP step per control step, QP by OSQP
  (:mod:`policyllm.mpc.rti`); the default, fastest in our measurements;
- ``fatrop``: FATROP interior point (structure-exploiting; ships with CasADi);
- ``sqp_qrqp``: CasADi's sqpmethod with the QRQP active-set QP solver, few iterations;
- ``ipopt``: IPOPT interior point, warm-started.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import casadi as ca

from .nlp import FrenetNLP

__all__ = ["SOLVERS", "SolverSetup", "make_solver", "solve_succeeded"]

SOLVERS = ("fatrop", "sqp_qrqp", "ipopt", "rti")


@dataclass(frozen=True)
class SolverSetup:
    """Iteration limits and tolerances shared by the back ends."""

    max_iter: int = 40  # interior-point iterations (fatrop, ipopt)
    sqp_max_iter: int = 4  # SQP iterations per step (warm-started, real-time flavour)
    rti_iterations: int = 1  # Gauss-Newton iterations per step of the "rti" back end
    tol: float = 1e-3  # optimality tolerance (a 20 Hz MPC re-solves every step anyway)
    acceptable_violation: float = 1e-3  # max constraint violation accepted at an iteration limit


def _common(setup: SolverSetup) -> dict[str, Any]:
    return {"print_time": False, "error_on_fail": False}


def make_solver(name: str, problem: FrenetNLP, setup: SolverSetup | None = None) -> Any:
    """Create the CasADi solver function ``name`` for ``problem``."""
    setup = setup or SolverSetup()
    opts = _common(setup)
    if name == "fatrop":
        opts.update(
            {
                "structure_detection": "auto",
                "equality": problem.equality,
                "expand": True,
                "fatrop": {
                    "print_level": 0,
                    "max_iter": setup.max_iter,
                    "tol": setup.tol,
                    "mu_init": 1e-3,  # warm-started from the shifted plan: start near the edge
                },
            }
        )
        return ca.nlpsol("mpc_fatrop", "fatrop", problem.nlp, opts)
    if name == "ipopt":
        opts.update(
            {
                "expand": True,
                "ipopt": {
                    "print_level": 0,
                    "sb": "yes",
                    "max_iter": setup.max_iter * 2,
                    "tol": setup.tol,
                    "acceptable_tol": 1e-3,
                    "acceptable_iter": 3,
                    "mu_init": 1e-2,
                    "warm_start_init_point": "yes",
                    "warm_start_bound_push": 1e-6,
                    "warm_start_mult_bound_push": 1e-6,
                    "mu_strategy": "adaptive",
                },
            }
        )
        return ca.nlpsol("mpc_ipopt", "ipopt", problem.nlp, opts)
    if name == "sqp_qrqp":
        opts.update(
            {
                "expand": True,
                "qpsol": "qrqp",
                "qpsol_options": {
                    "print_iter": False,
                    "print_header": False,
                    "print_info": False,
                    "error_on_fail": False,
                    "max_iter": 200,  # bounds the active-set tail (it can run for seconds)
                },
                "max_iter": setup.sqp_max_iter,
                "tol_pr": setup.tol,
                "tol_du": setup.tol,
                "print_header": False,
                "print_iteration": False,
                "print_status": False,
                "hessian_approximation": "exact",
                "convexify_strategy": "regularize",
            }
        )
        return ca.nlpsol("mpc_sqp", "sqpmethod", problem.nlp, opts)
    if name == "rti":
        from .rti import RTISolver

        return RTISolver(problem, iterations=setup.rti_iterations)
    raise ValueError(f"unknown MPC solver {name!r}; choose one of {', '.join(SOLVERS)}")


def solve_succeeded(stats: dict[str, Any], violation: float, setup: SolverSetup) -> bool:
    """Whether a solve is usable: converged, or stopped at the iteration limit yet feasible."""
    if stats.get("success", False):
        return True
    status = str(stats.get("return_status", ""))
    hit_limit = any(word in status.lower() for word in ("max", "limit", "iter", "acceptable"))
    return hit_limit and violation <= setup.acceptable_violation
