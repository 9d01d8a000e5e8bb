"""Regenerate the test track files in this folder (deterministic; run from the repo root).

    python tests/data/tracks/make_test_tracks.py

- ``kidney_centerline.csv``: TUMFTM centerline CSV of a kidney-shaped circuit, 1.7-2.3 m wide.
- ``triangle_global_waypoints.json``: ForzaETH waypoints (racing line, walls, speeds) of a
  rounded-triangle circuit, 2.0 m wide.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from policyllm.sim.track import build_track
from policyllm.sim.track_io import save_forzaeth_json, save_tumftm_csv

HERE = Path(__file__).resolve().parent


def _polar(base: float, harmonics: list[tuple[int, float, float]], stretch=(1.0, 1.0), n=360):
    theta = np.linspace(0.0, 2.0 * math.pi, n, endpoint=False)
    r = np.ones_like(theta)
    for k, amp, phase in harmonics:
        r += amp * np.cos(k * theta + phase)
    r *= base
    return stretch[0] * r * np.cos(theta), stretch[1] * r * np.sin(theta)


def main() -> None:
    x, y = _polar(6.0, [(2, 0.22, 0.0), (3, 0.12, 0.8)], stretch=(1.3, 1.0))
    theta = np.linspace(0.0, 2.0 * math.pi, len(x), endpoint=False)
    half = 1.0 + 0.15 * np.sin(3.0 * theta)
    kidney = build_track("kidney", x, y, half, half, source="generated")
    save_tumftm_csv(kidney, HERE / "kidney_centerline.csv")

    x, y = _polar(6.5, [(3, 0.16, 0.3)], stretch=(1.1, 1.0))
    half = np.full(len(x), 1.0)
    triangle = build_track("triangle", x, y, half, half, source="generated")
    save_forzaeth_json(triangle, HERE / "triangle_global_waypoints.json")


if __name__ == "__main__":
    main()
