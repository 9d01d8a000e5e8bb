"""The MPC's nonlinear program: variables, parameters, cost and constraints (built once).

Variables, stage by stage (the order FATROP's structure detection needs):
``w = [x_0, u_0, x_1, u_1, ..., x_{N-1}, u_{N-1}, x_N]`` with ``x = [s, n, dphi, delta, v]`` and
``u = [ddelta, a, eps_n, eps_v, eps_lat]`` (the ``eps`` are slacks of the soft constraints).

Parameters ``p`` (everything that may change between steps, so nothing is ever rebuilt):
the measured state ``x_init`` (5), the MPC's slots in :data:`SLOT_NAMES` order (each fed by
the parameter the space binds to it, see :mod:`policyllm.spec.slots`), and per
stage ``k = 0..N`` the line's curvature ``kappa_k``, the reference speed ``v_ref_k`` and the
corridor ``n_lo_k <= n <= n_up_k`` (walls less half the car width, before the safety margin).

Constraints ordered ``[gap_0, path_0, gap_1, path_1, ..., path_{N-1}]`` with
``gap_k = x_{k+1} - F(x_k, u_k)`` and the path constraints of stage k (all ``<= 0`` except the
initial-state equality in stage 0).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from ..spec.slots import SLOT_NAMES
from .model import rk4_step

__all__ = ["SLOT_NAMES", "SlackWeights", "FrenetNLP", "build_nlp", "NX", "NU"]

NX = 5  # s, n, dphi, delta, v
NU = 5  # ddelta, a, eps_n, eps_v, eps_lat
_STAGE_PARAMS = 4  # kappa, v_ref, n_lo, n_up


@dataclass(frozen=True)
class SlackWeights:
    """Penalties of the soft constraints: linear (exact penalty) and quadratic parts.

    The linear parts make the penalty exact (no slack while a feasible plan exists, as long as
    they exceed the constraints' multipliers); the small quadratic parts keep the QP strictly
    convex in the slacks without the ill-conditioning large ones cause (a closed corridor then
    converges in ~200 OSQP iterations instead of ~700, so a busy machine does not turn it into
    a failed step).

    The walls weigh most: a speed window or lateral limit that cannot be met from the current
    state gives way before the corridor does (e.g. v_min = 8 m/s on a hairpin slows down
    rather than hitting the wall).
    """

    corridor_linear: float = 100.0  # per m
    corridor_quadratic: float = 50.0  # per m^2
    speed_linear: float = 10.0  # per m/s
    speed_quadratic: float = 10.0  # per (m/s)^2
    lateral_linear: float = 20.0  # per m/s^2
    lateral_quadratic: float = 10.0  # per (m/s^2)^2


@dataclass
class FrenetNLP:
    """The symbolic NLP plus the constant bounds and packing helpers."""

    horizon: int
    dt_s: float
    nlp: dict[str, ca.SX]
    lbx: np.ndarray
    ubx: np.ndarray
    lbg: np.ndarray
    ubg: np.ndarray
    equality: list[bool]
    n_param: int
    stage_constraints: int
    x_index: np.ndarray = field(repr=False)  # (N+1, NX) indices into w
    u_index: np.ndarray = field(repr=False)  # (N, NU) indices into w

    @property
    def n_var(self) -> int:
        return int(self.lbx.size)

    def pack_parameters(
        self,
        x_init: np.ndarray,
        tunables: np.ndarray,
        kappa: np.ndarray,
        v_ref: np.ndarray,
        n_lo: np.ndarray,
        n_up: np.ndarray,
    ) -> np.ndarray:
        """The parameter vector for one solve (stage arrays have N+1 entries)."""
        stages = np.column_stack([kappa, v_ref, n_lo, n_up]).reshape(-1)
        return np.concatenate([x_init, tunables, stages])

    def unpack(self, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(states (N+1, 5), inputs (N, 5)) from a solution vector."""
        w = np.asarray(w).reshape(-1)
        return w[self.x_index], w[self.u_index]

    def pack(self, states: np.ndarray, inputs: np.ndarray) -> np.ndarray:
        """Solution vector from states (N+1, 5) and inputs (N, 5)."""
        w = np.empty(self.n_var)
        w[self.x_index] = states
        w[self.u_index] = inputs
        return w


def build_nlp(
    horizon: int,
    dt_s: float,
    wheelbase_m: float,
    max_steer_rad: float,
    max_steer_rate_radps: float,
    slack: SlackWeights | None = None,
    terminal_factor: float = 5.0,
) -> FrenetNLP:
    """Build the parametric NLP once; every tunable enters through ``p``."""
    slack = slack or SlackWeights()
    n = horizon
    x_init = ca.SX.sym("x_init", NX)
    theta = ca.SX.sym("theta", len(SLOT_NAMES))
    tun = {name: theta[i] for i, name in enumerate(SLOT_NAMES)}
    stage_p = ca.SX.sym("stage", _STAGE_PARAMS, n + 1)
    p = ca.vertcat(x_init, theta, ca.vec(stage_p))

    xs = [ca.SX.sym(f"x{k}", NX) for k in range(n + 1)]
    us = [ca.SX.sym(f"u{k}", NU) for k in range(n)]
    w_parts: list[ca.SX] = []
    for k in range(n):
        w_parts += [xs[k], us[k]]
    w_parts.append(xs[n])
    w = ca.vertcat(*w_parts)

    margin = tun["wall_margin"]
    cost = 0
    g_parts: list[ca.SX] = []
    equality: list[bool] = []
    for k in range(n):
        x, u = xs[k], us[k]
        kappa, v_ref, n_lo, n_up = (stage_p[i, k] for i in range(_STAGE_PARAMS))
        # dynamics gap first, then the path constraints of stage k
        g_parts.append(xs[k + 1] - rk4_step(x, u[0:2], kappa, dt_s, wheelbase_m))
        equality += [True] * NX
        path: list[ca.SX] = []
        if k == 0:
            path.append(x - x_init)
            equality += [True] * NX
        eps_n, eps_v, eps_lat = u[2], u[3], u[4]
        lat_acc = x[4] ** 2 * ca.tan(x[3]) / wheelbase_m
        path += [
            x[1] - eps_n - (n_up - margin),  # left wall (soft)
            (n_lo + margin) - x[1] - eps_n,  # right wall (soft)
            x[4] - eps_v - tun["speed_upper"],  # speed window (soft)
            tun["speed_lower"] - x[4] - eps_v,
            lat_acc - eps_lat - tun["lateral_accel_upper"],  # lateral acceleration (soft)
            -tun["lateral_accel_upper"] - lat_acc - eps_lat,
            tun["accel_lower"] - u[1],  # acceleration window (hard)
            u[1] - tun["accel_upper"],
        ]
        equality += [False] * 8
        g_parts.append(ca.vertcat(*path))
        cost += (
            tun["lateral_weight"] * x[1] ** 2
            + tun["heading_weight"] * x[2] ** 2
            + tun["speed_weight"] * (x[4] - v_ref) ** 2
            + tun["accel_weight"] * u[1] ** 2
            + tun["steer_rate_weight"] * u[0] ** 2
            + slack.corridor_linear * eps_n
            + slack.corridor_quadratic * eps_n**2
            + slack.speed_linear * eps_v
            + slack.speed_quadratic * eps_v**2
            + slack.lateral_linear * eps_lat
            + slack.lateral_quadratic * eps_lat**2
        )
    x_end = xs[n]
    cost += terminal_factor * (
        tun["lateral_weight"] * x_end[1] ** 2
        + tun["heading_weight"] * x_end[2] ** 2
        + tun["speed_weight"] * (x_end[4] - stage_p[1, n]) ** 2
    )
    g = ca.vertcat(*g_parts)

    lbg = np.array([0.0 if eq else -np.inf for eq in equality])
    ubg = np.zeros(len(equality))
    x_lo = np.array([-np.inf, -np.inf, -np.inf, -max_steer_rad, -np.inf])
    x_hi = np.array([np.inf, np.inf, np.inf, max_steer_rad, np.inf])
    u_lo = np.array([-max_steer_rate_radps, -np.inf, 0.0, 0.0, 0.0])
    u_hi = np.array([max_steer_rate_radps, np.inf, np.inf, np.inf, np.inf])
    lbx = np.concatenate([np.concatenate([x_lo, u_lo])] * n + [x_lo])
    ubx = np.concatenate([np.concatenate([x_hi, u_hi])] * n + [x_hi])
    # the measured state may sit a hair outside the steering bounds (servo overshoot)
    lbx[3] -= 1e-3
    ubx[3] += 1e-3
    stride = NX + NU
    x_index = np.array([[k * stride + i for i in range(NX)] for k in range(n + 1)])
    u_index = np.array([[k * stride + NX + i for i in range(NU)] for k in range(n)])
    return FrenetNLP(
        horizon=n,
        dt_s=dt_s,
        nlp={"x": w, "p": p, "f": cost, "g": g},
        lbx=lbx,
        ubx=ubx,
        lbg=lbg,
        ubg=ubg,
        equality=equality,
        n_param=int(p.numel()),
        stage_constraints=8,
        x_index=x_index,
        u_index=u_index,
    )
