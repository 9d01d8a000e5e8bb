"""The guard's affine model of the MPC's kinematics (mpc.linearise) against the RK4 step."""

from __future__ import annotations

import casadi as ca
import numpy as np

from policyllm.mpc.linearise import HorizonPlan, linearise
from policyllm.mpc.model import rk4_step

DT_S, WHEELBASE_M = 0.05, 0.33


def _step(x: np.ndarray, u: np.ndarray, kappa: float) -> np.ndarray:
    """The RK4 step evaluated numerically, the reference for the linearisation."""
    xs, us, ks = ca.SX.sym("x", 5), ca.SX.sym("u", 2), ca.SX.sym("k")
    fn = ca.Function("f", [xs, us, ks], [rk4_step(xs, us, ks, DT_S, WHEELBASE_M)])
    return np.asarray(fn(x, u, kappa)).ravel()


def _plan(rng: np.random.Generator, n: int) -> HorizonPlan:
    states = np.column_stack([
        np.linspace(0.0, 3.0, n + 1), rng.uniform(-0.3, 0.3, n + 1),
        rng.uniform(-0.2, 0.2, n + 1), rng.uniform(-0.3, 0.3, n + 1),
        rng.uniform(0.5, 5.0, n + 1)])
    inputs = np.column_stack([rng.uniform(-1.0, 1.0, n), rng.uniform(-3.0, 3.0, n)])
    return HorizonPlan(states=states, inputs=inputs, kappa=rng.uniform(-0.5, 0.5, n + 1),
                       n_lo=-np.ones(n + 1), n_up=np.ones(n + 1))


def test_the_affine_model_is_the_rk4_step_and_its_jacobian_along_the_plan():
    rng = np.random.default_rng(3)
    plan = _plan(rng, 12)
    lin = linearise(plan, DT_S, WHEELBASE_M)
    assert lin.a.shape == (12, 4, 4) and lin.b.shape == (12, 4, 2) and lin.c.shape == (12, 4)
    for k in (0, 5, 11):
        x, u, kappa = plan.states[k], plan.inputs[k], float(plan.kappa[k])
        affine = lin.a[k] @ x[1:] + lin.b[k] @ u + lin.c[k]
        assert np.allclose(affine, _step(x, u, kappa)[1:], atol=1e-12)
        # a small move of the state and input: the affine model's error is second order
        dx = np.concatenate([[0.0], rng.normal(size=4)]) * 1e-4
        du = rng.normal(size=2) * 1e-4
        moved = lin.a[k] @ (x + dx)[1:] + lin.b[k] @ (u + du) + lin.c[k]
        assert np.max(np.abs(moved - _step(x + dx, u + du, kappa)[1:])) < 1e-6
