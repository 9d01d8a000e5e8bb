"""Control metrics of a closed-loop run, as the MPCxLLM paper defines them.

- ``E_C``: RMSE of the lateral distance to the centerline [m] (``d_pos``);
- ``E_V``: RMSE of the speed to a reference speed [m/s] (1.25 m/s in the paper);
- ``E_R``: RMSE of the speed to -1 m/s (reversing) [m/s];
- ``E_S``: RMSE of the acceleration magnitude ``sqrt(a_long^2 + a_lat^2)`` [m/s^2]
  (smoothness), with its longitudinal and lateral parts;
- laps completed, crashes, first lap time.

By default the metrics cover the first completed lap (all samples when no lap was completed,
e.g. a fixed-time reversing run).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Literal

import numpy as np

from ..sim.loop import Trajectory

__all__ = ["ControlMetrics", "compute_metrics", "rmse", "PAPER_REFERENCE_SPEED_MPS",
           "PAPER_REVERSE_SPEED_MPS"]

PAPER_REFERENCE_SPEED_MPS = 1.25
PAPER_REVERSE_SPEED_MPS = -1.0

Scope = Literal["first_lap", "all"]


def rmse(values: np.ndarray, reference: float | np.ndarray = 0.0) -> float:
    """Root mean square of ``values - reference`` (NaN for no samples)."""
    values = np.asarray(values, dtype=float)
    if values.size == 0:
        return math.nan
    return float(np.sqrt(np.mean((values - reference) ** 2)))


@dataclass(frozen=True)
class ControlMetrics:
    """Metrics of one run over its scope (see module docstring)."""

    E_C: float  # [m]
    E_V: float  # [m/s]
    E_R: float  # [m/s]
    E_S: float  # [m/s^2]
    E_S_long: float  # [m/s^2]
    E_S_lat: float  # [m/s^2]
    laps: int
    crashes: int
    lap_time_s: float | None
    mean_speed_mps: float
    duration_s: float  # time covered by the scope [s]
    samples: int
    reference_speed_mps: float
    scope: str

    def as_dict(self) -> dict[str, float | int | str | None]:
        return asdict(self)


def compute_metrics(
    trajectory: Trajectory,
    reference_speed_mps: float = PAPER_REFERENCE_SPEED_MPS,
    reverse_speed_mps: float = PAPER_REVERSE_SPEED_MPS,
    scope: Scope = "first_lap",
    skip_s: float = 0.0,
) -> ControlMetrics:
    """Metrics of ``trajectory`` over ``scope``, ignoring the first ``skip_s`` seconds."""
    t = trajectory.states["time"]
    if scope == "first_lap":
        mask = trajectory.first_lap_mask()
    elif scope == "all":
        mask = np.ones(len(t), dtype=bool)
    else:
        raise ValueError(f"unknown metrics scope {scope!r}")
    mask = mask & (t >= t[0] + skip_s)
    v = trajectory.states["v"][mask]
    d = trajectory.states["d_pos"][mask]
    a_long = trajectory.states["a_long"][mask]
    a_lat = trajectory.states["a_lat"][mask]
    magnitude = np.hypot(a_long, a_lat)
    crashes = sum(1 for e in trajectory.events if e.kind == "crash")
    covered = float(t[mask][-1] - t[mask][0]) if mask.any() else 0.0
    return ControlMetrics(
        E_C=rmse(d),
        E_V=rmse(v, reference_speed_mps),
        E_R=rmse(v, reverse_speed_mps),
        E_S=rmse(magnitude),
        E_S_long=rmse(a_long),
        E_S_lat=rmse(a_lat),
        laps=trajectory.laps_completed,
        crashes=crashes,
        lap_time_s=trajectory.lap_times[0] if trajectory.lap_times else None,
        mean_speed_mps=float(v.mean()) if v.size else math.nan,
        duration_s=covered,
        samples=int(mask.sum()),
        reference_speed_mps=reference_speed_mps,
        scope=scope,
    )
